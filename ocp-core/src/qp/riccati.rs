//! Riccati recursion for the equality-constrained OCP-QP, with the stage
//! equalities eliminated by projection onto the null space of `D_k`.
//!
//! Per stage, with `D_k' = [Q1 Z] [R_D; 0]` (Householder QR, `T = [Q1 Z]`
//! orthogonal, `Z` an orthonormal null-space basis of `D_k`), the input is
//! written `du = T v`, `v = [v1; w]`, where `v1 = -R_D^{-T} (C dx + e)` is fixed
//! by the equalities and `w` is free. The backward pass forms the usual
//! Gauss-Newton/Riccati quantities
//!
//! ```text
//! H_k = R_k + B_k' P_{k+1} B_k,   G_k = S_k + B_k' P_{k+1} A_k,   g_k = r_k + B_k' (P_{k+1} b_k + p_{k+1})
//! ```
//!
//! rotates them by `T`, factorizes the reduced Hessian `Z' H_k Z` (`L D L'`
//! without square roots, the typed error if it is not positive definite),
//! forms its (8 x 8 at most) inverse, minimizes over `w` and returns to the
//! full input: `du_k = K_k dx_k + k_k`. The cost-to-go
//! `V_k(dx) = 1/2 dx' P_k dx + p_k' dx` follows from
//! `P_k = Q~ + K'H K + G' K + K' G`; in the blocks of `v` (`Gq = T' G = [G1; Gw]`,
//! `Hq = T' H T`, `Kv = [Kv1; Kw]`) that is the symmetric part of `[X2 rt] Kv`, with
//! `X2 = 2 G1' + Kv1' H11` and `rt = Gw' + Kv1' H1w` the free part's right-hand sides,
//! because the terms in `Kw'` vanish (`Hww Kw = -rt'`).
//!
//! Rows of `D_k` that fix one input, `alpha du_c + e = 0` with a zero row of `C_k` (the MPC's
//! swing-foot forces, eq. 21; recorded when pushed, `StageEqualities::push_row`), come first in
//! the factorization: `T = [E_F | T_U]` with the unit vectors of the fixed inputs `F` and an
//! orthogonal part over the free inputs only (the QR of the other rows restricted to them), so
//! that `v_F = -e_F / alpha` has no feedback and the products with `T` and `Kv` run over the
//! free inputs (`EqProjection::factor_unit`).
//!
//! The forward pass rolls out `dx`, `du`, the costates `lambda_k = P_k dx_k + p_k`
//! and the equality multipliers `nu_k = K^nu_k dx_k + k^nu_k` (from the input
//! stationarity condition, at no extra factorization).
//!
//! The hot loop is compiled three times (baseline, AVX2+FMA, AVX-512; the
//! matrix products use explicit intrinsics, module `simd`) and the best one
//! for the CPU is picked at run time. The transpose `S'` and the QR of `D_k` do not
//! depend on `P_{k+1}` and come first in a stage, so
//! the CPU overlaps them with the previous stage's dependency chain. No
//! allocation happens in [`RiccatiSolver::solve`].

use super::error::{QpError, QpField};
use super::kernels::{
    dot, gemv, ldlt, ldlt_neg_inverse, ldlt_solve_neg, ldlt_solve_neg_vec, transpose, Baseline, Isa, Mat,
};
use super::problem::{check_finite_stages, OcpQp, Stage};
#[cfg(target_arch = "x86_64")]
use super::simd::{Avx2, Avx512};
use super::solution::QpSolution;
use core::sync::atomic::{AtomicU8, Ordering};
use nalgebra::{SMatrix, SVector};

/// Relative tolerance for the row-rank test of `D_k` in its QR factorization.
const RANK_TOL: f64 = 1e-12;

/// Instruction set the Riccati kernels are compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum SimdLevel {
    /// Baseline target (SSE2 on x86-64), no fused multiply-add.
    Scalar,
    /// AVX2 with FMA.
    Avx2Fma,
    /// AVX-512F (+VL, DQ) with FMA.
    Avx512,
}

/// The process-wide cap on [`SimdLevel::detect`] ([`SimdLevel::set_cap`]), as `SimdLevel as u8`.
static SIMD_CAP: AtomicU8 = AtomicU8::new(SimdLevel::Avx512 as u8);

impl SimdLevel {
    /// Best level supported by the running CPU, at most the cap of [`set_cap`](Self::set_cap).
    pub fn detect() -> Self {
        let cap = match SIMD_CAP.load(Ordering::Relaxed) {
            0 => SimdLevel::Scalar,
            1 => SimdLevel::Avx2Fma,
            _ => SimdLevel::Avx512,
        };
        Self::cpu().min(cap)
    }

    /// Cap the level that solvers created from now on pick (process-wide; for benchmarks, e.g.
    /// the AVX2 kernels measured on an AVX-512 CPU). Returns what [`detect`](Self::detect) now
    /// gives.
    pub fn set_cap(level: SimdLevel) -> SimdLevel {
        SIMD_CAP.store(level as u8, Ordering::Relaxed);
        Self::detect()
    }

    /// Best level supported by the running CPU.
    fn cpu() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
                && std::arch::is_x86_feature_detected!("avx512dq")
                && std::arch::is_x86_feature_detected!("fma")
                && std::arch::is_x86_feature_detected!("avx2")
            {
                return SimdLevel::Avx512;
            }
            if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                return SimdLevel::Avx2Fma;
            }
        }
        SimdLevel::Scalar
    }
}

/// Riccati solver workspace for horizon `N`: cost-to-go, gains and
/// multiplier maps of every stage, allocated once in [`RiccatiSolver::new`].
#[allow(non_snake_case)]
#[derive(Clone, Debug)]
pub struct RiccatiSolver<const NX: usize, const NU: usize> {
    n: usize,
    simd: SimdLevel,
    /// Cost-to-go Hessians `P_0..P_N`.
    P: Vec<SMatrix<f64, NX, NX>>,
    /// Cost-to-go gradients `p_0..p_N`.
    p: Vec<SVector<f64, NX>>,
    /// Feedback gains `K_0..K_{N-1}` (full `du`).
    K: Vec<SMatrix<f64, NU, NX>>,
    /// Feedforward terms `k_0..k_{N-1}`.
    k: Vec<SVector<f64, NU>>,
    /// Transposed equality-multiplier maps: `nu_k = K_nu' dx_k + k_nu`
    /// (columns `< n_eq` used).
    K_nu_t: Vec<SMatrix<f64, NX, NU>>,
    /// Equality-multiplier offsets.
    k_nu: Vec<SVector<f64, NU>>,
    /// Whether the costates and equality multipliers are computed (see `set_multipliers`).
    multipliers: bool,
    /// Work arrays of the backward stages (boxed: about 11 KB).
    scratch: Box<StageScratch<NX, NU>>,
}

/// Work arrays of a backward stage that every stage writes before it reads them (or never
/// writes, and reads as the zeros they start as): kept from stage to stage, so that no stage
/// zeroes them again.
#[derive(Clone, Debug)]
struct StageScratch<const NX: usize, const NU: usize> {
    /// `W = P V` (columns `NQ..`; then `2 X`).
    w: Mat<NX, NX>,
    /// `P_v` (block `(NQ.., NQ..)`; the rows `0..NQ` stay zero).
    pv: Mat<NX, NX>,
    /// The dense velocity rows of `A` as columns (`NQ..vd`).
    at: Mat<NX, NX>,
    /// The dense velocity rows of `B` as columns.
    bt: Mat<NU, NX>,
    /// `A_v' P_v` (columns `NQ..`; then `Y`).
    avpv: Mat<NX, NX>,
    /// `P_v B_v`.
    pvb: Mat<NX, NU>,
    /// `R_D` of the projection (the entries of the stage's `m` written).
    rr: Mat<NU, NU>,
    /// `T'`.
    tt: Mat<NU, NU>,
    /// `Kv1'` in the columns `0..m`, then `Kw'` in the others.
    kv1t: Mat<NX, NU>,
    /// `[X2 rt]`.
    xr: Mat<NX, NU>,
    /// `L` of the reduced Hessian (columns `m..` written).
    l: Mat<NU, NU>,
    /// The layout of a projection with unit rows ([`UnitLayout`]).
    lay: UnitLayout<NU>,
    /// `G'` (from `S'`).
    gt: Mat<NX, NU>,
    /// `H T`.
    ht: Mat<NU, NU>,
    /// `Hq = T' H T`.
    hq: Mat<NU, NU>,
    /// `H = R + B'PB` (the first product starts from `R`).
    h: Mat<NU, NU>,
}

