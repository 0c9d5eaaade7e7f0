//! x86-64 matrix-product microkernels (AVX2+FMA and AVX-512) for the
//! Riccati recursion: column-major `c (+)= a * b` with up to 16 rows held in
//! registers (masked loads/stores for the tail rows), several output columns
//! at a time.
//!
//! The [`Isa`] implementations here must only be used from functions compiled
//! with the matching target features and reached after run-time detection
//! (`riccati::solve_avx2`, `riccati::solve_avx512`).

use super::kernels::{
    axpy_scalar, b_entry, gemm_nt2_two_pass, gemm_portable, symmetrize, transpose_rows, InnerIdx, Isa, Mat,
};
use core::arch::x86_64::*;
use core::ops::Range;

/// AVX2 + FMA kernels.
pub struct Avx2;
/// AVX-512F (+VL, DQ) kernels.
pub struct Avx512;

/// The `Isa` products of an instruction set, each a call of its driver `$kern` (`gemm256`,
/// `gemm512`): the same wrappers for both.
macro_rules! products_on {
    ($kern:ident) => {
        #[inline(always)]
        fn gemm_sub<const M: usize, const K: usize, const N: usize>(
            c: &mut Mat<M, N>,
            a: &Mat<M, K>,
            b: &Mat<K, N>,
            ks: Range<usize>,
            cols: Range<usize>,
            accumulate: bool,
        ) {
            let src = acc_src(c, accumulate);
            $kern::<M, K, N, false, _>(c, src, a, b.as_ptr().cast(), ks, cols, Seg2::NONE)
        }

        #[inline(always)]
        fn gemm_sub_from<const M: usize, const K: usize, const N: usize>(
            c: &mut Mat<M, N>,
            c0: &Mat<M, N>,
            a: &Mat<M, K>,
            b: &Mat<K, N>,
            ks: Range<usize>,
            cols: Range<usize>,
        ) {
            $kern::<M, K, N, false, _>(c, c0.as_ptr().cast(), a, b.as_ptr().cast(), ks, cols, Seg2::NONE)
        }

        #[inline(always)]
        fn gemm_idx<const M: usize, const K: usize, const N: usize>(
            c: &mut Mat<M, N>,
            a: &Mat<M, K>,
            b: &Mat<K, N>,
            ks: &[usize],
            cols: Range<usize>,
            accumulate: bool,
        ) {
            let src = acc_src(c, accumulate);
            $kern::<M, K, N, false, _>(c, src, a, b.as_ptr().cast(), ks.iter().copied(), cols, Seg2::NONE)
        }

        #[inline(always)]
        fn gemm_nt_sub<const M: usize, const K: usize, const N: usize>(
            c: &mut Mat<M, N>,
            a: &Mat<M, K>,
            bt: &Mat<N, K>,
            ks: Range<usize>,
            accumulate: bool,
        ) {
            let src = acc_src(c, accumulate);
            $kern::<M, K, N, true, _>(c, src, a, bt.as_ptr().cast(), ks, 0..N, Seg2::NONE)
        }

        #[inline(always)]
        fn gemm_nt2_from<const M: usize, const K1: usize, const K2: usize, const N: usize>(
            c: &mut Mat<M, N>,
            c0: Option<&Mat<M, N>>,
            (a1, bt1, ks1): (&Mat<M, K1>, &Mat<N, K1>, Range<usize>),
            (a2, bt2, ks2): (&Mat<M, K2>, &Mat<N, K2>, Range<usize>),
        ) {
            if M > 16 {
                return gemm_nt2_two_pass::<Self, M, K1, K2, N>(c, c0, (a1, bt1, ks1), (a2, bt2, ks2));
            }
            assert!(ks2.end <= K2);
            let src: *const f64 = match c0 {
                Some(c0) => c0.as_ptr().cast(),
                None => c.as_ptr().cast(),
            };
            let seg = Seg2 { a: a2.as_ptr().cast(), bt: bt2.as_ptr().cast(), lo: ks2.start, hi: ks2.end };
            $kern::<M, K1, N, true, _>(c, src, a1, bt1.as_ptr().cast(), ks1, 0..N, seg)
        }
    };
}

/// A second product `a bt'` (`a`: `M` rows, `bt`: `N` rows, both column-major) summed over its
/// inner indices `lo..hi` into the accumulators of a block after the first one
/// ([`Isa::gemm_nt2_from`]); `NONE`: none.
#[derive(Clone, Copy)]
struct Seg2 {
    a: *const f64,
    bt: *const f64,
    lo: usize,
    hi: usize,
}

impl Seg2 {
    const NONE: Seg2 = Seg2 { a: core::ptr::null(), bt: core::ptr::null(), lo: 0, hi: 0 };
}

