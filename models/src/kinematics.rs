//! Forward kinematics of links and feet, contact Jacobians and the centre of mass.
//!
//! Positions in [`Kinematics`] are relative to the base point (the hip axis) in world axes; add
//! `base` for world positions. Everything is generic over [`Real`] so that derivatives come from
//! the same code, and over the coordinate count `NQ = 3 + 2 n` (n joints per leg): arrays per
//! link have `NQ` entries, of which the first `NQ - 2` (the links) are used.

use crate::model::{Model, IPITCH, IX, IZ, NB, NFEET};
use crate::real::Real;
use crate::spatial::{self, cross_motion, Motion};

/// Positions and motion subspaces for one configuration `q`.
#[derive(Clone, Copy, Debug)]
pub struct Kinematics<T, const NQ: usize = 7> {
    /// Base position (x, z) in the world.
    pub base: [T; 2],
    /// World pitch angle of each link (entries from `NQ - 2` on unused).
    pub angle: [T; NQ],
    /// (sin, cos) of each link's pitch.
    pub sin_cos: [(T, T); NQ],
    /// Joint point of each link relative to the base (torso: zero).
    pub joint_pos: [[T; 2]; NQ],
    /// Centre of mass of each link relative to the base.
    pub com: [[T; 2]; NQ],
    /// Foot positions relative to the base.
    pub feet: [[T; 2]; NFEET],
    /// Motion subspace S_k of every coordinate (world axes, about the base point).
    pub s: [Motion<T>; NQ],
}

impl<T: Real, const NQ: usize> Kinematics<T, NQ> {
    /// The same kinematics with every number mapped (e.g. the value parts of dual numbers).
    #[inline(always)]
    pub fn map<U: Real>(&self, f: impl Fn(T) -> U) -> Kinematics<U, NQ> {
        let p2 = |a: &[T; 2]| [f(a[0]), f(a[1])];
        Kinematics {
            base: p2(&self.base),
            angle: self.angle.map(&f),
            sin_cos: self.sin_cos.map(|(s, c)| (f(s), f(c))),
            joint_pos: self.joint_pos.map(|a| p2(&a)),
            com: self.com.map(|a| p2(&a)),
            feet: self.feet.map(|a| p2(&a)),
            s: self.s.map(|a| [f(a[0]), f(a[1]), f(a[2])]),
        }
    }
}

/// Link spatial velocities for `(q, qdot)`.
#[derive(Clone, Copy, Debug)]
pub struct Velocities<T, const NQ: usize = 7> {
    /// Spatial velocity of each link (entries from `NQ - 2` on unused).
    pub v: [Motion<T>; NQ],
}

/// Number of links for `NQ` coordinates: the torso and two legs of `(NQ - 3) / 2`.
#[inline(always)]
pub const fn link_count(nq: usize) -> usize {
    nq - 2
}

/// The coordinate index that moves link `i` (`None` for the torso).
#[inline(always)]
pub fn joint_coordinate(link: usize) -> Option<usize> {
    if link == 0 {
        None
    } else {
        Some(NB + link - 1)
    }
}

