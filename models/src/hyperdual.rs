//! Second-order forward-mode automatic differentiation with a fixed number of directions.
//!
//! `HyperDual<N>` carries a value, its gradient along `N` seeded directions and the full
//! (symmetric) `N x N` Hessian, so the generic algorithms of this crate evaluated once over it give
//! exact second derivatives (used for the exact Hessian of the Lagrangian of the gait NLP). The
//! cost per operation is O(N^2): seed only the variables that enter nonlinearly.

use crate::real::Real;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A value with gradient and Hessian along `N` seeded directions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HyperDual<const N: usize> {
    /// The value.
    pub re: f64,
    /// First derivatives.
    pub g: [f64; N],
    /// Second derivatives: the lower triangle `h[i][j]`, `j <= i`, of the symmetric Hessian (the
    /// entries above the diagonal are not computed and stay zero).
    pub h: [[f64; N]; N],
}

impl<const N: usize> HyperDual<N> {
    /// A constant.
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Self { re, g: [0.0; N], h: [[0.0; N]; N] }
    }

    /// An independent variable along direction `dir`.
    #[inline(always)]
    pub fn variable(re: f64, dir: usize) -> Self {
        let mut v = Self::constant(re);
        v.g[dir] = 1.0;
        v
    }

    /// `f(self)` given `f`, `f'` and `f''` at the value.
    #[inline(always)]
    fn unary(&self, f: f64, d1: f64, d2: f64) -> Self {
        let mut out = Self::constant(f);
        for i in 0..N {
            out.g[i] = d1 * self.g[i];
        }
        for i in 0..N {
            let gi = d2 * self.g[i];
            for j in 0..=i {
                out.h[i][j] = d1 * self.h[i][j] + gi * self.g[j];
            }
        }
        out
    }

    #[inline(always)]
    fn scale(&self, a: f64) -> Self {
        let mut out = *self;
        out.re *= a;
        for i in 0..N {
            out.g[i] *= a;
            for j in 0..=i {
                out.h[i][j] *= a;
            }
        }
        out
    }
}

impl<const N: usize> Add for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: Self) -> Self {
        self.re += o.re;
        for i in 0..N {
            self.g[i] += o.g[i];
            for j in 0..=i {
                self.h[i][j] += o.h[i][j];
            }
        }
        self
    }
}

impl<const N: usize> Sub for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: Self) -> Self {
        self.re -= o.re;
        for i in 0..N {
            self.g[i] -= o.g[i];
            for j in 0..=i {
                self.h[i][j] -= o.h[i][j];
            }
        }
        self
    }
}

impl<const N: usize> Mul for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut out = Self::constant(self.re * o.re);
        for i in 0..N {
            out.g[i] = self.re * o.g[i] + o.re * self.g[i];
        }
        for i in 0..N {
            let (a, b) = (self.g[i], o.g[i]);
            for j in 0..=i {
                out.h[i][j] = self.re * o.h[i][j] + o.re * self.h[i][j] + a * o.g[j] + b * self.g[j];
            }
        }
        out
    }
}

impl<const N: usize> Div for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.re;
        self * o.unary(inv, -inv * inv, 2.0 * inv * inv * inv)
    }
}

impl<const N: usize> Neg for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.scale(-1.0)
    }
}

impl<const N: usize> Add<f64> for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: f64) -> Self {
        self.re += o;
        self
    }
}

impl<const N: usize> Sub<f64> for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: f64) -> Self {
        self.re -= o;
        self
    }
}

impl<const N: usize> Mul<f64> for HyperDual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        self.scale(o)
    }
}

impl<const N: usize> AddAssign for HyperDual<N> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const N: usize> SubAssign for HyperDual<N> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}

impl<const N: usize> MulAssign for HyperDual<N> {
    #[inline(always)]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}

impl<const N: usize> Real for HyperDual<N> {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        Self::constant(v)
    }
    #[inline(always)]
    fn re(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (self.unary(s, c, -s), self.unary(c, -s, -c))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.re.sqrt();
        self.unary(r, 0.5 / r, -0.25 / (r * r * r))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn second_derivatives_match_finite_differences() {
        let f = |x: f64, y: f64| {
            let (s, c) = (x * y).sin_cos();
            s / (c + 3.0) + (x * x + 1.0).sqrt() * y - y * y * x
        };
        let fh = |x: HyperDual<2>, y: HyperDual<2>| {
            let (s, c) = (x * y).sin_cos();
            s / (c + 3.0) + (x * x + 1.0).sqrt() * y - y * y * x
        };
        let (x0, y0) = (0.7, -1.3);
        let v = fh(HyperDual::variable(x0, 0), HyperDual::variable(y0, 1));
        let h = 1e-4;
        let fxx = (f(x0 + h, y0) - 2.0 * f(x0, y0) + f(x0 - h, y0)) / (h * h);
        let fyy = (f(x0, y0 + h) - 2.0 * f(x0, y0) + f(x0, y0 - h)) / (h * h);
        let fxy = (f(x0 + h, y0 + h) - f(x0 + h, y0 - h) - f(x0 - h, y0 + h) + f(x0 - h, y0 - h)) / (4.0 * h * h);
        let fx = (f(x0 + h, y0) - f(x0 - h, y0)) / (2.0 * h);
        assert!((v.re - f(x0, y0)).abs() < 1e-14);
        assert!((v.g[0] - fx).abs() < 1e-7);
        assert!((v.h[0][0] - fxx).abs() < 1e-5, "{} vs {fxx}", v.h[0][0]);
        assert!((v.h[1][1] - fyy).abs() < 1e-5);
        assert!((v.h[1][0] - fxy).abs() < 1e-5);
        assert_eq!(v.h[0][1], 0.0, "only the lower triangle is computed");
    }
}
