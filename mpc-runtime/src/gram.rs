//! The Gauss-Newton products of a stage's quadratic model (eq. 17 and the barriers of eq. 22):
//! `C = sum_k a_k b_k'` over stacked rows `a_k` (M entries) and `b_k` (N entries), C stored by
//! columns (`c[j] = sum_k b_k[j] a_k`). With `a = b` the rows scaled by the square roots of their
//! weights this is `J' W J` (Q, R), with the input and state parts of the same rows `J_u' W J_x`
//! (S). The shapes are the stage's: rows of 10 (the state along `SEEDED_STATES`) or 8 (the
//! input) entries, 10 or 8 columns, for AMBER-3M; rows of other lengths (other leg lengths)
//! take the plain form.
//!
//! Every entry is accumulated over `k` in order, one fused (AVX2 + FMA) or unfused (portable)
//! multiply-add per row, from zero or from C's entries: so `a = b` gives an exactly symmetric C
//! (entry `(i, j)` takes the products of `(j, i)` in the same order).

/// A flavour of the products: [`Portable`] everywhere, [`Avx2Fma`] in code compiled with AVX2
/// and FMA.
pub trait Gram {
    /// `c = sum_k a[k] b[k]'` (or `c += ...` when `add`); `a` and `b` have the same length.
    #[inline(always)]
    fn gram<const M: usize, const N: usize>(c: &mut [[f64; M]; N], a: &[[f64; M]], b: &[[f64; N]], add: bool) {
        Self::gram_into(c, &core::array::from_fn(|j| j), a, b, add)
    }

    /// [`gram`](Self::gram) with column j of the product stored as column `cols[j]` of `c` (a
    /// block of a larger matrix: S's seeded columns; the other columns are not touched).
    fn gram_into<const M: usize, const N: usize, const NC: usize>(
        c: &mut [[f64; M]; NC],
        cols: &[usize; N],
        a: &[[f64; M]],
        b: &[[f64; N]],
        add: bool,
    );
}

/// The plain form: entry by entry, unfused.
pub struct Portable;

impl Gram for Portable {
    #[inline(always)]
    fn gram_into<const M: usize, const N: usize, const NC: usize>(
        c: &mut [[f64; M]; NC],
        cols: &[usize; N],
        a: &[[f64; M]],
        b: &[[f64; N]],
        add: bool,
    ) {
        assert_eq!(a.len(), b.len(), "as many rows on both sides");
        for (j, &cj) in cols.iter().enumerate() {
            let col = &mut c[cj];
            let mut acc = if add { *col } else { [0.0; M] };
            for (ak, bk) in a.iter().zip(b) {
                for (o, v) in acc.iter_mut().zip(ak) {
                    *o += v * bk[j];
                }
            }
            *col = acc;
        }
    }
}

/// AVX2 + FMA: the row `a_k` in 4-lane chunks (10 entries: two and a 2-lane one; 8: two), its
/// products with three (10 rows) or four (8 rows) entries of `b_k` at a time in registers over
/// all k, with no masking. Only for code compiled with `avx2,fma` on a CPU that has them (the
/// callers' `#[target_feature]` functions, selected at run time).
#[cfg(target_arch = "x86_64")]
pub struct Avx2Fma;

#[cfg(target_arch = "x86_64")]
impl Gram for Avx2Fma {
    #[inline(always)]
    fn gram_into<const M: usize, const N: usize, const NC: usize>(
        c: &mut [[f64; M]; NC],
        cols: &[usize; N],
        a: &[[f64; M]],
        b: &[[f64; N]],
        add: bool,
    ) {
        if M != 8 && M != 10 {
            // Rows of other lengths (robots of other leg lengths): the plain form.
            return Portable::gram_into(c, cols, a, b, add);
        }
        assert_eq!(a.len(), b.len(), "as many rows on both sides");
        assert!(cols.iter().all(|&cj| cj < NC), "the columns are within c");
        // The stage's row counts (8 state-input rows; 12, 14 or 16 with a state part: the feet's
        // velocities, positions of the swing feet, accelerations, torques) get the loop over the
        // rows unrolled (a constant count; its loop overhead is about as large as the products).
        match a.len() {
            8 => Self::gram_rows::<M, N, NC, 8>(c, cols, a, b, add),
            12 => Self::gram_rows::<M, N, NC, 12>(c, cols, a, b, add),
            14 => Self::gram_rows::<M, N, NC, 14>(c, cols, a, b, add),
            16 => Self::gram_rows::<M, N, NC, 16>(c, cols, a, b, add),
            _ => Self::gram_rows::<M, N, NC, 0>(c, cols, a, b, add),
        }
    }
}