impl Isa for Avx2 {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }

    #[inline(always)]
    fn axpy<const M: usize>(y: &mut [f64; M], a: f64, x: &[f64; M]) {
        if M > 16 {
            return axpy_scalar::<Self, M>(y, a, x);
        }
        // SAFETY: only reached from code compiled with avx2+fma on a CPU that has them (module
        // invariant); the chunks stay within the M entries (the short last one by
        // `load_tail256` / `store_tail256`).
        unsafe {
            let ch = M.div_ceil(4);
            let tail = M % 4;
            let s = _mm256_set1_pd(a);
            let (xp, yp) = (x.as_ptr(), y.as_mut_ptr());
            for q in 0..ch {
                if tail != 0 && q + 1 == ch {
                    let v = _mm256_fmadd_pd(load_tail256(xp.add(4 * q), tail), s, load_tail256(yp.add(4 * q), tail));
                    store_tail256(yp.add(4 * q), tail, v);
                } else {
                    let v = _mm256_fmadd_pd(_mm256_loadu_pd(xp.add(4 * q)), s, _mm256_loadu_pd(yp.add(4 * q)));
                    _mm256_storeu_pd(yp.add(4 * q), v);
                }
            }
        }
    }

    products_on!(gemm256);

    #[inline(always)]
    fn symmetrize<const M: usize>(a: &mut Mat<M, M>) {
        // SAFETY: only reached from code compiled with avx2 (module invariant).
        unsafe { symmetrize256(a) }
    }

    #[inline(always)]
    fn transpose_into<const M: usize, const N: usize>(a: &Mat<M, N>, t: &mut Mat<N, M>) {
        // SAFETY: only reached from code compiled with avx2 (module invariant).
        unsafe { transpose256(a, t) }
    }

    #[inline(always)]
    fn transpose_rows_into<const M: usize, const N: usize>(a: &Mat<M, N>, rows: Range<usize>, t: &mut Mat<N, M>) {
        // SAFETY: only reached from code compiled with avx2 (module invariant).
        unsafe { transpose_rows256(a, rows, t) }
    }
}

impl Isa for Avx512 {
    #[inline(always)]
    fn madd(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }

    #[inline(always)]
    fn axpy<const M: usize>(y: &mut [f64; M], a: f64, x: &[f64; M]) {
        if M > 16 {
            return axpy_scalar::<Self, M>(y, a, x);
        }
        // SAFETY: only reached from code compiled with avx512f/vl/dq on a CPU that has them
        // (module invariant); the masks keep the chunks within the M entries.
        unsafe {
            let m0: __mmask8 = if M >= 8 { 0xff } else { ((1u32 << M) - 1) as u8 };
            let m1: __mmask8 = if M > 8 { ((1u32 << (M - 8)) - 1) as u8 } else { 0 };
            let s = _mm512_set1_pd(a);
            let (xp, yp) = (x.as_ptr(), y.as_mut_ptr());
            let v = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m0, xp), s, _mm512_maskz_loadu_pd(m0, yp));
            _mm512_mask_storeu_pd(yp, m0, v);
            if M > 8 {
                let v = _mm512_fmadd_pd(_mm512_maskz_loadu_pd(m1, xp.add(8)), s, _mm512_maskz_loadu_pd(m1, yp.add(8)));
                _mm512_mask_storeu_pd(yp.add(8), m1, v);
            }
        }
    }

    products_on!(gemm512);

    #[inline(always)]
    fn symmetrize<const M: usize>(a: &mut Mat<M, M>) {
        // SAFETY: only reached from code compiled with avx512f (which implies avx2; module
        // invariant).
        unsafe { symmetrize256(a) }
    }

    #[inline(always)]
    fn transpose_into<const M: usize, const N: usize>(a: &Mat<M, N>, t: &mut Mat<N, M>) {
        // SAFETY: only reached from code compiled with avx512f (which implies avx2; module
        // invariant).
        unsafe { transpose256(a, t) }
    }

    #[inline(always)]
    fn transpose_rows_into<const M: usize, const N: usize>(a: &Mat<M, N>, rows: Range<usize>, t: &mut Mat<N, M>) {
        // SAFETY: only reached from code compiled with avx512f (which implies avx2; module
        // invariant).
        unsafe { transpose_rows256(a, rows, t) }
    }
}

/// AVX2 driver: columns `cols` of `c (+)= a * b` (`b` or, if `TB`, `bt` at
/// `bp`) over the inner indices `ks`: four output columns at a time for up to 8 rows, then two,
/// then one.
#[inline(always)]
fn gemm256<const M: usize, const K: usize, const N: usize, const TB: bool, I: InnerIdx>(
    c: &mut Mat<M, N>,
    src: *const f64,
    a: &Mat<M, K>,
    bp: *const f64,
    ks: I,
    cols: Range<usize>,
    seg: Seg2,
) {
    if M > 16 {
        // (`gemm_nt2_from` takes its two-call path at these sizes.)
        debug_assert!(seg.lo == seg.hi);
        if !src.is_null() {
            // SAFETY: `src` is `c` or another `M x N` matrix (`acc_src`, `gemm_sub_from`).
            let c0 = unsafe { &*(src as *const Mat<M, N>) };
            if !core::ptr::eq(c0, c) {
                c[cols.clone()].copy_from_slice(&c0[cols.clone()]);
            }
        }
        return gemm_portable::<Avx2, M, K, N, TB, I>(c, a, bp, ks, cols, !src.is_null());
    }
    assert!(ks.below(K) && cols.end <= N);
    let mut j = cols.start;
    // SAFETY: only reached from code compiled with avx2+fma on a CPU that has
    // them (module invariant); `bp` points to `K * N` entries (caller passes a
    // matrix reference), `ks` and `cols` are in bounds (asserted) and the tail rows
    // are masked.
    unsafe {
        // Columns of up to 8 rows four at a time (8 accumulators, the column of `a` and the four
        // broadcast entries of `b` fit the 16 registers; three columns of 9-16 rows spill).
        if M <= 8 {
            while j + 4 <= cols.end {
                block256::<M, K, N, 4, TB>(c, src, a, bp, ks.clone(), j, seg);
                j += 4;
            }
        }
        while j + 2 <= cols.end {
            block256::<M, K, N, 2, TB>(c, src, a, bp, ks.clone(), j, seg);
            j += 2;
        }
        if j < cols.end {
            block256::<M, K, N, 1, TB>(c, src, a, bp, ks.clone(), j, seg);
        }
    }
}

