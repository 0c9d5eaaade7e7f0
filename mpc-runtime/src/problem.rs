//! The optimal control problem of eq. 9 for the biped, as one plain struct of collections (the
//! OCS2 layout): dynamics (eq. 16, discretized), stage costs (eq. 17), equality constraints
//! (eqs. 19-21), soft inequality constraints (eq. 22, joint and torque limits) as relaxed
//! barriers, and the terminal cost (eq. 18). A per-node pre-computation ([`Node`]) evaluates the
//! kinematics, torques and their Jacobians once for every term.
//!
//! The SQP sees only the [`ShootingProblem`] trait: it knows nothing of robots.

use core::mem::MaybeUninit;

use nalgebra::{SMatrix, SVector};

use models::contact::impact;
use models::derivatives::{impact_jacobian_of, NodeLinearization, Row};
use models::kinematics::{self, forward_kinematics, forward_velocities};
use models::{dynamics, Model, NB};

use crate::gram::Gram;
use crate::qp::{DrivenVelocityRows, Stage, StageEqualities};
use crate::reference::NodeReference;
use crate::schedule::Contact;
use ocp_core::qp::kernels::Isa;

pub use ocp_core::shooting::{NodeValue, ShootingProblem};

/// A vector's entries as an array, by reference (no copy).
#[inline(always)]
fn as_array<const N: usize>(v: &SVector<f64, N>) -> &[f64; N] {
    &v.data.0[0]
}

/// The per-node pre-computation shared by all terms, for a robot of `NQ` coordinates (the other
/// sizes follow from it: [`models::derivatives::sizes_agree`]; AMBER-3M's by default).
pub struct Node<
    'a,
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
> {
    /// Node index.
    pub k: usize,
    /// Time, s.
    pub t: f64,
    /// State.
    pub x: &'a [f64; NX],
    /// Input.
    pub u: &'a [f64; NU],
    /// Feet in contact.
    pub contact: Contact,
    /// References at this node.
    pub reference: &'a NodeReference<NX, NU>,
    /// xdot of eq. 16.
    pub xdot: [f64; NX],
    /// Joint torques of eq. 14.
    pub tau: [f64; NJ],
    /// Foot positions.
    pub foot_pos: [[f64; 2]; 2],
    /// Foot velocities.
    pub foot_vel: [[f64; 2]; 2],
    /// Foot accelerations.
    pub foot_acc: [[f64; 2]; 2],
    /// The node's linearization (present when linearizing): eq. 16, eq. 14 and the feet with
    /// the non-zero parts of their Jacobians.
    pub jac: Option<&'a NodeLinearization<NQ, NJ, NX, NU, NA, NS>>,
}

impl<'a, const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    Node<'a, NQ, NJ, NX, NU, NA, NS>
{
    /// Values and Jacobians.
    pub fn linearized(
        jac: &'a NodeLinearization<NQ, NJ, NX, NU, NA, NS>,
        k: usize,
        t: f64,
        x: &'a [f64; NX],
        u: &'a [f64; NU],
        contact: Contact,
        reference: &'a NodeReference<NX, NU>,
    ) -> Self {
        Node {
            k,
            t,
            x,
            u,
            contact,
            reference,
            xdot: jac.f,
            tau: jac.tau,
            foot_pos: jac.foot_pos,
            foot_vel: jac.foot_vel,
            foot_acc: jac.foot_acc,
            jac: Some(jac),
        }
    }

    /// Values only (the line search).
    pub fn evaluated(
        model: &Model,
        k: usize,
        t: f64,
        x: &'a [f64; NX],
        u: &'a [f64; NU],
        contact: Contact,
        reference: &'a NodeReference<NX, NU>,
    ) -> Self {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        let qdd_j: [f64; NJ] = core::array::from_fn(|i| u[i]);
        let lambda: [f64; 4] = core::array::from_fn(|i| u[NJ + i]);
        // One forward kinematics, one velocity and one acceleration pass for eq. 14 and the feet.
        let kin = forward_kinematics(model, &q);
        let vel = forward_velocities(model, &kin, &qd);
        let (tau, qdd, acc) = dynamics::joint_torques_of(model, &kin, &vel, &qd, &qdd_j, &lambda);
        let mut xdot = [0.0; NX];
        xdot[..NQ].copy_from_slice(&qd);
        xdot[NQ..].copy_from_slice(&qdd);
        Node {
            k,
            t,
            x,
            u,
            contact,
            reference,
            xdot,
            tau,
            foot_pos: [kinematics::foot_position(&kin, 0), kinematics::foot_position(&kin, 1)],
            foot_vel: [0, 1].map(|f| kinematics::foot_velocity(model, &kin, &vel, f)),
            foot_acc: [0, 1].map(|f| kinematics::foot_acceleration(model, &kin, &vel, &acc, f)),
            jac: None,
        }
    }
}

/// Number of the state columns outside the seeded ones: the base position and linear velocity
/// (x, z, vx, vz), on which no node quantity depends but through the identity (a foot's world
/// position, velocity). The same for every leg length (`NX - NS = 4`).
const NSL: usize = 4;

/// Where a state column sits in a [`StateRow`]: along the seeded columns
/// ([`NodeLinearization::SEEDED`]), or the n-th of the base's position and velocity columns.
#[derive(Clone, Copy)]
enum Slot {
    Seeded(usize),
    Slider(usize),
}

/// The state columns of a robot of `NX = 2 NQ` states and `NS = 2 NQ - 4` seeded columns: the
/// seeded ones are the angles `IPITCH..NQ` and their rates, the sliders `0, 1, NQ, NQ + 1`.
struct Columns<const NX: usize, const NS: usize>;