/// Forward kinematics: link poses, COMs, feet and motion subspaces.
#[inline(always)]
pub fn forward_kinematics<T: Real, const NQ: usize>(model: &Model, q: &[T; NQ]) -> Kinematics<T, NQ> {
    debug_assert_eq!(model.nq(), NQ, "model and coordinate count differ");
    let z = T::zero();
    let mut k = Kinematics {
        base: [q[IX], q[IZ]],
        angle: [z; NQ],
        sin_cos: [(z, z); NQ],
        joint_pos: [[z; 2]; NQ],
        com: [[z; 2]; NQ],
        feet: [[z; 2]; NFEET],
        s: [[z; 3]; NQ],
    };
    k.s[IX] = [z, T::cst(1.0), z];
    k.s[IZ] = [z, z, T::cst(1.0)];
    k.s[IPITCH] = [T::cst(1.0), z, z];
    for (i, link) in model.links[..link_count(NQ)].iter().enumerate() {
        match link.parent {
            None => {
                k.angle[i] = q[IPITCH];
            }
            Some(p) => {
                let o = spatial::rotate(k.sin_cos[p], link.joint_origin);
                k.joint_pos[i] = [k.joint_pos[p][0] + o[0], k.joint_pos[p][1] + o[1]];
                let qi = joint_coordinate(i).expect("non-root link has a joint");
                k.angle[i] = k.angle[p] + q[qi] * link.axis_sign + link.joint_pitch;
                let sg = link.axis_sign;
                k.s[qi] = [T::cst(sg), -(k.joint_pos[i][1] * sg), k.joint_pos[i][0] * sg];
            }
        }
        k.sin_cos[i] = k.angle[i].sin_cos();
        let c = spatial::rotate(k.sin_cos[i], link.com);
        k.com[i] = [k.joint_pos[i][0] + c[0], k.joint_pos[i][1] + c[1]];
    }
    for (f, foot) in model.feet.iter().enumerate() {
        let o = spatial::rotate(k.sin_cos[foot.link], foot.offset);
        let jp = k.joint_pos[foot.link];
        k.feet[f] = [jp[0] + o[0], jp[1] + o[1]];
    }
    k
}

/// Link spatial velocities (first-order forward kinematics).
#[inline(always)]
pub fn forward_velocities<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    qd: &[T; NQ],
) -> Velocities<T, NQ> {
    let links = &model.links[..link_count(NQ)];
    let mut v = [[T::zero(); 3]; NQ];
    v[0] = [qd[IPITCH], qd[IX], qd[IZ]];
    for i in 1..link_count(NQ) {
        let p = links[i].parent.expect("non-root link has a parent");
        let qi = NB + i - 1;
        let s = &kin.s[qi];
        v[i] = [v[p][0] + s[0] * qd[qi], v[p][1] + s[1] * qd[qi], v[p][2] + s[2] * qd[qi]];
    }
    Velocities { v }
}

/// Link spatial accelerations for `(q, qdot, qddot)`, plus `a0` added to the root (use
/// `(0, 0, g)` to fold gravity in, as RNEA does, or zero for true accelerations).
#[inline(always)]
pub fn forward_accelerations<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    vel: &Velocities<T, NQ>,
    qd: &[T; NQ],
    qdd: &[T; NQ],
    a0: Motion<T>,
) -> [Motion<T>; NQ] {
    let links = &model.links[..link_count(NQ)];
    let mut a = [[T::zero(); 3]; NQ];
    // Root: x and z sliders, then the pitch hinge about the base point; the hinge's subspace
    // moves with the sliders' velocity (0, xd, zd).
    let slider_v: Motion<T> = [T::zero(), qd[IX], qd[IZ]];
    let c = cross_motion(&slider_v, &kin.s[IPITCH]);
    a[0] = [
        a0[0] + qdd[IPITCH] + c[0] * qd[IPITCH],
        a0[1] + qdd[IX] + c[1] * qd[IPITCH],
        a0[2] + qdd[IZ] + c[2] * qd[IPITCH],
    ];
    for i in 1..link_count(NQ) {
        let p = links[i].parent.expect("non-root link has a parent");
        let qi = NB + i - 1;
        let s = &kin.s[qi];
        let sqd = [s[0] * qd[qi], s[1] * qd[qi], s[2] * qd[qi]];
        let c = cross_motion(&vel.v[i], &sqd);
        a[i] = [a[p][0] + s[0] * qdd[qi] + c[0], a[p][1] + s[1] * qdd[qi] + c[1], a[p][2] + s[2] * qdd[qi] + c[2]];
    }
    a
}

/// Whether coordinate `k` moves link `link` (is the base or a joint on its path to the torso):
/// with the links ordered leg by leg from the hip down ([`Model`]), joint `j` moves link `l` when
/// both are in the same leg and `j` is at or above `l`.
#[inline(always)]
pub fn supports<const NQ: usize>(k: usize, link: usize) -> bool {
    if k < NB {
        return true;
    }
    if link == 0 {
        return false;
    }
    let n = (NQ - NB) / NFEET;
    let (joint, leg_link) = (k - NB, link - 1);
    joint / n == leg_link / n && joint <= leg_link
}