/// AVX-512 driver: columns `cols` of `c (+)= a * b` (`b` or, if `TB`, `bt` at
/// `bp`) over the inner indices `ks`, four, then two, then one output column at
/// a time.
#[inline(always)]
fn gemm512<const M: usize, const K: usize, const N: usize, const TB: bool, I: InnerIdx>(
    c: &mut Mat<M, N>,
    src: *const f64,
    a: &Mat<M, K>,
    bp: *const f64,
    ks: I,
    cols: Range<usize>,
    seg: Seg2,
) {
    if M > 16 {
        // (`gemm_nt2_from` takes its two-call path at these sizes.)
        debug_assert!(seg.lo == seg.hi);
        if !src.is_null() {
            // SAFETY: `src` is `c` or another `M x N` matrix (`acc_src`, `gemm_sub_from`).
            let c0 = unsafe { &*(src as *const Mat<M, N>) };
            if !core::ptr::eq(c0, c) {
                c[cols.clone()].copy_from_slice(&c0[cols.clone()]);
            }
        }
        return gemm_portable::<Avx512, M, K, N, TB, I>(c, a, bp, ks, cols, !src.is_null());
    }
    assert!(ks.below(K) && cols.end <= N);
    let mut j = cols.start;
    // SAFETY: only reached from code compiled with avx512f/vl/dq on a CPU that
    // has them (module invariant); in-bounds as for `gemm256`.
    unsafe {
        while j + 4 <= cols.end {
            block512::<M, K, N, 4, TB>(c, src, a, bp, ks.clone(), j, seg);
            j += 4;
        }
        if j + 2 <= cols.end {
            block512::<M, K, N, 2, TB>(c, src, a, bp, ks.clone(), j, seg);
            j += 2;
        }
        if j < cols.end {
            block512::<M, K, N, 1, TB>(c, src, a, bp, ks.clone(), j, seg);
        }
    }
}

/// Output columns `j..j + JB` of `c = [src +] a * b` (`src` null: none), AVX-512, `M <= 16`: rows in
/// two 8-lane chunks, the second (and a short first) one masked.
#[inline(always)]
unsafe fn block512<const M: usize, const K: usize, const N: usize, const JB: usize, const TB: bool>(
    c: &mut Mat<M, N>,
    src: *const f64,
    a: &Mat<M, K>,
    bp: *const f64,
    ks: impl Iterator<Item = usize>,
    j: usize,
    seg: Seg2,
) {
    let two = M > 8;
    let m0: __mmask8 = if M >= 8 { 0xff } else { ((1u32 << M) - 1) as u8 };
    let m1: __mmask8 = if M > 8 { ((1u32 << (M - 8)) - 1) as u8 } else { 0 };
    let ap = a.as_ptr() as *const f64;
    let cp = c.as_mut_ptr() as *mut f64;
    let ld0 = |p: *const f64| {
        if M >= 8 {
            _mm512_loadu_pd(p)
        } else {
            _mm512_maskz_loadu_pd(m0, p)
        }
    };
    let ld1 = |p: *const f64| _mm512_maskz_loadu_pd(m1, p);
    let mut x0 = [_mm512_setzero_pd(); JB];
    let mut x1 = [_mm512_setzero_pd(); JB];
    if !src.is_null() {
        for jj in 0..JB {
            x0[jj] = ld0(src.add((j + jj) * M));
            if two {
                x1[jj] = ld1(src.add((j + jj) * M + 8));
            }
        }
    }
    for kk in ks {
        let a0 = ld0(ap.add(kk * M));
        let a1 = if two { ld1(ap.add(kk * M + 8)) } else { _mm512_setzero_pd() };
        for jj in 0..JB {
            let s = _mm512_set1_pd(b_entry::<K, N, TB>(bp, kk, j + jj));
            x0[jj] = _mm512_fmadd_pd(a0, s, x0[jj]);
            if two {
                x1[jj] = _mm512_fmadd_pd(a1, s, x1[jj]);
            }
        }
    }
    for kk in seg.lo..seg.hi {
        let a0 = ld0(seg.a.add(kk * M));
        let a1 = if two { ld1(seg.a.add(kk * M + 8)) } else { _mm512_setzero_pd() };
        for jj in 0..JB {
            let s = _mm512_set1_pd(*seg.bt.add(kk * N + j + jj));
            x0[jj] = _mm512_fmadd_pd(a0, s, x0[jj]);
            if two {
                x1[jj] = _mm512_fmadd_pd(a1, s, x1[jj]);
            }
        }
    }
    for jj in 0..JB {
        let p = cp.add((j + jj) * M);
        if M >= 8 {
            _mm512_storeu_pd(p, x0[jj])
        } else {
            _mm512_mask_storeu_pd(p, m0, x0[jj])
        }
        if two {
            _mm512_mask_storeu_pd(p.add(8), m1, x1[jj]);
        }
    }
}

