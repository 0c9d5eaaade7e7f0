//! Shared test helpers: an independent planar reference model of AMBER-3M built from
//! models/amber3m.urdf (the source of truth), a leg inverse kinematics, a standing pose.
//!
//! The comparison that matters is MuJoCo vs the `models` crate (tests/mujoco_model.rs); this
//! reference is a second, independent opinion (it shares no code with either).
#![allow(dead_code)]

use std::path::PathBuf;

pub const URDF_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/amber3m.urdf");
pub const MJCF_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/amber3m.xml");

pub fn mjcf_path() -> PathBuf {
    PathBuf::from(MJCF_PATH)
}

/// One rigid body of the planar chain.
#[derive(Clone, Debug)]
pub struct Body {
    pub name: String,
    pub mass: f64,
    pub iyy: f64,
    /// COM in the body frame, (x, z).
    pub com: [f64; 2],
    /// Index of the parent body (None for the torso).
    pub parent: Option<usize>,
    /// Joint origin in the parent frame, (x, z).
    pub origin: [f64; 2],
    /// Generalized-coordinate index of the joint that turns this body relative to its parent
    /// (the torso: 2 = pitch).
    pub dof: usize,
}

/// The planar reference: bodies + armature per dof + gravity.
#[derive(Clone, Debug)]
pub struct Planar {
    pub bodies: Vec<Body>,
    pub armature: [f64; 7],
    pub g: f64,
}

fn num(node: roxmltree::Node, attr: &str) -> f64 {
    node.attribute(attr).unwrap_or_else(|| panic!("missing {attr}")).parse().unwrap()
}

fn xyz(s: &str) -> [f64; 3] {
    let v: Vec<f64> = s.split_whitespace().map(|t| t.parse().unwrap()).collect();
    [v[0], v[1], v[2]]
}

impl Planar {
    /// Build from the URDF (masses, COMs, I_yy, joint origins, gear and rotor inertia).
    pub fn from_urdf(g: f64) -> Planar {
        let text = std::fs::read_to_string(URDF_PATH).expect("read URDF");
        let doc = roxmltree::Document::parse(&text).expect("parse URDF");
        let root = doc.root_element();
        let link = |name: &str| {
            root.children()
                .find(|n| n.has_tag_name("link") && n.attribute("name") == Some(name))
                .unwrap_or_else(|| panic!("no link {name}"))
        };
        let joint = |name: &str| {
            root.children()
                .find(|n| n.has_tag_name("joint") && n.attribute("name") == Some(name))
                .unwrap_or_else(|| panic!("no joint {name}"))
        };
        let inertial = |name: &str| {
            let l = link(name);
            let i = l.children().find(|n| n.has_tag_name("inertial")).unwrap();
            let origin = i.children().find(|n| n.has_tag_name("origin")).unwrap();
            let p = xyz(origin.attribute("xyz").unwrap());
            let mass = num(i.children().find(|n| n.has_tag_name("mass")).unwrap(), "value");
            let iyy = num(i.children().find(|n| n.has_tag_name("inertia")).unwrap(), "iyy");
            (mass, iyy, [p[0], p[2]])
        };
        let jorigin = |name: &str| {
            let j = joint(name);
            let o = j.children().find(|n| n.has_tag_name("origin")).unwrap();
            let p = xyz(o.attribute("xyz").unwrap());
            let axis = xyz(j.children().find(|n| n.has_tag_name("axis")).unwrap().attribute("xyz").unwrap());
            assert_eq!(axis, [0.0, 1.0, 0.0], "joint {name} must turn about +y");
            [p[0], p[2]]
        };
        let mut bodies = Vec::new();
        let (m, i, c) = inertial("torso");
        bodies.push(Body { name: "torso".into(), mass: m, iyy: i, com: c, parent: None, origin: [0.0; 2], dof: 2 });
        for (side, hip_dof) in [("left", 3usize), ("right", 5usize)] {
            let (m, i, c) = inertial(&format!("{side}_thigh"));
            let thigh = bodies.len();
            bodies.push(Body {
                name: format!("{side}_thigh"),
                mass: m,
                iyy: i,
                com: c,
                parent: Some(0),
                origin: jorigin(&format!("{side}_hip")),
                dof: hip_dof,
            });
            let (m, i, c) = inertial(&format!("{side}_shin"));
            bodies.push(Body {
                name: format!("{side}_shin"),
                mass: m,
                iyy: i,
                com: c,
                parent: Some(thigh),
                origin: jorigin(&format!("{side}_knee")),
                dof: hip_dof + 1,
            });
        }
        // Reflected rotor inertia N^2 I_rotor from each transmission.
        let mut armature = [0.0; 7];
        for t in root.children().filter(|n| n.has_tag_name("transmission")) {
            let jname = t.children().find(|n| n.has_tag_name("joint")).unwrap().attribute("name").unwrap();
            let act = t.children().find(|n| n.has_tag_name("actuator")).unwrap();
            let text_of = |tag: &str| -> f64 {
                act.children().find(|n| n.has_tag_name(tag)).unwrap().text().unwrap().trim().parse().unwrap()
            };
            let n = text_of("mechanicalReduction");
            let ir = text_of("rotorInertia");
            let dof = match jname {
                "left_hip" => 3,
                "left_knee" => 4,
                "right_hip" => 5,
                "right_knee" => 6,
                other => panic!("unexpected transmission joint {other}"),
            };
            armature[dof] = n * n * ir;
        }
        Planar { bodies, armature, g }
    }

