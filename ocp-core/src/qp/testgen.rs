//! Random QPs of the MPC's shape (dependency-free deterministic RNG), for tests
//! and benchmarks.

use super::problem::{DrivenVelocityRows, OcpQp, Stage};
use nalgebra::{SMatrix, SVector};

/// SplitMix64 (Steele, Lea and Flood 2014) with the helpers the QP tests need: deterministic, the
/// same sequence on every platform, not cryptographic. The core depends on no robot crate, so it
/// has its own; the sequence is that of `models::sampling::Rng` (the QPs did not change when the
/// core left `mpc-runtime`).
#[derive(Clone, Debug)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform sample in `[-1, 1)`.
    pub fn uniform(&mut self) -> f64 {
        -1.0 + 2.0 * ((self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64))
    }

    /// Uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// Matrix with entries uniform in `[-scale, scale)`.
    pub fn matrix<const R: usize, const C: usize>(&mut self, scale: f64) -> SMatrix<f64, R, C> {
        SMatrix::from_fn(|_, _| scale * self.uniform())
    }

    /// Symmetric positive definite matrix `W W' / n + shift I` (`n = R`).
    pub fn spd<const R: usize>(&mut self, shift: f64) -> SMatrix<f64, R, R> {
        let w: SMatrix<f64, R, R> = self.matrix(1.0);
        w * w.transpose() / R as f64 + SMatrix::identity() * shift
    }
}

/// Random QP of horizon `n`: `A_k = 0.99 I + ` small noise (spectral radius
/// about 1.05), dense `B_k`, a joint cost Hessian `[Q S'; S R]` that is
/// positive definite with eigenvalues in about `[0.5, 2]`, `Q_N` likewise,
/// random gradients, defects and initial state, and `n_eq,k` uniform in
/// `0..=max_eq` stage equalities with random dense `C_k`, `D_k`.
pub fn random_qp<const NX: usize, const NU: usize>(n: usize, max_eq: usize, seed: u64) -> OcpQp<NX, NU> {
    let mut rng = SplitMix64::new(seed);
    let mut qp = OcpQp::<NX, NU>::zeros(n);
    let noise = 0.1 / (NX as f64).sqrt();
    let max_eq = max_eq.min(NU);
    for st in qp.stages.iter_mut() {
        *st = random_stage(&mut rng, noise, max_eq);
    }
    qp.dx0 = rng.matrix(0.1);
    qp.Q_N = rng.spd(0.5);
    qp.q_N = rng.matrix(1.0);
    qp
}

/// [`random_qp`] with the dynamics of a semi-implicit Euler step over `dt` of a second-order
/// system (`x = (q, qd)`, `NX / 2` each): velocity rows `A_v = [dt N_q, I + dt N_v]`,
/// `B_v = N_u` with random `N`, position rows `[I, 0] + dt A_v` and `dt B_v`, and
/// [`Stage::semi_implicit`] set, except at every `impact_every`-th stage (if not 0), whose
/// `A`, `B` are then multiplied from the left by a random `[[I, 0], [J_q, J_v]]`, as the
/// impact map does, and marked dense.
pub fn random_semi_implicit_qp<const NX: usize, const NU: usize>(
    n: usize,
    max_eq: usize,
    seed: u64,
    dt: f64,
    impact_every: usize,
) -> OcpQp<NX, NU> {
    let mut qp = random_qp::<NX, NU>(n, max_eq, seed);
    let mut rng = SplitMix64::new(seed ^ 0x5EC0_0D0F);
    let nq = NX / 2;
    for (k, st) in qp.stages.iter_mut().enumerate() {
        let nav: SMatrix<f64, NX, NX> = rng.matrix(1.0);
        let nbu: SMatrix<f64, NX, NU> = rng.matrix(1.0);
        for r in 0..nq {
            for c in 0..NX {
                let av = dt * nav[(r, c)] + if c == nq + r { 1.0 } else { 0.0 };
                st.A[(nq + r, c)] = av;
                st.A[(r, c)] = dt * av + if c == r { 1.0 } else { 0.0 };
            }
            for c in 0..NU {
                st.B[(nq + r, c)] = nbu[(r, c)];
                st.B[(r, c)] = dt * nbu[(r, c)];
            }
        }
        st.semi_implicit = Some(dt);
        if impact_every > 0 && k % impact_every == impact_every - 1 {
            let mut j = SMatrix::<f64, NX, NX>::identity();
            for r in nq..NX {
                for c in 0..NX {
                    j[(r, c)] = if r == c { 0.5 } else { 0.0 } + 0.1 * rng.uniform();
                }
            }
            st.A = j * st.A;
            st.B = j * st.B;
            st.semi_implicit = None;
        }
    }
    qp
}