/// Contact Jacobian of foot `f`: rows (x, z), columns q (eq. 3's J_c block of one foot).
pub fn foot_jacobian<T: Real, const NQ: usize>(model: &Model, kin: &Kinematics<T, NQ>, f: usize) -> [[T; NQ]; 2] {
    let [mut x, mut z] = [[T::zero(); NQ]; 2];
    write_foot_jacobian(model, kin, f, &mut x, &mut z);
    [x, z]
}

/// The stacked contact Jacobian J_c of both feet: rows (x_0, z_0, x_1, z_1).
#[inline(always)]
pub fn contact_jacobian<T: Real, const NQ: usize>(model: &Model, kin: &Kinematics<T, NQ>) -> [[T; NQ]; 4] {
    let mut j = [[T::zero(); NQ]; 4];
    let [x0, z0, x1, z1] = &mut j;
    write_foot_jacobian(model, kin, 0, x0, z0);
    write_foot_jacobian(model, kin, 1, x1, z1);
    j
}

/// Foot `f`'s Jacobian rows (x, z) into `x_row`, `z_row` (zero entries left as they are), in
/// place: the stacked Jacobian of the MPC's nodes is built without moving dual-number rows.
#[inline(always)]
fn write_foot_jacobian<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    f: usize,
    x_row: &mut [T; NQ],
    z_row: &mut [T; NQ],
) {
    let link = model.feet[f].link;
    let r = kin.feet[f];
    for k in 0..NQ {
        if supports::<NQ>(k, link) {
            let pv = spatial::point_velocity(&kin.s[k], &r);
            x_row[k] = pv[0];
            z_row[k] = pv[1];
        }
    }
}

/// Foot velocity of foot `f` (world).
#[inline(always)]
pub fn foot_velocity<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    vel: &Velocities<T, NQ>,
    f: usize,
) -> [T; 2] {
    spatial::point_velocity(&vel.v[model.feet[f].link], &kin.feet[f])
}

/// Foot acceleration of foot `f` given the links' true spatial accelerations `acc` (no gravity).
#[inline(always)]
pub fn foot_acceleration<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    vel: &Velocities<T, NQ>,
    acc: &[Motion<T>; NQ],
    f: usize,
) -> [T; 2] {
    let l = model.feet[f].link;
    let pv = spatial::point_velocity(&vel.v[l], &kin.feet[f]);
    spatial::point_acceleration(&vel.v[l], &acc[l], &kin.feet[f], &pv)
}

/// The term J_c_dot * qdot of both feet, rows (x_0, z_0, x_1, z_1) (eq. 3).
pub fn contact_jacobian_dot_times_v<T: Real, const NQ: usize>(
    model: &Model,
    kin: &Kinematics<T, NQ>,
    qd: &[T; NQ],
) -> [T; 4] {
    let vel = forward_velocities(model, kin, qd);
    let acc = forward_accelerations(model, kin, &vel, qd, &[T::zero(); NQ], [T::zero(); 3]);
    let a0 = foot_acceleration(model, kin, &vel, &acc, 0);
    let a1 = foot_acceleration(model, kin, &vel, &acc, 1);
    [a0[0], a0[1], a1[0], a1[1]]
}

/// Centre of mass of the whole robot (world).
pub fn center_of_mass<T: Real, const NQ: usize>(model: &Model, kin: &Kinematics<T, NQ>) -> [T; 2] {
    let mut c = [T::zero(); 2];
    for (i, l) in model.links[..link_count(NQ)].iter().enumerate() {
        c[0] += kin.com[i][0] * l.mass;
        c[1] += kin.com[i][1] * l.mass;
    }
    let m = model.total_mass();
    [c[0] * (1.0 / m) + kin.base[0], c[1] * (1.0 / m) + kin.base[1]]
}

/// World position of foot `f`.
#[inline(always)]
pub fn foot_position<T: Real, const NQ: usize>(kin: &Kinematics<T, NQ>, f: usize) -> [T; 2] {
    [kin.feet[f][0] + kin.base[0], kin.feet[f][1] + kin.base[1]]
}
