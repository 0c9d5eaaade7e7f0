//! Small dense kernels on column-major fixed-size arrays (`Mat<R, C>` = `C`
//! columns of `R` rows, the layout of nalgebra's `ArrayStorage`).
//!
//! Everything is `#[inline(always)]` with compile-time sizes so that LLVM
//! unrolls and vectorizes it inside the caller, which is compiled once per
//! instruction set (see `riccati`); `F: Isa` selects fused multiply-add.

use core::ops::Range;

/// Column-major `R x C` matrix: `m[j][i]` is entry `(i, j)`.
pub type Mat<const R: usize, const C: usize> = [[f64; R]; C];

/// Instruction-set flavour of the kernels: fused multiply-add or not, and the
/// matrix-product microkernel.
pub trait Isa {
    /// `a * b + c`.
    fn madd(a: f64, b: f64, c: f64) -> f64;

    /// `c = a * b` (or `c += a * b` when `accumulate`), `a: M x K`, `b: K x N`.
    #[inline(always)]
    fn gemm<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        a: &Mat<M, K>,
        b: &Mat<K, N>,
        accumulate: bool,
    ) {
        Self::gemm_sub::<M, K, N>(c, a, b, 0..K, 0..N, accumulate)
    }

    /// Columns `cols` of `c = a * b` (or `c += a * b`) over the inner indices `ks` only (the
    /// columns `ks` of `a`, the rows `ks` of `b`); the other columns of `c` are not touched.
    fn gemm_sub<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        a: &Mat<M, K>,
        b: &Mat<K, N>,
        ks: Range<usize>,
        cols: Range<usize>,
        accumulate: bool,
    );

    /// Columns `cols` of `c = c0 + a * b` over the inner indices `ks` (the other columns of `c`
    /// are not touched): the accumulating product that starts from `c0` instead of a copy of it.
    #[inline(always)]
    fn gemm_sub_from<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        c0: &Mat<M, N>,
        a: &Mat<M, K>,
        b: &Mat<K, N>,
        ks: Range<usize>,
        cols: Range<usize>,
    ) {
        c[cols.clone()].copy_from_slice(&c0[cols.clone()]);
        Self::gemm_sub::<M, K, N>(c, a, b, ks, cols, true)
    }

    /// `y += a x` on a column of `M` rows.
    #[inline(always)]
    fn axpy<const M: usize>(y: &mut [f64; M], a: f64, x: &[f64; M]) {
        axpy_scalar::<Self, M>(y, a, x)
    }

    /// Replace a square matrix by its symmetric part `(a + a') / 2`.
    #[inline(always)]
    fn symmetrize<const M: usize>(a: &mut Mat<M, M>) {
        symmetrize(a)
    }

    /// `t = a'`.
    #[inline(always)]
    fn transpose_into<const M: usize, const N: usize>(a: &Mat<M, N>, t: &mut Mat<N, M>) {
        *t = transpose(a)
    }

    /// The rows `rows` of `a` as the columns `rows` of `t` (`t[r][c] = a[c][r]`). The columns of
    /// `t` after `rows.end` may be overwritten (in part, with the rows of `a` after it), up to the next
    /// multiple of four rows from `rows.start`; the others are not touched.
    #[inline(always)]
    fn transpose_rows_into<const M: usize, const N: usize>(a: &Mat<M, N>, rows: Range<usize>, t: &mut Mat<N, M>) {
        transpose_rows(a, rows, t)
    }

    /// `c = a * bt'` (or `c += a * bt'`), `a: M x K`, `bt: N x K`.
    #[inline(always)]
    fn gemm_nt<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        a: &Mat<M, K>,
        bt: &Mat<N, K>,
        accumulate: bool,
    ) {
        Self::gemm_nt_sub::<M, K, N>(c, a, bt, 0..K, accumulate)
    }

    /// Columns `cols` of `c = a * b` (or `c += a * b`) over the inner indices listed in `ks`
    /// (each below `K`), as [`gemm_sub`](Self::gemm_sub) over a range: for operands whose zero
    /// rows of `b` are not contiguous (the projection of stages with unit equality rows).
    #[inline(always)]
    fn gemm_idx<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        a: &Mat<M, K>,
        b: &Mat<K, N>,
        ks: &[usize],
        cols: Range<usize>,
        accumulate: bool,
    ) {
        gemm_portable::<Self, M, K, N, false, _>(c, a, b.as_ptr().cast(), ks.iter().copied(), cols, accumulate)
    }

    /// `c (+)= a * bt'` over the inner indices `ks` only (the columns `ks` of `a` and `bt`).
    fn gemm_nt_sub<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        a: &Mat<M, K>,
        bt: &Mat<N, K>,
        ks: Range<usize>,
        accumulate: bool,
    );

    /// `c = c0 + a1 bt1' + a2 bt2'` over the inner indices `ks1` of the first product, then `ks2`
    /// of the second (`c0` `None`: `c` itself): two accumulating
    /// [`gemm_nt_sub`](Self::gemm_nt_sub) products in one pass over `c` (the same sums in the
    /// same order, so the bits of the two calls).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn gemm_nt2_from<const M: usize, const K1: usize, const K2: usize, const N: usize>(
        c: &mut Mat<M, N>,
        c0: Option<&Mat<M, N>>,
        (a1, bt1, ks1): (&Mat<M, K1>, &Mat<N, K1>, Range<usize>),
        (a2, bt2, ks2): (&Mat<M, K2>, &Mat<N, K2>, Range<usize>),
    ) {
        gemm_nt2_two_pass::<Self, M, K1, K2, N>(c, c0, (a1, bt1, ks1), (a2, bt2, ks2))
    }
}