/// Make the last `rows` (at most `NX / 2`) velocity rows of every semi-implicit stage of `qp`
/// a velocity driven by one input, as the MPC's joints are (`qdd_j = u_j`):
/// `qd_r+ = qd_r + dt du_c` with `c` the row's index among them (modulo `NU`), the position
/// rows to match (`A` rows `e_r` and `e_{r - NX/2} + dt e_r`, `B` rows `dt e_c` and `dt^2 e_c`),
/// and declare them ([`Stage::declare_driven_rows`]) when `rows > 0`.
pub fn drive_velocity_rows<const NX: usize, const NU: usize>(qp: &mut OcpQp<NX, NU>, rows: usize) {
    let nq = NX / 2;
    for st in qp.stages.iter_mut() {
        let Some(dt) = st.semi_implicit else { continue };

        for (i, r) in (NX - rows.min(nq)..NX).enumerate() {
            let c = i % NU;
            for j in 0..NX {
                st.A[(r, j)] = if j == r { 1.0 } else { 0.0 };
                st.A[(r - nq, j)] = if j == r - nq { 1.0 } else { 0.0 } + dt * st.A[(r, j)];
            }
            for j in 0..NU {
                st.B[(r, j)] = if j == c { dt } else { 0.0 };
                st.B[(r - nq, j)] = dt * st.B[(r, j)];
            }
        }
        let first_row = NX - rows.min(nq);
        st.declare_driven_rows((rows > 0).then_some(DrivenVelocityRows { first_row, first_input: 0, beta: dt }));
    }
}

fn random_stage<const NX: usize, const NU: usize>(rng: &mut SplitMix64, noise: f64, max_eq: usize) -> Stage<NX, NU> {
    let mut st = Stage::<NX, NU>::zeros();
    st.A = SMatrix::<f64, NX, NX>::identity() * 0.99 + rng.matrix::<NX, NX>(noise);
    st.B = rng.matrix(0.1);
    st.b = rng.matrix(0.1);
    // Joint Hessian W W'/n + 0.5 I of size NX + NU, split into blocks.
    let w: Vec<f64> = (0..(NX + NU) * (NX + NU)).map(|_| rng.uniform()).collect();
    let nt = NX + NU;
    let hess = |i: usize, j: usize| -> f64 {
        let s: f64 = (0..nt).map(|l| w[i * nt + l] * w[j * nt + l]).sum();
        s / nt as f64 + if i == j { 0.5 } else { 0.0 }
    };
    st.Q = SMatrix::from_fn(&hess);
    st.S = SMatrix::from_fn(|i, j| hess(NX + i, j));
    st.R = SMatrix::from_fn(|i, j| hess(NX + i, NX + j));
    st.q = rng.matrix(1.0);
    st.r = rng.matrix(1.0);
    let m = rng.below(max_eq + 1);
    for _ in 0..m {
        let c: SVector<f64, NX> = rng.matrix(1.0);
        let d: SVector<f64, NU> = rng.matrix(1.0);
        let e = 0.1 * rng.uniform();
        st.eq.push_row(&c, &d, e);
    }
    st
}
