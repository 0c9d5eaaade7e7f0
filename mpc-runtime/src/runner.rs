//! The MPC in its own thread (Fig. 3): the consumer posts the latest measured state without
//! waiting, the thread solves at its rate (or as fast as it can) and publishes each new plan to a
//! [`PlanSlot`]; only the plan and the latest state are shared.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use models::NX;

use crate::mpc::Mpc;
use crate::plan::{Plan, PlanSlot};
use crate::schedule::{ContactEvent, Mode};
use crate::stats::SolveHistory;

/// A command to the MPC thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MpcCommand {
    /// Change the locomotion mode.
    SetMode(Mode),
    /// Change the commanded speed.
    SetSpeed(f64),
    /// A contact event of the robot ([`Mpc::contact_event`]).
    Contact(ContactEvent),
}

/// Failed solves kept in full (the count covers all).
const FAILURES_KEPT: usize = 16;

/// Failed solves: how many, and the last [`FAILURES_KEPT`] (time, error), oldest first.
#[derive(Default)]
struct Failures {
    count: u64,
    last: std::collections::VecDeque<(f64, String)>,
}

#[derive(Default)]
struct Inbox {
    state: Option<(f64, [f64; NX])>,
    fresh: bool,
    commands: Vec<MpcCommand>,
}

struct Shared {
    inbox: Mutex<Inbox>,
    wake: Condvar,
    plans: PlanSlot,
    stop: AtomicBool,
    log: Mutex<SolveHistory>,
    failures: Mutex<Failures>,
}

/// Handle of the MPC thread.
pub struct MpcThread {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<Mpc>>,
}

impl MpcThread {
    /// Start the thread. With `rate_hz` it solves at most that often; without, as soon as a new
    /// state arrives.
    pub fn spawn(mut mpc: Mpc, rate_hz: Option<f64>) -> Self {
        let shared = Arc::new(Shared {
            inbox: Mutex::new(Inbox::default()),
            wake: Condvar::new(),
            plans: PlanSlot::default(),
            stop: AtomicBool::new(false),
            log: Mutex::new(SolveHistory::default()),
            failures: Mutex::new(Failures::default()),
        });
        let sh = shared.clone();
        let period = rate_hz.map(|r| Duration::from_secs_f64(1.0 / r));
        let handle = std::thread::Builder::new()
            .name("mpc".into())
            .spawn(move || {
                let mut next = Instant::now();
                while !sh.stop.load(Ordering::Acquire) {
                    let (t, x, commands) = {
                        let mut g = sh.inbox.lock().unwrap_or_else(|e| e.into_inner());
                        while !g.fresh && !sh.stop.load(Ordering::Acquire) {
                            g = sh.wake.wait_timeout(g, Duration::from_millis(50)).unwrap_or_else(|e| e.into_inner()).0;
                        }
                        if sh.stop.load(Ordering::Acquire) {
                            break;
                        }
                        g.fresh = false;
                        let (t, x) = g.state.expect("fresh implies a state");
                        (t, x, std::mem::take(&mut g.commands))
                    };
                    for c in commands {
                        match c {
                            MpcCommand::SetMode(m) => mpc.set_mode(m, t),
                            MpcCommand::SetSpeed(v) => mpc.set_speed(v, t),
                            MpcCommand::Contact(e) => {
                                mpc.contact_event(e);
                            }
                        }
                    }
                    match mpc.solve(t, &x) {
                        Ok(plan) => {
                            sh.log.lock().unwrap_or_else(|e| e.into_inner()).record(&plan.stats);
                            sh.plans.publish(plan);
                        }
                        Err(f) => {
                            let mut g = sh.failures.lock().unwrap_or_else(|e| e.into_inner());
                            g.count += 1;
                            if g.last.len() == FAILURES_KEPT {
                                g.last.pop_front();
                            }
                            g.last.push_back((t, f.error.to_string()));
                        }
                    }
                    if let Some(p) = period {
                        next += p;
                        let now = Instant::now();
                        if next > now {
                            std::thread::sleep(next - now);
                        } else {
                            next = now;
                        }
                    }
                }
                mpc
            })
            .expect("spawn the MPC thread");
        MpcThread { shared, handle: Some(handle) }
    }

    /// Post the latest measured state (never blocks on the solver).
    pub fn observe(&self, t: f64, x: &[f64; NX]) {
        let mut g = self.shared.inbox.lock().unwrap_or_else(|e| e.into_inner());
        g.state = Some((t, *x));
        g.fresh = true;
        drop(g);
        self.shared.wake.notify_one();
    }

    /// Queue a command; it takes effect before the next solve.
    pub fn command(&self, c: MpcCommand) {
        self.shared.inbox.lock().unwrap_or_else(|e| e.into_inner()).commands.push(c);
    }

    /// The latest plan.
    pub fn latest_plan(&self) -> Option<Arc<Plan>> {
        self.shared.plans.latest()
    }

    /// Statistics of the solves so far.
    pub fn stats(&self) -> SolveHistory {
        self.shared.log.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// `f` of the statistics of the solves so far, under the lock (no copy of the window).
    pub fn with_stats<T>(&self, f: impl FnOnce(&SolveHistory) -> T) -> T {
        f(&self.shared.log.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Failed solves so far.
    pub fn failure_count(&self) -> u64 {
        self.shared.failures.lock().unwrap_or_else(|e| e.into_inner()).count
    }

    /// The last failed solve (time, error).
    pub fn last_failure(&self) -> Option<(f64, String)> {
        self.shared.failures.lock().unwrap_or_else(|e| e.into_inner()).last.back().cloned()
    }

    /// The last few failed solves (time, error), oldest first.
    pub fn failures(&self) -> Vec<(f64, String)> {
        self.shared.failures.lock().unwrap_or_else(|e| e.into_inner()).last.iter().cloned().collect()
    }

    /// Stop the thread and get the MPC back.
    pub fn stop(mut self) -> Option<Mpc> {
        self.shared.stop.store(true, Ordering::Release);
        self.shared.wake.notify_all();
        self.handle.take().and_then(|h| h.join().ok())
    }
}

impl Drop for MpcThread {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.shared.wake.notify_all();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
