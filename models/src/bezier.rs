//! Bezier polynomials in Bernstein form: the desired outputs `y_d(s)` of the HZD virtual
//! constraints (eq. 10), evaluated by gait synthesis, the MPC reference and the driver — one
//! implementation for all of them.
//!
//! A Bezier polynomial of degree `M` with coefficients `alpha_0 .. alpha_M` is
//! `B(s) = sum_i alpha_i C(M, i) s^i (1 - s)^(M - i)`; `B(0) = alpha_0`, `B(1) = alpha_M`,
//! `B'(0) = M (alpha_1 - alpha_0)`, `B'(1) = M (alpha_M - alpha_{M-1})`. The functions are generic
//! over [`Real`] (values and exact derivatives with respect to `s` and the coefficients by the
//! dual numbers of this crate), take the coefficients as a slice (degree = `len - 1`, at most
//! [`MAX_DEGREE`]) and allocate nothing. Outside `[0, 1]` the polynomial is simply extended.

use crate::real::Real;

/// Largest supported degree.
pub const MAX_DEGREE: usize = 15;

/// Binomial coefficient C(n, k) as f64 (exact for the degrees used here).
#[inline]
pub fn binomial(n: usize, k: usize) -> f64 {
    if k > n {
        return 0.0;
    }
    let k = k.min(n - k);
    let mut c = 1.0;
    for i in 0..k {
        c = c * (n - i) as f64 / (i + 1) as f64;
    }
    c
}

/// The Bernstein basis of degree `n` at `s` into `out[..=n]`.
#[inline]
pub fn bernstein<T: Real>(n: usize, s: T, out: &mut [T]) {
    assert!(n <= MAX_DEGREE && out.len() > n, "Bezier degree {n} unsupported or output too short");
    let one_minus = T::cst(1.0) - s;
    // s^i and (1-s)^(n-i) by running products.
    let mut sp = [T::cst(1.0); MAX_DEGREE + 1];
    let mut cp = [T::cst(1.0); MAX_DEGREE + 1];
    for i in 1..=n {
        sp[i] = sp[i - 1] * s;
        cp[i] = cp[i - 1] * one_minus;
    }
    for i in 0..=n {
        out[i] = sp[i] * cp[n - i] * binomial(n, i);
    }
}

/// `d^k b_{i,n}(s)` of the Bernstein basis of degree `n`, `k = 0..=3`, as `out[i][k]` (the gait
/// optimiser's exact Hessians of the virtual constraints).
pub fn bernstein_derivatives(n: usize, s: f64) -> [[f64; 4]; MAX_DEGREE + 1] {
    let mut out = [[0.0; 4]; MAX_DEGREE + 1];
    for k in 0..=n.min(3) {
        // d^k b_{i,n} = n! / (n - k)! sum_j (-1)^(k - j) C(k, j) b_{i - j, n - k}.
        let p = n - k;
        let mut basis = [0.0; MAX_DEGREE + 1];
        bernstein(p, s, &mut basis);
        let falling: f64 = (p + 1..=n).map(|v| v as f64).product();
        for (i, o) in out.iter_mut().enumerate().take(n + 1) {
            let mut v = 0.0;
            for jj in 0..=k.min(i) {
                if i - jj <= p {
                    let sign = if (k - jj) % 2 == 0 { 1.0 } else { -1.0 };
                    v += sign * binomial(k, jj) * basis[i - jj];
                }
            }
            o[k] = falling * v;
        }
    }
    out
}

/// `sum_i c_i b_{i,n}(s)` for `n = c.len() - 1` (empty: zero).
#[inline]
fn combine<T: Real>(c: &[T], s: T) -> T {
    if c.is_empty() {
        return T::zero();
    }
    let n = c.len() - 1;
    let mut b = [T::zero(); MAX_DEGREE + 1];
    bernstein(n, s, &mut b);
    let mut v = T::zero();
    for i in 0..=n {
        v += c[i] * b[i];
    }
    v
}

/// Value `B(s)`.
#[inline]
pub fn value<T: Real>(alpha: &[T], s: T) -> T {
    assert!(!alpha.is_empty() && alpha.len() <= MAX_DEGREE + 1, "Bezier needs 1..={} coefficients", MAX_DEGREE + 1);
    combine(alpha, s)
}

/// First derivative `dB/ds`.
#[inline]
pub fn derivative<T: Real>(alpha: &[T], s: T) -> T {
    assert!(!alpha.is_empty() && alpha.len() <= MAX_DEGREE + 1, "Bezier needs 1..={} coefficients", MAX_DEGREE + 1);
    let m = alpha.len() - 1;
    if m == 0 {
        return T::zero();
    }
    let mut d = [T::zero(); MAX_DEGREE];
    for i in 0..m {
        d[i] = (alpha[i + 1] - alpha[i]) * m as f64;
    }
    combine(&d[..m], s)
}