impl<const NX: usize, const NS: usize> Columns<NX, NS> {
    /// Coordinates.
    const NQ: usize = NX / 2;
    /// Angle coordinates (half of the seeded columns).
    const NA: usize = NS / 2;
    /// The seeded columns as the two runs of state columns they are: the angles, then their rates.
    const ANGLES: core::ops::Range<usize> = models::model::IPITCH..Self::NQ;
    const RATES: core::ops::Range<usize> = Self::NQ + models::model::IPITCH..NX;
    /// The seeded columns in order ([`NodeLinearization::SEEDED`]).
    const SEEDED: [usize; NS] = {
        assert!(NX - NS == NSL, "four base-slider columns");
        models::derivatives::seeded_states::<NX, NS>()
    };
    /// [`Slot`] of every state column.
    const SLOTS: [Slot; NX] = {
        let mut slots = [Slot::Slider(0); NX];
        let (mut dir, mut n, mut c) = (0, 0, 0);
        while c < NX {
            if dir < NS && Self::SEEDED[dir] == c {
                slots[c] = Slot::Seeded(dir);
                dir += 1;
            } else {
                slots[c] = Slot::Slider(n);
                n += 1;
            }
            c += 1;
        }
        slots
    };
    /// The state columns outside the seeded ones, in order ([`Slot::Slider`]'s index).
    const SLIDERS: [usize; NSL] = {
        let mut cols = [0; NSL];
        let mut c = 0;
        while c < NX {
            if let Slot::Slider(a) = Self::SLOTS[c] {
                cols[a] = c;
            }
            c += 1;
        }
        cols
    };
}

/// A state row of a Gauss-Newton term in the structure of the node's linearization
/// ([`NodeLinearization`]): its entries along [`SEEDED_STATES`] and at most one unit entry at a
/// state column outside them (a foot's world position and velocity have the base's); every other
/// entry is zero. The Hessian products then run over 10 columns instead of 14.
#[derive(Clone, Copy, Debug)]
pub struct StateRow<const NS: usize = { models::derivatives::NS }> {
    /// Entries along the seeded columns.
    pub seeded: Row<NS>,
    /// State column of the unit entry, if any (not a seeded one).
    pub unit: Option<usize>,
}

impl<const NS: usize> StateRow<NS> {
    /// A row with entries along the seeded columns only.
    #[inline(always)]
    pub fn seeded(seeded: Row<NS>) -> Self {
        StateRow { seeded, unit: None }
    }

    /// The row with its zeros written out, as a row of `NX` states.
    pub fn dense<const NX: usize>(&self) -> SVector<f64, NX> {
        let mut v = SVector::zeros();
        for (dir, &c) in Columns::<NX, NS>::SEEDED.iter().enumerate() {
            v[c] = self.seeded[dir];
        }
        if let Some(c) = self.unit {
            v[c] += 1.0;
        }
        v
    }

    /// The slider index of the unit entry of a row of `NX` states. Panics if the unit sits at a
    /// seeded column (a programming error of the term that built the row).
    #[inline(always)]
    fn slider<const NX: usize>(&self) -> Option<usize> {
        self.unit.map(|c| match Columns::<NX, NS>::SLOTS[c] {
            Slot::Slider(a) => a,
            Slot::Seeded(_) => panic!("a StateRow's unit entry must be outside SEEDED_STATES (column {c})"),
        })
    }
}

/// Capacity of the block of state-only Gauss-Newton rows of a [`StageQuadratic`] (the feet's
/// position and velocity rows of eq. 17 need 8). More rows are fine: a full block is reduced early.
const X_ROWS: usize = 8;
/// Capacity of the block of state-and-input rows (feet accelerations and torque limits: 8).
const XU_ROWS: usize = 8;
/// Capacity of the block of input-only rows (the friction cones' half-planes: 4).
const U_ROWS: usize = 4;
/// Rows with a state part: the state-only block, then the state parts of the state-input rows.
const ROWS_WITH_X: usize = X_ROWS + XU_ROWS;
/// Rows with an input part: the input parts of the state-input rows, then the input-only block.
const ROWS_WITH_U: usize = XU_ROWS + U_ROWS;

/// The quadratic model of a stage's cost, accumulated by the terms and scaled by `scale` (the
/// interval length: the running cost is integrated over the interval).
///
/// Terms add Gauss-Newton rows `c j j^T` (Hessian) and `g j` (gradient) for a row `j = (j_x, j_u)`
/// of a residual's or a constraint's Jacobian (state parts as [`StateRow`]s), and diagonal
/// entries. The rows are stacked into three small blocks by what they depend on (state only,
/// state and input, input only), each written once, and the Hessian blocks and the rows'
/// gradient are formed once per node by [`finish`](Self::finish), `Q = J_x^T W J_x`,
/// `S = J_u^T W J_x` (state-input rows only), `R = J_u^T W J_u`, as products over the seeded
/// state columns ([`crate::gram`]; the rows' unit entries add sums of weighted rows) written
/// into Q and S with their zeros. Sized for a robot of `NX` states, `NU` inputs and `NS` seeded
/// state columns (AMBER-3M's by default).
pub struct StageQuadratic<
    's,
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NS: usize = { models::derivatives::NS },
> {
    q_xx: &'s mut SMatrix<f64, NX, NX>,
    q_ux: &'s mut SMatrix<f64, NU, NX>,
    q_uu: &'s mut SMatrix<f64, NU, NU>,
    g_x: &'s mut SVector<f64, NX>,
    g_u: &'s mut SVector<f64, NU>,
    /// The rows' scaled gradient along [`SEEDED_STATES`], added to `g_x` by
    /// [`finish`](Self::finish) (contiguous here, scattered once).
    g_seeded: Row<NS>,
    /// Scale of everything added (the interval length for a running cost).
    scale: f64,
    /// The rows with a state part: state-only rows at `0..X_ROWS`, filled from the end, state-input
    /// rows at `X_ROWS..` (the rows used are one run, one product). Only the rows counted by
    /// `n_x`, `n_xu` are written (nothing is zeroed per stage).
    xrows: [MaybeUninit<XRow<NS>>; ROWS_WITH_X],
    /// The rows with an input part: state-input rows at `0..XU_ROWS` (row m with `xrows[X_ROWS +
    /// m]`), input-only rows at `XU_ROWS..`; the used ones written, as `xrows`.
    urows: [MaybeUninit<URow<NU>>; ROWS_WITH_U],
    /// Rows used in each block.
    n_x: usize,
    n_xu: usize,
    n_u: usize,
    /// Input-only rows with two entries ([`add_input_pair`](Self::add_input_pair)): their
    /// off-diagonal Hessian entries `(i, k, c a b)` (the diagonal ones are in `diag_u`).
    pairs: [(usize, usize, f64); U_ROWS],
    n_pairs: usize,
    /// Diagonal Hessian entries.
    diag_x: [f64; NX],
    diag_u: [f64; NU],
    /// Whether the Hessian blocks hold an early reduction already (to add to, not overwrite).
    reduced: bool,
}