/// Output columns `j..j + JB` of `c = [src +] a * b` (`src` null: none), AVX2, `M <= 16`: rows in up
/// to four 4-lane chunks; a short last chunk (`M % 4` rows) is moved with
/// 128-bit and scalar loads and stores (AMD's `vmaskmovpd` store is slow),
/// its unused lanes zero.
#[inline(always)]
unsafe fn block256<const M: usize, const K: usize, const N: usize, const JB: usize, const TB: bool>(
    c: &mut Mat<M, N>,
    src: *const f64,
    a: &Mat<M, K>,
    bp: *const f64,
    ks: impl Iterator<Item = usize>,
    j: usize,
    seg: Seg2,
) {
    let ch = M.div_ceil(4);
    let tail = M % 4;
    let ap = a.as_ptr() as *const f64;
    let cp = c.as_mut_ptr() as *mut f64;
    let ld = |p: *const f64, q: usize| {
        if tail != 0 && q + 1 == ch {
            load_tail256(p, tail)
        } else {
            _mm256_loadu_pd(p)
        }
    };
    let mut ks = ks;
    let mut x = [[_mm256_setzero_pd(); 4]; JB];
    if !src.is_null() {
        for jj in 0..JB {
            for q in 0..ch {
                x[jj][q] = ld(src.add((j + jj) * M + 4 * q), q);
            }
        }
    } else if let Some(kk) = ks.next() {
        // The first term as a product rather than a multiply-add on zeros (the same values but
        // for the sign of a zero; no zeroed registers to copy).
        let mut av = [_mm256_setzero_pd(); 4];
        for q in 0..ch {
            av[q] = ld(ap.add(kk * M + 4 * q), q);
        }
        for jj in 0..JB {
            let s = _mm256_set1_pd(b_entry::<K, N, TB>(bp, kk, j + jj));
            for q in 0..ch {
                x[jj][q] = _mm256_mul_pd(av[q], s);
            }
        }
    }
    for kk in ks {
        let mut av = [_mm256_setzero_pd(); 4];
        for q in 0..ch {
            av[q] = ld(ap.add(kk * M + 4 * q), q);
        }
        for jj in 0..JB {
            let s = _mm256_set1_pd(b_entry::<K, N, TB>(bp, kk, j + jj));
            for q in 0..ch {
                x[jj][q] = _mm256_fmadd_pd(av[q], s, x[jj][q]);
            }
        }
    }
    for kk in seg.lo..seg.hi {
        let mut av = [_mm256_setzero_pd(); 4];
        for q in 0..ch {
            av[q] = ld(seg.a.add(kk * M + 4 * q), q);
        }
        for jj in 0..JB {
            let s = _mm256_set1_pd(*seg.bt.add(kk * N + j + jj));
            for q in 0..ch {
                x[jj][q] = _mm256_fmadd_pd(av[q], s, x[jj][q]);
            }
        }
    }
    for jj in 0..JB {
        for q in 0..ch {
            let p = cp.add((j + jj) * M + 4 * q);
            if tail != 0 && q + 1 == ch {
                store_tail256(p, tail, x[jj][q])
            } else {
                _mm256_storeu_pd(p, x[jj][q])
            }
        }
    }
}

/// `a <- (a + a') / 2` (the bits of [`symmetrize`]): the leading `4 * (M / 4)` rows and columns
/// in 4 x 4 blocks (AVX2 transposes), the rest entry by entry.
#[inline(always)]
unsafe fn symmetrize256<const M: usize>(a: &mut Mat<M, M>) {
    let nb = M / 4;
    if M > 16 || nb == 0 {
        return symmetrize(a);
    }
    let p = a.as_mut_ptr() as *mut f64;
    // Columns 4 j0 .. 4 j0 + 4 of the rows 4 i0 .. 4 i0 + 4, and the 4 x 4 transpose.
    let ld = |j0: usize, i0: usize| -> [__m256d; 4] {
        core::array::from_fn(|k| _mm256_loadu_pd(p.add((4 * j0 + k) * M + 4 * i0)))
    };
    let tr = |c: [__m256d; 4]| -> [__m256d; 4] {
        let t0 = _mm256_unpacklo_pd(c[0], c[1]);
        let t1 = _mm256_unpackhi_pd(c[0], c[1]);
        let t2 = _mm256_unpacklo_pd(c[2], c[3]);
        let t3 = _mm256_unpackhi_pd(c[2], c[3]);
        [
            _mm256_permute2f128_pd::<0x20>(t0, t2),
            _mm256_permute2f128_pd::<0x20>(t1, t3),
            _mm256_permute2f128_pd::<0x31>(t0, t2),
            _mm256_permute2f128_pd::<0x31>(t1, t3),
        ]
    };
    let half = _mm256_set1_pd(0.5);
    for bj in 0..nb {
        for bi in bj..nb {
            // Lower block (rows bi, columns bj) and the transpose of the upper one.
            let x = ld(bj, bi);
            let yt = tr(ld(bi, bj));
            let s: [__m256d; 4] = core::array::from_fn(|k| _mm256_mul_pd(half, _mm256_add_pd(x[k], yt[k])));
            let st = tr(s);
            for k in 0..4 {
                _mm256_storeu_pd(p.add((4 * bj + k) * M + 4 * bi), s[k]);
                _mm256_storeu_pd(p.add((4 * bi + k) * M + 4 * bj), st[k]);
            }
        }
    }
    for j in 0..M {
        for i in (4 * nb).max(j + 1)..M {
            let s = 0.5 * (a[j][i] + a[i][j]);
            a[j][i] = s;
            a[i][j] = s;
        }
    }
}