/// How a stage's projection orders the inputs and rows when `mf > 0` of its equality rows are
/// unit rows (see [`EqProjection::factor_unit`]); written by every such stage before it is read.
#[derive(Clone, Debug)]
struct UnitLayout<const NU: usize> {
    /// The fixed inputs `c_0..c_{mf-1}` (of the unit rows, in row order), then the free ones in
    /// increasing order.
    cols: [usize; NU],
    /// The equality rows in the order of the factorization: the unit rows, then the others.
    rows: [usize; NU],
}

impl<const NX: usize, const NU: usize> StageScratch<NX, NU> {
    fn zeros() -> Box<Self> {
        Box::new(Self {
            w: [[0.0; NX]; NX],
            pv: [[0.0; NX]; NX],
            at: [[0.0; NX]; NX],
            bt: [[0.0; NU]; NX],
            avpv: [[0.0; NX]; NX],
            pvb: [[0.0; NX]; NU],
            rr: [[0.0; NU]; NU],
            tt: [[0.0; NU]; NU],
            kv1t: [[0.0; NX]; NU],
            xr: [[0.0; NX]; NU],
            l: [[0.0; NU]; NU],
            lay: UnitLayout { cols: [0; NU], rows: [0; NU] },
            gt: [[0.0; NX]; NU],
            ht: [[0.0; NU]; NU],
            hq: [[0.0; NU]; NU],
            h: [[0.0; NU]; NU],
        })
    }
}

impl<const NX: usize, const NU: usize> RiccatiSolver<NX, NU> {
    /// Workspace for horizon `n`, using the best SIMD level of this CPU.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            simd: SimdLevel::detect(),
            P: vec![SMatrix::zeros(); n + 1],
            p: vec![SVector::zeros(); n + 1],
            K: vec![SMatrix::zeros(); n],
            k: vec![SVector::zeros(); n],
            K_nu_t: vec![SMatrix::zeros(); n],
            k_nu: vec![SVector::zeros(); n],
            multipliers: true,
            scratch: StageScratch::zeros(),
        }
    }

    /// Whether solves compute the costates `lambda` and equality multipliers `nu` (default:
    /// yes). An SQP that uses only the primal step turns them off: the backward pass then skips
    /// the multiplier maps and the forward pass the costates, and both are NaN in the solution.
    pub fn set_multipliers(&mut self, on: bool) {
        self.multipliers = on;
    }

    /// Whether solves compute the multipliers (see [`set_multipliers`](Self::set_multipliers)).
    pub fn multipliers(&self) -> bool {
        self.multipliers
    }

    /// Horizon `N` this workspace was allocated for.
    pub fn horizon(&self) -> usize {
        self.n
    }

    /// SIMD level in use.
    pub fn simd_level(&self) -> SimdLevel {
        self.simd
    }

    /// Request a SIMD level (e.g. to compare code paths); it is capped at what
    /// the CPU supports. Returns the level actually used.
    pub fn set_simd_level(&mut self, level: SimdLevel) -> SimdLevel {
        self.simd = level.min(SimdLevel::detect());
        self.simd
    }

    /// Feedback gains `K_k` of `du_k = K_k dx_k + k_k` (`N` entries), valid
    /// after a successful [`solve`](Self::solve).
    pub fn feedback_gains(&self) -> &[SMatrix<f64, NU, NX>] {
        &self.K
    }

    /// Exchange the feedback gains with `gains` without copying them: `gains` then holds the
    /// gains of the last backward pass, and the workspace the entries `gains` held, which the
    /// next backward pass overwrites (every stage's `K_k` is written in full).
    /// [`QpError::DimensionMismatch`] (and nothing exchanged) unless `gains` has `N` entries.
    pub fn swap_feedback_gains(&mut self, gains: &mut Vec<SMatrix<f64, NU, NX>>) -> Result<(), QpError> {
        if gains.len() != self.n {
            return Err(QpError::DimensionMismatch { what: "feedback gains", expected: self.n, found: gains.len() });
        }
        core::mem::swap(&mut self.K, gains);
        Ok(())
    }

    /// Feedforward terms `k_k` of `du_k = K_k dx_k + k_k` (`N` entries).
    pub fn feedforward(&self) -> &[SVector<f64, NU>] {
        &self.k
    }

    /// Policy `(K_k, k_k)` of stage `k`.
    pub fn policy(&self, k: usize) -> (&SMatrix<f64, NU, NX>, &SVector<f64, NU>) {
        (&self.K[k], &self.k[k])
    }

    /// Cost-to-go Hessians `P_0..P_N` (`N + 1` entries). Without multipliers
    /// ([`set_multipliers`](Self::set_multipliers)) only `P_N` and the first entry of each
    /// backward segment (`P_0` for [`solve`](Self::solve)) are stored; the others are stale.
    pub fn cost_to_go_hessians(&self) -> &[SMatrix<f64, NX, NX>] {
        &self.P
    }

    /// Cost-to-go gradients `p_0..p_N` (`N + 1` entries; stored as the Hessians are).
    pub fn cost_to_go_gradients(&self) -> &[SVector<f64, NX>] {
        &self.p
    }

    /// Solve the QP; writes the primal-dual solution into `sol` and keeps
    /// `P_k, p_k, K_k, k_k` in the workspace.
    ///
    /// Errors: [`QpError::NonFinite`] if the data contain NaN/inf (located by a
    /// scan that runs only on failure), [`QpError::NotPositiveDefinite`] if the
    /// reduced Hessian of a stage is not positive definite,
    /// [`QpError::RankDeficientEqualities`], [`QpError::TooManyEqualities`] and
    /// [`QpError::DimensionMismatch`] for malformed input. On error `sol` and
    /// the workspace hold unspecified values.
    pub fn solve(&mut self, qp: &OcpQp<NX, NU>, sol: &mut QpSolution<NX, NU>) -> Result<(), QpError> {
        let n = self.n;
        for (what, found) in [
            ("QP horizon", qp.stages.len()),
            ("solution horizon (du)", sol.du.len()),
            ("solution horizon (nu)", sol.nu.len()),
            ("solution length (dx) - 1", sol.dx.len().wrapping_sub(1)),
            ("solution length (lambda) - 1", sol.lambda.len().wrapping_sub(1)),
        ] {
            if found != n {
                return Err(QpError::DimensionMismatch { what, expected: n, found });
            }
        }
        // (`backward_segment` checks the equality counts.) Bad data take precedence over the
        // symptom they caused (the whole QP is scanned, the initial state first).
        if let Err(e) = self.backward_segment(0, &qp.stages, Some((&qp.Q_N, &qp.q_N))) {
            qp.check_finite()?;
            return Err(e);
        }
        self.forward(qp, sol)
    }

    /// The backward pass over one segment of the horizon, stages `lo..lo + stages.len()`, so
    /// that two threads can each run the recursion over stages they hold in cache: the last
    /// segment comes first and takes the terminal cost `(Q_N, q_N)`; every other segment starts
    /// from the cost-to-go `P_hi, p_hi` that the segment after it left in the workspace. The
    /// segments of a horizon, run last to first, do exactly the arithmetic of
    /// [`solve`](Self::solve)'s backward pass; [`forward`](Self::forward) then completes the
    /// solve.
    ///
    /// Errors as for `solve` ([`QpError::NonFinite`] is located within the segment);
    /// [`QpError::DimensionMismatch`] if the segment does not fit the horizon, or if `terminal`
    /// is given for a segment that does not end at `N` (or missing for the one that does).
    #[allow(non_snake_case)]
    pub fn backward_segment(
        &mut self,
        lo: usize,
        stages: &[Stage<NX, NU>],
        terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
    ) -> Result<(), QpError> {
        let hi = lo + stages.len();
        if hi > self.n || (hi == self.n) != terminal.is_some() {
            return Err(QpError::DimensionMismatch {
                what: "segment end (N when terminal)",
                expected: self.n,
                found: hi,
            });
        }
        for (i, st) in stages.iter().enumerate() {
            if st.eq.n_eq > NU {
                return Err(QpError::TooManyEqualities { stage: lo + i, n_eq: st.eq.n_eq, nu: NU });
            }
        }
        let res = match self.simd {
            // SAFETY: `self.simd` never exceeds `SimdLevel::detect()` (constructor and
            // `set_simd_level`), so the CPU has the features.
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => unsafe { backward_avx512(self, lo, stages, terminal) },
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2Fma => unsafe { backward_avx2(self, lo, stages, terminal) },
            _ => backward_impl::<Baseline, NX, NU>(self, lo, stages, terminal),
        };
        if res.is_err() {
            check_finite_stages(lo, stages, terminal, self.n)?;
        }
        res
    }

    /// The forward pass after the backward segments have covered the whole horizon: rolls out
    /// `dx`, `du`, the costates and the equality multipliers from `qp.dx0` into `sol`.
    pub fn forward(&self, qp: &OcpQp<NX, NU>, sol: &mut QpSolution<NX, NU>) -> Result<(), QpError> {
        let n = self.n;
        for (what, found) in [
            ("QP horizon", qp.stages.len()),
            ("solution horizon (du)", sol.du.len()),
            ("solution horizon (nu)", sol.nu.len()),
            ("solution length (dx) - 1", sol.dx.len().wrapping_sub(1)),
            ("solution length (lambda) - 1", sol.lambda.len().wrapping_sub(1)),
        ] {
            if found != n {
                return Err(QpError::DimensionMismatch { what, expected: n, found });
            }
        }
        let seg = SolutionSegment { dx: &mut sol.dx, du: &mut sol.du, lambda: &mut sol.lambda, nu: &mut sol.nu };
        if let Err(e) = self.forward_segment(0, &qp.stages, &qp.dx0, seg) {
            qp.check_finite()?;
            return Err(e);
        }
        Ok(())
    }

    /// The forward pass over one segment, stages `lo..lo + stages.len()`, from the state `x_lo`
    /// at its start (`dx0` for the first; for the others, what the segment before returned), so
    /// that each thread rolls out the stages it holds in cache: the segments of a horizon, run
    /// first to last, do exactly the arithmetic of [`forward`](Self::forward). Writes the
    /// segment's `dx`, `du`, costates and multipliers into `seg` (whose `dx` and `lambda` have one
    /// entry more, for `N`, in the segment that ends at `N`) and returns the state at its end.
    pub fn forward_segment(
        &self,
        lo: usize,
        stages: &[Stage<NX, NU>],
        x_lo: &SVector<f64, NX>,
        seg: SolutionSegment<'_, NX, NU>,
    ) -> Result<SVector<f64, NX>, QpError> {
        let len = stages.len();
        let hi = lo + len;
        let extra = usize::from(hi == self.n);
        for (what, expected, found) in [
            ("segment end", self.n, hi.max(self.n)),
            ("segment du", len, seg.du.len()),
            ("segment nu", len, seg.nu.len()),
            ("segment dx", len + extra, seg.dx.len()),
            ("segment lambda", len + extra, seg.lambda.len()),
        ] {
            if found != expected {
                return Err(QpError::DimensionMismatch { what, expected, found });
            }
        }
        match self.simd {
            // SAFETY: `self.simd` never exceeds `SimdLevel::detect()` (constructor and
            // `set_simd_level`), so the CPU has the features.
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx512 => unsafe { forward_avx512(self, lo, stages, x_lo, seg) },
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Avx2Fma => unsafe { forward_avx2(self, lo, stages, x_lo, seg) },
            _ => forward_impl::<Baseline, NX, NU>(self, lo, stages, x_lo, seg),
        }
    }
}