/// A stacked row's state part as added: its seeded entries, curvature, scaled gradient weight
/// and the slider index of its unit entry.
#[derive(Clone, Copy)]
struct XRow<const NS: usize> {
    j: Row<NS>,
    c: f64,
    g: f64,
    unit: Option<usize>,
}

/// A stacked row's input part as added: its entries, curvature and scaled gradient weight.
#[derive(Clone, Copy)]
struct URow<const NU: usize> {
    j: [f64; NU],
    c: f64,
    g: f64,
}

/// The initialized rows `range` of a block.
///
/// # Safety
/// Every row in `range` must have been written.
#[inline(always)]
unsafe fn written<T>(rows: &[MaybeUninit<T>], range: core::ops::Range<usize>) -> &[T] {
    let rows = &rows[range];
    // SAFETY: the rows are initialized (the caller's contract); `MaybeUninit<T>` has T's layout.
    unsafe { core::slice::from_raw_parts(rows.as_ptr().cast::<T>(), rows.len()) }
}

impl<'s, const NX: usize, const NU: usize, const NS: usize> StageQuadratic<'s, NX, NU, NS> {
    /// An empty model writing into the given Hessian blocks and gradients, every contribution
    /// multiplied by `scale`. The gradients are zeroed now; Q, S and R are overwritten by
    /// [`finish`](Self::finish) (which must be called).
    pub fn new(
        scale: f64,
        q_xx: &'s mut SMatrix<f64, NX, NX>,
        q_ux: &'s mut SMatrix<f64, NU, NX>,
        q_uu: &'s mut SMatrix<f64, NU, NU>,
        g_x: &'s mut SVector<f64, NX>,
        g_u: &'s mut SVector<f64, NU>,
    ) -> Self {
        g_x.as_mut_slice().fill(0.0);
        g_u.as_mut_slice().fill(0.0);
        StageQuadratic {
            q_xx,
            q_ux,
            q_uu,
            g_x,
            g_u,
            g_seeded: [0.0; NS],
            scale,
            xrows: [const { MaybeUninit::uninit() }; ROWS_WITH_X],
            urows: [const { MaybeUninit::uninit() }; ROWS_WITH_U],
            n_x: 0,
            n_xu: 0,
            n_u: 0,
            pairs: [(0, 0, 0.0); U_ROWS],
            n_pairs: 0,
            diag_x: [0.0; NX],
            diag_u: [0.0; NU],
            reduced: false,
        }
    }

    /// Add `w/2 (r + jx dx + ju du)^2`'s Gauss-Newton model: Hessian `w j j^T`, gradient `w r j`.
    #[inline]
    pub fn add_residual(&mut self, w: f64, r: f64, jx: Option<&StateRow<NS>>, ju: Option<&SVector<f64, NU>>) {
        self.add_row(w, w * r, jx, ju);
    }

    /// Add the row `j = (jx, ju)` (a missing part is zero): Hessian `c j j^T`, gradient `g j`.
    /// The curvature `c` must be non-negative (a Gauss-Newton or barrier curvature).
    #[inline]
    pub fn add_row(&mut self, c: f64, g: f64, jx: Option<&StateRow<NS>>, ju: Option<&SVector<f64, NU>>) {
        debug_assert!(c >= 0.0, "a row's curvature is non-negative ({c})");
        let gs = g * self.scale;
        match (jx, ju) {
            (Some(jx), Some(ju)) => {
                if self.n_xu == XU_ROWS {
                    self.flush();
                }
                let (mx, mu) = (X_ROWS + self.n_xu, self.n_xu);
                self.n_xu += 1;
                self.xrows[mx].write(XRow { j: jx.seeded, c, g: gs, unit: jx.slider::<NX>() });
                self.urows[mu].write(URow { j: ju.data.0[0], c, g: gs });
            }
            (Some(jx), None) => {
                if self.n_x == X_ROWS {
                    self.flush();
                }
                self.n_x += 1;
                self.xrows[X_ROWS - self.n_x].write(XRow { j: jx.seeded, c, g: gs, unit: jx.slider::<NX>() });
            }
            (None, Some(ju)) => {
                if self.n_u == U_ROWS {
                    self.flush();
                }
                let m = XU_ROWS + self.n_u;
                self.n_u += 1;
                self.urows[m].write(URow { j: ju.data.0[0], c, g: gs });
            }
            (None, None) => return,
        }
        // The rows' gradient `gs j` is added by the reduction (vectors of the rows at once);
        // a unit entry's now.
        if let Some(col) = jx.and_then(|jx| jx.unit) {
            self.g_x[col] += gs;
        }
    }

    /// Add a term of x_i alone: Hessian entry `(i, i)` += `c`, gradient entry `i` += `g`.
    #[inline]
    pub fn add_state_diagonal(&mut self, i: usize, c: f64, g: f64) {
        self.diag_x[i] += c;
        self.g_x[i] += self.scale * g;
    }

    /// Add a term of u_i alone: Hessian entry `(i, i)` += `c`, gradient entry `i` += `g`.
    #[inline]
    pub fn add_input_diagonal(&mut self, i: usize, c: f64, g: f64) {
        self.diag_u[i] += c;
        self.g_u[i] += self.scale * g;
    }

