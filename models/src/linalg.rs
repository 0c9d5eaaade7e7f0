//! Small dense linear algebra over [`Real`], for the fixed sizes of this model. Pivoting decisions
//! are taken on the value part, so dual numbers propagate derivatives through the same solve.

use crate::real::Real;

/// Solve `a x = b` by Gaussian elimination with partial pivoting. `None` when `a` is singular
/// (a pivot below 1e-300 in magnitude) or the data are not finite.
pub fn solve<T: Real, const N: usize>(a: [[T; N]; N], b: [T; N]) -> Option<[T; N]> {
    solve_leading(a, b, N)
}

/// [`solve`] for the leading `n x n` block of `a` and the first `n` entries of `b` (the rest is
/// neither read nor changed): for systems whose size follows from a const parameter (the contact
/// KKT system of `NQ + 4` rows), kept in arrays of a fixed capacity. With `n = N` it is
/// [`solve`], operation for operation.
#[inline(always)]
pub fn solve_leading<T: Real, const N: usize>(mut a: [[T; N]; N], mut b: [T; N], n: usize) -> Option<[T; N]> {
    assert!(n <= N, "system of {n} rows in arrays of {N}");
    // `b` follows the elimination as it happens (no multipliers stored).
    eliminate(&mut a, n, |step| match step {
        Step::Swap { col, pivot } => b.swap(col, pivot),
        Step::Multiplier { col, row, m } => {
            let v = b[col];
            b[row] -= m * v;
        }
    })?;
    Some(back_substitute(&a, b, n))
}

/// One step of [`eliminate`], for the right-hand sides to follow.
enum Step<T> {
    /// Rows `col` and `pivot` were swapped.
    Swap { col: usize, pivot: usize },
    /// Row `row` lost `m` times row `col` (`m` non-zero).
    Multiplier { col: usize, row: usize, m: T },
}

/// Gaussian elimination with partial pivoting of `a` in place (its upper triangle is left),
/// reporting each row swap and each non-zero multiplier to `on_step` as it happens, so that
/// right-hand sides follow it ([`solve`]) or replay it ([`Lu::solve`]) with the same operations.
/// `None` when `a` is singular (a pivot below 1e-300 in magnitude) or not finite. Pivoting
/// decisions are taken on the value part.
#[inline(always)]
fn eliminate<T: Real, const N: usize>(a: &mut [[T; N]; N], n: usize, mut on_step: impl FnMut(Step<T>)) -> Option<()> {
    for col in 0..n {
        let mut pivot = col;
        let mut best = a[col][col].re().abs();
        for r in col + 1..n {
            let v = a[r][col].re().abs();
            if v > best {
                best = v;
                pivot = r;
            }
        }
        if !(best > 1e-300) || !best.is_finite() {
            return None;
        }
        a.swap(col, pivot);
        on_step(Step::Swap { col, pivot });
        let inv = T::cst(1.0) / a[col][col];
        for row in col + 1..n {
            let m = a[row][col] * inv;
            if m.re() == 0.0 {
                continue;
            }
            for c in col + 1..n {
                let v = a[col][c];
                a[row][c] -= m * v;
            }
            on_step(Step::Multiplier { col, row, m });
        }
    }
    Some(())
}

/// `x` with `u x = b`, `u` upper triangular.
#[inline(always)]
fn back_substitute<T: Real, const N: usize>(u: &[[T; N]; N], b: [T; N], n: usize) -> [T; N] {
    let mut x = b;
    for r in (0..n).rev() {
        let mut s = x[r];
        for c in r + 1..n {
            s -= u[r][c] * x[c];
        }
        x[r] = s / u[r][r];
    }
    x
}

/// A matrix eliminated once by [`eliminate`] and kept, so that any number of right-hand sides
/// is solved with the same operations (bit for bit [`solve`] of each system).
#[derive(Clone, Debug)]
pub struct Lu<T, const N: usize> {
    /// The eliminated matrix (upper triangle used).
    u: [[T; N]; N],
    /// The pivot row of each column.
    piv: [usize; N],
    /// `mult[col][r]`: the multiplier of row `r` at the elimination of column `col` (0: none).
    mult: [[T; N]; N],
}

impl<T: Real, const N: usize> Lu<T, N> {
    /// Factor `a`; `None` when it is singular (a pivot below 1e-300 in magnitude) or not finite.
    pub fn factor(mut a: [[T; N]; N]) -> Option<Self> {
        let mut piv = [0; N];
        let mut mult = [[T::zero(); N]; N];
        eliminate(&mut a, N, |step| match step {
            Step::Swap { col, pivot } => piv[col] = pivot,
            Step::Multiplier { col, row, m } => mult[col][row] = m,
        })?;
        Some(Lu { u: a, piv, mult })
    }

    /// Solve `a x = b` for the factored `a`.
    pub fn solve(&self, b: [T; N]) -> [T; N] {
        self.solve_columns(b.map(|v| [v])).map(|[v]| v)
    }

    /// Solve `a X = B` for `K` right-hand sides at once, `b[row][k]` the entry of column k:
    /// every column with the operations of [`solve`](Self::solve) (the same bits), the columns
    /// side by side (as vectors).
    pub fn solve_columns<const K: usize>(&self, mut b: [[T; K]; N]) -> [[T; K]; N] {
        for col in 0..N {
            b.swap(col, self.piv[col]);
            for r in col + 1..N {
                let m = self.mult[col][r];
                if m.re() == 0.0 {
                    continue;
                }
                let v = b[col];
                for (o, v) in b[r].iter_mut().zip(v) {
                    *o -= m * v;
                }
            }
        }
        // Back substitution, as `back_substitute` column by column.
        for r in (0..N).rev() {
            let mut s = b[r];
            for c in r + 1..N {
                let u = self.u[r][c];
                for (o, x) in s.iter_mut().zip(b[c]) {
                    *o -= u * x;
                }
            }
            let d = self.u[r][r];
            b[r] = s.map(|v| v / d);
        }
        b
    }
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

    #[test]
    fn one_factorization_solves_many_right_hand_sides() {
        let a = [[0.0, 2.0, 1.0], [1.0, 1.0, 0.0], [3.0, 0.0, 1.0]];
        let lu = Lu::factor(a).unwrap();
        for b in [[5.0, 3.0, 7.0], [1.0, 0.0, 0.0], [-2.0, 4.5, 1e3]] {
            let x = lu.solve(b);
            for (r, row) in a.iter().enumerate() {
                let lhs: f64 = row.iter().zip(&x).map(|(a, b)| a * b).sum();
                assert!((lhs - b[r]).abs() < 1e-10 * (1.0 + b[r].abs()), "{lhs} vs {}", b[r]);
            }
        }
        assert!(Lu::factor([[1.0, 2.0], [2.0, 4.0]]).is_none());
    }
}