/// The part of a [`QpSolution`] that one forward segment writes: stages `lo..hi` of `du` and
/// `nu`, and of `dx` and `lambda` (plus entry `N` in the segment that ends at `N`).
pub struct SolutionSegment<'a, const NX: usize, const NU: usize> {
    /// `dx_lo..` (with `dx_N` in the last segment).
    pub dx: &'a mut [SVector<f64, NX>],
    /// `du_lo..du_{hi-1}`.
    pub du: &'a mut [SVector<f64, NU>],
    /// Costates, as `dx`.
    pub lambda: &'a mut [SVector<f64, NX>],
    /// Equality multipliers, as `du`.
    pub nu: &'a mut [SVector<f64, NU>],
}

/// Failure inside one backward stage.
enum StageFail {
    NotPd,
    RankDeficient,
}

/// Outputs of one backward stage.
#[allow(non_snake_case)]
struct StageOut<'a, const NX: usize, const NU: usize> {
    P: &'a mut Mat<NX, NX>,
    p: &'a mut [f64; NX],
    K: &'a mut Mat<NU, NX>,
    k: &'a mut [f64; NU],
    K_nu_t: &'a mut Mat<NX, NU>,
    k_nu: &'a mut [f64; NU],
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn backward_avx512<const NX: usize, const NU: usize>(
    ws: &mut RiccatiSolver<NX, NU>,
    lo: usize,
    stages: &[Stage<NX, NU>],
    terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
) -> Result<(), QpError> {
    backward_impl::<Avx512, NX, NU>(ws, lo, stages, terminal)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn backward_avx2<const NX: usize, const NU: usize>(
    ws: &mut RiccatiSolver<NX, NU>,
    lo: usize,
    stages: &[Stage<NX, NU>],
    terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
) -> Result<(), QpError> {
    backward_impl::<Avx2, NX, NU>(ws, lo, stages, terminal)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
unsafe fn forward_avx512<const NX: usize, const NU: usize>(
    ws: &RiccatiSolver<NX, NU>,
    lo: usize,
    stages: &[Stage<NX, NU>],
    x0: &SVector<f64, NX>,
    seg: SolutionSegment<'_, NX, NU>,
) -> Result<SVector<f64, NX>, QpError> {
    forward_impl::<Avx512, NX, NU>(ws, lo, stages, x0, seg)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn forward_avx2<const NX: usize, const NU: usize>(
    ws: &RiccatiSolver<NX, NU>,
    lo: usize,
    stages: &[Stage<NX, NU>],
    x0: &SVector<f64, NX>,
    seg: SolutionSegment<'_, NX, NU>,
) -> Result<SVector<f64, NX>, QpError> {
    forward_impl::<Avx2, NX, NU>(ws, lo, stages, x0, seg)
}

/// Backward recursion over stages `lo..lo + stages.len()` (the terminal cost-to-go first, when
/// given; see [`RiccatiSolver::backward_segment`]).
#[inline(always)]
#[allow(non_snake_case)]
fn backward_impl<F: Isa, const NX: usize, const NU: usize>(
    ws: &mut RiccatiSolver<NX, NU>,
    lo: usize,
    stages: &[Stage<NX, NU>],
    terminal: Option<(&SMatrix<f64, NX, NX>, &SVector<f64, NX>)>,
) -> Result<(), QpError> {
    let hi = lo + stages.len();
    let multipliers = ws.multipliers;
    if let Some((q_n, p_n)) = terminal {
        let mut pn = q_n.data.0;
        F::symmetrize(&mut pn);
        ws.P[hi].data.0 = pn;
        ws.p[hi] = *p_n;
    }
    let fail = |k: usize| {
        move |e| match e {
            StageFail::NotPd => QpError::NotPositiveDefinite { stage: k },
            StageFail::RankDeficient => QpError::RankDeficientEqualities { stage: k },
        }
    };
    if !multipliers {
        // Only the forward pass's policy is needed: the cost-to-go goes from stage to stage in
        // two local buffers and only the segment's first one (the next segment's start) is
        // stored, so that the recursion's data per stage are the stage, K_k and k_k.
        let (mut a, mut b) = ((ws.P[hi].data.0, ws.p[hi].data.0[0]), ([[0.0; NX]; NX], [0.0; NX]));
        // `next` holds the cost-to-go of stage k + 1; the references swap, not the data.
        let (mut next, mut cur) = (&mut a, &mut b);
        for k in (lo..hi).rev() {
            let out = StageOut {
                P: &mut cur.0,
                p: &mut cur.1,
                K: &mut ws.K[k].data.0,
                k: &mut ws.k[k].data.0[0],
                K_nu_t: &mut ws.K_nu_t[k].data.0,
                k_nu: &mut ws.k_nu[k].data.0[0],
            };
            backward_stage::<F, NX, NU>(&stages[k - lo], &next.0, &next.1, out, &mut ws.scratch, false)
                .map_err(fail(k))?;
            core::mem::swap(&mut next, &mut cur);
        }
        (ws.P[lo].data.0, ws.p[lo].data.0[0]) = *next;
        return Ok(());
    }
    for k in (lo..hi).rev() {
        let (p_head, p_tail) = ws.P.split_at_mut(k + 1);
        let (v_head, v_tail) = ws.p.split_at_mut(k + 1);
        let out = StageOut {
            P: &mut p_head[k].data.0,
            p: &mut v_head[k].data.0[0],
            K: &mut ws.K[k].data.0,
            k: &mut ws.k[k].data.0[0],
            K_nu_t: &mut ws.K_nu_t[k].data.0,
            k_nu: &mut ws.k_nu[k].data.0[0],
        };
        backward_stage::<F, NX, NU>(
            &stages[k - lo],
            &p_tail[0].data.0,
            &v_tail[0].data.0[0],
            out,
            &mut ws.scratch,
            true,
        )
        .map_err(fail(k))?;
    }
    Ok(())
}

/// Forward rollout of the policy over stages `lo..lo + stages.len()` from `x` (after the
/// backward pass); returns the state at the segment's end (see [`RiccatiSolver::forward_segment`]).
#[inline(always)]
fn forward_impl<F: Isa, const NX: usize, const NU: usize>(
    ws: &RiccatiSolver<NX, NU>,
    lo: usize,
    stages: &[Stage<NX, NU>],
    x0: &SVector<f64, NX>,
    seg: SolutionSegment<'_, NX, NU>,
) -> Result<SVector<f64, NX>, QpError> {
    let n = ws.n;
    let hi = lo + stages.len();
    let mut x = x0.data.0[0];
    let mut bad = 0.0;
    for (j, st) in stages.iter().enumerate() {
        let k = lo + j;
        let mut du = ws.k[k].data.0[0];
        gemv::<F, NU, NX>(&mut du, &ws.K[k].data.0, &x);
        let (mut lam, mut nu) = ([f64::NAN; NX], [f64::NAN; NU]);
        if ws.multipliers {
            lam = ws.p[k].data.0[0];
            gemv::<F, NX, NX>(&mut lam, &ws.P[k].data.0, &x);
            nu = ws.k_nu[k].data.0[0];
            let knut = &ws.K_nu_t[k].data.0;
            for i in 0..st.eq.n_eq.min(NU) {
                nu[i] += dot::<F, NX>(&knut[i], &x);
            }
            for v in lam.iter().chain(nu.iter()) {
                bad += v * 0.0;
            }
        }
        let mut xn = st.b.data.0[0];
        gemv::<F, NX, NX>(&mut xn, &st.A.data.0, &x);
        gemv::<F, NX, NU>(&mut xn, &st.B.data.0, &du);
        for v in du.iter() {
            bad += v * 0.0;
        }
        seg.dx[j].data.0[0] = x;
        seg.du[j].data.0[0] = du;
        seg.lambda[j].data.0[0] = lam;
        seg.nu[j].data.0[0] = nu;
        x = xn;
    }
    let len = stages.len();
    if hi == n {
        let mut lam = [f64::NAN; NX];
        if ws.multipliers {
            lam = ws.p[n].data.0[0];
            gemv::<F, NX, NX>(&mut lam, &ws.P[n].data.0, &x);
            for v in lam.iter() {
                bad += v * 0.0;
            }
        }
        seg.dx[len].data.0[0] = x;
        seg.lambda[len].data.0[0] = lam;
    }
    for v in x.iter() {
        bad += v * 0.0;
    }
    if bad != 0.0 {
        let fin = |s: &[f64]| s.iter().all(|v| v.is_finite());
        let j = (0..seg.dx.len())
            .find(|&j| {
                let multipliers_ok =
                    !ws.multipliers || (fin(seg.lambda[j].as_slice()) && (j == len || fin(seg.nu[j].as_slice())));
                !(fin(seg.dx[j].as_slice()) && (j == len || fin(seg.du[j].as_slice())) && multipliers_ok)
            })
            .unwrap_or(len);
        return Err(QpError::NonFinite { stage: lo + j, field: QpField::Solution });
    }
    Ok(SVector::from(x))
}

/// One step of the backward recursion: from `(P_{k+1}, p_{k+1})` and the stage
/// data to `(P_k, p_k)`, the policy `(K_k, k_k)` and the multiplier map.
#[inline(always)]
#[allow(non_snake_case)]
fn backward_stage<F: Isa, const NX: usize, const NU: usize>(
    st: &Stage<NX, NU>,
    P1: &Mat<NX, NX>,
    p1: &[f64; NX],
    out: StageOut<'_, NX, NU>,
    sc: &mut StageScratch<NX, NU>,
    multipliers: bool,
) -> Result<(), StageFail> {
    let a = &st.A.data.0;
    let b = &st.B.data.0;
    let m = st.eq.n_eq;

    // --- Work that does not depend on P_{k+1} (overlaps the previous stage's
    // latency-bound tail in the CPU): transposed data, QR of D'. ---
    let StageScratch { w: sw, pv, at, bt, avpv, pvb, rr, tt, kv1t, xr, l, lay, gt: gt_s, ht: ht_s, hq: hq_s, h } = sc;
    let (gt, ht, hq) = (&mut *gt_s, &mut *ht_s, &mut *hq_s);
    F::transpose_into(&st.S.data.0, gt);
    // (Filled in place: the projection is 2.5 KB, which moves would copy.)
    let (mut t, mut kv1) = ([[0.0; NU]; NU], [0.0; NU]);
    let mut ep = EqProjection::<NX, NU> { t: &mut t, tt, r: rr, kv1t, kv1: &mut kv1 };
    // mf: the unit rows taken out of the projection (0: the dense projection).
    let mut mf = 0;
    if m > 0 {
        let unit = st.eq.unit_mask();
        if unit == 0 {
            ep.factor::<F>(st)?;
        } else {
            debug_assert!(st.eq.unit_rows_hold(), "stale unit-row record");
            mf = ep.factor_unit::<F>(st, unit, lay)?;
        }
    }

    // Q~ = Q + A'PA, G' = S' + A'PB, H = R + B'PB; gradients w = P b + p, q~ = q + A'w,
    // g = r + B'w.
    // Q~ and then P_k are formed in place, in the output (the first product starts from Q).
    let qt: &mut Mat<NX, NX> = out.P;
    let mut w = *p1;
    gemv::<F, NX, NX>(&mut w, P1, &st.b.data.0[0]);
    let mut qv = st.q.data.0[0];
    let mut g = st.r.data.0[0];
    // Some(vd): a semi-implicit stage, whose Q~ is formed where P_k is, from Q, 2 X (in `sw`) and
    // the dense velocity rows NQ..vd of A (as columns, in `at`): `finish_semi_implicit_q`.
    let mut semi = None;
    match st.semi_implicit {
        Some(dt) => {
            // The declared driven rows (checked when declared; again here in debug builds, so
            // that tests catch a declaration that A or B no longer match).
            let vd = match st.driven_rows() {
                Some(d) => {
                    debug_assert!(d.hold(a, b), "stale driven-row declaration {d:?}");
                    (d.first_row, d.first_input, d.beta)
                }
                None => (NX, 0, 0.0),
            };
            semi = Some(vd.0.clamp(NX / 2, NX));
            let out = SemiImplicitOut { gt: &mut *gt, h: &mut *h, qv: &mut qv, g: &mut g };
            let work = SemiImplicitWork { w: &mut *sw, pv, at: &mut *at, bt, avpv, pvb };
            semi_implicit_products::<F, NX, NU>(P1, &st.R.data.0, a, b, dt, vd, &w, out, work)
        }
        None => {
            // A'P, B'P (P symmetric), then the products with A and B.
            let at: Mat<NX, NX> = transpose(a);
            let bt: Mat<NU, NX> = transpose(b);
            let mut atp: Mat<NX, NX> = [[0.0; NX]; NX];
            F::gemm::<NX, NX, NX>(&mut atp, &at, P1, false);
            let mut btp: Mat<NU, NX> = [[0.0; NU]; NX];
            F::gemm::<NU, NX, NX>(&mut btp, &bt, P1, false);
            F::gemm_sub_from::<NX, NX, NX>(qt, &st.Q.data.0, &atp, a, 0..NX, 0..NX);
            F::gemm::<NX, NX, NU>(&mut *gt, &atp, b, true);
            F::gemm_sub_from::<NU, NX, NU>(h, &st.R.data.0, &btp, b, 0..NX, 0..NU);
            gemv::<F, NX, NX>(&mut qv, &at, &w);
            gemv::<F, NU, NX>(&mut g, &bt, &w);
        }
    }

    let mut dinv = [0.0; NU];
    if m == 0 {
        // Unconstrained stage: K = -H^{-1} G (from G' as transposed operand),
        // k = -H^{-1} g.
        if !ldlt::<F, NU>(&*h, 0, l, &mut dinv) {
            return Err(StageFail::NotPd);
        }
        let mut nhinv = [[0.0; NU]; NU];
        ldlt_neg_inverse::<F, NU>(l, &dinv, 0, &mut nhinv);
        let mut kmat: Mat<NU, NX> = [[0.0; NU]; NX];
        F::gemm_nt::<NU, NU, NX>(&mut kmat, &nhinv, &*gt, false);
        let mut kff = [0.0; NU];
        gemv::<F, NU, NU>(&mut kff, &nhinv, &g);
        // P = Q~ + G'K, p = q~ + G'k.
        if let Some(vd) = semi {
            let x2a = (&*sw, &*at, NX / 2..vd);
            F::gemm_nt2_from::<NX, NX, NX, NX>(qt, Some(&st.Q.data.0), x2a, (&*sw, &*at, 0..0));
            finish_semi_implicit_q::<F, NX>(qt, P1, sw, vd);
        }
        F::gemm::<NX, NU, NX>(qt, &*gt, &kmat, true);
        gemv::<F, NX, NU>(&mut qv, &*gt, &kff);
        F::symmetrize(qt);
        *out.p = qv;
        *out.K = kmat;
        *out.k = kff;
        *out.k_nu = [0.0; NU];
        return Ok(());
    }

    // --- Constrained stage, in the rotated input v = T' du = [v1; w]. ---
    // With mf unit rows, T = [E_F | T_U]: its columns 0..mf are the unit vectors of the fixed
    // inputs c_i and the others vanish on them (`factor_unit`), so the products with T run over
    // the free inputs only, and the rows 0..mf of Kv (v_F = -e_F / alpha, no feedback) vanish.
    let tm = &*ep.t;
    let (fixed, free) = lay.cols.split_at(mf);
    // Gq' = G' T (in xr, below), Hq = T' H T, gq = T' g.
    if mf == 0 {
        F::gemm::<NX, NU, NU>(xr, &*gt, tm, false);
        F::gemm::<NU, NU, NU>(&mut *ht, &*h, tm, false);
        F::gemm::<NU, NU, NU>(&mut *hq, ep.tt, &*ht, false);
    } else {
        // Gq' column i < mf is G' e_{c_i}, read again only for the multipliers (the columns
        // 0..mf of [X2 rt] meet the zero rows of Kv).
        if multipliers {
            for (i, &c) in fixed.iter().enumerate() {
                xr[i] = gt[c];
            }
        }
        F::gemm_idx::<NX, NU, NU>(xr, &*gt, tm, free, mf..NU, false);
        for (i, &c) in fixed.iter().enumerate() {
            ht[i] = h[c];
        }
        F::gemm_idx::<NU, NU, NU>(&mut *ht, &*h, tm, free, mf..NU, false);
        // T' = [E_F'; T_U']: the rows 0..mf of T' H T are the rows c_i of H T (the product over
        // the free inputs leaves them zero).
        F::gemm_idx::<NU, NU, NU>(&mut *hq, ep.tt, &*ht, free, 0..NU, false);
        for (hqj, htj) in hq.iter_mut().zip(ht.iter()) {
            for (i, &c) in fixed.iter().enumerate() {
                hqj[i] = htj[c];
            }
        }
    }
    // (Gq' is read again only for the multipliers.)
    let gqt = multipliers.then_some(*xr);
    F::symmetrize(&mut *hq);
    let mut gq = [0.0; NU];
    gemv::<F, NU, NU>(&mut gq, ep.tt, &g);

    // In the blocks of v = [v1; w]: columns 0..m of xr are X2 = 2 G1' + Kv1' H11, columns m..
    // the right-hand sides rt = Gw' + Kv1' H1w of the free part
    // w = Kw dx + kw = -Hww^{-1} (Gw dx + Hw1 v1 + gw); one product over the m inner indices
    // (mf..m: the rows 0..mf of Kv1 vanish; so do the columns 0..mf of X2 that it would give).
    for col in xr[mf..m].iter_mut() {
        for v in col.iter_mut() {
            *v += *v;
        }
    }
    F::gemm_sub::<NX, NU, NU>(xr, ep.kv1t, &*hq, mf..m, mf..NU, true);
    // rk = gq + Hq kv1 (kv1 is zero in the entries m..): entries m.. are the free part's.
    let mut rk = gq;
    gemv::<F, NU, NU>(&mut rk, &*hq, ep.kv1);
    // Kv' is Kv1' with the columns m.. (free in Kv1') filled by Kw' = -rt Hww^{-1}, and kv is
    // kv1 with the entries m.. (zero in kv1) filled by kw = -Hww^{-1} rk_w: sweeps with the
    // factors Hww = L D L' on the columns of rt and on rk (no inverse formed).
    let kvt = &mut *ep.kv1t;
    let mut kvv = *ep.kv1;
    let fp = FreePart { hq: &*hq, l, dinv: &mut dinv, rt: &*xr, kvt, rk: &rk, kvv: &mut kvv };
    // The trailing block's start as a constant for the MPC's stages (3 or 4 free directions), so
    // that these small loops unroll.
    let pd = match NU.wrapping_sub(m) {
        3 => fp.solve::<F>(NU - 3),
        4 => fp.solve::<F>(NU - 4),
        _ => fp.solve::<F>(m),
    };
    if !pd {
        return Err(StageFail::NotPd);
    }
    let kvt = &*kvt;

    // mv1 = (gq + Hq kv)_{1:m}, the part of the gradient along range(D').
    let mut mv1 = gq;
    gemv::<F, NU, NU>(&mut mv1, &*hq, &kvv);
    mv1[m..].fill(0.0);

    // Back to the full input: K = T Kv (over the rows mf.. of Kv), k = T kv.
    F::gemm_nt_sub::<NU, NU, NX>(out.K, tm, kvt, mf..NU, false);
    let mut kff = [0.0; NU];
    gemv::<F, NU, NU>(&mut kff, tm, &kvv);

    // P = Q~ + Kv'Hq Kv + Gq'Kv + Kv'Gq = Q~ + sym(X2 Kv1) + rt Kw (the terms in Kw' vanish as
    // Hww Kw = -rt'): one product [X2 rt] Kv (over the rows mf.. of Kv; for a semi-implicit
    // stage in the same pass as Q + 2 X A_v over the dense velocity rows). p = q~ + Gq' kv +
    // Kv1' mv1, with Gq' kv = G' k.
    match semi {
        Some(vd) => {
            let x2a = (&*sw, &*at, NX / 2..vd);
            F::gemm_nt2_from::<NX, NX, NU, NX>(qt, Some(&st.Q.data.0), x2a, (&*xr, kvt, mf..NU));
            finish_semi_implicit_q::<F, NX>(qt, P1, sw, vd);
        }
        None => F::gemm_nt_sub::<NX, NU, NX>(qt, xr, kvt, mf..NU, true),
    }
    gemv::<F, NX, NU>(&mut qv, &*gt, &kff);
    gemv::<F, NX, NU>(&mut qv, kvt, &mv1);
    F::symmetrize(qt);

    *out.p = qv;
    *out.k = kff;
    let Some(mut m1t) = gqt else {
        return Ok(());
    };
    // Multipliers: R_D nu = -(M1 dx + mv1)  =>  K_nu' = -M1' R_D^{-T} (backward), with
    // M1 = (Gq + Hq Kv)_{1:m} (the part of G + H K along range(D')), transposed; in the order of
    // the factorization's rows (`UnitLayout::rows` when mf > 0).
    F::gemm_sub::<NX, NU, NU>(&mut m1t, kvt, &*hq, mf..NU, 0..m, true);
    let rr = &*ep.r;
    let mut knut: Mat<NX, NU> = [[0.0; NX]; NU];
    let mut knu = [0.0; NU];
    for j in (0..m).rev() {
        let mut col = m1t[j];
        let mut s = mv1[j];
        for i in (j + 1)..m {
            let rji = rr[i][j];
            F::axpy(&mut col, rji, &knut[i]);
            s = F::madd(rji, knu[i], s);
        }
        let inv = -1.0 / rr[j][j];
        for r in 0..NX {
            col[r] *= inv;
        }
        knut[j] = col;
        knu[j] = s * inv;
    }

    if mf == 0 {
        *out.K_nu_t = knut;
        *out.k_nu = knu;
    } else {
        *out.K_nu_t = [[0.0; NX]; NU];
        *out.k_nu = [0.0; NU];
        for (j, &row) in lay.rows[..m].iter().enumerate() {
            out.K_nu_t[row] = knut[j];
            out.k_nu[row] = knu[j];
        }
    }
    Ok(())
}

/// The free part `w = Kw dx + kw` of a constrained stage's input from the reduced Hessian `hq`
/// (its trailing block `Hww`), the right-hand sides `rt` (columns `o..` of `[X2 rt]`) and `rk`.
struct FreePart<'a, const NX: usize, const NU: usize> {
    hq: &'a Mat<NU, NU>,
    l: &'a mut Mat<NU, NU>,
    dinv: &'a mut [f64; NU],
    rt: &'a Mat<NX, NU>,
    kvt: &'a mut Mat<NX, NU>,
    rk: &'a [f64; NU],
    kvv: &'a mut [f64; NU],
}

impl<const NX: usize, const NU: usize> FreePart<'_, NX, NU> {
    /// `Hww = L D L'` (the block `o..` of `hq`; `false` if not positive definite), then
    /// `Kw' = -rt Hww^{-1}` into the columns `o..` of `kvt` and `kw = -Hww^{-1} rk` into the
    /// entries `o..` of `kvv`.
    #[inline(always)]
    fn solve<F: Isa>(self, o: usize) -> bool {
        if !ldlt::<F, NU>(self.hq, o, self.l, self.dinv) {
            return false;
        }
        ldlt_solve_neg::<F, NX, NU>(self.l, self.dinv, o, self.rt, self.kvt);
        ldlt_solve_neg_vec::<F, NU>(self.l, self.dinv, o, self.rk, self.kvv);
        true
    }
}

/// What [`semi_implicit_products`] adds to.
struct SemiImplicitOut<'a, const NX: usize, const NU: usize> {
    gt: &'a mut Mat<NX, NU>,
    h: &'a mut Mat<NU, NU>,
    qv: &'a mut [f64; NX],
    g: &'a mut [f64; NU],
}