    /// Add the input-only row with the two entries `a` at input `i` and `b` at input `k`
    /// (`i != k`; a friction cone's half-plane): Hessian `c j j^T`, gradient `g j`, as
    /// [`add_row`](Self::add_row) with that row but written entry by entry.
    #[inline]
    pub fn add_input_pair(&mut self, c: f64, g: f64, (i, a): (usize, f64), (k, b): (usize, f64)) {
        debug_assert_ne!(i, k, "the pair's entries are at two inputs");
        if self.n_pairs == U_ROWS {
            self.flush();
        }
        self.pairs[self.n_pairs] = (i, k, c * a * b);
        self.n_pairs += 1;
        self.diag_u[i] += c * a * a;
        self.diag_u[k] += c * b * b;
        let gs = self.scale * g;
        self.g_u[i] += gs * a;
        self.g_u[k] += gs * b;
    }

    /// Reduce full row blocks early and start them afresh (only when a problem has more rows
    /// than the blocks hold).
    #[cold]
    #[inline(never)]
    fn flush(&mut self) {
        self.reduce();
        (self.n_x, self.n_xu, self.n_u, self.n_pairs) = (0, 0, 0, 0);
    }

    /// Form (or, after an early reduction, add) the scaled Hessian blocks and the gradient of
    /// the stacked rows: `J^T W J` as products of the rows scaled by `sqrt(W)` over the seeded
    /// state columns ([`crate::gram`]). Compiled for AVX2 + FMA as well (picked at run time,
    /// cached by std); the two differ by rounding only.
    fn reduce(&mut self) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above), what `Avx2` needs.
            unsafe { self.reduce_avx2() };
            return;
        }
        self.reduce_body::<ocp_core::qp::kernels::Baseline, crate::gram::Portable>();
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn reduce_avx2(&mut self) {
        self.reduce_body::<ocp_core::qp::simd::Avx2, crate::gram::Avx2Fma>();
    }

    #[inline(always)]
    fn reduce_body<F: Isa, G: Gram>(&mut self) {
        let add = self.reduced;
        self.reduced = true;
        let s = self.scale;
        let (n_x, n_xu, n_u) = (self.n_x, self.n_xu, self.n_u);
        // SAFETY: `add_row` wrote exactly these rows (the counts are those it incremented).
        let xrows = unsafe { written(&self.xrows, X_ROWS - n_x..X_ROWS + n_xu) };
        let (xu_urows, u_urows) =
            unsafe { (written(&self.urows, 0..n_xu), written(&self.urows, XU_ROWS..XU_ROWS + n_u)) };
        // The rows scaled by the square roots of their (non-negative) weights, `sqrt(s w_m) j_m`:
        // then Q = sum_m jx_m' jx_m etc. are exactly symmetric (each entry's products are those of
        // its mirror, in the same order), so Q and R are written whole, without mirroring. A
        // row's unit entry at slider a adds its weighted row `s w_m jx_m` to Q's row and column
        // a and its weight to Q's (a, a). The scaled rows are written before they are read
        // (uninitialized storage: nothing zeroed).
        // One pass over the rows: the gradient `sum_m g_m j_m` (accumulated in registers, in the
        // rows' order), the unit entries' sums and the scaled rows.
        let mut jxs = [MaybeUninit::<Row<NS>>::uninit(); ROWS_WITH_X];
        let (mut cross, mut slider) = ([[0.0; NS]; NSL], [0.0; NSL]);
        let mut any_unit = false;
        let mut g_seeded = self.g_seeded;
        for (o, r) in jxs.iter_mut().zip(xrows) {
            let w = s * r.c;
            let sw = w.sqrt();
            F::axpy::<NS>(&mut g_seeded, r.g, &r.j);
            o.write(r.j.map(|v| sw * v));
            if let Some(a) = r.unit {
                for (o, v) in cross[a].iter_mut().zip(&r.j) {
                    *o += w * v;
                }
                slider[a] += w;
                any_unit = true;
            }
        }
        self.g_seeded = g_seeded;
        let mut g_u = self.g_u.data.0[0];
        let mut jus = [MaybeUninit::<[f64; NU]>::uninit(); ROWS_WITH_U];
        let (jus_a, jus_b) = jus.split_at_mut(XU_ROWS);
        for (o, r) in jus_a.iter_mut().zip(xu_urows).chain(jus_b.iter_mut().zip(u_urows)) {
            let sw = (s * r.c).sqrt();
            F::axpy::<NU>(&mut g_u, r.g, &r.j);
            o.write(r.j.map(|v| sw * v));
        }
        self.g_u.data.0[0] = g_u;
        // SAFETY: the scaled rows were written above, as many as the rows they scale.
        let (jxs, jus_xu, jus_u) =
            unsafe { (written(&jxs, 0..n_x + n_xu), written(&jus, 0..n_xu), written(&jus, XU_ROWS..XU_ROWS + n_u)) };
        let mut qs = [[0.0; NS]; NS];
        G::gram(&mut qs, jxs, jxs, false);
        let q = &mut self.q_xx.data.0;
        if add {
            // After an early reduction (more rows than the blocks hold): added.
            let mut qf = [[0.0; NX]; NX];
            assemble_q(&mut qf, &qs, &cross, &slider, &self.diag_x, s);
            for (o, v) in q.as_flattened_mut().iter_mut().zip(qf.as_flattened()) {
                *o += v;
            }
        } else {
            assemble_q(q, &qs, &cross, &slider, &self.diag_x, s);
        }
        let r = &mut self.q_uu.data.0;
        G::gram(r, jus_xu, jus_xu, add);
        if n_u > 0 {
            G::gram(r, jus_u, jus_u, true);
        }
        for c in 0..NU {
            r[c][c] += s * self.diag_u[c];
        }
        for &(i, k, v) in &self.pairs[..self.n_pairs] {
            r[k][i] += s * v;
            r[i][k] += s * v;
        }
        self.diag_x = [0.0; NX];
        self.diag_u = [0.0; NU];
        self.n_pairs = 0;
        // S = sum over the state-input rows of ju_m jx_m' (both scaled): input row m goes with
        // state row X_ROWS + m (the last n_xu of the scaled state rows), the product's columns
        // stored as S's seeded ones; a unit entry at slider a adds s w_m ju_m to column a.
        let out = &mut self.q_ux.data.0;
        G::gram_into(out, &Columns::<NX, NS>::SEEDED, jus_xu, &jxs[n_x..], add);
        let mut s_slider = [[0.0; NU]; NSL];
        if any_unit {
            for (xr, ur) in xrows[n_x..].iter().zip(xu_urows) {
                if let Some(a) = xr.unit {
                    let w = s * ur.c;
                    for (o, v) in s_slider[a].iter_mut().zip(&ur.j) {
                        *o += w * v;
                    }
                }
            }
        }
        for (a, &ca) in Columns::<NX, NS>::SLIDERS.iter().enumerate() {
            if add {
                for (o, v) in out[ca].iter_mut().zip(&s_slider[a]) {
                    *o += v;
                }
            } else {
                out[ca] = s_slider[a];
            }
        }
    }

    /// Form the Hessian blocks and the gradient: call once, after the last term.
    pub fn finish(&mut self) {
        self.reduce();
        for (&col, v) in Columns::<NX, NS>::SEEDED.iter().zip(&self.g_seeded) {
            self.g_x[col] += v;
        }
        self.g_seeded = [0.0; NS];
    }
}

