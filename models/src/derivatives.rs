//! Exact first derivatives for the MPC and the gait optimiser.
//!
//! The MPC's node linearization ([`linearize_node_into`]: eq. 16's f, A, B; eq. 14's torques and
//! the feet's positions, velocities and accelerations with their Jacobians) is in closed form,
//! the analytical derivatives of the recursive Newton-Euler algorithm (in the manner of Carpentier
//! and Mansard, RSS 2018) specialised to the planar chain:
//! - every point of interest (a link's COM, a foot) is the base point plus a sum of segments
//!   `r_s` rigidly fixed to links, each turned by its link's pitch `theta_L`, which is linear in q
//!   (`d theta_L / d q = c_L`, the link's angle selector); so `d r_s / d theta = E r_s` and
//!   `d (E r_s) / d theta = -r_s` (E: the quarter turn, see [`crate::spatial::point_velocity`]),
//!   and a point's velocity `sum E r_s w_L`, its acceleration `sum E r_s a_L - r_s w_L^2` and their
//!   derivatives by q and qd (the rate terms included) are short closed-form sums;
//! - the inverse dynamics is the virtual work of the links' forces `m (a + g)` and the contact
//!   forces `-lambda` through those points, `ID = sum_P J_P^T f_P + sum_L c_L I_L a_L`, so its
//!   partial derivatives at fixed qdd follow from the points' by the product rule;
//! - eq. 13 (`ID_b(q, qd, qdd) - J_cb^T lambda = 0`) gives `d qdd_b = -D_bb^-1 d ID_b` and eq. 14
//!   `d tau = d ID_j + D_jb d qdd_b`; eq. 16 is affine in u, so B comes from D and J_c.
//!
//! The dynamics are invariant to the base position (x, z) and, by Galilean invariance, to the base
//! linear velocity: only the [`SEEDED_STATES`] columns are computed (the others are zero, or the
//! identity for world positions). The tests check everything against num-dual and central finite
//! differences of all columns. One forward kinematics and one mass matrix per node, in a
//! [`NodeData`] shared by [`linearize_mpc_dynamics_with`] and [`node_kinematics_with`].
//! The impact map's Jacobian and [`jacobian_xu`] (offline, tests) are forward-mode AD ([`Dual`])
//! over the generic code.

use nalgebra::{SMatrix, SVector};

use crate::dual::Dual;
use crate::dynamics::{self, crba, Composite};
use crate::impact::Impact;
use crate::kinematics::{forward_kinematics, joint_coordinate, Kinematics};
use crate::linalg::Lu;
use crate::model::{Model, IPITCH, IX, IZ, NB, NFEET, NJ, NLINKS, NQ, NU, NX};

/// Number of angle coordinates of AMBER-3M: the pitch and the joints, `q[IPITCH..]`; the
/// dynamics depend on the state only through them and their rates. (For `nq` coordinates it is
/// `nq - 2`, which is also the link count: one angle per link.)
pub const NA: usize = NQ - IPITCH;
/// Number of derivative columns computed: d/dq and d/dqd of the angle coordinates.
pub const NS: usize = 2 * NA;
/// The state indices of those columns (pitch, joints, and their rates) for AMBER-3M.
pub const SEEDED_STATES: [usize; NS] = seeded_states::<NX, NS>();

/// The state indices of the derivative columns for `NX = 2 NQ` states (`NS = 2 (NQ - 2)`): the
/// angles `IPITCH..NQ`, then their rates.
pub const fn seeded_states<const NX: usize, const NS: usize>() -> [usize; NS] {
    let nq = NX / 2;
    assert!(NX == 2 * nq && NS == 2 * (nq - IPITCH), "NS is twice the angle count, NX twice the coordinates");
    let na = NS / 2;
    let mut cols = [0; NS];
    let mut dir = 0;
    while dir < NS {
        cols[dir] = if dir < na { IPITCH + dir } else { nq + IPITCH + dir - na };
        dir += 1;
    }
    cols
}

/// A derivative row along the seeded columns ([`SEEDED_STATES`] for AMBER-3M):
/// `[d/dq_angle; d/dqd_angle]`.
pub type Row<const NS: usize = { self::NS }> = [f64; NS];

/// The sizes of a robot of `NQ` coordinates, checked at compile time where generic code is
/// instantiated (stable Rust cannot derive one array length from another in generic code, so
/// each is a parameter): `NJ = NQ - 3` joints, `NX = 2 NQ` states, `NU = NJ + 4` inputs,
/// `NA = NQ - 2` angles (and links), `NS = 2 NA` seeded columns.
pub const fn sizes_agree(nq: usize, nj: usize, nx: usize, nu: usize, na: usize, ns: usize) -> bool {
    nq >= NB + 2 && nj == nq - NB && nx == 2 * nq && nu == nj + 2 * NFEET && na == nq - IPITCH && ns == 2 * na
}

/// How the node linearization evaluates `a * b + c`: rounded twice ([`Unfused`], every target),
/// or fused into one rounding ([`Fused`], only in the variant compiled for FMA, where it is one
/// instruction; elsewhere `mul_add` is a slow library call). Rust never fuses on its own.
trait Madd {
    fn madd(a: f64, b: f64, c: f64) -> f64;
}

/// `a * b + c` as written.
struct Unfused;

impl Madd for Unfused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// `a * b + c` with one rounding (FMA).
#[cfg(target_arch = "x86_64")]
struct Fused;

#[cfg(target_arch = "x86_64")]
impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// The linearization of eq. 16 about `(x, u)`: `xdot ~ f + A dx + B du`.
#[derive(Clone, Debug)]
pub struct DynamicsLinearization {
    /// f(x, u).
    pub f: SVector<f64, NX>,
    /// A = df/dx.
    pub a: SMatrix<f64, NX, NX>,
    /// B = df/du.
    pub b: SMatrix<f64, NX, NU>,
}

impl DynamicsLinearization {
    /// All zero (storage for the `_into` functions, which overwrite every entry).
    pub fn zeros() -> Self {
        DynamicsLinearization { f: SVector::zeros(), a: SMatrix::zeros(), b: SMatrix::zeros() }
    }
}

/// The motion of a point fixed to a link relative to the base point (world axes; add the base's
/// for world motion), with its partial derivatives along [`SEEDED_STATES`] at fixed qdd.
#[derive(Clone, Copy, Debug)]
pub struct PointMotion<const NS: usize = { self::NS }> {
    /// Velocity relative to the base point: `J_a qd_a` (J_a: the angle columns of the Jacobian).
    pub vel: [f64; 2],
    /// Acceleration relative to the base point: `J_a qdd_a + Jdot_a qd_a`.
    pub acc: [f64; 2],
    /// d vel / d (q_a, qd_a); its qd half is J_a.
    pub dvel: [Row<NS>; 2],
    /// d acc / d (q_a, qd_a) at fixed qdd.
    pub dacc: [Row<NS>; 2],
}

impl<const NS: usize> PointMotion<NS> {
    const ZERO: Self = PointMotion { vel: [0.0; 2], acc: [0.0; 2], dvel: [[0.0; NS]; 2], dacc: [[0.0; NS]; 2] };
}

/// The chain of segments from the base point to the point `pt` (relative to the base point) fixed
/// to `link`: per segment the link that turns it and the segment vector; returns the count.
#[inline(always)]
fn segments<const NQ: usize, const NL: usize>(
    model: &Model,
    kin: &Kinematics<f64, NQ>,
    link: usize,
    pt: [f64; 2],
) -> ([(usize, [f64; 2]); NL], usize) {
    let links = model.link_array::<NL>();
    let mut segs = [(0, [0.0; 2]); NL];
    let (mut n, mut l, mut tip) = (0, link, pt);
    loop {
        let o = kin.joint_pos[l];
        segs[n] = (l, [tip[0] - o[0], tip[1] - o[1]]);
        n += 1;
        match links[l].parent {
            Some(p) => (l, tip) = (p, o),
            None => return (segs, n),
        }
    }
}

