//! Random QPs of the MPC's shape (dependency-free deterministic RNG), for tests
//! and benchmarks.

use super::problem::{OcpQp, Stage};
use nalgebra::{SMatrix, SVector};

/// The project's SplitMix64 generator (`models::sampling::Rng`) with the helpers the QP tests
/// need (deterministic, not cryptographic).
#[derive(Clone, Debug)]
pub struct SplitMix64(models::sampling::Rng);

impl SplitMix64 {
    /// Generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(models::sampling::Rng::new(seed))
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform sample in `[-1, 1)`.
    pub fn uniform(&mut self) -> f64 {
        self.0.range(-1.0, 1.0)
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
