//! The planning-frequency benchmark of Table I: warm-started receding-horizon solves along a
//! walking trajectory, at the paper's horizons, with exactly 10 SQP iterations per solve (and,
//! separately, until converged).

use serde::Serialize;

use models::Model;

use crate::closed_loop::{run_nominal, ClosedLoopConfig};
use crate::nominal::NominalSim;
use crate::reference::nominal_stance;
use crate::MpcSetup;

/// The paper's Table I (Ryzen 9 5950X, 10 SQP iterations), horizon (s) -> Hz.
pub const PAPER_TABLE_I: [(f64, f64); 4] = [(2.0, 270.0), (1.0, 480.0), (0.5, 670.0), (0.2, 850.0)];

/// One row of the benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    /// Horizon, s.
    pub horizon: f64,
    /// Shooting intervals.
    pub intervals: usize,
    /// Exactly 10 iterations (true) or until converged (false).
    pub fixed_iterations: bool,
    /// Solves timed.
    pub solves: usize,
    /// Median solve time, s.
    pub median: f64,
    /// 95th percentile, s.
    pub p95: f64,
    /// 1 / median, Hz.
    pub frequency: f64,
    /// Mean SQP iterations.
    pub mean_iterations: f64,
    /// Mean time per solve in linearization and assembly, s.
    pub linearization: f64,
    /// Mean time per solve in the QP, s.
    pub qp: f64,
    /// Mean time per solve in the line search, s.
    pub line_search: f64,
    /// The paper's figure at this horizon, Hz.
    pub paper: Option<f64>,
}

/// Walk at 0.5 m/s with the heuristic reference for `seconds` (after 1 s of settling into the
/// gait, not timed), re-planning at 100 Hz, and time every solve.
pub fn run(horizon: f64, fixed_iterations: bool, seconds: f64) -> BenchRow {
    let model = Model::amber3m();
    let mut setup = MpcSetup { speed: 0.5, start_walking: true, ..MpcSetup::heuristic(horizon) };
    setup.settings.sqp.fixed_iterations = fixed_iterations;
    let x0 = nominal_stance(&model, 0.5, 0.0);
    let (mut mpc, _) = setup.build(&model).expect("valid settings");
    let mut sim = NominalSim::new(&model, &x0, [true, false]);
    let cfg = ClosedLoopConfig { duration: 1.0 + seconds, ..Default::default() };
    let _ = run_nominal(&model, &mut mpc, &mut sim, &cfg);
    // The first 100 solves (1 s) are not timed; the window holds the last solves.
    let windowed = mpc.history.window();
    let skip = 100usize.saturating_sub(mpc.history.solves() as usize - windowed.len());
    let stats: Vec<_> = windowed.into_iter().skip(skip).collect();
    let mut times: Vec<f64> = stats.iter().map(|s| s.total_time).collect();
    times.sort_by(f64::total_cmp);
    let n = times.len().max(1) as f64;
    let pick =
        |p: f64| times.get(((times.len().saturating_sub(1)) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN);
    let median = pick(0.5);
    BenchRow {
        horizon,
        intervals: mpc.settings().intervals(),
        fixed_iterations,
        solves: times.len(),
        median,
        p95: pick(0.95),
        frequency: 1.0 / median,
        mean_iterations: stats.iter().map(|s| s.iterations as f64).sum::<f64>() / n,
        linearization: stats.iter().map(|s| s.linearization_time).sum::<f64>() / n,
        qp: stats.iter().map(|s| s.qp_time).sum::<f64>() / n,
        line_search: stats.iter().map(|s| s.line_search_time).sum::<f64>() / n,
        paper: PAPER_TABLE_I.iter().find(|(h, _)| (h - horizon).abs() < 1e-9).map(|p| p.1),
    }
}