    /// Dofs whose angles add up to the absolute angle of body `b`.
    fn angle_dofs(&self, b: usize) -> Vec<usize> {
        let mut out = Vec::new();
        let mut cur = Some(b);
        while let Some(i) = cur {
            out.push(self.bodies[i].dof);
            cur = self.bodies[i].parent;
        }
        out
    }

    /// Terms (frame body, vector in that frame) whose rotated sum + base gives the COM of `b`.
    fn com_terms(&self, b: usize) -> Vec<(usize, [f64; 2])> {
        let mut terms = vec![(b, self.bodies[b].com)];
        let mut cur = b;
        while let Some(p) = self.bodies[cur].parent {
            terms.push((p, self.bodies[cur].origin));
            cur = p;
        }
        terms
    }

    fn angle(&self, b: usize, q: &[f64; 7]) -> f64 {
        self.angle_dofs(b).iter().map(|&i| q[i]).sum()
    }

    /// Total mass.
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// COM position of body `b`, its Jacobian (2 x 7) and the velocity-product acceleration
    /// (Jdot qdot).
    fn com_kinematics(&self, b: usize, q: &[f64; 7], qd: &[f64; 7]) -> ([f64; 2], [[f64; 7]; 2], [f64; 2]) {
        let mut p = [q[0], q[1]];
        let mut jac = [[0.0; 7]; 2];
        jac[0][0] = 1.0;
        jac[1][1] = 1.0;
        let mut abias = [0.0; 2];
        for (frame, v) in self.com_terms(b) {
            let phi = self.angle(frame, q);
            let phid: f64 = self.angle_dofs(frame).iter().map(|&i| qd[i]).sum();
            let (s, c) = phi.sin_cos();
            // R(phi) (x, z) = (c x + s z, -s x + c z); dR/dphi (x, z) = (-s x + c z, -c x - s z).
            let r = [c * v[0] + s * v[1], -s * v[0] + c * v[1]];
            let dr = [-s * v[0] + c * v[1], -c * v[0] - s * v[1]];
            p[0] += r[0];
            p[1] += r[1];
            for &i in &self.angle_dofs(frame) {
                jac[0][i] += dr[0];
                jac[1][i] += dr[1];
            }
            abias[0] -= phid * phid * r[0];
            abias[1] -= phid * phid * r[1];
        }
        (p, jac, abias)
    }