/// Closed-form [`PointMotion`] of a point given its [`segments`], the links' angle selectors
/// `sel`, pitch rates `w` and pitch accelerations `a`.
///
/// Link `L`'s pitch is `theta_L = sum_a sel[L][a] q_a` with `sel[L] = sel[parent] + s_L e_L`
/// (angle `a = L` is link L's own joint, or the base pitch for the torso, with sign `s_L`), so
/// the derivative along angle `a` is `s_a` times the sum of the segment terms of link `a` and its
/// descendants on the chain: running sums from the point's link towards the root, one per
/// segment, instead of a product with the (mostly zero) selectors; the columns of the angles not
/// on the chain are zero. The same bits as the product (the selectors are +-1 or 0).
#[inline(always)]
fn point_motion<M: Madd, const NA: usize, const NS: usize>(
    segs: &[(usize, [f64; 2])],
    sel: &[[f64; NA]; NA],
    w: &[f64; NA],
    a: &[f64; NA],
) -> PointMotion<NS> {
    let mut pm = PointMotion::ZERO;
    point_motion_into::<M, NA, NS>(&mut pm, segs, sel, w, a);
    pm
}

/// [`point_motion`] written into `pm` (every entry; built in place, not moved there).
#[inline(always)]
fn point_motion_into<M: Madd, const NA: usize, const NS: usize>(
    pm: &mut PointMotion<NS>,
    segs: &[(usize, [f64; 2])],
    sel: &[[f64; NA]; NA],
    w: &[f64; NA],
    a: &[f64; NA],
) {
    *pm = PointMotion::ZERO;
    // Running sums of the segment terms: d vel / d theta, d vel / d theta_dot, d acc / d theta,
    // d acc / d theta_dot, per axis.
    let (mut sv_q, mut sv_qd, mut sa_q, mut sa_qd) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]);
    for &(l, r) in segs {
        let e = [r[1], -r[0]]; // d r / d theta
        let (wl, al) = (w[l], a[l]);
        let w2 = wl * wl;
        let sign = sel[l][l];
        for i in 0..2 {
            pm.vel[i] = M::madd(e[i], wl, pm.vel[i]);
            pm.acc[i] += M::madd(e[i], al, -(r[i] * w2));
            sv_q[i] = M::madd(-r[i], wl, sv_q[i]);
            sv_qd[i] += e[i];
            sa_q[i] += M::madd(-r[i], al, -(e[i] * w2));
            sa_qd[i] = M::madd(-2.0 * r[i], wl, sa_qd[i]);
            pm.dvel[i][l] = sign * sv_q[i];
            pm.dvel[i][NA + l] = sign * sv_qd[i];
            pm.dacc[i][l] = sign * sa_q[i];
            pm.dacc[i][NA + l] = sign * sa_qd[i];
        }
    }
}

/// The per-node work shared by [`linearize_mpc_dynamics_with`] and [`node_kinematics_with`]
/// (Pinocchio's `Data`, for one node): the kinematics and mass matrix of `q`, the generalized
/// acceleration of eq. 13, and the partial derivatives of the inverse dynamics at it.
#[derive(Clone, Debug)]
pub struct NodeData<
    const NQ: usize = { self::NQ },
    const NJ: usize = { self::NJ },
    const NX: usize = { self::NX },
    const NU: usize = { self::NU },
    const NA: usize = { self::NA },
    const NS: usize = { self::NS },
> {
    /// The state it was computed at.
    pub x: [f64; NX],
    /// The input it was computed at.
    pub u: [f64; NU],
    /// Forward kinematics of q.
    pub kin: Kinematics<f64, NQ>,
    /// D(q), by CRBA.
    pub mass_matrix: [[f64; NQ]; NQ],
    /// The composite of all links (D_bb, solved in closed form).
    pub composite: Composite<f64>,
    /// The full generalized acceleration: qdd_b by eq. 13, then qdd_j.
    pub qdd: [f64; NQ],
    /// `ID(q, qd, qdd) - J_c^T lambda` (gravity included): the joint rows are eq. 14's torques,
    /// the base rows zero up to rounding.
    pub tau: [f64; NQ],
    /// Its partial derivatives along [`SEEDED_STATES`] at fixed qdd (and lambda).
    pub dtau: [Row<NS>; NQ],
    /// The feet's motion relative to the base point.
    pub feet: [PointMotion<NS>; NFEET],
}

/// The angle selectors `c_L = d theta_L / d q_a` of the links. Angle `a` is link `a`'s own
/// (the torso's is the base pitch, link L's joint coordinate is `IPITCH + L`), so `c_L[L]` is the
/// sign of link L's own angle, the diagonal [`point_motion`] reads.
#[inline(always)]
fn angle_selectors<const NA: usize>(model: &Model) -> [[f64; NA]; NA] {
    let links = model.link_array::<NA>();
    let mut sel = [[0.0; NA]; NA];
    sel[0][0] = 1.0;
    for i in 1..NA {
        let p = links[i].parent.expect("non-root link has a parent");
        sel[i] = sel[p];
        let a = joint_coordinate(i).expect("non-root link has a joint") - IPITCH;
        debug_assert_eq!(a, i, "link i's joint is angle i");
        sel[i][a] = links[i].axis_sign;
    }
    sel
}

/// The links' pitch rates `c_L . qd_a` for generalized velocities `qd` (or accelerations).
#[inline(always)]
fn link_rates<M: Madd, const NQ: usize, const NA: usize>(sel: &[[f64; NA]; NA], qd: &[f64; NQ]) -> [f64; NA] {
    let mut w = [0.0; NA];
    for l in 0..NA {
        for k in 0..NA {
            w[l] = M::madd(sel[l][k], qd[IPITCH + k], w[l]);
        }
    }
    w
}

/// `[f(0), .., f(N - 1)]`, inlined whole into its caller: under [`NodeLinearization::new`]'s
/// AVX2 variant it is compiled for AVX2 too, where `core::array::from_fn` with a large closure
/// stays an out-of-line call compiled without it.
#[inline(always)]
fn build<T: Copy, const N: usize>(zero: T, mut f: impl FnMut(usize) -> T) -> [T; N] {
    let mut out = [zero; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = f(i);
    }
    out
}

/// The sums of [`virtual_work`]: the point forces and their derivatives at fixed qdd on the
/// base rows (`f_b`, `df_b`), the links' moments (`mu`, `dmu`) and `rf_sum[L]`, the sum of
/// `r . f` over link L's segments (its moments' q-derivative at fixed f is `-rf_sum c_L`).
struct ForceSums<const NA: usize, const NS: usize> {
    f_b: [f64; 2],
    df_b: [Row<NS>; 2],
    mu: [f64; NA],
    dmu: [Row<NS>; NA],
    rf_sum: [f64; NA],
}

impl<const NA: usize, const NS: usize> ForceSums<NA, NS> {
    /// All zero. (A constant, so that it is one `memset` of the storage: built from nested
    /// array literals of generic lengths it is a temporary copied over.)
    const ZERO: Self =
        ForceSums { f_b: [0.0; 2], df_b: [[0.0; NS]; 2], mu: [0.0; NA], dmu: [[0.0; NS]; NA], rf_sum: [0.0; NA] };