/// [`Isa::gemm_nt2_from`] as two [`Isa::gemm_nt_sub`] calls.
#[inline(always)]
pub(crate) fn gemm_nt2_two_pass<F: Isa + ?Sized, const M: usize, const K1: usize, const K2: usize, const N: usize>(
    c: &mut Mat<M, N>,
    c0: Option<&Mat<M, N>>,
    (a1, bt1, ks1): (&Mat<M, K1>, &Mat<N, K1>, Range<usize>),
    (a2, bt2, ks2): (&Mat<M, K2>, &Mat<N, K2>, Range<usize>),
) {
    if let Some(c0) = c0 {
        *c = *c0;
    }
    F::gemm_nt_sub::<M, K1, N>(c, a1, bt1, ks1, true);
    F::gemm_nt_sub::<M, K2, N>(c, a2, bt2, ks2, true);
}

/// Baseline target (SSE2 on x86-64, anything elsewhere): separate multiply
/// and add, auto-vectorized portable kernels.
pub struct Baseline;

impl Isa for Baseline {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }

    #[inline(always)]
    fn gemm_sub<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        a: &Mat<M, K>,
        b: &Mat<K, N>,
        ks: Range<usize>,
        cols: Range<usize>,
        accumulate: bool,
    ) {
        gemm_portable::<Self, M, K, N, false, _>(c, a, b.as_ptr().cast(), ks, cols, accumulate)
    }

    #[inline(always)]
    fn gemm_nt_sub<const M: usize, const K: usize, const N: usize>(
        c: &mut Mat<M, N>,
        a: &Mat<M, K>,
        bt: &Mat<N, K>,
        ks: Range<usize>,
        accumulate: bool,
    ) {
        gemm_portable::<Self, M, K, N, true, _>(c, a, bt.as_ptr().cast(), ks, 0..N, accumulate)
    }
}

/// The inner indices of a product: a range, or the entries of a list.
pub(crate) trait InnerIdx: Iterator<Item = usize> + Clone {
    /// Whether every index is below `k` (the kernels' bounds check).
    fn below(&self, k: usize) -> bool;
}

impl InnerIdx for Range<usize> {
    #[inline(always)]
    fn below(&self, k: usize) -> bool {
        self.end <= k
    }
}

impl InnerIdx for core::iter::Copied<core::slice::Iter<'_, usize>> {
    #[inline(always)]
    fn below(&self, k: usize) -> bool {
        self.clone().all(|i| i < k)
    }
}

/// Number of output columns computed together in [`gemm`] (register blocking).
const JB: usize = 2;

/// Entry `(kk, j)` of the right operand of a product, stored at `bp` as a
/// column-major `K x N` matrix, or transposed (`N x K`) when `TB`.
///
/// # Safety
/// `bp` must point to `K * N` readable `f64`, `kk < K`, `j < N`.
#[inline(always)]
pub(crate) unsafe fn b_entry<const K: usize, const N: usize, const TB: bool>(
    bp: *const f64,
    kk: usize,
    j: usize,
) -> f64 {
    // SAFETY: in bounds by the caller's contract.
    unsafe {
        if TB {
            *bp.add(kk * N + j)
        } else {
            *bp.add(j * K + kk)
        }
    }
}

/// Portable `c (+)= a * b` (or `a * bt'` when `TB`, `bp` pointing to the
/// `K * N` entries of `b` or `bt`) on the output columns `cols`, summed over the
/// inner indices `ks` (`0..K`, `0..N` for the whole product): column (axpy)
/// form, `JB` output columns at a time, so the inner loop runs over the `M`
/// rows of a column of `a`.
#[inline(always)]
pub(crate) fn gemm_portable<
    F: Isa + ?Sized,
    const M: usize,
    const K: usize,
    const N: usize,
    const TB: bool,
    I: InnerIdx,
