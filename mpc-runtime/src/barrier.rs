//! The relaxed logarithmic barrier of Feller and Ebenbauer (the paper's ref. \[33\]) that turns the
//! inequalities h >= 0 of eq. 9f into smooth penalties defined everywhere:
//!
//! ```text
//! B(h) = -mu ln h                                   for h > delta
//! B(h) =  mu ( ((h - 2 delta) / delta)^2 / 2 - 1/2 - ln delta )   for h <= delta
//! ```
//!
//! The quadratic extension matches value, slope and curvature at h = delta.

/// A relaxed log barrier with weight `mu` and relaxation `delta`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RelaxedBarrier {
    /// Weight.
    pub mu: f64,
    /// Relaxation: below this the barrier is quadratic.
    pub delta: f64,
}

impl RelaxedBarrier {
    /// Value B(h).
    #[inline]
    pub fn value(&self, h: f64) -> f64 {
        if h > self.delta {
            -self.mu * h.ln()
        } else {
            let z = (h - 2.0 * self.delta) / self.delta;
            self.mu * (0.5 * z * z - 0.5 - self.delta.ln())
        }
    }

    /// Value, first and second derivative (B, B', B'').
    #[inline]
    pub fn derivatives(&self, h: f64) -> (f64, f64, f64) {
        if h > self.delta {
            (-self.mu * h.ln(), -self.mu / h, self.mu / (h * h))
        } else {
            let d2 = self.delta * self.delta;
            (self.value(h), self.mu * (h - 2.0 * self.delta) / d2, self.mu / d2)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_extension_is_c2_at_delta_and_derivatives_are_exact() {
        let b = RelaxedBarrier { mu: 0.3, delta: 0.5 };
        let (d, e) = (b.delta, 1e-9);
        let (l, r) = (b.derivatives(d - e), b.derivatives(d + e));
        assert!((l.0 - r.0).abs() < 1e-8 && (l.1 - r.1).abs() < 1e-7 && (l.2 - r.2).abs() < 1e-6);
        for h in [-3.0, -0.1, 0.2, 0.5, 0.9, 4.0] {
            let (_, g, hh) = b.derivatives(h);
            let s = 1e-6;
            let fd1 = (b.value(h + s) - b.value(h - s)) / (2.0 * s);
            let s2 = 1e-4;
            let fd2 = (b.value(h + s2) - 2.0 * b.value(h) + b.value(h - s2)) / (s2 * s2);
            assert!((g - fd1).abs() < 1e-6, "{h}: {g} vs {fd1}");
            assert!((hh - fd2).abs() < 1e-3 * (1.0 + hh.abs()), "{h}: {hh} vs {fd2}");
        }
        assert!(b.value(-10.0).is_finite());
    }
}