/// Second derivative `d2B/ds2`.
#[inline]
pub fn second_derivative<T: Real>(alpha: &[T], s: T) -> T {
    assert!(!alpha.is_empty() && alpha.len() <= MAX_DEGREE + 1, "Bezier needs 1..={} coefficients", MAX_DEGREE + 1);
    let m = alpha.len() - 1;
    if m < 2 {
        return T::zero();
    }
    let mut d = [T::zero(); MAX_DEGREE];
    for i in 0..m - 1 {
        d[i] = (alpha[i + 2] - alpha[i + 1] * 2.0 + alpha[i]) * (m * (m - 1)) as f64;
    }
    combine(&d[..m - 1], s)
}

/// Value, first and second derivative together.
#[inline]
pub fn eval<T: Real>(alpha: &[T], s: T) -> (T, T, T) {
    (value(alpha, s), derivative(alpha, s), second_derivative(alpha, s))
}

/// Least-squares Bezier fit of degree `degree` to samples `(s_k, y_k)` (normal equations, solved
/// by Gaussian elimination; needs at least `degree + 1` distinct sample abscissae). Offline use
/// (initial guesses, resampling); allocates.
pub fn fit(degree: usize, s: &[f64], y: &[f64]) -> Option<Vec<f64>> {
    assert_eq!(s.len(), y.len(), "Bezier fit: as many abscissae as values");
    if degree > MAX_DEGREE || s.len() <= degree {
        return None;
    }
    let n = degree + 1;
    let mut ata = vec![vec![0.0; n]; n];
    let mut aty = vec![0.0; n];
    let mut b = [0.0; MAX_DEGREE + 1];
    for (&sk, &yk) in s.iter().zip(y) {
        bernstein(degree, sk, &mut b);
        for i in 0..n {
            aty[i] += b[i] * yk;
            for j in 0..n {
                ata[i][j] += b[i] * b[j];
            }
        }
    }
    // Gaussian elimination with partial pivoting.
    for col in 0..n {
        let piv = (col..n).max_by(|&a, &b| ata[a][col].abs().total_cmp(&ata[b][col].abs()))?;
        if !(ata[piv][col].abs() > 1e-14) {
            return None;
        }
        ata.swap(col, piv);
        aty.swap(col, piv);
        for r in col + 1..n {
            let m = ata[r][col] / ata[col][col];
            for c in col..n {
                ata[r][c] -= m * ata[col][c];
            }
            aty[r] -= m * aty[col];
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let mut v = aty[r];
        for c in r + 1..n {
            v -= ata[r][c] * x[c];
        }
        x[r] = v / ata[r][r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dual::Dual;

    #[test]
    fn basis_derivatives_combine_into_the_polynomial_derivatives() {
        let alpha = [0.3, -0.2, 0.9, 0.1, 0.5, -0.4];
        for s in [0.0, 0.17, 0.5, 0.93, 1.0] {
            let d = bernstein_derivatives(alpha.len() - 1, s);
            let comb = |k: usize| alpha.iter().enumerate().map(|(i, a)| a * d[i][k]).sum::<f64>();
            let (v, dv, ddv) = eval(&alpha, s);
            for (got, want) in [(comb(0), v), (comb(1), dv), (comb(2), ddv)] {
                assert!((got - want).abs() < 1e-12, "s {s}: {got} vs {want}");
            }
        }
    }

    #[test]
    fn endpoints_and_derivatives_match_finite_differences() {
        let a = [0.3, -0.2, 0.9, 0.1, 0.5, -0.4];
        assert!((value(&a, 0.0) - a[0]).abs() < 1e-15);
        assert!((value(&a, 1.0) - a[5]).abs() < 1e-15);
        assert!((derivative(&a, 0.0) - 5.0 * (a[1] - a[0])).abs() < 1e-13);
        assert!((derivative(&a, 1.0) - 5.0 * (a[5] - a[4])).abs() < 1e-13);
        for &s in &[-0.1, 0.0, 0.27, 0.5, 0.81, 1.0, 1.1] {
            let h = 1e-5;
            let fd1 = (value(&a, s + h) - value(&a, s - h)) / (2.0 * h);
            let fd2 = (derivative(&a, s + h) - derivative(&a, s - h)) / (2.0 * h);
            assert!((derivative(&a, s) - fd1).abs() < 1e-8, "d/ds at {s}");
            assert!((second_derivative(&a, s) - fd2).abs() < 1e-7, "d2/ds2 at {s}");
            // The same code over dual numbers gives d/ds exactly.
            let d = value(&a.map(Dual::<1>::constant), Dual::variable(s, 0));
            assert!((d.eps[0] - derivative(&a, s)).abs() < 1e-12);
        }
        // Partition of unity, and a polynomial of lower degree is reproduced by the fit.
        let mut b = [0.0; 6];
        bernstein(5, 0.37, &mut b);
        assert!((b.iter().sum::<f64>() - 1.0).abs() < 1e-14);
        let ss: Vec<f64> = (0..20).map(|k| k as f64 / 19.0).collect();
        let ys: Vec<f64> = ss.iter().map(|&s| value(&a, s)).collect();
        let fitted = fit(5, &ss, &ys).unwrap();
        for i in 0..6 {
            assert!((fitted[i] - a[i]).abs() < 1e-9);
        }
        assert!(fit(5, &ss[..4], &ys[..4]).is_none());
    }
}