/// Q with its zeros from the seeded block `qs`, the unit entries' cross terms and weights, and
/// the diagonal entries `s diag`: column by column as stored (a seeded column is qs's, its seeded
/// rows in the two runs of SEEDED_STATES, with the sliders' entries; a slider's column is its
/// cross terms and its weight). Every entry is written.
#[inline(always)]
fn assemble_q<const NX: usize, const NS: usize>(
    q: &mut [[f64; NX]; NX],
    qs: &[Row<NS>; NS],
    cross: &[Row<NS>; NSL],
    slider: &[f64; NSL],
    diag: &[f64; NX],
    s: f64,
) {
    let na = Columns::<NX, NS>::NA;
    let scatter = |col: &mut [f64; NX], seeded: &Row<NS>| {
        col[Columns::<NX, NS>::ANGLES].copy_from_slice(&seeded[..na]);
        col[Columns::<NX, NS>::RATES].copy_from_slice(&seeded[na..]);
    };
    let sliders = Columns::<NX, NS>::SLIDERS;
    for (j, &cj) in Columns::<NX, NS>::SEEDED.iter().enumerate() {
        scatter(&mut q[cj], &qs[j]);
        for (a, &ca) in sliders.iter().enumerate() {
            q[cj][ca] = cross[a][j];
        }
    }
    for (a, &ca) in sliders.iter().enumerate() {
        scatter(&mut q[ca], &cross[a]);
        for &cb in &sliders {
            q[ca][cb] = 0.0;
        }
        q[ca][ca] = slider[a];
    }
    for c in 0..NX {
        q[c][c] += s * diag[c];
    }
}

/// A stage cost term of a robot of `NQ` coordinates (the other sizes follow from it). `apply`
/// returns the term's value and, when `quad` is given (the node is linearized), adds its
/// Gauss-Newton model.
pub trait StageCost<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
>: Send + Sync
{
    /// Short name for statistics.
    fn name(&self) -> &'static str;
    /// Value, and its quadratic model when `quad` is `Some`.
    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, quad: Option<&mut StageQuadratic<NX, NU, NS>>) -> f64;
}

/// A stage equality constraint `g(x, u) = 0`, met exactly by the QP (projected out).
pub trait EqualityConstraint<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
>: Send + Sync
{
    /// Short name.
    fn name(&self) -> &'static str;
    /// Append the linearized rows to `eq` (when linearizing) and return the L1 norm of the
    /// residual.
    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, eq: Option<&mut StageEqualities<NX, NU>>) -> f64;
}

/// The per-node data prepared before an SQP solve.
#[derive(Clone, Debug)]
pub struct NodeSetup<const NX: usize = { models::NX }, const NU: usize = { models::NU }> {
    /// Time, s.
    pub t: f64,
    /// Feet in contact.
    pub contact: Contact,
    /// References.
    pub reference: NodeReference<NX, NU>,
}

/// The terminal cost term of eq. 18: `rho/2 (x - x_ref)^T S (x - x_ref)`.
#[derive(Clone, Debug)]
pub struct TerminalQuadratic<const NX: usize = { models::NX }> {
    /// rho S.
    pub weight: SMatrix<f64, NX, NX>,
}

/// The biped's optimal control problem, for a robot of `NQ` coordinates (AMBER-3M's by default;
/// the other sizes follow from it, checked by [`models::derivatives::sizes_agree`]).
pub struct BipedOcp<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
> {
    /// The planning model (whole-body, or lumped-mass).
    pub model: Model,
    /// Nominal shooting interval, s (intervals are cut at contact switches; see `nodes`).
    pub dt: f64,
    /// Stage costs (eq. 17 and the barrier penalties of the soft constraints).
    pub costs: Vec<Box<dyn StageCost<NQ, NJ, NX, NU, NA, NS>>>,
    /// Hard equalities (eqs. 19-21).
    pub equalities: Vec<Box<dyn EqualityConstraint<NQ, NJ, NX, NU, NA, NS>>>,
    /// Terminal cost (eq. 18), if any.
    pub terminal: Option<TerminalQuadratic<NX>>,
    /// Node set-up (times, contacts, references) of the current solve; N + 1 entries.
    pub nodes: Vec<NodeSetup<NX, NU>>,
    /// Model touchdowns by the impact map of eqs. 6-8 (the paper used the identity and let eq. 20
    /// damp the foot velocity; its future work).
    pub impacts: bool,
}

/// The discrete dynamics: semi-implicit Euler of eq. 16 over `dt`,
/// `qd+ = qd + dt qdd`, `q+ = q + dt qd+`.
#[inline]
pub fn discrete_successor<const NX: usize>(x: &[f64; NX], xdot: &[f64; NX], dt: f64) -> [f64; NX] {
    let nq = NX / 2;
    let mut y = [0.0; NX];
    for i in 0..nq {
        let v = x[nq + i] + dt * xdot[nq + i];
        y[nq + i] = v;
        y[i] = x[i] + dt * v;
    }
    y
}

