//! The MuJoCo model (MJCF) of a [`Model`], as `amber model mjcf --urdf R.urdf -o R.xml` writes it.
//!
//! What is made from the model: the torso body at the hip axis with the planar root joints
//! `root_x` (slide x), `root_z` (slide z), `root_pitch` (hinge y) at qpos 0..3, then one body per
//! link with the link's name, its mass, COM and `I_yy` (as `diaginertia`, `inertiafromgeom` off:
//! the geoms carry no mass), one hinge per actuated joint with the joint's name, its range, and
//! `armature` = the reflected rotor inertia `N^2 I_rotor` written to full precision (0 with the
//! rotor inertia switched off); at each foot frame a sphere geom and a site with the foot's name;
//! one torque motor `JOINT_motor` per joint (gear 1, `ctrlrange` +- the URDF effort); capsules
//! for the eye.
//!
//! What is not in a URDF and is the project's, measured for AMBER-3M (see the header of
//! `models/amber3m.xml` for why): timestep 1 ms, `implicitfast`, elliptic cone, impratio 10,
//! Newton solver; point feet as spheres of [`FOOT_RADIUS`] with the floor plane lowered by it;
//! friction 0.6 (the paper's); contact and joint-limit `solref` (0.002, 1) (2 ms, critically
//! damped: MuJoCo's default 0.02 loses a third of the angular momentum the rigid impact map
//! keeps); `solimp` (0.9, 0.95, 0.001). Only the feet collide, and only with the floor.

use std::fmt::Write;

use crate::model::Model;

/// Foot sphere radius (m): the floor plane sits this much below z = 0, so a foot point in
/// contact is at z = 0 as in the rigid model.
pub const FOOT_RADIUS: f64 = 0.005;
/// Sliding friction of feet and floor (the paper's mu).
pub const FRICTION: f64 = 0.6;
/// Contact and joint-limit solref: time constant (s) and damping ratio.
pub const SOLREF: [f64; 2] = [0.002, 1.0];
/// Contact solimp (MuJoCo's default).
pub const SOLIMP: [f64; 3] = [0.9, 0.95, 0.001];
/// MuJoCo timestep (s): the 1 kHz control cycle.
pub const TIMESTEP: f64 = 0.001;

