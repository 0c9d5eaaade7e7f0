//! Timing of short calls: batches long enough for the clock, then median and p95 per call.

use std::hint::black_box;
use std::time::Instant;

/// Per-call timing statistics, nanoseconds.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Timing {
    /// Median over batches.
    pub median_ns: f64,
    /// 95th percentile over batches.
    pub p95_ns: f64,
    /// Fastest batch.
    pub min_ns: f64,
    /// Calls timed in all.
    pub calls: usize,
}

/// Time `f` for about `seconds`, in batches of `batch` calls.
pub fn time_calls<R>(seconds: f64, batch: usize, mut f: impl FnMut() -> R) -> Timing {
    // Warm up caches and branch predictors.
    for _ in 0..batch {
        black_box(f());
    }
    let mut per_call = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds || per_call.len() < 11 {
        let t = Instant::now();
        for _ in 0..batch {
            black_box(f());
        }
        per_call.push(t.elapsed().as_nanos() as f64 / batch as f64);
    }
    per_call.sort_by(f64::total_cmp);
    let pick = |p: f64| per_call[((per_call.len() - 1) as f64 * p).round() as usize];
    Timing { median_ns: pick(0.5), p95_ns: pick(0.95), min_ns: per_call[0], calls: per_call.len() * batch }
}

/// A one-line description of the machine (CPU model and core count).
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!("{cpu}, {cores} cores")
}

/// The instruction sets this build runs its hot paths with on this CPU (all are chosen at run
/// time; the baseline is what the binary was compiled for).
#[derive(Clone, Debug, serde::Serialize)]
pub struct InstructionSets {
    /// Target features the binary was compiled with (the floor every path can use).
    pub compiled: String,
    /// Riccati kernels of the QP.
    pub riccati: String,
    /// Node linearization (models::derivatives) and the Gauss-Newton products (problem.rs).
    pub linearization: String,
}

/// What [`InstructionSets`] reports for this binary on this CPU.
pub fn instruction_sets() -> InstructionSets {
    let mut compiled: Vec<&str> = Vec::new();
    macro_rules! compiled_with {
        ($($f:tt),*) => {$( if cfg!(target_feature = $f) { compiled.push($f); } )*};
    }
    compiled_with!("sse2", "sse4.2", "avx", "avx2", "fma", "avx512f");
    let riccati = format!("{:?}", mpc_runtime::qp::SimdLevel::detect());
    // As `models::derivatives::NodeLinearization::new` and the Gauss-Newton reduction dispatch.
    #[cfg(target_arch = "x86_64")]
    let (avx2, fma) = (std::arch::is_x86_feature_detected!("avx2"), std::arch::is_x86_feature_detected!("fma"));
    #[cfg(not(target_arch = "x86_64"))]
    let (avx2, fma) = (false, false);
    let linearization = match (avx2, fma) {
        (true, true) => "AVX2 + FMA",
        (true, false) => "AVX2 (no FMA)",
        _ => "baseline",
    }
    .to_string();
    InstructionSets { compiled: compiled.join(","), riccati, linearization }
}

impl std::fmt::Display for InstructionSets {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "compiled for {}; Riccati kernels {}; linearization {}",
            self.compiled, self.riccati, self.linearization
        )
    }
}
