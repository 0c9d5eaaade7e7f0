//! num-dual's `Dual64` as an independent forward-mode AD to check the crate's own `Dual`.

use crate::real::Real;
use num_dual::{Dual64, DualNum};

impl Real for Dual64 {
    fn cst(v: f64) -> Self {
        Dual64::from_re(v)
    }
    fn re(self) -> f64 {
        self.re
    }
    fn sin_cos(self) -> (Self, Self) {
        DualNum::sin_cos(&self)
    }
    fn sqrt(self) -> Self {
        DualNum::sqrt(&self)
    }
}

/// Directional derivative of `f` along `dir` at `p`, with num-dual.
pub fn num_dual_column<const N: usize, const M: usize>(
    p: &[f64; N],
    dir: usize,
    f: impl Fn(&[Dual64; N]) -> [Dual64; M],
) -> ([f64; M], [f64; M]) {
    let x: [Dual64; N] = core::array::from_fn(|i| Dual64::new(p[i], if i == dir { 1.0 } else { 0.0 }));
    let y = f(&x);
    (core::array::from_fn(|i| y[i].re), core::array::from_fn(|i| y[i].eps))
}

/// Central finite-difference column of `f` along `dir` at `p`.
pub fn fd_column<const N: usize, const M: usize>(
    p: &[f64; N],
    dir: usize,
    h: f64,
    f: impl Fn(&[f64; N]) -> [f64; M],
) -> [f64; M] {
    let mut a = *p;
    let mut b = *p;
    a[dir] += h;
    b[dir] -= h;
    let (fa, fb) = (f(&a), f(&b));
    core::array::from_fn(|i| (fa[i] - fb[i]) / (2.0 * h))
}
