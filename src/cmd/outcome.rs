//! What a run ended as, and the exit status that says so (documented in `amber --help`,
//! `amber run --help` and the README):
//!
//! | status | outcome |
//! |---|---|
//! | 0 | walked as asked: ran to `--duration` with no fall and no safety fault |
//! | 1 | error (bad input, a file that cannot be read or written, a backend that fails) |
//! | 2 | usage (an unknown option, a missing value: clap) |
//! | 3 | the robot fell, the simulation diverged, or a safety fault stopped it |
//! | 4 | communication with the robot lost |
//! | 128 + n | stopped by signal n (SIGINT 130, SIGTERM 143, SIGHUP 129); log and summary finished |

use hw_driver::driver::{RunSummary, COMM_LOST_STOP};
use hw_driver::safety::SafetyFault;

/// The text `--help` shows for the exit statuses.
pub const EXIT_STATUS_HELP: &str = "Exit status: 0 walked as asked (ran to --duration, no fall, no safety fault); \
1 error; 2 usage; 3 the robot fell, the simulation diverged or a safety fault stopped it; \
4 communication with the robot lost; 128+N stopped by signal N (SIGINT 130, SIGTERM 143, SIGHUP 129), \
with the log and the summary finished.";

/// Lowest hip height (m) of AMBER-3M still walking; below it, it fell (another robot's:
/// [`fell_below`]).
pub const FELL_BELOW: f64 = 0.5;

/// Lowest hip height (m) of `model` still walking: [`FELL_BELOW`] scaled by its leg length
/// (0.46 m for RABBIT; exactly 0.5 m for AMBER-3M).
pub fn fell_below(model: &models::Model) -> f64 {
    FELL_BELOW * (model.leg_length(0) / models::Model::amber3m().leg_length(0))
}
/// Highest plausible hip height (m); above it (or not finite), the simulation diverged.
pub const DIVERGED_ABOVE: f64 = 2.0;

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Outcome {
    /// Ran to the end, no fall, no fault.
    Walked,
    /// The robot fell or the simulation diverged (what was seen).
    Fell(String),
    /// A safety fault or a robot fault stopped it.
    Fault(String),
    /// The robot was lost.
    CommLost(String),
    /// A stop signal ended the run (its number).
    Interrupted(i32),
}

impl Outcome {
    /// Decide from the driver's summary, the hip heights seen (lowest, highest; MuJoCo's
    /// truth or the estimator's), the robot's lowest hip still walking ([`fell_below`]) and the
    /// stop signal.
    pub fn of<const NJ: usize>(s: &RunSummary<NJ>, hip_z: (f64, f64), fell_below: f64, signal: Option<i32>) -> Outcome {
        let (lo, hi) = hip_z;
        // No sample at all (stopped before the first cycle): nothing fell.
        let seen = !(lo.is_nan() && hi.is_nan());
        let lost = s.stopped.as_deref().is_some_and(|w| w.starts_with(COMM_LOST_STOP))
            || s.faults.iter().any(|(_, f)| *f == SafetyFault::CommLoss);
        if lost {
            return Outcome::CommLost(s.stopped.clone().unwrap_or_else(|| "comm loss fault".into()));
        }
        if seen && (!(hi.is_finite() && lo.is_finite()) || hi > DIVERGED_ABOVE) {
            return Outcome::Fell(format!("the simulation diverged (hip height up to {hi:.3} m)"));
        }
        if seen && lo < fell_below {
            return Outcome::Fell(format!("fell (hip down to {lo:.3} m)"));
        }
        if let Some((t, f)) = s.faults.first() {
            return Outcome::Fault(format!("safety fault {} at {t:.3} s", f.name()));
        }
        if let Some(sig) = signal {
            return Outcome::Interrupted(sig);
        }
        match &s.stopped {
            Some(w) => Outcome::Fault(format!("stopped: {w}")),
            None => Outcome::Walked,
        }
    }

    /// The process exit status.
    pub fn exit_status(&self) -> i32 {
        match self {
            Outcome::Walked => 0,
            Outcome::Fell(_) | Outcome::Fault(_) => 3,
            Outcome::CommLost(_) => 4,
            Outcome::Interrupted(sig) => 128 + sig,
        }
    }

    /// A short name for the JSON summary.
    pub fn name(&self) -> &'static str {
        match self {
            Outcome::Walked => "walked",
            Outcome::Fell(_) => "fell",
            Outcome::Fault(_) => "fault",
            Outcome::CommLost(_) => "comm_lost",
            Outcome::Interrupted(_) => "interrupted",
        }
    }

    /// One line for stderr.
    pub fn describe(&self) -> String {
        match self {
            Outcome::Walked => "outcome: walked as asked (exit 0)".into(),
            Outcome::Fell(w) | Outcome::Fault(w) | Outcome::CommLost(w) => {
                format!("outcome: {} — {w} (exit {})", self.name(), self.exit_status())
            }
            Outcome::Interrupted(sig) => format!(
                "outcome: interrupted by {} (exit {})",
                hw_driver::log::signal::signal_name(*sig),
                self.exit_status()
            ),
        }
    }
}