/// The work arrays of [`semi_implicit_products`] (see [`StageScratch`]).
struct SemiImplicitWork<'a, const NX: usize, const NU: usize> {
    w: &'a mut Mat<NX, NX>,
    pv: &'a mut Mat<NX, NX>,
    at: &'a mut Mat<NX, NX>,
    bt: &'a mut Mat<NU, NX>,
    avpv: &'a mut Mat<NX, NX>,
    pvb: &'a mut Mat<NX, NU>,
}

/// `gt += A'PB`, `h = r + B'PB`, `qv += A'wb`, `g += B'wb` and the factors of `A'PA` for a stage
/// with the semi-implicit Euler structure of [`Stage::semi_implicit`](super::problem::Stage): with
/// `F = [[I, 0], [0, 0]]`,
/// `V = [dt I; I]` (`NX x NQ`, `NQ = NX / 2`) and the velocity rows `A_v`, `B_v`,
/// `W = P V`, `P_v = V' P V`, `Y = F' W + A_v' P_v`, `X = F' W + A_v' P_v / 2`, so that
/// `A'PA` is the symmetric part of `F'PF + 2 X A_v` (`2 X` is left in `work.w`, the dense velocity
/// rows of `A` as columns in `work.at`: [`finish_semi_implicit_q`] and the product that forms
/// `P_k` add it to `Q`, as the recursion keeps the symmetric part of `Q~ + ...`):
///
/// ```text
/// A'PA = F'PF + X A_v + (X A_v)',   A'PB = Y B_v,   B'PB = B_v' P_v B_v,
/// A'wb = F'wb + A_v' V'wb,           B'wb = B_v' V'wb
/// ```
///
/// The `NQ`-dimensional quantities live in full-size arrays, in the columns (and rows) `NQ..`,
/// so that `A_v`, `B_v` are the rows `NQ..` of `A`, `B` and the products run over the inner
/// indices `NQ..` only: about 40 % of the dense products' flops. The trailing velocity rows that
/// are a velocity driven by one input (`A_v` row a unit row of the velocity block, `B_v` row
/// `beta e_c`; [`Stage::declare_driven_rows`](super::problem::Stage)) cost one column update
/// each instead of a kernel's inner index: the rows `vd..` with input `c0 + r - vd` and
/// coefficient `beta` (`vd = NX`: none). `r` is the stage's `R`, which `h` starts from.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn semi_implicit_products<F: Isa, const NX: usize, const NU: usize>(
    p1: &Mat<NX, NX>,
    r: &Mat<NU, NU>,
    a: &Mat<NX, NX>,
    b: &Mat<NX, NU>,
    dt: f64,
    (vd, c0, beta): (usize, usize, f64),
    wb: &[f64; NX],
    out: SemiImplicitOut<'_, NX, NU>,
    work: SemiImplicitWork<'_, NX, NU>,
) {
    let SemiImplicitOut { gt, h, qv, g } = out;
    let SemiImplicitWork { w, pv, at, bt, avpv, pvb } = work;
    let nq = NX / 2;
    let v = nq..NX;
    // W = P V in the columns NQ.., and P_v = V' W in the block (NQ.., NQ..).
    for i in 0..nq {
        let mut col = p1[nq + i];
        F::axpy(&mut col, dt, &p1[i]);
        w[nq + i] = col;
    }
    for j in v.clone() {
        for i in 0..nq {
            pv[j][nq + i] = F::madd(dt, w[j][i], w[j][nq + i]);
        }
    }
    // The trailing velocity rows r = vd.. that are `qd_r+ = qd_r + beta du_c`, c = c0 + r - vd
    // (A row e_r, B row beta e_c: the MPC's joints, qdd_j = u_j) enter the products below as
    // single columns; the kernels run over the other velocity rows NQ..vd only.
    let vd = vd.clamp(nq, NX);
    let (vk, vr) = (nq..vd, vd..NX);
    let input = |r: usize| c0 + (r - vd);
    // The rows NQ..vd of A and B as columns (the only transposed rows the products read).
    F::transpose_rows_into(a, vk.clone(), at);
    F::transpose_rows_into(b, vk.clone(), bt);
    // Gradients: A'w = F'w + A_v' z and B'w = B_v' z with z = V'w.
    let mut z = [0.0; NX];
    for i in 0..nq {
        z[nq + i] = F::madd(dt, wb[i], wb[nq + i]);
        qv[i] += wb[i];
    }
    for kk in vk.clone() {
        F::axpy(qv, z[kk], &at[kk]);
        F::axpy(g, z[kk], &bt[kk]);
    }
    for kk in vr.clone() {
        let c = input(kk);
        qv[kk] += z[kk];
        g[c] = F::madd(beta, z[kk], g[c]);
    }
    // A_v' P_v (columns NQ..), then Y and 2 X (F' W is the rows 0..NQ of W).
    F::gemm_sub::<NX, NX, NX>(avpv, at, pv, vk.clone(), v.clone(), false);
    for kk in vr.clone() {
        for j in v.clone() {
            avpv[j][kk] += pv[j][kk];
        }
    }
    // (In place: Y over A_v' P_v, 2 X over W, both read in the columns NQ.. only.)
    for j in v.clone() {
        for r in 0..NX {
            let (fw, av) = (if r < nq { w[j][r] } else { 0.0 }, avpv[j][r]);
            avpv[j][r] = fw + av;
            w[j][r] = F::madd(2.0, fw, av);
        }
    }
    let (y, pv) = (&*avpv, &*pv);
    // G' += Y B_v;  H += B_v' (P_v B_v).
    F::gemm_sub::<NX, NX, NU>(gt, y, b, vk.clone(), 0..NU, true);
    F::gemm_sub::<NX, NX, NU>(pvb, pv, b, vk.clone(), 0..NU, false);
    for kk in vr.clone() {
        let c = input(kk);
        F::axpy(&mut gt[c], beta, &y[kk]);
        F::axpy(&mut pvb[c], beta, &pv[kk]);
    }
    F::gemm_sub_from::<NU, NX, NU>(h, r, bt, pvb, vk, 0..NU);
    for kk in vr {
        let c = input(kk);
        for col in h.iter_mut().zip(pvb.iter()) {
            let (hj, pj) = col;
            hj[c] = F::madd(beta, pj[kk], hj[c]);
        }
    }
}