/// Four 4-lane columns at `p`, `stride` entries apart.
#[inline(always)]
unsafe fn load4x4(p: *const f64, stride: usize) -> [__m256d; 4] {
    [
        _mm256_loadu_pd(p),
        _mm256_loadu_pd(p.add(stride)),
        _mm256_loadu_pd(p.add(2 * stride)),
        _mm256_loadu_pd(p.add(3 * stride)),
    ]
}

/// The 4 x 4 transpose of four 4-lane columns.
#[inline(always)]
unsafe fn transpose4x4(c: [__m256d; 4]) -> [__m256d; 4] {
    let t0 = _mm256_unpacklo_pd(c[0], c[1]);
    let t1 = _mm256_unpackhi_pd(c[0], c[1]);
    let t2 = _mm256_unpacklo_pd(c[2], c[3]);
    let t3 = _mm256_unpackhi_pd(c[2], c[3]);
    [
        _mm256_permute2f128_pd::<0x20>(t0, t2),
        _mm256_permute2f128_pd::<0x20>(t1, t3),
        _mm256_permute2f128_pd::<0x31>(t0, t2),
        _mm256_permute2f128_pd::<0x31>(t1, t3),
    ]
}

/// `t = a'` (the bits of [`transpose`](super::kernels::transpose)): the leading
/// `4 * (M / 4)` rows and `4 * (N / 4)` columns in 4 x 4 blocks (AVX2 transposes), the rest
/// entry by entry.
#[inline(always)]
unsafe fn transpose256<const M: usize, const N: usize>(a: &Mat<M, N>, t: &mut Mat<N, M>) {
    let (mb, nb) = (M / 4, N / 4);
    if M > 16 || N > 16 || mb == 0 || nb == 0 {
        *t = super::kernels::transpose(a);
        return;
    }
    let (p, q) = (a.as_ptr() as *const f64, t.as_mut_ptr() as *mut f64);
    for bj in 0..nb {
        for bi in 0..mb {
            // Columns 4 bj .. 4 bj + 4 of a, rows 4 bi .. 4 bi + 4.
            let c: [__m256d; 4] = core::array::from_fn(|k| _mm256_loadu_pd(p.add((4 * bj + k) * M + 4 * bi)));
            let t0 = _mm256_unpacklo_pd(c[0], c[1]);
            let t1 = _mm256_unpackhi_pd(c[0], c[1]);
            let t2 = _mm256_unpacklo_pd(c[2], c[3]);
            let t3 = _mm256_unpackhi_pd(c[2], c[3]);
            let r = [
                _mm256_permute2f128_pd::<0x20>(t0, t2),
                _mm256_permute2f128_pd::<0x20>(t1, t3),
                _mm256_permute2f128_pd::<0x31>(t0, t2),
                _mm256_permute2f128_pd::<0x31>(t1, t3),
            ];
            for (k, v) in r.iter().enumerate() {
                _mm256_storeu_pd(q.add((4 * bi + k) * N + 4 * bj), *v);
            }
        }
    }
    // The rows past the blocks (none when M is a multiple of four), then the columns past them.
    for j in 0..4 * nb {
        for i in 4 * mb..M {
            t[i][j] = a[j][i];
        }
    }
    for j in 4 * nb..N {
        for i in 0..M {
            t[i][j] = a[j][i];
        }
    }
}

/// [`Isa::transpose_rows_into`] (the bits are copies): groups of four rows against four columns
/// at a time by AVX2 4 x 4 transposes (a short last group also writes the columns of the rows
/// after it, up to four in all, where they exist: the trait allows it), the columns past
/// `4 * (N / 4)` entry by entry; rows too close to the end for a group of four entry by entry.
#[inline(always)]
unsafe fn transpose_rows256<const M: usize, const N: usize>(a: &Mat<M, N>, rows: Range<usize>, t: &mut Mat<N, M>) {
    assert!(rows.end <= M);
    let nb = N / 4;
    let (p, q) = (a.as_ptr() as *const f64, t.as_mut_ptr() as *mut f64);
    let mut r = rows.start;
    while r < rows.end {
        if r + 4 > M || nb == 0 {
            transpose_rows(a, r..rows.end, t);
            return;
        }
        for bj in 0..nb {
            // Rows r..r + 4 of the columns 4 bj .. 4 bj + 4.
            let v = transpose4x4(load4x4(p.add(4 * bj * M + r), M));
            for (k, v) in v.iter().enumerate() {
                _mm256_storeu_pd(q.add((r + k) * N + 4 * bj), *v);
            }
        }
        for rr in r..(r + 4).min(rows.end) {
            for c in 4 * nb..N {
                t[rr][c] = a[c][rr];
            }
        }
        r += 4;
    }
}

