//! Small dense linear algebra over [`Real`], for the fixed sizes of this model. Pivoting decisions
//! are taken on the value part, so dual numbers propagate derivatives through the same solve.

use crate::real::Real;

/// Solve `a x = b` by Gaussian elimination with partial pivoting. `None` when `a` is singular
/// (a pivot below 1e-300 in magnitude) or the data are not finite.
pub fn solve<T: Real, const N: usize>(mut a: [[T; N]; N], mut b: [T; N]) -> Option<[T; N]> {
    for col in 0..N {
        let mut piv = col;
        let mut best = a[col][col].re().abs();
        for r in col + 1..N {
            let v = a[r][col].re().abs();
            if v > best {
                best = v;
                piv = r;
            }
        }
        if !(best > 1e-300) || !best.is_finite() {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        let inv = T::cst(1.0) / a[col][col];
        for r in col + 1..N {
            let m = a[r][col] * inv;
            if m.re() == 0.0 {
                continue;
            }
            for c in col + 1..N {
                let v = a[col][c];
                a[r][c] -= m * v;
            }
            let v = b[col];
            b[r] -= m * v;
        }
    }
    let mut x = b;
    for r in (0..N).rev() {
        let mut s = x[r];
        for c in r + 1..N {
            s -= a[r][c] * x[c];
        }
        x[r] = s / a[r][r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_pivoting_system_and_rejects_singular() {
        let a = [[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]];
        let x = solve(a, [5.0, 3.0, 7.0]).unwrap();
        for (r, row) in a.iter().enumerate() {
            let lhs: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
            assert!((lhs - [5.0, 3.0, 7.0][r]).abs() < 1e-12);
        }
        assert!(solve([[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0]).is_none());
        assert!(solve([[f64::NAN, 0.0], [0.0, 1.0]], [1.0, 1.0]).is_none());
    }
}