/// The rest of `Q~ = Q + A'PA` of a semi-implicit stage (see [`semi_implicit_products`]), added
/// to `qt` once it holds `Q + 2 X A_v` over the dense velocity rows `NQ..vd` (and what the caller
/// sums with it): `F'PF` (the block `(0..NQ, 0..NQ)` of `P_{k+1}`) and the columns `2 X e_r` of
/// the driven rows `r = vd..` (`x2` = `2 X`).
#[inline(always)]
fn finish_semi_implicit_q<F: Isa, const NX: usize>(
    qt: &mut Mat<NX, NX>,
    p1: &Mat<NX, NX>,
    x2: &Mat<NX, NX>,
    vd: usize,
) {
    let nq = NX / 2;
    for j in 0..nq {
        for r in 0..nq {
            qt[j][r] += p1[j][r];
        }
    }
    for kk in vd..NX {
        F::axpy(&mut qt[kk], 1.0, &x2[kk]);
    }
}

/// The P-independent part of a constrained stage: `D' = T [R_D; 0]`
/// (Householder QR, `T = [Q1 Z]` orthogonal) and the input part fixed by the
/// equalities, `v1 = Q1' du = Kv1 dx + kv1` with `Kv1 = -R_D^{-T} C`,
/// `kv1 = -R_D^{-T} e`.
/// The fields are the caller's arrays, each zeroed on its own (one 2.5 KB struct would be
/// zeroed, or moved, as one block).
struct EqProjection<'a, const NX: usize, const NU: usize> {
    /// `T` (`NU x NU`; zero on entry).
    t: &'a mut Mat<NU, NU>,
    /// `T'`.
    tt: &'a mut Mat<NU, NU>,
    /// `R_D` (upper `m x m`, `r[j][i] = R_ij`; only those entries are written).
    r: &'a mut Mat<NU, NU>,
    /// `Kv1'` in columns `0..m` (only those are written; the recursion then writes `Kw'` into
    /// the others).
    kv1t: &'a mut Mat<NX, NU>,
    /// `kv1` in entries `0..m`, zero in the others.
    kv1: &'a mut [f64; NU],
}