    /// Add the force `f` (with its derivative `df`, if it has one) acting at the point at the
    /// end of the segments `segs`. (A function, not a closure, so that it is inlined into the
    /// AVX2 variant of the node linearization rather than compiled apart without AVX2.)
    #[inline(always)]
    fn add<M: Madd>(&mut self, segs: &[(usize, [f64; 2])], f: [f64; 2], df: Option<&[Row<NS>; 2]>) {
        self.f_b[0] += f[0];
        self.f_b[1] += f[1];
        if let Some(df) = df {
            for i in 0..2 {
                for k in 0..NS {
                    self.df_b[i][k] += df[i][k];
                }
            }
        }
        for &(l, r) in segs {
            let e = [r[1], -r[0]];
            self.mu[l] += M::madd(e[0], f[0], e[1] * f[1]);
            self.rf_sum[l] += M::madd(r[0], f[0], r[1] * f[1]);
            if let Some(df) = df {
                for k in 0..NS {
                    self.dmu[l][k] += M::madd(e[0], df[0][k], e[1] * df[1][k]);
                }
            }
        }
    }
}

/// The inverse dynamics as the virtual work of the point forces, `ID(q, qd, qdd) - J_c^T lambda`
/// under gravity `gravity` (the joint rows eq. 14's torques when qdd solves eq. 13; at `qd = 0`
/// and no gravity, `D qdd - J_c^T lambda`), with its partial derivatives along
/// [`SEEDED_STATES`] at fixed qdd and lambda, and the feet's motion relative to the base point.
#[inline(always)]
fn virtual_work<M: Madd, const NQ: usize, const NA: usize, const NS: usize>(
    model: &Model,
    kin: &Kinematics<f64, NQ>,
    qd: &[f64; NQ],
    qdd: &[f64; NQ],
    lambda: &[f64; NFEET * 2],
    gravity: f64,
) -> ([f64; NQ], [Row<NS>; NQ], [PointMotion<NS>; NFEET]) {
    // Angle selectors c_L (d theta_L / d q_a), pitch rates and accelerations of the links.
    let sel = angle_selectors::<NA>(model);
    let (w, a) = (link_rates::<M, NQ, NA>(&sel, qd), link_rates::<M, NQ, NA>(&sel, qdd));

    // Virtual work of the point forces: the base rows take the force itself, link L's moment
    // mu_L the moments of its segments (d/dq_a of E r . f at fixed f is -r . f c_L).
    let mut sums = ForceSums::<NA, NS>::ZERO;
    let links = model.link_array::<NA>();
    for (l, link) in links.iter().enumerate() {
        let (segs, n) = segments::<NQ, NA>(model, kin, l, kin.com[l]);
        let pm = point_motion::<M, NA, NS>(&segs[..n], &sel, &w, &a);
        let m = link.mass;
        let f = [m * (qdd[IX] + pm.acc[0]), m * (qdd[IZ] + pm.acc[1] + gravity)];
        let df = pm.dacc.map(|row| row.map(|v| m * v));
        sums.add::<M>(&segs[..n], f, Some(&df));
    }
    let mut feet = [PointMotion::ZERO; NFEET];
    for (ft, pm) in feet.iter_mut().enumerate() {
        let link = model.feet[ft].link;
        let (segs, n) = segments::<NQ, NA>(model, kin, link, kin.feet[ft]);
        sums.add::<M>(&segs[..n], [-lambda[2 * ft], -lambda[2 * ft + 1]], None);
        point_motion_into::<M, NA, NS>(pm, &segs[..n], &sel, &w, &a);
    }
    // (Used where they are: destructured by value, the sums would be copied out.)
    let ForceSums { f_b, df_b, mu, dmu, rf_sum } = &mut sums;
    for (l, link) in links.iter().enumerate() {
        mu[l] += link.inertia * a[l];
        for k in 0..NA {
            dmu[l][k] = M::madd(-rf_sum[l], sel[l][k], dmu[l][k]);
        }
    }

    // Generalized forces: tau_a = sum_L c_L[a] mu_L (plus the rotor inertia on the joints).
    // c_L[a] is s_a for the links L of angle a's subtree and zero elsewhere, so tau_a is s_a
    // times the subtree's sum: sums from the leaves up (a parent's index is below its
    // children's), no products with the selectors' zeros.
    // (In place: `mu` and `dmu` are not needed apart.)
    let (sub, dsub) = (mu, dmu);
    for l in (1..NA).rev() {
        let p = links[l].parent.expect("non-root link has a parent");
        debug_assert!(p < l, "links are ordered parents first");
        sub[p] += sub[l];
        for j in 0..NS {
            dsub[p][j] += dsub[l][j];
        }
    }
    let mut tau = [0.0; NQ];
    let mut dtau = [[0.0; NS]; NQ];
    tau[IX] = f_b[0];
    tau[IZ] = f_b[1];
    dtau[IX] = df_b[0];
    dtau[IZ] = df_b[1];
    for a in 0..NA {
        let s = sel[a][a];
        tau[IPITCH + a] = s * sub[a];
        dtau[IPITCH + a] = dsub[a].map(|v| s * v);
    }
    for j in 0..NQ - NB {
        tau[NB + j] += model.armature(j) * qdd[NB + j];
    }
    (tau, dtau, feet)
}

/// `explicit + w . d qdd_b / dx` along the seeded columns, for the base rows `a_b` of eq. 16's
/// A: the chain rule through the base acceleration of eq. 13. (Whole rows at a time, left to
/// right as written, so that they run as vectors; a function, not a closure, so that it is
/// inlined into the AVX2 variant of the node linearization, not compiled apart without AVX2.)
#[inline(always)]
fn chain_x<M: Madd, const NS: usize>(a_b: &[Row<NS>; NB], explicit: &Row<NS>, w: [f64; NB]) -> Row<NS> {
    let mut out = *explicit;
    for (wk, row) in w.iter().zip(a_b) {
        for (o, v) in out.iter_mut().zip(row) {
            *o = M::madd(*wk, *v, *o);
        }
    }
    out
}