/// The MJCF text of `model`.
pub fn mjcf(model: &Model) -> String {
    let mut s = String::new();
    let f = |v: f64| format!("{v:?}");
    let _ = writeln!(s, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        s,
        "<!-- {}: made by `amber model mjcf` from its URDF (model hash {}); the contact, solver and \
         integration settings are the project's, documented in models/src/mjcf.rs. -->",
        model.name,
        model.identity().hash
    );
    let _ = writeln!(s, "<mujoco model=\"{}\">", model.name);
    let _ = writeln!(s, "  <compiler angle=\"radian\" inertiafromgeom=\"false\" autolimits=\"true\"/>");
    let _ = writeln!(
        s,
        "  <option timestep=\"{}\" gravity=\"0 0 {}\" integrator=\"implicitfast\" cone=\"elliptic\" impratio=\"10\" \
         solver=\"Newton\" iterations=\"100\" tolerance=\"1e-10\"/>",
        f(TIMESTEP),
        f(-model.gravity)
    );
    let solref = format!("{} {}", f(SOLREF[0]), f(SOLREF[1]));
    let solimp = format!("{} {} {}", f(SOLIMP[0]), f(SOLIMP[1]), f(SOLIMP[2]));
    let friction = format!("{} 0.005 0.0001", f(FRICTION));
    let _ = writeln!(s, "  <default>");
    let _ = writeln!(s, "    <geom contype=\"0\" conaffinity=\"0\" group=\"1\" rgba=\"0.6 0.6 0.7 1\"/>");
    let _ = writeln!(s, "    <joint damping=\"0\" frictionloss=\"0\" armature=\"0\"/>");
    let _ = writeln!(s, "    <default class=\"actuated\">");
    let _ = writeln!(s, "      <joint type=\"hinge\" axis=\"0 1 0\" solreflimit=\"{solref}\"/>");
    let _ = writeln!(s, "    </default>");
    let _ = writeln!(s, "    <default class=\"foot\">");
    let _ = writeln!(
        s,
        "      <geom type=\"sphere\" size=\"{}\" contype=\"1\" conaffinity=\"0\" condim=\"3\" friction=\"{friction}\" \
         solref=\"{solref}\" solimp=\"{solimp}\" group=\"2\" rgba=\"0.9 0.2 0.2 1\"/>",
        f(FOOT_RADIUS)
    );
    let _ = writeln!(s, "    </default>");
    let _ = writeln!(s, "    <motor gear=\"1\"/>");
    let _ = writeln!(s, "  </default>");
    let _ = writeln!(s, "  <worldbody>");
    let _ = writeln!(s, "    <light name=\"sun\" pos=\"0 -2 3\" dir=\"0 1 -1\" directional=\"true\"/>");
    let _ = writeln!(
        s,
        "    <geom name=\"floor\" type=\"plane\" pos=\"0 0 {}\" size=\"50 2 0.1\" contype=\"0\" conaffinity=\"1\" \
         condim=\"3\" friction=\"{friction}\" solref=\"{solref}\" solimp=\"{solimp}\" group=\"0\" rgba=\"0.8 0.8 0.8 1\"/>",
        f(-FOOT_RADIUS)
    );
    let torso = &model.links[0];
    let _ = writeln!(s, "    <body name=\"{}\" pos=\"0 0 0\">", torso.name);
    for (name, kind, axis) in
        [("root_x", "slide", "1 0 0"), ("root_z", "slide", "0 0 1"), ("root_pitch", "hinge", "0 1 0")]
    {
        let _ = writeln!(
            s,
            "      <joint name=\"{name}\" type=\"{kind}\" axis=\"{axis}\" pos=\"0 0 0\" limited=\"false\"/>"
        );
    }
    inertial(&mut s, 6, torso.com, torso.mass, torso.inertia);
    // The torso's capsule reaches from the hip to twice its COM height (a stand-in length).
    let top = (2.0 * torso.com[1]).max(0.1);
    let _ = writeln!(
        s,
        "      <geom name=\"{}_vis\" type=\"capsule\" fromto=\"0 0 0 0 0 {}\" size=\"0.04\"/>",
        torso.name,
        f(top)
    );
    for leg in 0..2 {
        let links: Vec<usize> = model.leg_links(leg).collect();
        let last = links.len() - 1;
        let y = if leg == 0 { 0.05 } else { -0.05 };
        let mut indent = 6;
        for (k, &li) in links.iter().enumerate() {
            let l = &model.links[li];
            let j = &model.joints[li - 1];
            let pad = " ".repeat(indent);
            let _ = writeln!(
                s,
                "{pad}<body name=\"{}\" pos=\"{} 0 {}\"{}>",
                l.name,
                f(l.joint_origin[0]),
                f(l.joint_origin[1]),
                if l.joint_pitch != 0.0 { format!(" euler=\"0 {} 0\"", f(l.joint_pitch)) } else { String::new() }
            );
            let _ = writeln!(
                s,
                "{pad}  <joint name=\"{}\" class=\"actuated\" axis=\"0 {} 0\" pos=\"0 0 0\" range=\"{} {}\" armature=\"{}\"/>",
                j.name,
                if l.axis_sign > 0.0 { 1 } else { -1 },
                f(j.lower),
                f(j.upper),
                f(model.armature(li - 1))
            );
            inertial(&mut s, indent + 2, l.com, l.mass, l.inertia);
            // The link's capsule: to the next joint, or to the foot from the last link.
            let end = if k < last { model.links[links[k + 1]].joint_origin } else { model.feet[leg].offset };
            let _ = writeln!(
                s,
                "{pad}  <geom name=\"{}_vis\" type=\"capsule\" fromto=\"0 {y} 0 {} {y} {}\" size=\"{}\"/>",
                l.name,
                f(end[0]),
                f(end[1]),
                if k < last { "0.025" } else { "0.02" }
            );
            if k == last {
                let foot = &model.feet[leg];
                let (x, z) = (f(foot.offset[0]), f(foot.offset[1]));
                let _ = writeln!(s, "{pad}  <geom name=\"{}\" class=\"foot\" pos=\"{x} 0 {z}\"/>", foot.name);
                let _ = writeln!(s, "{pad}  <site name=\"{}\" pos=\"{x} 0 {z}\" size=\"0.006\"/>", foot.name);
            }
            indent += 2;
        }
        for k in (0..links.len()).rev() {
            let _ = writeln!(s, "{}</body>", " ".repeat(6 + 2 * k));
        }
    }
    let _ = writeln!(s, "    </body>");
    let _ = writeln!(s, "  </worldbody>");
    let _ = writeln!(s, "  <actuator>");
    for j in &model.joints {
        let _ = writeln!(
            s,
            "    <motor name=\"{}_motor\" joint=\"{}\" ctrlrange=\"{} {}\"/>",
            j.name,
            j.name,
            f(-j.torque_limit),
            f(j.torque_limit)
        );
    }
    let _ = writeln!(s, "  </actuator>");
    let _ = writeln!(s, "</mujoco>");
    s
}

fn inertial(s: &mut String, indent: usize, com: [f64; 2], mass: f64, iyy: f64) {
    let _ = writeln!(
        s,
        "{}<inertial pos=\"{:?} 0 {:?}\" mass=\"{mass:?}\" diaginertia=\"{iyy:?} {iyy:?} {iyy:?}\"/>",
        " ".repeat(indent),
        com[0],
        com[1]
    );
}
