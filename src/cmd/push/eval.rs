//! `amber eval push`'s evaluation: the sweep of forces of one configuration, each force one
//! trial ([`hw_driver::campaign::push::push_trial`]) recorded for the plots.

use std::io::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use hw_driver::campaign::push::{push_trial, PushSetup, PushTrial};

use super::{Config, PushArgs};
use crate::runplot::Trace;

/// One trial and its ground truth (the plots).
#[derive(Clone, Debug)]
pub(super) struct Trial {
    pub(super) result: PushTrial,
    pub(super) trace: Trace,
}

impl std::ops::Deref for Trial {
    type Target = PushTrial;
    fn deref(&self) -> &PushTrial {
        &self.result
    }
}

/// The sweep of one configuration.
#[derive(Clone, Debug)]
pub(super) struct Outcome {
    pub(super) config: Config,
    pub(super) trials: Vec<Trial>,
    pub(super) error: Option<String>,
}

impl Outcome {
    /// The largest force survived with every smaller force tried also survived.
    pub(super) fn best(&self) -> Option<&Trial> {
        let mut sorted: Vec<&Trial> = self.trials.iter().collect();
        sorted.sort_by(|a, b| a.force.total_cmp(&b.force));
        let mut best = None;
        for t in sorted {
            if !t.survived {
                break;
            }
            best = Some(t);
        }
        best
    }

    pub(super) fn first_failure(&self) -> Option<&Trial> {
        self.trials.iter().filter(|t| !t.survived).min_by(|a, b| a.force.total_cmp(&b.force))
    }
}

fn trial(s: &PushSetup, cfg: Config, force: f64, threads: usize) -> Result<Trial, String> {
    let mut trace = <Trace>::default();
    let result = push_trial(s, cfg.controller.push(), cfg.horizon, force, threads, |p| {
        trace.record(p.t, p.q, p.qd, p.tau, p.forces)
    })?;
    Ok(Trial { result, trace })
}

/// The live progress line.
pub(super) struct Progress {
    pub(super) started: Instant,
    pub(super) configs: usize,
    pub(super) done: AtomicUsize,
    pub(super) trials: AtomicUsize,
    pub(super) last: Mutex<String>,
}

impl Progress {
    pub(super) fn report(&self, what: String) {
        let done = self.done.load(Ordering::Relaxed);
        let width = 24;
        let filled = (width * done).checked_div(self.configs).unwrap_or(width);
        let bar: String = (0..width).map(|i| if i < filled { '#' } else { '.' }).collect();
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        *last = what;
        let el = self.started.elapsed().as_secs();
        eprint!(
            "\r[{bar}] {done}/{} configurations, {} trials, {}:{:02}  {:<60}",
            self.configs,
            self.trials.load(Ordering::Relaxed),
            el / 60,
            el % 60,
            truncate(&last, 60)
        );
        let _ = std::io::stderr().flush();
    }
}

fn truncate(s: &str, n: usize) -> String {
    s.chars().take(n).collect()
}

/// The forces of a sweep: coarse steps up to the first failure, then 1 N steps from the last
/// force survived.
pub(super) fn sweep(s: &PushSetup, a: &PushArgs, cfg: Config, threads: usize, progress: &Progress) -> Outcome {
    let mut out = Outcome { config: cfg, trials: Vec::new(), error: None };
    let run = |f: f64, out: &mut Outcome| -> Option<bool> {
        match trial(s, cfg, f, threads) {
            Ok(t) => {
                let ok = t.survived;
                progress.trials.fetch_add(1, Ordering::Relaxed);
                progress.report(format!("{}: {f} N {}", cfg.name(), if ok { "survived" } else { "failed" }));
                out.trials.push(t);
                Some(ok)
            }
            Err(e) => {
                out.error = Some(format!("{f} N: {e}"));
                None
            }
        }
    };
    if !a.forces.is_empty() {
        for &f in &a.forces {
            if run(f, &mut out).is_none() {
                break;
            }
        }
        return out;
    }
    let coarse = a.coarse.max(1.0);
    let mut last_ok: Option<f64> = None;
    let mut failed_at = None;
    let mut f = 0.0;
    while f <= a.max_force + 1e-9 {
        match run(f, &mut out) {
            None => return out,
            Some(true) => last_ok = Some(f),
            Some(false) => {
                failed_at = Some(f);
                break;
            }
        }
        f += coarse;
    }
    if let (Some(ok), Some(fail)) = (last_ok, failed_at) {
        let mut f = ok + 1.0;
        while f < fail - 1e-9 {
            if run(f, &mut out) != Some(true) {
                break;
            }
            f += 1.0;
        }
    }
    out
}