/// `w . d qdd_b / du` for the base rows `b_b` of eq. 16's B (as [`chain_x`]).
#[inline(always)]
fn chain_u<M: Madd, const NU: usize>(b_b: &[[f64; NU]; NB], w: [f64; NB]) -> [f64; NU] {
    let mut out = b_b[0].map(|v| w[0] * v);
    for (wk, row) in w.iter().zip(b_b).skip(1) {
        for (o, v) in out.iter_mut().zip(row) {
            *o = M::madd(*wk, *v, *o);
        }
    }
    out
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    NodeData<NQ, NJ, NX, NU, NA, NS>
{
    /// Kinematics, D, eq. 13 and the derivatives of the inverse dynamics at `(x, u)`.
    #[inline(always)]
    pub fn new(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> Self {
        Self::compute::<Unfused>(model, x, u)
    }

    /// [`new`](Self::new), its sums of products evaluated by `M`.
    #[inline(always)]
    fn compute<M: Madd>(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> Self {
        const { assert!(sizes_agree(NQ, NJ, NX, NU, NA, NS), "the sizes of one robot") };
        debug_assert_eq!(model.nq(), NQ, "model and coordinate count differ");
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        let qdd_j: [f64; NJ] = core::array::from_fn(|i| u[i]);
        let lambda: [f64; 4] = core::array::from_fn(|i| u[NJ + i]);
        let kin = forward_kinematics(model, &q);
        let mass_matrix = crba(model, &kin);
        let (composite, r) = dynamics::base_rows(model, &kin, &qd, &qdd_j, &lambda);
        let qdd_b = composite.solve(&[-r[0], -r[1], -r[2]]);
        let qdd: [f64; NQ] = core::array::from_fn(|i| if i < NB { qdd_b[i] } else { qdd_j[i - NB] });

        let (tau, dtau, feet) = virtual_work::<M, NQ, NA, NS>(model, &kin, &qd, &qdd, &lambda, model.gravity);
        NodeData { x: *x, u: *u, kin, mass_matrix, composite, qdd, tau, dtau, feet }
    }

    /// Whether this data was computed at `(x, u)`.
    #[inline]
    pub fn is_at(&self, x: &[f64; NX], u: &[f64; NU]) -> bool {
        self.x == *x && self.u == *u
    }
}

/// Linearize the MPC dynamics (eq. 16), dense; allocation-free. The node linearization
/// ([`NodeLinearization::new`], AVX2 when the CPU has it) with the zeros written out: the same
/// numbers as [`linearize_mpc_dynamics_with`] of a fresh [`NodeData`].
pub fn linearize_mpc_dynamics(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> DynamicsLinearization {
    let mut lin = DynamicsLinearization::zeros();
    NodeLinearization::new(model, x, u).dense_dynamics_into(&mut lin);
    lin
}

/// Linearize the MPC dynamics (eq. 16) at the point of the node's [`NodeData`]; allocation-free.
/// The MPC's hot path is [`NodeLinearization::new`].
pub fn linearize_mpc_dynamics_with(data: &NodeData) -> DynamicsLinearization {
    let mut lin = DynamicsLinearization::zeros();
    NodeLinearization::from_data::<Unfused>(data).dense_dynamics_into(&mut lin);
    lin
}

/// The whole per-node linearization of the MPC in its structure: eq. 16's f and the base rows
/// of its A, B (the other rows are the kinematic identity `d q/dt = qd` and `qdd_j = u_j`),
/// eq. 14's torques and the feet's positions, velocities and accelerations with the non-zero
/// parts of their Jacobians. A state derivative here is along [`SEEDED_STATES`] (the other
/// columns are zero) unless said otherwise; the dense matrices are
/// [`DynamicsLinearization`] and [`NodeKinematics`] ([`dense_dynamics_into`],
/// [`dense_kinematics_into`]), the same numbers with the zeros written out. Every field is
/// built by [`new`], so nothing needs zeroing first.
///
/// [`dense_dynamics_into`]: Self::dense_dynamics_into
/// [`dense_kinematics_into`]: Self::dense_kinematics_into
/// [`new`]: Self::new
#[derive(Clone, Debug)]
pub struct NodeLinearization<
    const NQ: usize = { self::NQ },
    const NJ: usize = { self::NJ },
    const NX: usize = { self::NX },
    const NU: usize = { self::NU },
    const NA: usize = { self::NA },
    const NS: usize = { self::NS },
> {
    /// xdot = f(x, u) of eq. 16.
    pub f: [f64; NX],
    /// d qdd_b / d x along [`SEEDED_STATES`] (rows x, z, pitch): the base rows of eq. 16's A.
    pub dqdd_b_dx: [Row<NS>; NB],
    /// d qdd_b / d u: the base rows of eq. 16's B.
    pub dqdd_b_du: [[f64; NU]; NB],
    /// Joint torques of eq. 14.
    pub tau: [f64; NJ],
    /// d tau / d x along [`SEEDED_STATES`].
    pub dtau_dx: [Row<NS>; NJ],
    /// d tau / d u.
    pub dtau_du: [[f64; NU]; NJ],
    /// Foot positions (x, z), per foot.
    pub foot_pos: [[f64; 2]; NFEET],
    /// Foot velocities.
    pub foot_vel: [[f64; 2]; NFEET],
    /// Foot accelerations (under eq. 16).
    pub foot_acc: [[f64; 2]; NFEET],
    /// Rows x0, z0, x1, z1 of the contact Jacobian's angle columns, `d p / d q_a = d v / d qd_a`
    /// (the base columns are the identity).
    pub foot_jac: [[f64; NA]; 4],
    /// d foot_vel / d q_a (rows x0, z0, x1, z1).
    pub dvel_dq: [[f64; NA]; 4],
    /// d foot_acc / d x along [`SEEDED_STATES`].
    pub dacc_dx: [Row<NS>; 4],
    /// d foot_acc / d u.
    pub dacc_du: [[f64; NU]; 4],
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    NodeLinearization<NQ, NJ, NX, NU, NA, NS>
{
    /// The seeded state columns ([`SEEDED_STATES`] for AMBER-3M).
    pub const SEEDED: [usize; NS] = seeded_states::<NX, NS>();

    /// All zero.
    pub fn zeros() -> Self {
        NodeLinearization {
            f: [0.0; NX],
            dqdd_b_dx: [[0.0; NS]; NB],
            dqdd_b_du: [[0.0; NU]; NB],
            tau: [0.0; NJ],
            dtau_dx: [[0.0; NS]; NJ],
            dtau_du: [[0.0; NU]; NJ],
            foot_pos: [[0.0; 2]; NFEET],
            foot_vel: [[0.0; 2]; NFEET],
            foot_acc: [[0.0; 2]; NFEET],
            foot_jac: [[0.0; NA]; 4],
            dvel_dq: [[0.0; NA]; 4],
            dacc_dx: [[0.0; NS]; 4],
            dacc_du: [[0.0; NU]; 4],
        }
    }

    /// Linearize at `(x, u)` (one forward kinematics and one mass matrix, see [`NodeData`]):
    /// the MPC's hot path, one call per shooting node and SQP iteration; allocation-free, built
    /// in place (no storage zeroed first).
    #[inline]
    pub fn new(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> Self {
        // The derivative rows are 10 lanes wide (AMBER-3M; 2 NQ - 4 in general): compiled for AVX2 they run on 4-wide vectors
        // instead of SSE2's 2-wide ones, and with FMA the sums of products are fused
        // ([`Fused`]: other bits than the portable path, within rounding). The instruction set is
        // picked at run time (once, cached by std). What it calls is `#[inline(always)]` so that
        // it is compiled into the variant too.
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            if std::arch::is_x86_feature_detected!("fma") {
                // SAFETY: the CPU supports AVX2 and FMA (checked just above).
                return unsafe { Self::new_avx2_fma(model, x, u) };
            }
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { Self::new_avx2(model, x, u) };
        }
        Self::from_data::<Unfused>(&NodeData::new(model, x, u))
    }

    /// [`new`](Self::new) into existing storage.
    pub fn compute_into(&mut self, model: &Model, x: &[f64; NX], u: &[f64; NU]) {
        *self = Self::new(model, x, u);
    }

    /// [`new`](Self::new)'s body compiled with AVX2 enabled (everything it calls is inlined
    /// into it), unfused: the portable path's bits.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn new_avx2(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> Self {
        Self::from_data::<Unfused>(&NodeData::new(model, x, u))
    }

    /// [`new`](Self::new)'s body compiled with AVX2 and FMA enabled, fused.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn new_avx2_fma(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> Self {
        Self::from_data::<Fused>(&NodeData::compute::<Fused>(model, x, u))
    }

    /// The linearization from a [`NodeData`]: eq. 16's base rows of A and B, then the rest.
    #[inline(always)]
    fn from_data<M: Madd>(data: &NodeData<NQ, NJ, NX, NU, NA, NS>) -> Self {
        let (d, comp) = (&data.mass_matrix, &data.composite);
        // A of the base rows: d qdd_b = -D_bb^-1 d(ID_b - J_cb^T lambda) (eq. 13 at fixed u).
        let cols: [[f64; NB]; NS] =
            build([0.0; NB], |dir| comp.solve(&[-data.dtau[IX][dir], -data.dtau[IZ][dir], -data.dtau[IPITCH][dir]]));
        // B of the base rows, closed form: D_bb^-1 [-D_bj, J_cb^T] (eq. 16 is affine in u).
        let cols_u: [[f64; NB]; NU] = build([0.0; NB], |c| {
            let rhs = if c < NJ {
                [-d[IX][NB + c], -d[IZ][NB + c], -d[IPITCH][NB + c]]
            } else {
                let f = (c - NJ) / 2;
                let p = data.kin.feet[f];
                if (c - NJ).is_multiple_of(2) {
                    [1.0, 0.0, p[1]]
                } else {
                    [0.0, 1.0, -p[0]]
                }
            };
            comp.solve(&rhs)
        });
        let dqdd_b_dx = build([0.0; NS], |k| build(0.0, |dir| cols[dir][k]));
        let dqdd_b_du = build([0.0; NU], |k| build(0.0, |c| cols_u[c][k]));
        Self::with_base_rows::<M>(data, dqdd_b_dx, dqdd_b_du)
    }

    /// The linearization from a [`NodeData`] and the base rows of eq. 16's A and B: eq. 14's
    /// torques and the feet from the partial derivatives at fixed qdd, the chain rule through
    /// the base rows for the dependence through the base acceleration of eq. 13, and the input
    /// columns in closed form from D and J_c.
    #[inline(always)]
    fn with_base_rows<M: Madd>(
        data: &NodeData<NQ, NJ, NX, NU, NA, NS>,
        dqdd_b_dx: [Row<NS>; NB],
        dqdd_b_du: [[f64; NU]; NB],
    ) -> Self {
        let (x, d) = (&data.x, &data.mass_matrix);
        let (a_b, b_b) = (&dqdd_b_dx, &dqdd_b_du);
        // eq. 14: tau = ID_j(q, qd, qdd) - J_cj^T lambda, with d tau = d ID_j + D_jb d qdd_b.
        let d_jb = |j: usize| [d[NB + j][IX], d[NB + j][IZ], d[NB + j][IPITCH]];
        // (Loops, not `build` closures: closures this large stay out-of-line calls compiled
        // without AVX2.)
        let mut dtau_du = [[0.0; NU]; NJ];
        for (j, du) in dtau_du.iter_mut().enumerate() {
            *du = chain_u::<M, _>(b_b, d_jb(j));
            for k in 0..NJ {
                du[k] += d[NB + j][NB + k];
            }
            for (ft, pm) in data.feet.iter().enumerate() {
                for i in 0..2 {
                    du[NJ + 2 * ft + i] -= pm.dvel[i][NA + 1 + j];
                }
            }
        }
        // Foot row r = 2 ft + i: J_c's row is the identity on the base slider and the angle
        // columns from the chain; a = J qdd + Jdot qd: chain rule through qdd_b, and J_j for the
        // joint accelerations.
        let pm = |r: usize| (&data.feet[r / 2], r % 2);
        let foot_jac: [[f64; NA]; 4] = build([0.0; NA], |r| {
            let (pm, i) = pm(r);
            build(0.0, |k| pm.dvel[i][NA + k])
        });
        let j_b = |r: usize| {
            let i = r % 2;
            [if i == 0 { 1.0 } else { 0.0 }, if i == 1 { 1.0 } else { 0.0 }, foot_jac[r][0]]
        };
        let mut dacc_du = [[0.0; NU]; 4];
        for (r, du) in dacc_du.iter_mut().enumerate() {
            *du = chain_u::<M, _>(b_b, j_b(r));
            for k in 0..NJ {
                du[k] += foot_jac[r][1 + k];
            }
        }
        NodeLinearization {
            f: core::array::from_fn(|i| if i < NQ { x[NQ + i] } else { data.qdd[i - NQ] }),
            tau: core::array::from_fn(|j| data.tau[NB + j]),
            dtau_dx: build([0.0; NS], |j| chain_x::<M, _>(a_b, &data.dtau[NB + j], d_jb(j))),
            dtau_du,
            foot_pos: core::array::from_fn(|ft| core::array::from_fn(|i| x[i] + data.kin.feet[ft][i])),
            foot_vel: core::array::from_fn(|ft| core::array::from_fn(|i| x[NQ + i] + data.feet[ft].vel[i])),
            foot_acc: core::array::from_fn(|ft| core::array::from_fn(|i| data.qdd[i] + data.feet[ft].acc[i])),
            dvel_dq: build([0.0; NA], |r| {
                let (pm, i) = pm(r);
                build(0.0, |k| pm.dvel[i][k])
            }),
            dacc_dx: build([0.0; NS], |r| {
                let (pm, i) = pm(r);
                chain_x::<M, _>(a_b, &pm.dacc[i], j_b(r))
            }),
            dacc_du,
            foot_jac,
            dqdd_b_dx,
            dqdd_b_du,
        }
    }

    /// A state row given along [`SEEDED_STATES`] with its zeros written out.
    #[inline(always)]
    pub fn seeded_row(row: &Row<NS>) -> [f64; NX] {
        let mut out = [0.0; NX];
        for (dir, &c) in Self::SEEDED.iter().enumerate() {
            out[c] = row[dir];
        }
        out
    }

    /// Row `r` (x0, z0, x1, z1) of d foot_pos / d x along [`SEEDED_STATES`] (the angle columns);
    /// the row's only other entry is the base slider's unit, at state column `r % 2`.
    #[inline(always)]
    pub fn dpos_dx_seeded(&self, r: usize) -> Row<NS> {
        core::array::from_fn(|dir| if dir < NA { self.foot_jac[r][dir] } else { 0.0 })
    }

    /// Row `r` (x0, z0, x1, z1) of d foot_vel / d x along [`SEEDED_STATES`]; the row's only other
    /// entry is the base slider's unit, at state column `NQ + r % 2`.
    #[inline(always)]
    pub fn dvel_dx_seeded(&self, r: usize) -> Row<NS> {
        core::array::from_fn(|dir| if dir < NA { self.dvel_dq[r][dir] } else { self.foot_jac[r][dir - NA] })
    }

    /// Row `r` (x0, z0, x1, z1) of d foot_pos / d x.
    #[inline(always)]
    pub fn dpos_dx_row(&self, r: usize) -> [f64; NX] {
        let mut out = Self::seeded_row(&self.dpos_dx_seeded(r));
        out[r % 2] = 1.0;
        out
    }

    /// Row `r` (x0, z0, x1, z1) of d foot_vel / d x.
    #[inline(always)]
    pub fn dvel_dx_row(&self, r: usize) -> [f64; NX] {
        let mut out = Self::seeded_row(&self.dvel_dx_seeded(r));
        out[NQ + r % 2] = 1.0;
        out
    }
}

impl NodeLinearization {
    /// Eq. 16's linearization as dense matrices (every entry written), column by column as
    /// they are stored: the kinematic identity `d q / dt = qd`, the base rows along
    /// [`SEEDED_STATES`] (zero elsewhere) and `qdd_j = u_j`.
    pub fn dense_dynamics_into(&self, out: &mut DynamicsLinearization) {
        let (a, b) = (&mut out.a.data.0, &mut out.b.data.0);
        for col in a.iter_mut() {
            *col = [0.0; NX];
        }
        for col in b.iter_mut() {
            *col = [0.0; NX];
        }
        for i in 0..NQ {
            a[NQ + i][i] = 1.0;
        }
        for r in 0..NB {
            for (dir, &c) in SEEDED_STATES.iter().enumerate() {
                a[c][NQ + r] = self.dqdd_b_dx[r][dir];
            }
            for (c, col) in b.iter_mut().enumerate() {
                col[NQ + r] = self.dqdd_b_du[r][c];
            }
        }
        for j in 0..NJ {
            b[j][NQ + NB + j] = 1.0;
        }
        out.f = SVector::from(self.f);
    }

    /// Torques and feet with dense Jacobians (every entry written).
    pub fn dense_kinematics_into(&self, out: &mut NodeKinematics) {
        out.tau = self.tau;
        out.foot_pos = self.foot_pos;
        out.foot_vel = self.foot_vel;
        out.foot_acc = self.foot_acc;
        let set = |m: &mut SMatrix<f64, 4, NX>, r: usize, row: [f64; NX]| {
            m.set_row(r, &SVector::from(row).transpose());
        };
        for j in 0..NJ {
            out.dtau_dx.set_row(j, &SVector::from(Self::seeded_row(&self.dtau_dx[j])).transpose());
            out.dtau_du.set_row(j, &SVector::from(self.dtau_du[j]).transpose());
        }
        for r in 0..4 {
            set(&mut out.dpos_dx, r, self.dpos_dx_row(r));
            set(&mut out.dvel_dx, r, self.dvel_dx_row(r));
            set(&mut out.dacc_dx, r, Self::seeded_row(&self.dacc_dx[r]));
            out.dacc_du.set_row(r, &SVector::from(self.dacc_du[r]).transpose());
        }
    }
}

/// Everything a shooting node of the MPC needs beyond eq. 16, with Jacobians w.r.t. (x, u):
/// joint torques (eq. 14) and the world position, velocity and acceleration of both feet.
#[derive(Clone, Debug)]
pub struct NodeKinematics {
    /// Joint torques of eq. 14.
    pub tau: [f64; NJ],
    /// d tau / d x.
    pub dtau_dx: SMatrix<f64, NJ, NX>,
    /// d tau / d u.
    pub dtau_du: SMatrix<f64, NJ, NU>,
    /// Foot positions (x, z), per foot.
    pub foot_pos: [[f64; 2]; NFEET],
    /// Foot velocities.
    pub foot_vel: [[f64; 2]; NFEET],
    /// Foot accelerations (under eq. 16).
    pub foot_acc: [[f64; 2]; NFEET],
    /// d foot_pos / d x (rows x0, z0, x1, z1); it does not depend on u.
    pub dpos_dx: SMatrix<f64, 4, NX>,
    /// d foot_vel / d x; it does not depend on u.
    pub dvel_dx: SMatrix<f64, 4, NX>,
    /// d foot_acc / d x.
    pub dacc_dx: SMatrix<f64, 4, NX>,
    /// d foot_acc / d u.
    pub dacc_du: SMatrix<f64, 4, NU>,
}

impl NodeKinematics {
    /// All zero (storage for the `_into` functions, which overwrite every entry).
    pub fn zeros() -> Self {
        NodeKinematics {
            tau: [0.0; NJ],
            dtau_dx: SMatrix::zeros(),
            dtau_du: SMatrix::zeros(),
            foot_pos: [[0.0; 2]; NFEET],
            foot_vel: [[0.0; 2]; NFEET],
            foot_acc: [[0.0; 2]; NFEET],
            dpos_dx: SMatrix::zeros(),
            dvel_dx: SMatrix::zeros(),
            dacc_dx: SMatrix::zeros(),
            dacc_du: SMatrix::zeros(),
        }
    }
}

/// Torques and foot kinematics with exact Jacobians. Stand-alone form of
/// [`node_kinematics_with`] (it recomputes the [`NodeData`] that the linearization used; the MPC
/// shares one through [`NodeLinearization::new`]).
pub fn node_kinematics(model: &Model, x: &[f64; NX], u: &[f64; NU], lin: &DynamicsLinearization) -> NodeKinematics {
    node_kinematics_with(&NodeData::new(model, x, u), lin)
}

/// Torques and foot kinematics with exact Jacobians, given the node's [`NodeData`] and its
/// dynamics linearization `lin` (both at the same `(x, u)`; the chain rule through the base
/// acceleration of eq. 13 reads the base rows of `lin`).
pub fn node_kinematics_with(data: &NodeData, lin: &DynamicsLinearization) -> NodeKinematics {
    let dqdd_b_dx = core::array::from_fn(|k| core::array::from_fn(|dir| lin.a[(NQ + k, SEEDED_STATES[dir])]));
    let dqdd_b_du = core::array::from_fn(|k| core::array::from_fn(|c| lin.b[(NQ + k, c)]));
    let nl = NodeLinearization::with_base_rows::<Unfused>(data, dqdd_b_dx, dqdd_b_du);
    let mut out = NodeKinematics::zeros();
    nl.dense_kinematics_into(&mut out);
    out
}

/// Eq. 16's linearization and the node kinematics at `(x, u)`, sharing one [`NodeData`], as
/// dense matrices (the MPC uses [`NodeLinearization`] itself).
pub fn linearize_node(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> (DynamicsLinearization, NodeKinematics) {
    let (mut lin, mut kin) = (DynamicsLinearization::zeros(), NodeKinematics::zeros());
    linearize_node_into(model, x, u, &mut lin, &mut kin);
    (lin, kin)
}

/// [`linearize_node`] into caller-provided storage (every entry is overwritten); allocation-free.
pub fn linearize_node_into(
    model: &Model,
    x: &[f64; NX],
    u: &[f64; NU],
    lin: &mut DynamicsLinearization,
    nk: &mut NodeKinematics,
) {
    let nl = NodeLinearization::new(model, x, u);
    nl.dense_dynamics_into(lin);
    nl.dense_kinematics_into(nk);
}

/// The Jacobian of the impact map (eqs. 6-8) of `foot`: d qd^+ / d (q, qd^-), with the values.
pub fn impact_map_jacobian(
    model: &Model,
    q: &[f64; NQ],
    qd_minus: &[f64; NQ],
    foot: usize,
) -> Option<(Impact<f64>, SMatrix<f64, NQ, NX>)> {
    let (qd_plus, f, jac) = impact_jacobian(model, q, qd_minus, [foot == 0, foot == 1])?;
    Some((Impact { qd_plus, impulse: [f[2 * foot], f[2 * foot + 1]] }, jac))
}

/// The impact of eqs. 6-8 for the feet in `contact` after it ([`crate::contact::impact`]) with
/// its Jacobian d qd^+ / d (q, qd^-) in closed form: returns `(qd+, F, jacobian)`.
///
/// The impact solves `K(q) [qd+; F] = [D(q) qd-; 0]`, `K = [D -J^T; J 0]` (the rows of the feet
/// not in contact replaced by `F = 0`), so by the implicit function theorem, with the same
/// factorization of K: `K d[qd+; F] = [D dqd-; 0] - [d(D w - J^T F)/dq; d(J qd+)/dq] dq` at
/// `w = qd+ - qd-` and F fixed. `D w - J^T F` is the inverse dynamics at `qd = 0`, `qdd = w`
/// without gravity and `J qd+` the feet's velocities at `qd+`, whose q-derivatives are the
/// closed-form ones of the node linearization ([`virtual_work`]); neither depends on the base
/// position. Agrees with [`impact_jacobian_dual`] to rounding (tested, with central differences).
pub fn impact_jacobian(
    model: &Model,
    q: &[f64; NQ],
    qd_minus: &[f64; NQ],
    contact: crate::contact::ContactSet,
) -> Option<([f64; NQ], [f64; 4], SMatrix<f64, NQ, NX>)> {
    use crate::contact::{kkt_leading, kkt_matrix, kkt_rhs, kkt_size};
    const NKKT: usize = kkt_size(NQ);
    let kin = forward_kinematics(model, q);
    let d = crba(model, &kin);
    let jc = crate::kinematics::contact_jacobian(model, &kin);
    let lu = Lu::factor(kkt_leading::<_, NKKT>(&kkt_matrix(&d, &jc, contact)))?;
    let mut d_qd = [0.0; NQ];
    for r in 0..NQ {
        for c in 0..NQ {
            d_qd[r] += d[r][c] * qd_minus[c];
        }
    }
    // The same operations as `contact::impact` (one elimination, replayed): the same bits.
    let rhs0 = kkt_rhs(&d_qd, &[0.0; 4], contact);
    let s = lu.solve(core::array::from_fn(|i| rhs0[i]));
    let qd_plus: [f64; NQ] = core::array::from_fn(|i| s[i]);
    let f: [f64; 4] = core::array::from_fn(|i| s[NQ + i]);
    // The 12 right-hand sides at once (each solved with the operations of one `Lu::solve`):
    // d / d qd-: K^-1 [D; 0] (columns 0..NQ); d / d q_a: -K^-1 [d(D w - J^T F)/dq_a;
    // d(J qd+)/dq_a] (columns NQ.., the angles; zero in the base x, z columns).
    let w: [f64; NQ] = core::array::from_fn(|i| qd_plus[i] - qd_minus[i]);
    let (_, dres, _) = virtual_work::<Unfused, NQ, NA, NS>(model, &kin, &[0.0; NQ], &w, &f, 0.0);
    let sel = angle_selectors::<NA>(model);
    let rates = link_rates::<Unfused, _, _>(&sel, &qd_plus);
    let feet: [PointMotion; NFEET] = core::array::from_fn(|ft| {
        let (segs, n) = segments::<NQ, NA>(model, &kin, model.feet[ft].link, kin.feet[ft]);
        point_motion::<Unfused, _, _>(&segs[..n], &sel, &rates, &[0.0; NLINKS])
    });
    let mut rhs = [[0.0; NQ + NA]; NKKT];
    for c in 0..NQ + NA {
        let col = if c < NQ {
            kkt_rhs::<f64, NQ>(&core::array::from_fn(|r| d[r][c]), &[0.0; 4], contact)
        } else {
            let k = c - NQ;
            let top: [f64; NQ] = core::array::from_fn(|r| -dres[r][k]);
            let vel: [f64; 4] = core::array::from_fn(|row| -feet[row / 2].dvel[row % 2][k]);
            kkt_rhs(&top, &vel, contact)
        };
        for (row, v) in rhs.iter_mut().zip(col) {
            row[c] = v;
        }
    }
    let y = lu.solve_columns(rhs);
    let mut jac = SMatrix::<f64, NQ, NX>::zeros();
    for r in 0..NQ {
        for c in 0..NQ {
            jac[(r, NQ + c)] = y[r][c];
        }
        for k in 0..NA {
            jac[(r, IPITCH + k)] = y[r][NQ + k];
        }
    }
    Some((qd_plus, f, jac))
}

/// [`impact_jacobian`] for a robot of any leg length: the closed form for AMBER-3M's size, the
/// dual numbers of [`impact_jacobian_dual`] (its oracle) otherwise.
pub fn impact_jacobian_of<const N: usize, const N2: usize>(
    model: &Model,
    q: &[f64; N],
    qd_minus: &[f64; N],
    contact: crate::contact::ContactSet,
) -> Option<([f64; N], [f64; 4], SMatrix<f64, N, N2>)> {
    const { assert!(N2 == 2 * N, "the state has twice the coordinates") };
    if N != NQ {
        return impact_jacobian_dual(model, q, qd_minus, contact);
    }
    let (q7, v7): (&[f64; NQ], &[f64; NQ]) = (q[..].try_into().ok()?, qd_minus[..].try_into().ok()?);
    let (v_plus, f, jac) = impact_jacobian(model, q7, v7, contact)?;
    Some((core::array::from_fn(|i| v_plus[i]), f, SMatrix::from_column_slice(jac.as_slice())))
}

/// [`impact_jacobian`] by forward-mode dual numbers over the generic impact map (all `2 NQ`
/// directions), any leg length: the oracle of the closed form, for tests and other leg lengths.
pub fn impact_jacobian_dual<const NQ: usize, const NX: usize>(
    model: &Model,
    q: &[f64; NQ],
    qd_minus: &[f64; NQ],
    contact: crate::contact::ContactSet,
) -> Option<([f64; NQ], [f64; 4], SMatrix<f64, NQ, NX>)> {
    const { assert!(NX == 2 * NQ, "the state has twice the coordinates") };
    let qd_: [Dual<NX>; NQ] = core::array::from_fn(|i| Dual::variable(q[i], i));
    let vd: [Dual<NX>; NQ] = core::array::from_fn(|i| Dual::variable(qd_minus[i], NQ + i));
    let (qd_plus, f) = crate::contact::impact(model, &qd_, &vd, contact)?;
    let mut jac = SMatrix::<f64, NQ, NX>::zeros();
    for r in 0..NQ {
        for c in 0..NX {
            jac[(r, c)] = qd_plus[r].eps[c];
        }
    }
    Some((qd_plus.map(|v| v.re), f.map(|v| v.re), jac))
}

/// Jacobian of any generic map `R^NX x R^NU -> R^M` by full forward-mode AD (all 22 directions).
/// Slower than the structured routines above; meant for offline use (gait synthesis) and tests.
pub fn jacobian_xu<const M: usize>(
    x: &[f64; NX],
    u: &[f64; NU],
    f: impl Fn(&[Dual<{ NX + NU }>; NX], &[Dual<{ NX + NU }>; NU]) -> [Dual<{ NX + NU }>; M],
) -> ([f64; M], SMatrix<f64, M, NX>, SMatrix<f64, M, NU>) {
    let xd = core::array::from_fn(|i| Dual::variable(x[i], i));
    let ud = core::array::from_fn(|i| Dual::variable(u[i], NX + i));
    let y = f(&xd, &ud);
    let mut jx = SMatrix::<f64, M, NX>::zeros();
    let mut ju = SMatrix::<f64, M, NU>::zeros();
    for r in 0..M {
        for c in 0..NX {
            jx[(r, c)] = y[r].eps[c];
        }
        for c in 0..NU {
            ju[(r, c)] = y[r].eps[NX + c];
        }
    }
    (core::array::from_fn(|r| y[r].re), jx, ju)
}

/// Eq. 16 and its Jacobians `(xdot, A, B)` for a robot of any leg length, as
/// [`linearize_eq16_dual`] gives them: the MPC's closed form ([`linearize_mpc_dynamics`], the
/// same bits as the MPC's) for two joints per leg, dual numbers for other leg lengths. For
/// commands and bindings (not the hot path).
pub fn linearize_eq16<const N: usize, const NJ: usize>(
    model: &Model,
    q: &[f64; N],
    qd: &[f64; N],
    qdd_j: &[f64; NJ],
    lambda: &[f64; 4],
) -> (nalgebra::DVector<f64>, nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>) {
    if N != NQ {
        return linearize_eq16_dual(model, q, qd, qdd_j, lambda);
    }
    let x: [f64; NX] = core::array::from_fn(|i| if i < NQ { q[i] } else { qd[i - NQ] });
    let u: [f64; NU] = core::array::from_fn(|i| if i < NJ { qdd_j[i] } else { lambda[i - NJ] });
    let lin = linearize_mpc_dynamics(model, &x, &u);
    (
        nalgebra::DVector::from_column_slice(lin.f.as_slice()),
        nalgebra::DMatrix::from_column_slice(NX, NX, lin.a.as_slice()),
        nalgebra::DMatrix::from_column_slice(NX, NU, lin.b.as_slice()),
    )
}

/// Derivative lanes of [`linearize_eq16_dual`]: the state (2 NQ) and the input (NQ + 1) of the
/// largest robot.
pub const EQ16_DUAL_LANES: usize = 3 * crate::model::MAX_NQ + 1;

/// Eq. 16 and its Jacobians for a robot of any leg length, by forward-mode dual numbers over the
/// generic eqs. 12-13: `(xdot, A, B)` at the state `(q, qd)` and the input `(qdd_j, lambda)`, with
/// `A = d xdot / d(q, qd)` (2 NQ x 2 NQ) and `B = d xdot / d(qdd_j, lambda)` (2 NQ x (NJ + 4)).
/// Not for the MPC's hot path (the two-joint-per-leg closed form, [`NodeLinearization`], is the
/// one it uses and is tested against this); for commands, tests and other leg lengths.
pub fn linearize_eq16_dual<const N: usize, const NJ: usize>(
    model: &Model,
    q: &[f64; N],
    qd: &[f64; N],
    qdd_j: &[f64; NJ],
    lambda: &[f64; 4],
) -> (nalgebra::DVector<f64>, nalgebra::DMatrix<f64>, nalgebra::DMatrix<f64>) {
    type D = Dual<EQ16_DUAL_LANES>;
    let qv: [D; N] = core::array::from_fn(|i| Dual::variable(q[i], i));
    let qdv: [D; N] = core::array::from_fn(|i| Dual::variable(qd[i], N + i));
    let av: [D; NJ] = core::array::from_fn(|i| Dual::variable(qdd_j[i], 2 * N + i));
    let lv: [D; 4] = core::array::from_fn(|i| Dual::variable(lambda[i], 2 * N + NJ + i));
    let kin = forward_kinematics(model, &qv);
    let qdd_b = dynamics::base_acceleration(model, &kin, &qdv, &av, &lv);
    let xdot: Vec<D> = qdv.iter().chain(&qdd_b).chain(&av).copied().collect();
    let (nx, nu) = (2 * N, NJ + 4);
    let f = nalgebra::DVector::from_fn(nx, |r, _| xdot[r].re);
    let a = nalgebra::DMatrix::from_fn(nx, nx, |r, c| xdot[r].eps[c]);
    let b = nalgebra::DMatrix::from_fn(nx, nu, |r, c| xdot[r].eps[nx + c]);
    (f, a, b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::split_state;
    use crate::kinematics::forward_velocities;
    use crate::sampling::{random_input, random_state, Rng};

    /// The MPC's shared path gives bit for bit what the stand-alone functions give (those are the
    /// ones checked against num-dual and finite differences in `tests/derivatives.rs`) when both
    /// evaluate unfused; the dispatched path (fused sums of products where the CPU has FMA)
    /// differs from it by rounding only: at most `CROSS_ISA` relative to `1 + |value|`.
    #[test]
    fn shared_node_data_gives_the_stand_alone_results_exactly() {
        const CROSS_ISA: f64 = 1e-13;
        let m = Model::amber3m();
        let mut rng = Rng::new(19);
        let bits = |s: &[f64]| s.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut worst = 0.0f64;
        for _ in 0..200 {
            let x = random_state(&m, &mut rng);
            let u = random_input(&mut rng);
            // The shared path unfused (as on a CPU without FMA), and as dispatched.
            let shared = NodeLinearization::from_data::<Unfused>(&NodeData::new(&m, &x, &u));
            let (mut lin, mut nk) = (DynamicsLinearization::zeros(), NodeKinematics::zeros());
            shared.dense_dynamics_into(&mut lin);
            shared.dense_kinematics_into(&mut nk);
            let (lin_isa, nk_isa) = linearize_node(&m, &x, &u);
            let lin_dense = linearize_mpc_dynamics(&m, &x, &u);
            // The stand-alone functions.
            let lin_alone = linearize_mpc_dynamics_with(&NodeData::new(&m, &x, &u));
            let nk_alone = node_kinematics(&m, &x, &u, &lin_alone);
            let pairs = |lin: &DynamicsLinearization, nk: &NodeKinematics| {
                [
                    (lin.f.as_slice().to_vec(), lin_alone.f.as_slice().to_vec()),
                    (lin.a.as_slice().to_vec(), lin_alone.a.as_slice().to_vec()),
                    (lin.b.as_slice().to_vec(), lin_alone.b.as_slice().to_vec()),
                    (nk.tau.to_vec(), nk_alone.tau.to_vec()),
                    (nk.dtau_dx.as_slice().to_vec(), nk_alone.dtau_dx.as_slice().to_vec()),
                    (nk.dtau_du.as_slice().to_vec(), nk_alone.dtau_du.as_slice().to_vec()),
                    (nk.foot_pos.as_flattened().to_vec(), nk_alone.foot_pos.as_flattened().to_vec()),
                    (nk.foot_vel.as_flattened().to_vec(), nk_alone.foot_vel.as_flattened().to_vec()),
                    (nk.foot_acc.as_flattened().to_vec(), nk_alone.foot_acc.as_flattened().to_vec()),
                    (nk.dpos_dx.as_slice().to_vec(), nk_alone.dpos_dx.as_slice().to_vec()),
                    (nk.dvel_dx.as_slice().to_vec(), nk_alone.dvel_dx.as_slice().to_vec()),
                    (nk.dacc_dx.as_slice().to_vec(), nk_alone.dacc_dx.as_slice().to_vec()),
                    (nk.dacc_du.as_slice().to_vec(), nk_alone.dacc_du.as_slice().to_vec()),
                ]
            };
            for (a, b) in pairs(&lin, &nk) {
                assert_eq!(bits(&a), bits(&b));
            }
            let dense = [
                (lin_dense.a.as_slice().to_vec(), lin_isa.a.as_slice().to_vec()),
                (lin_dense.b.as_slice().to_vec(), lin_isa.b.as_slice().to_vec()),
            ];
            for (a, b) in pairs(&lin_isa, &nk_isa).into_iter().chain(dense) {
                for (a, b) in a.iter().zip(&b) {
                    worst = worst.max((a - b).abs() / (1.0 + b.abs()));
                }
            }
            // eq. 14 on shared kinematics and velocities is the stand-alone eq. 14.
            let (q, qd) = split_state(&x);
            let kin = forward_kinematics(&m, &q);
            let vel = forward_velocities(&m, &kin, &qd);
            let (tau, qdd, _) = dynamics::joint_torques_with(&m, &kin, &vel, &qd, &u);
            let (tau_alone, qdd_alone) = dynamics::joint_torques(&m, &x, &u);
            assert_eq!(bits(&tau), bits(&tau_alone));
            assert_eq!(bits(&qdd), bits(&qdd_alone));
        }
        println!("dispatched against unfused: {worst:e} relative to 1 + |value|");
        assert!(worst <= CROSS_ISA, "dispatched against unfused: {worst:e}");
    }

    /// The generic dual-number eq. 16 linearization is the closed form's for AMBER-3M.
    #[test]
    fn the_dual_number_linearization_of_any_leg_length_is_the_closed_forms_for_two() {
        let m = Model::amber3m();
        let mut rng = Rng::new(23);
        for _ in 0..50 {
            let x = random_state(&m, &mut rng);
            let u = random_input(&mut rng);
            let lin = linearize_mpc_dynamics(&m, &x, &u);
            let (q, qd) = split_state(&x);
            let (qdd_j, lambda) = dynamics::split_input(&u);
            let (f, a, b) = linearize_eq16_dual(&m, &q, &qd, &qdd_j, &lambda);
            let err = |x: &[f64], y: &[f64]| crate::tests::rel_err(x, y);
            assert!(err(f.as_slice(), lin.f.as_slice()) < 1e-13);
            assert!(err(a.as_slice(), lin.a.as_slice()) < 1e-12, "{}", err(a.as_slice(), lin.a.as_slice()));
            assert!(err(b.as_slice(), lin.b.as_slice()) < 1e-12);
        }
    }
}
