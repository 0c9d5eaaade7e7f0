//! The planning-frequency benchmark of Table I: warm-started receding-horizon solves along a
//! walking trajectory, at the paper's horizons, with exactly 10 SQP iterations per solve (and,
//! separately, until converged): its MPC, start state and the row made of the solves. The walk
//! itself is a closed loop, so it runs in the driver (`hw_driver::bench`).

use serde::Serialize;

use models::{Model, NX};

use crate::reference::nominal_stance;
use crate::{Mpc, MpcSetup};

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
    /// How busy the SQP threads were in the linearization rounds: their core time over
    /// threads x the rounds' wall time (1 = no thread ever waited), over all timed solves.
    pub round_busy: f64,
    /// The Riccati backward recursion's core time over the rounds' wall time: the recursion is
    /// one sequential chain, so near 1 it is what bounds a round (the critical path).
    pub recursion_share: f64,
    /// Share of the timed solves that ran on more than one thread (with adaptive threads, the
    /// others ran on the solving thread alone: probes, or a machine busy with other work).
    pub team_share: f64,
    /// The paper's figure at this horizon, Hz.
    pub paper: Option<f64>,
}

/// Solves of the walk before the timed ones (1 s at 100 Hz: settling into the gait).
pub const SETTLE_SOLVES: u64 = 100;

/// The benchmark's walking speed, m/s.
pub const SPEED: f64 = 0.5;

/// The MPC of the benchmark: the heuristic reference walking at [`SPEED`] from the first solve,
/// the default settings with `horizon`, exactly 10 SQP iterations per solve or until converged.
pub fn setup(horizon: f64, fixed_iterations: bool) -> MpcSetup {
    let mut setup = MpcSetup { speed: SPEED, start_walking: true, ..MpcSetup::heuristic(horizon) };
    setup.settings.sqp.fixed_iterations = fixed_iterations;
    setup
}

/// The start state of the benchmark's walk: the nominal stance, at rest.
pub fn start_state(model: &Model) -> [f64; NX] {
    nominal_stance(model, SPEED, 0.0)
}

impl BenchRow {
    /// The row from the solves `mpc` made along a closed-loop walk ([`Mpc::history`]), the first
    /// [`SETTLE_SOLVES`] not counted (the window holds the last solves).
    pub fn from_walk(mpc: &Mpc, fixed_iterations: bool) -> BenchRow {
        let horizon = mpc.settings().horizon;
        let windowed = mpc.history.window();
        let before_window = mpc.history.solves().saturating_sub(windowed.len() as u64);
        let skip = SETTLE_SOLVES.saturating_sub(before_window) as usize;
        let stats: Vec<_> = windowed.into_iter().skip(skip).collect();
        let mut times: Vec<f64> = stats.iter().map(|s| s.total_time).collect();
        times.sort_by(f64::total_cmp);
        let n = times.len().max(1) as f64;
        let pick = |p: f64| {
            times.get(((times.len().saturating_sub(1)) as f64 * p).round() as usize).copied().unwrap_or(f64::NAN)
        };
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
            round_busy: ratio(
                stats.iter().map(|s| s.round_busy).sum(),
                stats.iter().map(|s| s.threads.max(1) as f64 * s.round_time).sum(),
            ),
            recursion_share: ratio(
                stats.iter().map(|s| s.recursion_chain).sum(),
                stats.iter().map(|s| s.round_time).sum(),
            ),
            team_share: stats.iter().filter(|s| s.threads > 1).count() as f64 / n,
            paper: PAPER_TABLE_I.iter().find(|(h, _)| (h - horizon).abs() < 1e-9).map(|p| p.1),
        }
    }
}

/// `a / b`, NaN when there is nothing to divide (no timed solve).
fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 {
        a / b
    } else {
        f64::NAN
    }
}