/// Where the kernels' accumulators start: `c` itself when accumulating, none (null) otherwise.
#[inline(always)]
fn acc_src<const M: usize, const N: usize>(c: &Mat<M, N>, accumulate: bool) -> *const f64 {
    if accumulate {
        c.as_ptr().cast()
    } else {
        core::ptr::null()
    }
}

/// The first `n` (1..=3) entries at `p` in the low lanes, the others zero.
#[inline(always)]
unsafe fn load_tail256(p: *const f64, n: usize) -> __m256d {
    match n {
        1 => _mm256_zextpd128_pd256(_mm_load_sd(p)),
        2 => _mm256_zextpd128_pd256(_mm_loadu_pd(p)),
        _ => _mm256_insertf128_pd::<1>(_mm256_zextpd128_pd256(_mm_loadu_pd(p)), _mm_load_sd(p.add(2))),
    }
}

/// Store the low `n` (1..=3) lanes of `v` at `p`.
#[inline(always)]
unsafe fn store_tail256(p: *mut f64, n: usize, v: __m256d) {
    let lo = _mm256_castpd256_pd128(v);
    match n {
        1 => _mm_store_sd(p, lo),
        2 => _mm_storeu_pd(p, lo),
        _ => {
            _mm_storeu_pd(p, lo);
            _mm_store_sd(p.add(2), _mm256_extractf128_pd::<1>(v));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::kernels::Baseline;
    use crate::qp::testgen::SplitMix64;

    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_ops<const M: usize>(a: &mut Mat<M, M>, y: &mut [f64; M], s: f64, x: &[f64; M]) {
        Avx2::symmetrize(a);
        Avx2::axpy(y, s, x);
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_transpose<const M: usize, const N: usize>(a: &Mat<M, N>, t: &mut Mat<N, M>) {
        Avx2::transpose_into(a, t);
    }

    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
    unsafe fn avx512_transpose<const M: usize, const N: usize>(a: &Mat<M, N>, t: &mut Mat<N, M>) {
        Avx512::transpose_into(a, t);
    }

    /// The blocked transpose gives the entry-by-entry one at the shapes the Riccati recursion
    /// uses and at the edges of the blocking.
    fn check_transpose<const M: usize, const N: usize>(rng: &mut SplitMix64) {
        let a: Mat<M, N> = core::array::from_fn(|_| core::array::from_fn(|_| rng.uniform()));
        let want = crate::qp::kernels::transpose(&a);
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            let mut t = [[f64::NAN; N]; M];
            // SAFETY: the CPU has the features (checked above).
            unsafe { avx2_transpose(&a, &mut t) };
            assert_eq!(t, want, "AVX2, {M} x {N}");
        }
        if std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512dq")
        {
            let mut t = [[f64::NAN; N]; M];
            // SAFETY: as above.
            unsafe { avx512_transpose(&a, &mut t) };
            assert_eq!(t, want, "AVX-512, {M} x {N}");
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_transpose_rows<const M: usize, const N: usize>(a: &Mat<M, N>, r: Range<usize>, t: &mut Mat<N, M>) {
        Avx2::transpose_rows_into(a, r, t);
    }

    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
    unsafe fn avx512_transpose_rows<const M: usize, const N: usize>(a: &Mat<M, N>, r: Range<usize>, t: &mut Mat<N, M>) {
        Avx512::transpose_rows_into(a, r, t);
    }

    /// Rows transposed into columns give the entry-by-entry copies, and leave the other columns
    /// as they were, for every range of rows.
    fn check_transpose_rows<const M: usize, const N: usize>(rng: &mut SplitMix64) {
        let a: Mat<M, N> = core::array::from_fn(|_| core::array::from_fn(|_| rng.uniform()));
        let t0: Mat<N, M> = core::array::from_fn(|_| core::array::from_fn(|_| rng.uniform()));
        for lo in 0..=M {
            for hi in lo..=M {
                let mut want = t0;
                transpose_rows(&a, lo..hi, &mut want);
                // The columns after hi that the trait lets the kernel overwrite.
                let spare = hi..(lo + (hi - lo).div_ceil(4) * 4).min(M);
                let same = |t: &Mat<N, M>| (0..M).all(|r| spare.contains(&r) || t[r] == want[r]);
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    let mut t = t0;
                    // SAFETY: the CPU has the features (checked above).
                    unsafe { avx2_transpose_rows(&a, lo..hi, &mut t) };
                    assert!(same(&t), "AVX2, {M} x {N}, rows {lo}..{hi}");
                }
                if std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512vl")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                {
                    let mut t = t0;
                    // SAFETY: as above.
                    unsafe { avx512_transpose_rows(&a, lo..hi, &mut t) };
                    assert!(same(&t), "AVX-512, {M} x {N}, rows {lo}..{hi}");
                }
            }
        }
    }

    #[test]
    fn blocked_row_transpose_matches_the_scalar_one() {
        let mut rng = SplitMix64::new(18);
        macro_rules! rows {
            ($($m:literal)*) => {$(
                check_transpose_rows::<$m, 14>(&mut rng);
                check_transpose_rows::<$m, 8>(&mut rng);
                check_transpose_rows::<$m, 3>(&mut rng);
            )*};
        }
        rows!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17);
    }

    #[test]
    fn blocked_transpose_matches_the_scalar_one() {
        let mut rng = SplitMix64::new(16);
        check_transpose::<8, 14>(&mut rng);
        check_transpose::<8, 8>(&mut rng);
        check_transpose::<14, 8>(&mut rng);
        check_transpose::<5, 7>(&mut rng);
        check_transpose::<3, 9>(&mut rng);
        check_transpose::<16, 16>(&mut rng);
        check_transpose::<17, 4>(&mut rng);
    }

    type Nt2Args<'a, const M: usize, const N: usize> = (
        Option<&'a Mat<M, N>>,
        &'a Mat<M, 14>,
        &'a Mat<N, 14>,
        Range<usize>,
        &'a Mat<M, 8>,
        &'a Mat<N, 8>,
        Range<usize>,
    );

    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_nt2<const M: usize, const N: usize>(c: &mut Mat<M, N>, x: Nt2Args<'_, M, N>) {
        Avx2::gemm_nt2_from::<M, 14, 8, N>(c, x.0, (x.1, x.2, x.3), (x.4, x.5, x.6));
    }

    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
    unsafe fn avx512_nt2<const M: usize, const N: usize>(c: &mut Mat<M, N>, x: Nt2Args<'_, M, N>) {
        Avx512::gemm_nt2_from::<M, 14, 8, N>(c, x.0, (x.1, x.2, x.3), (x.4, x.5, x.6));
    }

    /// Two products in one pass (`gemm_nt2_from`) give the entry-by-entry sums bit for bit
    /// (`c0`, then the first product's terms in order, then the second's, each one fused
    /// multiply-add), with and without a separate start, on each instruction set this CPU has.
    fn check_nt2<const M: usize, const N: usize>(rng: &mut SplitMix64) {
        let mut r = || rng.uniform() - 0.5;
        let c0: Mat<M, N> = core::array::from_fn(|_| core::array::from_fn(|_| r()));
        let a1: Mat<M, 14> = core::array::from_fn(|_| core::array::from_fn(|_| r()));
        let b1: Mat<N, 14> = core::array::from_fn(|_| core::array::from_fn(|_| r()));
        let a2: Mat<M, 8> = core::array::from_fn(|_| core::array::from_fn(|_| r()));
        let b2: Mat<N, 8> = core::array::from_fn(|_| core::array::from_fn(|_| r()));
        let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        let avx512 = avx2
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512dq");
        for (k1, k2) in [(7..10, 2..8), (0..14, 0..8), (3..3, 1..7), (0..5, 4..4)] {
            let want: Mat<M, N> = core::array::from_fn(|j| {
                core::array::from_fn(|i| {
                    let mut v = c0[j][i];
                    for k in k1.clone() {
                        v = a1[k][i].mul_add(b1[k][j], v);
                    }
                    for k in k2.clone() {
                        v = a2[k][i].mul_add(b2[k][j], v);
                    }
                    v
                })
            });
            for own in [false, true] {
                let mut c = if own { c0 } else { [[f64::NAN; M]; N] };
                let src = (!own).then_some(&c0);
                let args = (src, &a1, &b1, k1.clone(), &a2, &b2, k2.clone());
                if avx2 {
                    // SAFETY: the CPU has the features (checked above).
                    unsafe { avx2_nt2(&mut c, args.clone()) };
                    assert_eq!(c, want, "AVX2, {M} x {N}, {k1:?} {k2:?}, own {own}");
                }
                let mut c = if own { c0 } else { [[f64::NAN; M]; N] };
                if avx512 {
                    // SAFETY: as above.
                    unsafe { avx512_nt2(&mut c, args) };
                    assert_eq!(c, want, "AVX-512, {M} x {N}, {k1:?} {k2:?}, own {own}");
                }
            }
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2_products<const M: usize, const N: usize>(
        c: &mut [Mat<M, N>; 3],
        a: &Mat<M, 8>,
        b: &Mat<8, N>,
        bt: &Mat<N, 8>,
        ks: &[usize],
    ) {
        Avx2::gemm_sub(&mut c[0], a, b, 2..7, 0..N, false);
        Avx2::gemm_nt_sub(&mut c[1], a, bt, 2..7, false);
        Avx2::gemm_idx(&mut c[2], a, b, ks, 0..N, false);
    }

    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
    unsafe fn avx512_products<const M: usize, const N: usize>(
        c: &mut [Mat<M, N>; 3],
        a: &Mat<M, 8>,
        b: &Mat<8, N>,
        bt: &Mat<N, 8>,
        ks: &[usize],
    ) {
        Avx512::gemm_sub(&mut c[0], a, b, 2..7, 0..N, false);
        Avx512::gemm_nt_sub(&mut c[1], a, bt, 2..7, false);
        Avx512::gemm_idx(&mut c[2], a, b, ks, 0..N, false);
    }

    /// The products that start from zero give the entry-by-entry sums (the first term a product,
    /// then fused multiply-adds in order; equal as numbers, a zero's sign aside), over a range
    /// and a list of inner indices, on each instruction set this CPU has.
    fn check_products<const M: usize, const N: usize>(rng: &mut SplitMix64) {
        let mut r = || rng.uniform() - 0.5;
        let a: Mat<M, 8> = core::array::from_fn(|_| core::array::from_fn(|_| r()));
        let b: Mat<8, N> = core::array::from_fn(|_| core::array::from_fn(|_| r()));
        let bt = crate::qp::kernels::transpose(&b);
        let sum = |ks: &[usize]| -> Mat<M, N> {
            core::array::from_fn(|j| {
                core::array::from_fn(|i| {
                    let mut v = a[ks[0]][i] * b[j][ks[0]];
                    for &k in &ks[1..] {
                        v = a[k][i].mul_add(b[j][k], v);
                    }
                    v
                })
            })
        };
        let list = [0, 1, 2, 3, 6, 7];
        let want = [sum(&[2, 3, 4, 5, 6]), sum(&[2, 3, 4, 5, 6]), sum(&list)];
        let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        if avx2 {
            let mut c = [[[f64::NAN; M]; N]; 3];
            // SAFETY: the CPU has the features (checked above).
            unsafe { avx2_products(&mut c, &a, &b, &bt, &list) };
            assert_eq!(c, want, "AVX2, {M} x {N}");
        }
        if avx2
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512dq")
        {
            let mut c = [[[f64::NAN; M]; N]; 3];
            // SAFETY: as above.
            unsafe { avx512_products(&mut c, &a, &b, &bt, &list) };
            assert_eq!(c, want, "AVX-512, {M} x {N}");
        }
    }

    #[test]
    fn products_from_zero_match_the_scalar_sums() {
        let mut rng = SplitMix64::new(19);
        macro_rules! rows {
            ($($m:literal)*) => {$(
                check_products::<$m, 1>(&mut rng);
                check_products::<$m, 3>(&mut rng);
                check_products::<$m, 8>(&mut rng);
                check_products::<$m, 14>(&mut rng);
            )*};
        }
        rows!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17);
    }

    #[test]
    fn two_products_in_one_pass_match_the_scalar_sums() {
        let mut rng = SplitMix64::new(17);
        macro_rules! rows {
            ($($m:literal)*) => {$(
                check_nt2::<$m, 1>(&mut rng);
                check_nt2::<$m, 3>(&mut rng);
                check_nt2::<$m, 8>(&mut rng);
                check_nt2::<$m, 14>(&mut rng);
            )*};
        }
        rows!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17);
    }

    #[target_feature(enable = "avx512f,avx512vl,avx512dq,avx2,fma")]
    unsafe fn avx512_ops<const M: usize>(a: &mut Mat<M, M>, y: &mut [f64; M], s: f64, x: &[f64; M]) {
        Avx512::symmetrize(a);
        Avx512::axpy(y, s, x);
    }

    /// The blocked symmetric part and the column axpy give the entry-by-entry results bit for bit
    /// (`(a_ij + a_ji) / 2`, one rounding of `x s + y`) at every size the tail handling
    /// distinguishes, on each instruction set this CPU has.
    fn check<const M: usize>(rng: &mut SplitMix64) {
        let a: Mat<M, M> = core::array::from_fn(|_| core::array::from_fn(|_| rng.uniform() - 0.5));
        let x: [f64; M] = core::array::from_fn(|_| rng.uniform() - 0.5);
        let y: [f64; M] = core::array::from_fn(|_| rng.uniform() - 0.5);
        let s = rng.uniform() - 0.5;
        let mut sym = a;
        Baseline::symmetrize(&mut sym);
        let fused: [f64; M] = core::array::from_fn(|i| x[i].mul_add(s, y[i]));
        let avx2 = std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma");
        if avx2 {
            let (mut a2, mut y2) = (a, y);
            // SAFETY: the CPU has the features (checked above).
            unsafe { avx2_ops(&mut a2, &mut y2, s, &x) };
            assert_eq!((a2, y2), (sym, fused), "AVX2, M = {M}");
        }
        if avx2
            && std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("avx512dq")
        {
            let (mut a5, mut y5) = (a, y);
            // SAFETY: as above.
            unsafe { avx512_ops(&mut a5, &mut y5, s, &x) };
            assert_eq!((a5, y5), (sym, fused), "AVX-512, M = {M}");
        }
    }

    #[test]
    fn blocked_symmetric_part_and_axpy_match_the_scalar_bits() {
        let mut rng = SplitMix64::new(15);
        for _ in 0..20 {
            macro_rules! sizes {
                ($($m:literal)*) => {$( check::<$m>(&mut rng); )*};
            }
            sizes!(1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17);
        }
    }
}
