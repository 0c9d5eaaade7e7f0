//! Timing of the Riccati solver (and of Clarabel for comparison) on random QPs
//! of the MPC's shape; callable from the bench target or a CLI.

use super::clarabel_ref::{solve_clarabel, ClarabelOptions};
use super::error::QpError;
use super::riccati::{flop_count, RiccatiSolver, SimdLevel};
use super::solution::QpSolution;
use super::testgen::{random_qp, random_semi_implicit_qp};
use super::{BENCH_NU, BENCH_NX};
use std::time::Instant;

/// Largest number of stage equalities in the benchmark QPs (uniform `0..=5`).
pub const BENCH_MAX_EQ: usize = 5;

/// Timing statistics of repeated solves of one QP.
#[derive(Clone, Debug, PartialEq)]
pub struct BenchStats {
    /// Horizon `N`.
    pub n: usize,
    /// Number of timed solves.
    pub samples: usize,
    /// Median wall time per solve, microseconds.
    pub median_us: f64,
    /// 95th-percentile wall time, microseconds.
    pub p95_us: f64,
    /// Fastest solve, microseconds.
    pub min_us: f64,
    /// Flops of one solve ([`flop_count`]; 0 for Clarabel).
    pub flops: u64,
    /// SIMD level of the Riccati kernels (`None` for Clarabel).
    pub simd: Option<SimdLevel>,
}

impl BenchStats {
    /// Achieved rate at the median time, GFLOP/s.
    pub fn gflops(&self) -> f64 {
        self.flops as f64 / (self.median_us * 1e3)
    }

    fn from_times(n: usize, mut t: Vec<f64>, flops: u64, simd: Option<SimdLevel>) -> Self {
        t.sort_by(f64::total_cmp);
        let at = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize];
        Self { n, samples: t.len(), median_us: at(0.5), p95_us: at(0.95), min_us: t[0], flops, simd }
    }
}

/// Time `samples` Riccati solves of a random `nx = 14, nu = 8` QP of horizon
/// `n` (after a warm-up), at the given SIMD level (`None`: best available); with
/// `semi_implicit`, its dynamics have the MPC's semi-implicit Euler structure
/// (`dt` = 15 ms, no impact stage) and the recursion uses it.
pub fn run(n: usize, samples: usize, simd: Option<SimdLevel>, semi_implicit: bool) -> Result<BenchStats, QpError> {
    let seed = 0xB0B0 + n as u64;
    let qp = if semi_implicit {
        random_semi_implicit_qp::<BENCH_NX, BENCH_NU>(n, BENCH_MAX_EQ, seed, 0.015, 0)
    } else {
        random_qp::<BENCH_NX, BENCH_NU>(n, BENCH_MAX_EQ, seed)
    };
    let mut solver = RiccatiSolver::<BENCH_NX, BENCH_NU>::new(n);
    if let Some(level) = simd {
        solver.set_simd_level(level);
    }
    let mut sol = QpSolution::zeros(n);
    for _ in 0..samples.div_ceil(10).max(3) {
        solver.solve(&qp, &mut sol)?;
    }
    let mut times = Vec::with_capacity(samples);
    for _ in 0..samples.max(1) {
        let t0 = Instant::now();
        solver.solve(&qp, &mut sol)?;
        times.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    Ok(BenchStats::from_times(n, times, flop_count(&qp), Some(solver.simd_level())))
}

/// Time `samples` Clarabel solves (setup included, default `1e-8` tolerances)
/// of the same QP as [`run`].
pub fn run_clarabel(n: usize, samples: usize) -> Result<BenchStats, QpError> {
    let qp = random_qp::<BENCH_NX, BENCH_NU>(n, BENCH_MAX_EQ, 0xB0B0 + n as u64);
    let opts = ClarabelOptions::default();
    solve_clarabel(&qp, None, &opts)?;
    let mut times = Vec::with_capacity(samples);
    for _ in 0..samples.max(1) {
        let t0 = Instant::now();
        solve_clarabel(&qp, None, &opts)?;
        times.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    Ok(BenchStats::from_times(n, times, 0, None))
}

/// Human-readable table: Riccati at `N = 14, 34, 67, 134` for every SIMD level
/// the CPU has, on dense dynamics and (`+si`) on the semi-implicit Euler
/// structure, and Clarabel at `N = 134`.
pub fn report(samples: usize) -> Result<String, QpError> {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<10} {:>4} {:>10} {:>10} {:>10} {:>10} {:>8}",
        "solver", "N", "median_us", "p95_us", "min_us", "Mflop", "GFLOP/s"
    );
    let best = SimdLevel::detect();
    for level in [SimdLevel::Scalar, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
        if level > best {
            continue;
        }
        for (n, si) in [14, 34, 67, 134].into_iter().flat_map(|n| [(n, false), (n, true)]) {
            let st = run(n, samples, Some(level), si)?;
            let _ = writeln!(
                s,
                "{:<10} {:>4} {:>10.1} {:>10.1} {:>10.1} {:>10.3} {:>8.2}",
                format!("{level:?}{}", if si { "+si" } else { "" }),
                n,
                st.median_us,
                st.p95_us,
                st.min_us,
                st.flops as f64 * 1e-6,
                st.gflops()
            );
        }
    }
    let st = run_clarabel(134, samples.div_ceil(20).max(5))?;
    let _ = writeln!(
        s,
        "{:<10} {:>4} {:>10.1} {:>10.1} {:>10.1} {:>10} {:>8}",
        "Clarabel", 134, st.median_us, st.p95_us, st.min_us, "-", "-"
    );
    Ok(s)
}