impl<const NX: usize, const NU: usize> EqProjection<'_, NX, NU> {
    /// Factor the stage's `n_eq > 0` equalities into `self`.
    #[inline(always)]
    fn factor<F: Isa>(&mut self, st: &Stage<NX, NU>) -> Result<(), StageFail> {
        let m = st.eq.n_eq;
        let dm = &st.eq.D.data.0;
        // Columns 0..m of wq: D' (row i of D), reduced in place.
        let mut wq: Mat<NU, NU> = [[0.0; NU]; NU];
        for i in 0..m {
            for c in 0..NU {
                wq[i][c] = dm[c][i];
            }
        }
        let mut vs: Mat<NU, NU> = [[0.0; NU]; NU];
        let mut beta = [0.0; NU];
        let rr = &mut *self.r;
        for j in 0..m {
            let rown = dot::<F, NU>(&wq[j], &wq[j]).sqrt();
            let mut sigma = 0.0;
            for r in j..NU {
                sigma += wq[j][r] * wq[j][r];
            }
            let norm = sigma.sqrt();
            if !(norm > RANK_TOL * rown) {
                return Err(StageFail::RankDeficient);
            }
            let x0 = wq[j][j];
            let alpha = if x0 >= 0.0 { -norm } else { norm };
            let mut v = [0.0; NU];
            v[j] = x0 - alpha;
            v[(j + 1)..].copy_from_slice(&wq[j][(j + 1)..]);
            let vtv = sigma - x0 * x0 + v[j] * v[j];
            let bj = 2.0 / vtv;
            rr[j][j] = alpha;
            // Full-length columns (v is zero above j), so that the updates vectorize.
            for c in (j + 1)..m {
                let s = -bj * dot::<F, NU>(&v, &wq[c]);
                F::axpy(&mut wq[c], s, &v);
                rr[c][j] = wq[c][j];
            }
            vs[j] = v;
            beta[j] = bj;
        }
        // T = H_0 H_1 ... H_{m-1}, applied to I from the left; H_j leaves the columns 0..j
        // (still those of I) unchanged.
        let t = &mut *self.t;
        for (i, col) in t.iter_mut().enumerate() {
            col[i] = 1.0;
        }
        for j in (0..m).rev() {
            for col in t[j..].iter_mut() {
                let s = -beta[j] * dot::<F, NU>(&vs[j], col);
                F::axpy(col, s, &vs[j]);
            }
        }
        equality_feedforward::<F, NX, NU>(st, rr, |j| j, 0, m, self.kv1t, self.kv1);
        F::transpose_into(self.t, self.tt);
        Ok(())
    }
}

