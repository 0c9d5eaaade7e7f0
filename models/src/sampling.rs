//! Deterministic pseudo-random states for tests, benchmarks and oracles (no `rand` dependency).

use crate::model::{Model, MAX_NQ, NB, NJ, NU};

/// SplitMix64: small, fast, and the same sequence on every platform.
#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
    }
}

/// A random state: joints within their limits, pitch within +-0.6 rad, base anywhere within
/// +-2 m, velocities within +-4 (rad or m)/s.
/// The state has `NX = 2 NQ` entries for the model's `NQ` coordinates, any leg length.
pub fn random_state<const NX: usize>(model: &Model, rng: &mut Rng) -> [f64; NX] {
    let mut x = [0.0; NX];
    fill_random_state(model, rng, &mut x);
    x
}

/// [`random_state`] as `(q, qdot)` (the same draws), for code generic over the coordinate count.
pub fn random_coordinates<const NQ: usize>(model: &Model, rng: &mut Rng) -> ([f64; NQ], [f64; NQ]) {
    let mut x = [0.0; MAX_NQ * 2];
    fill_random_state(model, rng, &mut x[..2 * NQ]);
    (core::array::from_fn(|i| x[i]), core::array::from_fn(|i| x[NQ + i]))
}

fn fill_random_state(model: &Model, rng: &mut Rng, x: &mut [f64]) {
    assert_eq!(2 * model.nq(), x.len(), "state size of another leg length");
    x[0] = rng.range(-2.0, 2.0);
    x[1] = rng.range(-0.5, 1.5);
    x[2] = rng.range(-0.6, 0.6);
    for (j, jt) in model.joints.iter().enumerate() {
        x[NB + j] = rng.range(jt.lower, jt.upper);
    }
    let nq = model.nq();
    for v in &mut x[nq..] {
        *v = rng.range(-4.0, 4.0);
    }
}

/// A random MPC input: joint accelerations within +-30 rad/s^2, contact forces within +-200 N.
pub fn random_input(rng: &mut Rng) -> [f64; NU] {
    let mut u = [0.0; NU];
    for (i, v) in u.iter_mut().enumerate() {
        *v = if i < NJ { rng.range(-30.0, 30.0) } else { rng.range(-200.0, 200.0) };
    }
    u
}