#[cfg(target_arch = "x86_64")]
impl Avx2Fma {
    /// [`Gram::gram`] over `K` rows (`a.len()` when `K` is 0).
    #[inline(always)]
    fn gram_rows<const M: usize, const N: usize, const NC: usize, const K: usize>(
        c: &mut [[f64; M]; NC],
        cols: &[usize; N],
        a: &[[f64; M]],
        b: &[[f64; N]],
        add: bool,
    ) {
        // SAFETY: reached only from code compiled with avx2+fma, on a CPU that has them (the
        // type's contract); the blocks stay within the N columns (`j + JB <= N`) and `cols` within c (asserted), the rows
        // within the slices (`K == a.len() == b.len()` when K is not 0).
        unsafe {
            let mut j = 0;
            if M == 10 {
                while j + 3 <= N {
                    avx2::block::<M, N, NC, 3, K>(c, cols, a, b, j, add);
                    j += 3;
                }
            } else {
                while j + 4 <= N {
                    avx2::block::<M, N, NC, 4, K>(c, cols, a, b, j, add);
                    j += 4;
                }
                if j + 2 <= N {
                    avx2::block::<M, N, NC, 2, K>(c, cols, a, b, j, add);
                    j += 2;
                }
            }
            while j < N {
                avx2::block::<M, N, NC, 1, K>(c, cols, a, b, j, add);
                j += 1;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use core::arch::x86_64::*;

    /// Columns `j..j + JB` of `c (+)= sum_k a_k b_k'`, `M` = 8 or 10 (two 4-lane chunks and, for
    /// 10, a 2-lane one), over the first `K` rows (a constant count: unrolled), all if `K` is 0.
    /// Inlined where the compiler finds it pays (a hint, not forced): as a call of its own for
    /// every block the reduction cost 360 instructions per stage more (callgrind, the Table I
    /// workload, 3,086 against 2,733 per stage).
    #[inline]
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn block<const M: usize, const N: usize, const NC: usize, const JB: usize, const K: usize>(
        c: &mut [[f64; M]; NC],
        cols: &[usize; N],
        a: &[[f64; M]],
        b: &[[f64; N]],
        j: usize,
        add: bool,
    ) {
        // Rows of 8 or 10 entries only (`gram_into` sends the others to the plain form).
        debug_assert!(M == 8 || M == 10, "rows of 8 or 10 entries");
        let tail = M == 10;
        let mut x0 = [_mm256_setzero_pd(); JB];
        let mut x1 = [_mm256_setzero_pd(); JB];
        let mut x2 = [_mm_setzero_pd(); JB];
        if add {
            for jj in 0..JB {
                let p = c.get_unchecked(cols[j + jj]).as_ptr();
                x0[jj] = _mm256_loadu_pd(p);
                x1[jj] = _mm256_loadu_pd(p.add(4));
                if tail {
                    x2[jj] = _mm_loadu_pd(p.add(8));
                }
            }
        }
        let n = if K == 0 { a.len() } else { K };
        for k in 0..n {
            let (ak, bk) = (a.get_unchecked(k), b.get_unchecked(k));
            let p = ak.as_ptr();
            let a0 = _mm256_loadu_pd(p);
            let a1 = _mm256_loadu_pd(p.add(4));
            let a2 = if tail { _mm_loadu_pd(p.add(8)) } else { _mm_setzero_pd() };
            for jj in 0..JB {
                let s = _mm256_broadcast_sd(&bk[j + jj]);
                x0[jj] = _mm256_fmadd_pd(a0, s, x0[jj]);
                x1[jj] = _mm256_fmadd_pd(a1, s, x1[jj]);
                if tail {
                    x2[jj] = _mm_fmadd_pd(a2, _mm256_castpd256_pd128(s), x2[jj]);
                }
            }
        }
        for jj in 0..JB {
            let p = c.get_unchecked_mut(cols[j + jj]).as_mut_ptr();
            _mm256_storeu_pd(p, x0[jj]);
            _mm256_storeu_pd(p.add(4), x1[jj]);
            if tail {
                _mm_storeu_pd(p.add(8), x2[jj]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbers(seed: u64) -> impl FnMut() -> f64 {
        let mut rng = models::sampling::Rng::new(seed);
        move || rng.range(-1.0, 1.0)
    }

    /// Every shape the stage uses (and 0 to 17 rows, from zero and added to C), against the
    /// sums written out: the portable form bit for bit (the same operations in the same order),
    /// the AVX2 + FMA form (when the CPU has it) to 1e-15 of the sum of the products' sizes;
    /// `a = b` exactly symmetric in both.
    fn check<const M: usize, const N: usize>(seed: u64) {
        let mut rnd = numbers(seed);
        for n in 0..18 {
            let a: Vec<[f64; M]> = (0..n).map(|_| core::array::from_fn(|_| rnd())).collect();
            let b: Vec<[f64; N]> = (0..n).map(|_| core::array::from_fn(|_| rnd())).collect();
            let c0: [[f64; M]; N] = core::array::from_fn(|_| core::array::from_fn(|_| rnd()));
            for add in [false, true] {
                let (mut exact, mut size) = ([[0.0; M]; N], [[0.0; M]; N]);
                for j in 0..N {
                    for i in 0..M {
                        let mut s = if add { c0[j][i] } else { 0.0 };
                        let mut m = s.abs();
                        for k in 0..n {
                            s += a[k][i] * b[k][j];
                            m += (a[k][i] * b[k][j]).abs();
                        }
                        (exact[j][i], size[j][i]) = (s, m);
                    }
                }
                let mut c = c0;
                Portable::gram(&mut c, &a, &b, add);
                assert_eq!(c, exact, "portable, {M} x {N}, {n} rows, add {add}");
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    #[target_feature(enable = "avx2,fma")]
                    unsafe fn run<const M: usize, const N: usize>(
                        c: &mut [[f64; M]; N],
                        a: &[[f64; M]],
                        b: &[[f64; N]],
                        add: bool,
                    ) {
                        Avx2Fma::gram(c, a, b, add)
                    }
                    let mut c = c0;
                    // SAFETY: the CPU has AVX2 and FMA (checked just above).
                    unsafe { run(&mut c, &a, &b, add) };
                    for j in 0..N {
                        for i in 0..M {
                            let e = (c[j][i] - exact[j][i]).abs();
                            assert!(e <= 1e-15 * size[j][i], "AVX2, {M} x {N}, {n} rows, ({i}, {j}): {e:e}");
                        }
                    }
                }
            }
            if M == N {
                let a2: Vec<[f64; N]> = a.iter().map(|r| core::array::from_fn(|i| r[i])).collect();
                let mut c = [[0.0; N]; N];
                Portable::gram(&mut c, &a2, &a2, false);
                assert!((0..N).all(|j| (0..N).all(|i| c[j][i] == c[i][j])), "portable symmetric");
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    #[target_feature(enable = "avx2,fma")]
                    unsafe fn run<const N: usize>(c: &mut [[f64; N]; N], a: &[[f64; N]]) {
                        Avx2Fma::gram(c, a, a, false)
                    }
                    // SAFETY: the CPU has AVX2 and FMA (checked just above).
                    unsafe { run(&mut c, &a2) };
                    assert!((0..N).all(|j| (0..N).all(|i| c[j][i] == c[i][j])), "AVX2 symmetric");
                }
            }
        }
    }

    /// Stored into mapped columns of a larger matrix (S's seeded columns), the products are the
    /// unmapped ones' bits, the other columns untouched, at every level.
    #[test]
    fn mapped_columns_hold_the_products() {
        let mut rnd = numbers(9);
        let cols = models::derivatives::SEEDED_STATES;
        for n in [0, 3, 8, 11] {
            let a: Vec<[f64; 8]> = (0..n).map(|_| core::array::from_fn(|_| rnd())).collect();
            let b: Vec<[f64; 10]> = (0..n).map(|_| core::array::from_fn(|_| rnd())).collect();
            let c0: [[f64; 8]; 14] = core::array::from_fn(|_| core::array::from_fn(|_| rnd()));
            for add in [false, true] {
                let mut plain: [[f64; 8]; 10] = core::array::from_fn(|j| c0[cols[j]]);
                let mut mapped = c0;
                Portable::gram(&mut plain, &a, &b, add);
                Portable::gram_into(&mut mapped, &cols, &a, &b, add);
                let mut expect = c0;
                for (j, &cj) in cols.iter().enumerate() {
                    expect[cj] = plain[j];
                }
                assert_eq!(mapped, expect, "portable, {n} rows, add {add}");
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    #[target_feature(enable = "avx2,fma")]
                    unsafe fn run(
                        plain: &mut [[f64; 8]; 10],
                        mapped: &mut [[f64; 8]; 14],
                        cols: &[usize; 10],
                        a: &[[f64; 8]],
                        b: &[[f64; 10]],
                        add: bool,
                    ) {
                        Avx2Fma::gram(plain, a, b, add);
                        Avx2Fma::gram_into(mapped, cols, a, b, add);
                    }
                    let mut plain: [[f64; 8]; 10] = core::array::from_fn(|j| c0[cols[j]]);
                    let mut mapped = c0;
                    // SAFETY: the CPU has AVX2 and FMA (checked just above).
                    unsafe { run(&mut plain, &mut mapped, &cols, &a, &b, add) };
                    let mut expect = c0;
                    for (j, &cj) in cols.iter().enumerate() {
                        expect[cj] = plain[j];
                    }
                    assert_eq!(mapped, expect, "AVX2, {n} rows, add {add}");
                }
            }
        }
    }

    #[test]
    fn the_products_are_the_sums_written_out() {
        check::<10, 10>(1);
        check::<8, 10>(2);
        check::<8, 8>(3);
        check::<10, 8>(4);
    }
}