>(
    c: &mut Mat<M, N>,
    a: &Mat<M, K>,
    bp: *const f64,
    ks: I,
    cols: Range<usize>,
    accumulate: bool,
) {
    assert!(ks.below(K) && cols.end <= N);
    // SAFETY (all `b_entry` calls): callers pass a `&Mat<K, N>` or `&Mat<N, K>`; `kk < K`,
    // `j < N` by the assertion.
    let mut j = cols.start;
    while j + JB <= cols.end {
        let mut acc = [[0.0; M]; JB];
        if accumulate {
            acc.copy_from_slice(&c[j..j + JB]);
        }
        for kk in ks.clone() {
            let col = &a[kk];
            for jj in 0..JB {
                let s = unsafe { b_entry::<K, N, TB>(bp, kk, j + jj) };
                for i in 0..M {
                    acc[jj][i] = F::madd(col[i], s, acc[jj][i]);
                }
            }
        }
        c[j..j + JB].copy_from_slice(&acc);
        j += JB;
    }
    while j < cols.end {
        let mut acc = if accumulate { c[j] } else { [0.0; M] };
        for kk in ks.clone() {
            let s = unsafe { b_entry::<K, N, TB>(bp, kk, j) };
            for i in 0..M {
                acc[i] = F::madd(a[kk][i], s, acc[i]);
            }
        }
        c[j] = acc;
        j += 1;
    }
}

/// `y += a * x`, `a: M x N` (two partial sums to halve the dependency chain).
#[inline(always)]
pub(crate) fn gemv<F: Isa, const M: usize, const N: usize>(y: &mut [f64; M], a: &Mat<M, N>, x: &[f64; N]) {
    let mut y1 = [0.0; M];
    let mut k = 0;
    while k + 2 <= N {
        F::axpy(y, x[k], &a[k]);
        F::axpy(&mut y1, x[k + 1], &a[k + 1]);
        k += 2;
    }
    if k < N {
        F::axpy(y, x[k], &a[k]);
    }
    // (1 y1 + y rounds once, as the sum does.)
    F::axpy(y, 1.0, &y1);
}

/// `a' b` of two columns.
#[inline(always)]
pub(crate) fn dot<F: Isa, const M: usize>(a: &[f64; M], b: &[f64; M]) -> f64 {
    // Two accumulators: shorter dependency chain, still deterministic.
    let mut s0 = 0.0;
    let mut s1 = 0.0;
    let mut i = 0;
    while i + 2 <= M {
        s0 = F::madd(a[i], b[i], s0);
        s1 = F::madd(a[i + 1], b[i + 1], s1);
        i += 2;
    }
    if i < M {
        s0 = F::madd(a[i], b[i], s0);
    }
    s0 + s1
}

/// `a'` of an `M x N` matrix.
#[inline(always)]
pub(crate) fn transpose<const M: usize, const N: usize>(a: &Mat<M, N>) -> Mat<N, M> {
    let mut t = [[0.0; N]; M];
    for j in 0..N {
        for i in 0..M {
            t[i][j] = a[j][i];
        }
    }
    t
}

/// [`Isa::transpose_rows_into`] entry by entry.
#[inline(always)]
pub(crate) fn transpose_rows<const M: usize, const N: usize>(a: &Mat<M, N>, rows: Range<usize>, t: &mut Mat<N, M>) {
    for r in rows {
        for c in 0..N {
            t[r][c] = a[c][r];
        }
    }
}

/// `y += a x` entry by entry with `F`'s multiply-add (the vector kernels' fallback for long
/// columns).
#[inline(always)]
pub(crate) fn axpy_scalar<F: Isa + ?Sized, const M: usize>(y: &mut [f64; M], a: f64, x: &[f64; M]) {
    for i in 0..M {
        y[i] = F::madd(x[i], a, y[i]);
    }
}

/// Replace a square matrix by its symmetric part `(a + a') / 2`.
#[inline(always)]
pub(crate) fn symmetrize<const M: usize>(a: &mut Mat<M, M>) {
    for j in 0..M {
        for i in (j + 1)..M {
            let s = 0.5 * (a[j][i] + a[i][j]);
            a[j][i] = s;
            a[i][j] = s;
        }
    }
}

/// Relative pivot below which the factorization is declared failed:
/// `d_j <= PD_TOL * h_jj` means the matrix is indefinite or numerically singular.
pub(crate) const PD_TOL: f64 = 1e-13;

