//! Forward-mode automatic differentiation with a fixed number of directions.
//!
//! `Dual<N>` carries a value and `N` directional derivatives in a stack array, so that the
//! generic algorithms of this crate, evaluated once over `Dual<N>`, give a whole Jacobian block
//! with no allocation. The arithmetic is written so that the compiler vectorises the `N` lanes.

use crate::real::Real;
use core::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// A value with `N` directional derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    /// The value.
    pub re: f64,
    /// The derivatives along the `N` seeded directions.
    pub eps: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// A constant.
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Self { re, eps: [0.0; N] }
    }

    /// An independent variable: derivative 1 along direction `dir`.
    #[inline(always)]
    pub fn variable(re: f64, dir: usize) -> Self {
        let mut eps = [0.0; N];
        eps[dir] = 1.0;
        Self { re, eps }
    }

    /// `a * self + b * other` on the derivative parts with value `re` (used by the operators).
    #[inline(always)]
    fn chain(re: f64, a: f64, x: &Self, b: f64, y: &Self) -> Self {
        let mut eps = [0.0; N];
        for i in 0..N {
            eps[i] = a * x.eps[i] + b * y.eps[i];
        }
        Self { re, eps }
    }

    #[inline(always)]
    fn scale(re: f64, a: f64, x: &Self) -> Self {
        let mut eps = [0.0; N];
        for i in 0..N {
            eps[i] = a * x.eps[i];
        }
        Self { re, eps }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        let mut eps = self.eps;
        for i in 0..N {
            eps[i] += o.eps[i];
        }
        Self { re: self.re + o.re, eps }
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        let mut eps = self.eps;
        for i in 0..N {
            eps[i] -= o.eps[i];
        }
        Self { re: self.re - o.re, eps }
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Self::chain(self.re * o.re, o.re, &self, self.re, &o)
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.re;
        let re = self.re * inv;
        Self::chain(re, inv, &self, -re * inv, &o)
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self::scale(-self.re, -1.0, &self)
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, o: f64) -> Self {
        self.re += o;
        self
    }
}

impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, o: f64) -> Self {
        self.re -= o;
        self
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        Self::scale(self.re * o, o, &self)
    }
}

impl<const N: usize> AddAssign for Dual<N> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const N: usize> SubAssign for Dual<N> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}

impl<const N: usize> MulAssign for Dual<N> {
    #[inline(always)]
    fn mul_assign(&mut self, o: Self) {
        *self = *self * o;
    }
}

impl<const N: usize> Real for Dual<N> {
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
        (Self::scale(s, c, &self), Self::scale(c, -s, &self))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.re.sqrt();
        Self::scale(r, 0.5 / r, &self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn product_quotient_and_trig_rules() {
        let x = Dual::<2>::variable(0.7, 0);
        let y = Dual::<2>::variable(-1.3, 1);
        let (s, c) = (x * y).sin_cos();
        let f = s / (c + 3.0) + (x * x).sqrt() * 2.0 - y;
        // d/dx and d/dy by central differences on the f64 version.
        let g = |x: f64, y: f64| (x * y).sin() / ((x * y).cos() + 3.0) + 2.0 * x.abs() - y;
        let h = 1e-6;
        let dx = (g(0.7 + h, -1.3) - g(0.7 - h, -1.3)) / (2.0 * h);
        let dy = (g(0.7, -1.3 + h) - g(0.7, -1.3 - h)) / (2.0 * h);
        assert!((f.re - g(0.7, -1.3)).abs() < 1e-14);
        assert!((f.eps[0] - dx).abs() < 1e-8, "{} vs {}", f.eps[0], dx);
        assert!((f.eps[1] - dy).abs() < 1e-8, "{} vs {}", f.eps[1], dy);
    }
}