    /// D(q) = sum_b m J^T J + I w w^T + diag(armature).
    pub fn mass_matrix(&self, q: &[f64; 7]) -> [[f64; 7]; 7] {
        let mut d = [[0.0; 7]; 7];
        for b in 0..self.bodies.len() {
            let (_, jac, _) = self.com_kinematics(b, q, &[0.0; 7]);
            let mut w = [0.0; 7];
            for &i in &self.angle_dofs(b) {
                w[i] = 1.0;
            }
            let (m, iyy) = (self.bodies[b].mass, self.bodies[b].iyy);
            for r in 0..7 {
                for c in 0..7 {
                    d[r][c] += m * (jac[0][r] * jac[0][c] + jac[1][r] * jac[1][c]) + iyy * w[r] * w[c];
                }
            }
        }
        for i in 0..7 {
            d[i][i] += self.armature[i];
        }
        d
    }

    /// h(q, qdot) = sum_b m J^T (Jdot qdot + g e_z) (projected Newton-Euler; planar bodies
    /// have no gyroscopic term).
    pub fn bias(&self, q: &[f64; 7], qd: &[f64; 7]) -> [f64; 7] {
        let mut h = [0.0; 7];
        for b in 0..self.bodies.len() {
            let (_, jac, abias) = self.com_kinematics(b, q, qd);
            let m = self.bodies[b].mass;
            let f = [m * abias[0], m * (abias[1] + self.g)];
            for i in 0..7 {
                h[i] += jac[0][i] * f[0] + jac[1][i] * f[1];
            }
        }
        h
    }

    /// Foot point (shin end) of each leg: the shin origin + R(shin angle) (0, -shin length).
    pub fn feet(&self, q: &[f64; 7], shin_length: f64) -> [[f64; 2]; 2] {
        let mut out = [[0.0; 2]; 2];
        for (k, thigh) in [1usize, 3].into_iter().enumerate() {
            let shin = thigh + 1;
            let ta = self.angle(thigh, q);
            let sa = self.angle(shin, q);
            let knee = self.bodies[shin].origin; // in the thigh frame
            let rot = |phi: f64, v: [f64; 2]| {
                let (s, c) = f64::sin_cos(phi);
                [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
            };
            let a = rot(ta, knee);
            let b = rot(sa, [0.0, -shin_length]);
            out[k] = [q[0] + a[0] + b[0], q[1] + a[1] + b[1]];
        }
        out
    }
}

/// Leg inverse kinematics (torso upright): joint angles (hip, knee >= 0) that put the foot at
/// `(dx, dz)` from the hip. Angles about +y, measured as atan2(x, z).
pub fn leg_ik(dx: f64, dz: f64, l1: f64, l2: f64) -> (f64, f64) {
    let d2 = dx * dx + dz * dz;
    let ck = ((d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
    let knee = ck.acos();
    let u = [-l2 * knee.sin(), -l1 - l2 * knee.cos()];
    let ang = |x: f64, z: f64| x.atan2(z);
    let hip = ang(dx, dz) - ang(u[0], u[1]);
    // Wrap to (-pi, pi].
    let hip = (hip + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI;
    (hip, knee)
}

pub const THIGH: f64 = 0.4064;
pub const SHIN: f64 = 0.4667;

/// A double-support standing pose: torso upright, hip at height `h`, feet at x = +-`half_step`
/// (left forward), feet points on z = 0.
pub fn standing_q(h: f64, half_step: f64) -> [f64; 7] {
    let (lh, lk) = leg_ik(half_step, -h, THIGH, SHIN);
    let (rh, rk) = leg_ik(-half_step, -h, THIGH, SHIN);
    [0.0, h, 0.0, lh, lk, rh, rk]
}

/// Norm-wise relative error: largest |a - b| over the largest |b|.
pub fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let num = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    let den = b.iter().map(|y| y.abs()).fold(f64::MIN_POSITIVE, f64::max);
    num / den
}