/// Semi-implicit Euler discretization of the linearized eq. 16 (the same map as
/// [`discrete_successor`]): `A_d = [[I + dt^2 A_q, dt I + dt^2 A_v], [dt A_q, I + dt A_v]]`.
pub fn discretize<
    const NQ: usize,
    const NJ: usize,
    const NX: usize,
    const NU: usize,
    const NA: usize,
    const NS: usize,
>(
    lin: &NodeLinearization<NQ, NJ, NX, NU, NA, NS>,
    dt: f64,
) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    let mut ad = SMatrix::<f64, NX, NX>::zeros();
    let mut bd = SMatrix::<f64, NX, NU>::zeros();
    discretize_into(lin, dt, &mut ad, &mut bd);
    (ad, bd)
}

/// [`discretize`] into existing matrices (every entry is overwritten), from the acceleration
/// rows of eq. 16 (its velocity rows are the identity by construction): the identity blocks and
/// `qdd_j = u_j` written directly, the base rows along [`SEEDED_STATES`] (their other columns
/// are zero), column by column as the matrices are stored, each column once (built whole, so
/// that nothing is zeroed first and written again).
pub fn discretize_into<
    const NQ: usize,
    const NJ: usize,
    const NX: usize,
    const NU: usize,
    const NA: usize,
    const NS: usize,
