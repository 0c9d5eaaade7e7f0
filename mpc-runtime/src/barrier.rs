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
        let (d1, d2) = self.slopes(h);
        (self.value(h), d1, d2)
    }

    /// First and second derivative (B', B'').
    #[inline]
    pub fn slopes(&self, h: f64) -> (f64, f64) {
        if h > self.delta {
            (-self.mu / h, self.mu / (h * h))
        } else {
            let d2 = self.delta * self.delta;
            (self.mu * (h - 2.0 * self.delta) / d2, self.mu / d2)
        }
    }
}

/// The summed values of one [`RelaxedBarrier`] over several constraints with one logarithm: the
/// logarithmic branches' `-mu sum ln h_i` as `-mu ln prod h_i` (the product folded into a
/// logarithm before it can leave the normal range), the quadratic branches summed as they come.
/// Equal to the sum of [`RelaxedBarrier::value`]s up to rounding; a logarithm costs some 70
/// instructions, a product one.
#[derive(Clone, Copy, Debug)]
pub struct BarrierSum {
    barrier: RelaxedBarrier,
    /// Product of the logarithmic branches' `h` not yet folded.
    prod: f64,
    /// Sum of the folded logarithms.
    logs: f64,
    /// Sum of the quadratic branches' values.
    quadratic: f64,
}

impl BarrierSum {
    /// Products beyond this are folded into a logarithm (far inside the normal range, so that
    /// one more factor within it cannot overflow or underflow).
    const FOLD: f64 = 1e100;

    /// No constraints yet.
    #[inline]
    pub fn new(barrier: RelaxedBarrier) -> Self {
        BarrierSum { barrier, prod: 1.0, logs: 0.0, quadratic: 0.0 }
    }

    /// Add `B(h)` and return its derivatives (B', B'').
    #[inline]
    pub fn add(&mut self, h: f64) -> (f64, f64) {
        let b = &self.barrier;
        if h > b.delta {
            // The product stays within [1/FOLD, FOLD]; a factor that would take it out (or that
            // is itself beyond any range: the product may then overflow, and is not used) is
            // folded with it into the logarithms.
            let p = self.prod * h;
            if p < Self::FOLD && p > 1.0 / Self::FOLD {
                self.prod = p;
            } else {
                self.logs += self.prod.ln() + h.ln();
                self.prod = 1.0;
            }
        } else {
            self.quadratic += b.value(h);
        }
        b.slopes(h)
    }

    /// The sum of the values added.
    #[inline]
    pub fn value(&self) -> f64 {
        let ln = if self.prod == 1.0 { self.logs } else { self.logs + self.prod.ln() };
        self.quadratic - self.barrier.mu * ln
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

    /// One logarithm of a product gives the sum of the values, for every branch and for
    /// products far outside the normal range.
    #[test]
    fn the_summed_values_are_the_sum_of_the_values() {
        let b = RelaxedBarrier { mu: 0.3, delta: 0.5 };
        let sets: [&[f64]; 4] = [
            &[-3.0, -0.1, 0.2, 0.5, 0.9, 4.0],
            &[1e-80, 1e-90, 1e-70, 3.0, 1e-60],
            &[1e120, 1e90, 1e95, 1e-3, 7.0, 1e200, 1e-150],
            &[2.0; 40],
        ];
        for hs in sets {
            let b = if hs[0] > 0.0 && hs[0] < 1e-10 { RelaxedBarrier { delta: 1e-200, ..b } } else { b };
            let mut sum = BarrierSum::new(b);
            let mut direct = 0.0;
            for &h in hs {
                let (d1, d2) = sum.add(h);
                let (v, e1, e2) = b.derivatives(h);
                assert_eq!((d1, d2), (e1, e2));
                direct += v;
            }
            assert!(
                (sum.value() - direct).abs() <= 1e-13 * (1.0 + direct.abs()),
                "{hs:?}: {} vs {direct}",
                sum.value()
            );
        }
        assert_eq!(BarrierSum::new(b).value(), 0.0);
    }
}