impl<const NX: usize, const NU: usize> EqProjection<'_, NX, NU> {
    /// Factor the stage's equalities into `self` when the rows in `unit` (a bit per row, not
    /// empty) are unit rows `alpha_i du_{c_i} + e_i = 0` (the row of `C` zero; recorded by
    /// [`StageEqualities::push_row`](super::problem::StageEqualities)), with the layout in `lay`;
    /// returns their number `mf`. The unit rows come first: with `F` the fixed inputs `c_i` and
    /// `U` the others (increasing), the other `md = m - mf` rows restricted to `U`,
    /// `D_U' = Q_U [R_U; 0]` (Householder QR in the coordinates `U`), give
    ///
    /// ```text
    /// T = [E_F | Q_U Z_U],   R_D = [[diag(alpha), D_F'], [0, R_U]],   D' = T [R_D; 0]
    /// ```
    ///
    /// (rows of `D` in the order unit rows, others), so that `v_F = du_F = -e_F / alpha` has no
    /// feedback (`Kv1` rows `0..mf` zero) and `T` vanishes on the fixed inputs outside its
    /// columns `0..mf`. Two unit rows on one input are rank deficient; a dense row's rank test is
    /// that of [`factor`](Self::factor) (its part orthogonal to the rows before it against its
    /// norm).
    #[inline(always)]
    fn factor_unit<F: Isa>(
        &mut self,
        st: &Stage<NX, NU>,
        unit: u64,
        lay: &mut UnitLayout<NU>,
    ) -> Result<usize, StageFail> {
        let m = st.eq.n_eq;
        let dm = &st.eq.D.data.0;
        let rr = &mut *self.r;
        let (cols, rows) = (&mut lay.cols, &mut lay.rows);
        // The unit rows and their inputs, then the other rows and the free inputs.
        let (mut mf, mut fixed) = (0, 0u64);
        for i in 0..m {
            if unit >> i & 1 == 1 {
                let c = st.eq.unit_col_of(i);
                let alpha = dm[c][i];
                if fixed >> c & 1 == 1 || !(alpha != 0.0 && alpha.is_finite()) {
                    return Err(StageFail::RankDeficient);
                }
                fixed |= 1 << c;
                cols[mf] = c;
                rows[mf] = i;
                mf += 1;
            }
        }
        let mut md = 0;
        for i in 0..m {
            if unit >> i & 1 == 0 {
                rows[mf + md] = i;
                md += 1;
            }
        }
        let mut nf = mf;
        for c in 0..NU {
            if fixed >> c & 1 == 0 {
                cols[nf] = c;
                nf += 1;
            }
        }
        let (fc, free) = cols.split_at(mf);
        // R_D's unit block: diag(alpha), zero above the diagonal.
        for i in 0..mf {
            for j in 0..i {
                rr[i][j] = 0.0;
            }
            rr[i][i] = dm[fc[i]][rows[i]];
        }
        // Columns 0..md of wq: the other rows of D with the fixed inputs' entries zeroed (those
        // go to R_D's block D_F'), reduced in place over the free inputs.
        let ufree: [f64; NU] = core::array::from_fn(|c| if fixed >> c & 1 == 1 { 0.0 } else { 1.0 });
        let mut wq: Mat<NU, NU> = [[0.0; NU]; NU];
        let mut rown = [0.0; NU];
        for d in 0..md {
            let row = rows[mf + d];
            let full: [f64; NU] = core::array::from_fn(|c| dm[c][row]);
            rown[d] = dot::<F, NU>(&full, &full).sqrt();
            for c in 0..NU {
                wq[d][c] = full[c] * ufree[c];
            }
            for (i, &c) in fc.iter().enumerate() {
                rr[mf + d][i] = full[c];
            }
        }
        let mut vs: Mat<NU, NU> = [[0.0; NU]; NU];
        let mut beta = [0.0; NU];
        // 1 on the active coordinates (the free inputs from the pivot on), 0 on the others.
        let mut act = ufree;
        for j in 0..md {
            // Pivot on the j-th free input; the column restricted to the active coordinates (a
            // product with the 0/1 mask, so that it vectorizes).
            let p = free[j];
            let mut v: [f64; NU] = core::array::from_fn(|c| wq[j][c] * act[c]);
            let sigma = dot::<F, NU>(&v, &v);
            let norm = sigma.sqrt();
            if !(norm > RANK_TOL * rown[j]) {
                return Err(StageFail::RankDeficient);
            }
            let x0 = wq[j][p];
            let alpha = if x0 >= 0.0 { -norm } else { norm };
            v[p] = x0 - alpha;
            act[p] = 0.0;
            let vtv = sigma - x0 * x0 + v[p] * v[p];
            let bj = 2.0 / vtv;
            rr[mf + j][mf + j] = alpha;
            for c in (j + 1)..md {
                let s = -bj * dot::<F, NU>(&v, &wq[c]);
                F::axpy(&mut wq[c], s, &v);
                rr[mf + c][mf + j] = wq[c][p];
            }
            vs[j] = v;
            beta[j] = bj;
        }
        // T: the columns 0..mf e_{c_i}; the columns mf + j = H_0 ... H_{md-1} e_{u_j}, where H_j
        // leaves e_{u_0} .. e_{u_{j-1}} unchanged (v_j vanishes on them and on F).
        let t = &mut *self.t;
        for (i, &c) in cols.iter().enumerate() {
            t[i][c] = 1.0;
        }
        for j in (0..md).rev() {
            for col in t[(mf + j)..].iter_mut() {
                let s = -beta[j] * dot::<F, NU>(&vs[j], col);
                F::axpy(col, s, &vs[j]);
            }
        }
        equality_feedforward::<F, NX, NU>(st, rr, |j| rows[j], mf, m, self.kv1t, self.kv1);
        F::transpose_into(self.t, self.tt);
        Ok(mf)
    }
}