>(
    lin: &NodeLinearization<NQ, NJ, NX, NU, NA, NS>,
    dt: f64,
    ad: &mut SMatrix<f64, NX, NX>,
    bd: &mut SMatrix<f64, NX, NU>,
) {
    let (a, b) = (&mut ad.data.0, &mut bd.data.0);
    // The position rows are `[I, 0] + dt` times the velocity rows exactly, the structure the
    // Riccati recursion uses (`Stage::semi_implicit`): velocity rows `v = dt acc + [0, I]`,
    // position rows `[I, 0] + dt v`.
    for (c, out) in a.iter_mut().enumerate() {
        let mut col = [0.0; NX];
        col[c] = 1.0;
        if c >= NQ {
            col[c - NQ] = dt;
        }
        if let Slot::Seeded(dir) = Columns::<NX, NS>::SLOTS[c] {
            for r in 0..NB {
                let v = dt * lin.dqdd_b_dx[r][dir] + if c == NQ + r { 1.0 } else { 0.0 };
                col[NQ + r] = v;
                col[r] = if c == r { 1.0 } else { 0.0 } + dt * v;
            }
        }
        *out = col;
    }
    for (c, out) in b.iter_mut().enumerate() {
        let mut col = [0.0; NX];
        for r in 0..NB {
            let v = dt * lin.dqdd_b_du[r][c];
            col[NQ + r] = v;
            col[r] = dt * v;
        }
        if c < NJ {
            col[NQ + NB + c] = dt;
            col[NB + c] = dt * dt;
        }
        *out = col;
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    BipedOcp<NQ, NJ, NX, NU, NA, NS>
{
    /// Length of interval `k`.
    #[inline]
    pub fn interval(&self, k: usize) -> f64 {
        self.nodes[k + 1].t - self.nodes[k].t
    }

    /// The contact set after interval `k` when a foot touches down at its end (the impact map
    /// applies then), if the problem models impacts.
    fn touchdown_after(&self, k: usize) -> Option<Contact> {
        if !self.impacts {
            return None;
        }
        let (a, b) = (self.nodes[k].contact, self.nodes.get(k + 1)?.contact);
        ((!a[0] && b[0]) || (!a[1] && b[1])).then_some(b)
    }

    fn node_cost(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, mut quad: Option<&mut StageQuadratic<NX, NU, NS>>) -> f64 {
        let mut c = 0.0;
        for term in &self.costs {
            c += term.apply(node, quad.as_deref_mut());
        }
        c
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    ShootingProblem<NX, NU> for BipedOcp<NQ, NJ, NX, NU, NA, NS>
{
    fn horizon(&self) -> usize {
        self.nodes.len() - 1
    }

    /// Without the base's forward position: the dynamics (eq. 16) and the references (anchored
    /// at the robot) do not depend on it, so neither may the step tolerance.
    fn state_size_squared(&self, x: &SVector<f64, NX>) -> f64 {
        x.iter().enumerate().filter(|&(i, _)| i != models::model::IX).map(|(_, v)| v * v).sum()
    }

    fn linearize_stage(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        stage: &mut Stage<NX, NU>,
    ) -> NodeValue {
        let setup = &self.nodes[k];
        let (xa, ua) = (as_array(x), as_array(u));
        let jac = NodeLinearization::<NQ, NJ, NX, NU, NA, NS>::new(&self.model, xa, ua);
        let node = Node::linearized(&jac, k, setup.t, xa, ua, setup.contact, &setup.reference);
        let dt = self.interval(k);
        discretize_into(&jac, dt, &mut stage.A, &mut stage.B);
        stage.semi_implicit = Some(dt);
        // The joint velocity rows `qdd_j = u_j` that `discretize_into` writes, for the recursion.
        stage.declare_driven_rows(Some(DrivenVelocityRows { first_row: NQ + NB, first_input: 0, beta: dt }));
        let mut succ = discrete_successor(xa, &node.xdot, dt);
        if let Some(contact) = self.touchdown_after(k) {
            // Eqs. 6-8 at the end of the interval: x_{k+1} = Delta(F(x_k, u_k)), A <- J A, B <- J B.
            let q: [f64; NQ] = core::array::from_fn(|i| succ[i]);
            let v: [f64; NQ] = core::array::from_fn(|i| succ[NQ + i]);
            if let Some((v_plus, _, jv)) = impact_jacobian_of::<NQ, NX>(&self.model, &q, &v, contact) {
                // J = [[I, 0], J_v]: the position rows stay, the velocity rows become J_v A, J_v B.
                let (va, vb) = (jv * stage.A, jv * stage.B);
                stage.A.fixed_rows_mut::<NQ>(NQ).copy_from(&va);
                stage.B.fixed_rows_mut::<NQ>(NQ).copy_from(&vb);
                stage.semi_implicit = None;
                succ[NQ..].copy_from_slice(&v_plus);
            }
        }
        stage.b = SVector::from_column_slice(&succ);
        // The running cost is integrated over the interval: its quadratic model is scaled by dt.
        let mut quad = StageQuadratic::new(dt, &mut stage.Q, &mut stage.S, &mut stage.R, &mut stage.q, &mut stage.r);
        let cost = self.node_cost(&node, Some(&mut quad));
        quad.finish();
        stage.eq.clear();
        let mut viol = 0.0;
        for e in &self.equalities {
            viol += e.apply(&node, Some(&mut stage.eq));
        }
        NodeValue { cost: cost * dt, eq_violation: viol, ..Default::default() }
    }

    fn evaluate_stage(&self, k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> (SVector<f64, NX>, NodeValue) {
        let setup = &self.nodes[k];
        let (xa, ua) = (as_array(x), as_array(u));
        let node = Node::evaluated(&self.model, k, setup.t, xa, ua, setup.contact, &setup.reference);
        let cost = self.node_cost(&node, None);
        let viol: f64 = self.equalities.iter().map(|e| e.apply(&node, None)).sum();
        let dt = self.interval(k);
        let mut succ = discrete_successor(xa, &node.xdot, dt);
        if let Some(contact) = self.touchdown_after(k) {
            let q: [f64; NQ] = core::array::from_fn(|i| succ[i]);
            let v: [f64; NQ] = core::array::from_fn(|i| succ[NQ + i]);
            if let Some((v_plus, _)) = impact(&self.model, &q, &v, contact) {
                succ[NQ..].copy_from_slice(&v_plus);
            }
        }
        (SVector::from_column_slice(&succ), NodeValue { cost: cost * dt, eq_violation: viol, ..Default::default() })
    }

    fn linearize_terminal(
        &self,
        x: &SVector<f64, NX>,
        hess: &mut SMatrix<f64, NX, NX>,
        grad: &mut SVector<f64, NX>,
    ) -> f64 {
        match &self.terminal {
            None => {
                hess.fill(0.0);
                grad.fill(0.0);
                0.0
            }
            Some(t) => {
                let r = &self.nodes.last().expect("nodes").reference;
                let e = x - SVector::<f64, NX>::from_column_slice(&r.x);
                *hess = t.weight;
                *grad = t.weight * e;
                0.5 * e.dot(&(t.weight * e))
            }
        }
    }

    fn terminal_cost(&self, x: &SVector<f64, NX>) -> f64 {
        match &self.terminal {
            None => 0.0,
            Some(t) => {
                let r = &self.nodes.last().expect("nodes").reference;
                let e = x - SVector::<f64, NX>::from_column_slice(&r.x);
                0.5 * e.dot(&(t.weight * e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::{NU, NX};

    /// Deterministic test numbers in [-1, 1) from the project's generator.
    fn numbers(seed: u64) -> impl FnMut() -> f64 {
        let mut rng = models::sampling::Rng::new(seed);
        move || rng.range(-1.0, 1.0)
    }

    /// The stacked rows give the Hessian and gradient of rank-one updates of their dense forms,
    /// also when the blocks overflow (early reductions), with the scale applied to everything;
    /// state rows with and without a unit entry at each of the base's columns, and input rows
    /// with two entries ([`StageQuadratic::add_input_pair`]); Q and R exactly symmetric.
    fn stacked_rows_give_the_rank_one_model_at<const NQ: usize, const NX: usize, const NU: usize, const NS: usize>() {
        let mut rnd = numbers(7);
        let scale = 0.015;
        let units = [None, Some(0), Some(1), Some(NQ), Some(NQ + 1)];
        for rows in [0usize, 3, 8, 30] {
            let (mut q, mut s, mut r) =
                (SMatrix::<f64, NX, NX>::zeros(), SMatrix::<f64, NU, NX>::zeros(), SMatrix::<f64, NU, NU>::zeros());
            let (mut gx, mut gu) = (SVector::<f64, NX>::from_element(9.0), SVector::<f64, NU>::from_element(9.0));
            let (mut q0, mut s0, mut r0) =
                (SMatrix::<f64, NX, NX>::zeros(), SMatrix::<f64, NU, NX>::zeros(), SMatrix::<f64, NU, NU>::zeros());
            let (mut gx0, mut gu0) = (SVector::<f64, NX>::zeros(), SVector::<f64, NU>::zeros());
            let mut quad = StageQuadratic::<NX, NU, NS>::new(scale, &mut q, &mut s, &mut r, &mut gx, &mut gu);
            for i in 0..rows {
                let row = StateRow::<NS> { seeded: core::array::from_fn(|_| rnd()), unit: units[i % units.len()] };
                let jx = row.dense();
                let ju = SVector::<f64, NU>::from_fn(|_, _| rnd());
                let (c, g) = (rnd().abs() * 10.0, rnd());
                let (with_x, with_u) = [(true, false), (true, true), (false, true)][i % 3];
                quad.add_row(c, g, with_x.then_some(&row), with_u.then_some(&ju));
                if with_x {
                    q0.ger(c, &jx, &jx, 1.0);
                    gx0.axpy(g, &jx, 1.0);
                }
                if with_x && with_u {
                    s0.ger(c, &ju, &jx, 1.0);
                }
                if with_u {
                    r0.ger(c, &ju, &ju, 1.0);
                    gu0.axpy(g, &ju, 1.0);
                }
                // An input row with two entries, as a pair and densely.
                let (pi, pk) = (i % NU, (i + 1 + i / NU) % NU);
                let (a, b, cp, gp) = (rnd(), rnd(), rnd().abs() * 10.0, rnd());
                if pi != pk {
                    quad.add_input_pair(cp, gp, (pi, a), (pk, b));
                    let mut jp = SVector::<f64, NU>::zeros();
                    (jp[pi], jp[pk]) = (a, b);
                    r0.ger(cp, &jp, &jp, 1.0);
                    gu0.axpy(gp, &jp, 1.0);
                }
            }
            quad.add_state_diagonal(3, 2.0, 0.5);
            quad.add_state_diagonal(NQ, 1.0, 0.25);
            quad.add_input_diagonal(NU - 2, 4.0, -0.5);
            quad.finish();
            q0[(3, 3)] += 2.0;
            gx0[3] += 0.5;
            q0[(NQ, NQ)] += 1.0;
            gx0[NQ] += 0.25;
            r0[(NU - 2, NU - 2)] += 4.0;
            gu0[NU - 2] -= 0.5;
            let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(a, b)| (a - scale * b).abs() < 1e-13);
            assert!(close(q.as_slice(), q0.as_slice()), "Q, {rows} rows");
            assert!(close(s.as_slice(), s0.as_slice()), "S, {rows} rows");
            assert!(close(r.as_slice(), r0.as_slice()), "R, {rows} rows");
            assert!(close(gx.as_slice(), gx0.as_slice()) && close(gu.as_slice(), gu0.as_slice()), "gradient");
            assert_eq!(q, q.transpose());
            assert_eq!(r, r.transpose());
        }
    }

    /// The column layout of every leg length: the seeded columns are the node's
    /// ([`NodeLinearization::SEEDED`]) in [`Slot::Seeded`] order, the sliders are x, z and their
    /// rates, every column has one slot.
    fn columns_agree_at<const NX: usize, const NS: usize>() {
        let seeded = Columns::<NX, NS>::SEEDED;
        assert_eq!(Columns::<NX, NS>::SLIDERS, [0, 1, NX / 2, NX / 2 + 1]);
        for c in 0..NX {
            match Columns::<NX, NS>::SLOTS[c] {
                Slot::Seeded(d) => assert_eq!(seeded[d], c),
                Slot::Slider(a) => assert_eq!(Columns::<NX, NS>::SLIDERS[a], c),
            }
        }
    }

    #[test]
    fn the_column_layout_holds_at_every_leg_length() {
        columns_agree_at::<14, 10>();
        assert_eq!(Columns::<14, 10>::SEEDED, models::derivatives::SEEDED_STATES);
        columns_agree_at::<18, 14>();
        columns_agree_at::<10, 6>();
    }

    /// [`stacked_rows_give_the_rank_one_model_at`] for AMBER-3M's sizes, the heron's (three
    /// joints per leg) and the compass's (one).
    #[test]
    fn stacked_rows_give_the_rank_one_model() {
        stacked_rows_give_the_rank_one_model_at::<7, 14, 8, 10>();
        stacked_rows_give_the_rank_one_model_at::<9, 18, 10, 14>();
        stacked_rows_give_the_rank_one_model_at::<5, 10, 6, 6>();
    }

    /// The portable and the AVX2 + FMA reductions give the same model to rounding (1e-14 of the
    /// entries' scale), on the rows of a real node (a walking stance at random inputs).
    #[test]
    fn the_reductions_agree_at_every_simd_level() {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            let model = Model::amber3m();
            let mut rnd = numbers(5);
            let mut rng = models::sampling::Rng::new(5);
            for _ in 0..20 {
                let x = models::sampling::random_state(&model, &mut rng);
                let u: [f64; NU] = core::array::from_fn(|_| 50.0 * rnd());
                let lin = <NodeLinearization>::new(&model, &x, &u);
                let reference = NodeReference { x, u, ..NodeReference::default() };
                let node = Node::linearized(&lin, 0, 0.0, &x, &u, [true, false], &reference);
                let settings = crate::settings::MpcSettings::default();
                let (costs, _) = crate::terms::standard_terms(&model, &settings.weights, &settings.constraints);
                let model_with = |avx2: bool| {
                    let (mut q, mut s, mut r) = (SMatrix::zeros(), SMatrix::zeros(), SMatrix::zeros());
                    let (mut gx, mut gu) = (SVector::zeros(), SVector::zeros());
                    let mut quad = StageQuadratic::new(0.015, &mut q, &mut s, &mut r, &mut gx, &mut gu);
                    for term in &costs {
                        term.apply(&node, Some(&mut quad));
                    }
                    if avx2 {
                        // SAFETY: AVX2 and FMA are present (checked above).
                        unsafe { quad.reduce_avx2() };
                    } else {
                        quad.reduce_body::<crate::qp::kernels::Baseline, crate::gram::Portable>();
                    }
                    (q, s, r)
                };
                let (a, b) = (model_with(false), model_with(true));
                for (x, y) in [
                    (a.0.as_slice(), b.0.as_slice()),
                    (a.1.as_slice(), b.1.as_slice()),
                    (a.2.as_slice(), b.2.as_slice()),
                ] {
                    let scale = x.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                    let worst = x.iter().zip(y).fold(0.0f64, |m, (p, q)| m.max((p - q).abs()));
                    assert!(worst <= 1e-14 * scale, "{worst:e} of {scale:e}");
                }
            }
        }
    }

    /// `discretize` is the linearization of `discrete_successor` under eq. 16's structure (the
    /// dense A, B of a random linearization), and it overwrites every entry.
    #[test]
    fn discretize_is_the_linear_map_of_the_discrete_successor() {
        let mut rnd = numbers(11);
        let dt = 0.015;
        let mut lin = <NodeLinearization>::zeros();
        for k in 0..models::NB {
            lin.dqdd_b_dx[k] = core::array::from_fn(|_| rnd());
            lin.dqdd_b_du[k] = core::array::from_fn(|_| rnd());
        }
        let mut dense = models::derivatives::DynamicsLinearization::zeros();
        lin.dense_dynamics_into(&mut dense);
        let (mut ad, mut bd) = (SMatrix::from_element(f64::NAN), SMatrix::from_element(f64::NAN));
        discretize_into(&lin, dt, &mut ad, &mut bd);
        for _ in 0..5 {
            let dx = SVector::<f64, NX>::from_fn(|_, _| rnd());
            let du = SVector::<f64, NU>::from_fn(|_, _| rnd());
            let xdot = dense.a * dx + dense.b * du;
            let y = discrete_successor(as_array(&dx), as_array(&xdot), dt);
            let e = ad * dx + bd * du - SVector::<f64, NX>::from_column_slice(&y);
            assert!(e.amax() < 1e-14, "{e}");
        }
    }
}