/// `h[o.., o..] = L D L'` of the trailing block starting at `o` (lower
/// triangle of `h` read; right-looking, no square roots). Writes the strict
/// lower part of the unit-lower `L` into `l` (`l[j][i] = L_ij`, zero
/// elsewhere in the columns `o..`) and `1 / D_j` into `dinv`. Returns `false`
/// if a pivot is not safely positive (indefinite, singular or NaN).
#[inline(always)]
pub(crate) fn ldlt<F: Isa, const N: usize>(h: &Mat<N, N>, o: usize, l: &mut Mat<N, N>, dinv: &mut [f64; N]) -> bool {
    let mut a = *h;
    for j in o..N {
        let d = a[j][j];
        // Also catches NaN (comparison is false).
        if !(d > PD_TOL * h[j][j]) || d <= 0.0 {
            return false;
        }
        let inv = 1.0 / d;
        dinv[j] = inv;
        let mut col = [0.0; N];
        for i in (j + 1)..N {
            col[i] = a[j][i] * inv;
        }
        // Trailing update of the lower triangle; full-length columns (entries
        // above the diagonal get garbage that is never read) so it vectorizes.
        for r in (j + 1)..N {
            let s = -a[j][r];
            F::axpy(&mut a[r], s, &col);
        }
        l[j] = col;
    }
    true
}

/// `x = -y H^{-1}` on the columns `o..N` (`x`, `y`: `M x N`, their columns `o..` read and
/// written), `H` the trailing block `o..` of [`ldlt`]'s `L D L'`: `z = y L^{-T}` by a forward
/// sweep, then `x L = -z D^{-1}` by a backward one, on whole columns (no inverse formed; the
/// columns `< o` of `x` are not touched). With `M = 1` and `y = r'` this is `(-H^{-1} r)'`.
#[inline(always)]
pub(crate) fn ldlt_solve_neg<F: Isa, const M: usize, const N: usize>(
    l: &Mat<N, N>,
    dinv: &[f64; N],
    o: usize,
    y: &Mat<M, N>,
    x: &mut Mat<M, N>,
) {
    // z_j = y_j - sum_{i<j} L_ji z_i  (L_ji = l[i][j]).
    for j in o..N {
        let mut col = y[j];
        for i in o..j {
            F::axpy(&mut col, -l[i][j], &x[i]);
        }
        x[j] = col;
    }
    // x_j = -z_j / D_j - sum_{i>j} L_ij x_i  (L_ij = l[j][i]).
    for j in (o..N).rev() {
        let s = -dinv[j];
        let mut col = x[j];
        for v in col.iter_mut() {
            *v *= s;
        }
        for i in (j + 1)..N {
            F::axpy(&mut col, -l[j][i], &x[i]);
        }
        x[j] = col;
    }
}

/// `x = -H^{-1} r` on the entries `o..N` ([`ldlt_solve_neg`] on one column, entry by entry;
/// the entries `< o` of `x` are not touched).
#[inline(always)]
pub(crate) fn ldlt_solve_neg_vec<F: Isa, const N: usize>(
    l: &Mat<N, N>,
    dinv: &[f64; N],
    o: usize,
    r: &[f64; N],
    x: &mut [f64; N],
) {
    for j in o..N {
        let mut v = r[j];
        for i in o..j {
            v = F::madd(-l[i][j], x[i], v);
        }
        x[j] = v;
    }
    for j in (o..N).rev() {
        let mut v = x[j] * -dinv[j];
        for i in (j + 1)..N {
            v = F::madd(-l[j][i], x[i], v);
        }
        x[j] = v;
    }
}

/// `-H^{-1}` of the trailing block `o..` from the [`ldlt`] factors into `x`, whose rows and
/// columns `< o` must be zero (left-looking sweeps on the columns of the identity, so every
/// column is read only once it is final; written in place, as the caller's array is zeroed
/// anyway and a returned 8 x 8 array is copied).
#[inline(always)]
pub(crate) fn ldlt_neg_inverse<F: Isa, const N: usize>(l: &Mat<N, N>, dinv: &[f64; N], o: usize, x: &mut Mat<N, N>) {
    // x <- -I L^{-T}  (columns j: e_j minus the earlier columns).
    for j in o..N {
        let mut col = [0.0; N];
        col[j] = -1.0;
        for i in o..j {
            F::axpy(&mut col, -l[i][j], &x[i]);
        }
        x[j] = col;
    }
    // x <- x D^{-1}.
    for j in o..N {
        let inv = dinv[j];
        for v in x[j].iter_mut() {
            *v *= inv;
        }
    }
    // x <- x L^{-1}.
    for j in (o..N).rev() {
        let mut col = x[j];
        for i in (j + 1)..N {
            F::axpy(&mut col, -l[j][i], &x[i]);
        }
        x[j] = col;
    }
}