/// The part of the input fixed by the equalities, `Kv1' = -C' R_D^{-1}` and `kv1 = -R_D^{-T} e`
/// (forward substitution over the `m` factored rows; factored row `j` is the stage's equality row
/// `row(j)`). The first `mf` factored rows are unit rows: their rows of `C` are zero, so their
/// columns of `Kv1'` are, and the other rows' sums skip them. `kv1` is zero past `m`.
#[inline(always)]
fn equality_feedforward<F: Isa, const NX: usize, const NU: usize>(
    st: &Stage<NX, NU>,
    rr: &Mat<NU, NU>,
    row: impl Fn(usize) -> usize,
    mf: usize,
    m: usize,
    kv1t: &mut Mat<NX, NU>,
    kv1: &mut [f64; NU],
) {
    let cm = &st.eq.C.data.0;
    *kv1 = [0.0; NU];
    for j in 0..mf {
        kv1t[j] = [0.0; NX];
        kv1[j] = -st.eq.e[row(j)] / rr[j][j];
    }
    for j in mf..m {
        let r = row(j);
        let mut col = [0.0; NX];
        for (c, cr) in col.iter_mut().zip(cm.iter()) {
            *c = -cr[r];
        }
        let mut s = -st.eq.e[r];
        for i in 0..j {
            let rij = -rr[j][i];
            if i >= mf {
                F::axpy(&mut col, rij, &kv1t[i]);
            }
            s = F::madd(kv1[i], rij, s);
        }
        let inv = 1.0 / rr[j][j];
        for v in col.iter_mut() {
            *v *= inv;
        }
        kv1t[j] = col;
        kv1[j] = s * inv;
    }
}

/// Floating-point operations of one [`RiccatiSolver::solve`] on `qp`, as
/// executed by this implementation (a multiply-add counts 2; transposes,
/// copies and comparisons are not counted).
pub fn flop_count<const NX: usize, const NU: usize>(qp: &OcpQp<NX, NU>) -> u64 {
    let (nx, nu) = (NX as u64, NU as u64);
    let mut f = 0u64;
    for st in &qp.stages {
        let m = st.eq.n_eq.min(NU) as u64;
        let nw = nu - m;
        // Unit rows taken out of the projection, the other rows, the free inputs.
        let mf = if m > 0 { u64::from(st.eq.unit_mask().count_ones()) } else { 0 };
        let (md, nf) = (m - mf, nu - mf);
        if st.semi_implicit.is_some() {
            // W, P_v; A_v' P_v, X A_v, Y B_v, P_v B_v (full-height columns), B_v' P_v B_v.
            let nq = nx / 2;
            f += 2 * nx * nq + 2 * nq * nq + 2 * nx * nq * nq + 2 * nx * nq * nx + 2 * 2 * nx * nq * nu;
            f += 2 * nu * nq * nu;
        } else {
            // A'P, B'P, Q~ = Q + A'PA, G' = S' + A'PB, H = R + B'PB.
            f += 2 * nx * nx * nx * 2 + 2 * nu * nx * nx + 2 * nx * nx * nu + 2 * nx * nu * nu;
        }
        // w = P b + p, q~ = q + A'w, g = r + B'w.
        f += 2 * nx * nx * 2 + 2 * nu * nx;
        // LDL' of the (reduced) Hessian and -H^{-1} (sweeps on nu-long columns).
        f += nw * nw * nw / 3 + 2 * nu * nw * nw;
        if m == 0 {
            // K = -H^{-1} G and k; P += G'K, p += G'k.
            f += 2 * nu * nu * nx + 2 * nu * nu + 2 * nx * nx * nu + 2 * nx * nu;
        } else {
            // Householder QR of D' (its dense rows over the free inputs), T, Kv1, kv1.
            f += 4 * md * nf * nf + 2 * md * md * nf + (nx + 1) * m * m;
            // G'T, T'HT, T'g (over the free inputs).
            f += 2 * nx * nf * nf + 2 * nu * nf * nf + 2 * nu * nf * nu + 2 * nu * nu;
            // [X2 rt], rk; Kw' = rt (-Hww^{-1}), kv; mv1.
            f += 2 * nx * md * nf + 2 * nu * nu + 2 * nx * nw * nw + 4 * nu * nu;
            // P += [X2 rt] Kv, p += Gq' kv + Kv1' mv1; K = T Kv, k = T kv (over the rows of Kv
            // the unit rows leave); M1, K_nu, k_nu.
            f += 2 * nx * nf * nx + 4 * nx * nu + 2 * nu * nf * nx + 2 * nu * nu + 2 * nx * nf * m + (nx + 1) * m * m;
        }
        // Forward pass: du, lambda, nu, dx_{k+1}.
        f += 2 * nu * nx + 2 * nx * nx + 2 * m * nx + 2 * nx * nx + 2 * nx * nu;
    }
    // Terminal costate.
    f + 2 * nx * nx
}
