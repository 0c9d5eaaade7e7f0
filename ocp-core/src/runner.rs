//! A receding-horizon planner in its own thread (Fig. 3): the consumer posts the latest measured
//! state and its commands without waiting, the thread solves at its rate (or as fast as it can)
//! and publishes each new plan to a [`PlanSlot`]; only the plan, the latest state and the
//! commands are shared. What the planner is and what its commands mean is the layer above's
//! ([`RecedingHorizon`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::plan::{Plan, PlanSlot};
use crate::stats::SolveHistory;

/// What the planner thread runs: a receding-horizon controller that takes commands and solves
/// from a measured state, publishing plans of `NX` states and `NU` inputs.
pub trait RecedingHorizon<const NX: usize, const NU: usize>: Send + 'static {
    /// The phase label of the plan's nodes.
    type Phase: Copy + PartialEq + Send + Sync + 'static;
    /// A command (taken before the next solve).
    type Command: Copy + Send + 'static;
    /// Why a solve failed.
    type Failure: std::fmt::Display;
    /// Apply a command that came before the solve from the state of time `t`.
    fn apply(&mut self, t: f64, command: Self::Command);
    /// Solve from state `x` at time `t`.
    fn solve(&mut self, t: f64, x: &[f64; NX]) -> Result<Arc<Plan<NX, NU, Self::Phase>>, Self::Failure>;
}

/// Failed solves kept in full (the count covers all).
const FAILURES_KEPT: usize = 16;

/// Failed solves: how many, and the last [`FAILURES_KEPT`] (time, error), oldest first.
#[derive(Default)]
struct Failures {
    count: u64,
    last: std::collections::VecDeque<(f64, String)>,
}

/// Commands the inbox holds until the MPC thread takes them; a caller that finds it full is told
/// so ([`MpcThread::try_command`]) instead of the queue growing (which would allocate on the
/// caller's thread).
pub const INBOX_COMMANDS: usize = 32;

struct Inbox<const NX: usize, C> {
    state: Option<(f64, [f64; NX])>,
    fresh: bool,
    /// Queued commands (`try_command` keeps them within the capacity); the MPC thread swaps it with its own buffer
    /// of the same capacity, so that neither side ever allocates.
    commands: Vec<C>,
}

impl<const NX: usize, C> Default for Inbox<NX, C> {
    fn default() -> Self {
        Inbox { state: None, fresh: false, commands: Vec::with_capacity(INBOX_COMMANDS) }
    }
}

struct Shared<const NX: usize, const NU: usize, M: RecedingHorizon<NX, NU>> {
    inbox: Mutex<Inbox<NX, M::Command>>,
    wake: Condvar,
    plans: PlanSlot<Plan<NX, NU, M::Phase>>,
    stop: AtomicBool,
    log: Mutex<SolveHistory>,
    failures: Mutex<Failures>,
}

/// Handle of the planner's thread (the MPC thread).
pub struct MpcThread<M: RecedingHorizon<NX, NU>, const NX: usize, const NU: usize> {
    shared: Arc<Shared<NX, NU, M>>,
    handle: Option<JoinHandle<M>>,
}

impl<M: RecedingHorizon<NX, NU>, const NX: usize, const NU: usize> MpcThread<M, NX, NU> {
    /// Start the thread. With `rate_hz` it solves at most that often; without, as soon as a new
    /// state arrives.
    pub fn spawn(mut mpc: M, rate_hz: Option<f64>) -> Self {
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
                let mut commands = Vec::with_capacity(INBOX_COMMANDS);
                while !sh.stop.load(Ordering::Acquire) {
                    let (t, x) = {
                        let mut g = sh.inbox.lock().unwrap_or_else(|e| e.into_inner());
                        while !g.fresh && !sh.stop.load(Ordering::Acquire) {
                            g = sh.wake.wait_timeout(g, Duration::from_millis(50)).unwrap_or_else(|e| e.into_inner()).0;
                        }
                        if sh.stop.load(Ordering::Acquire) {
                            break;
                        }
                        g.fresh = false;
                        let (t, x) = g.state.expect("fresh implies a state");
                        std::mem::swap(&mut g.commands, &mut commands);
                        (t, x)
                    };
                    for c in commands.drain(..) {
                        mpc.apply(t, c);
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
                            g.last.push_back((t, f.to_string()));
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

    /// Post the latest measured state (never blocks on the solver; waits only for the inbox,
    /// which the MPC thread holds to take a state out).
    pub fn observe(&self, t: f64, x: &[f64; NX]) {
        let g = self.shared.inbox.lock().unwrap_or_else(|e| e.into_inner());
        self.post(g, t, x);
    }

    /// [`MpcThread::observe`] without waiting: false (nothing posted) when the MPC thread holds
    /// the inbox at this instant. For a real-time caller: std's mutex has no priority
    /// inheritance, so waiting for an MPC thread of lower priority preempted while it holds the
    /// inbox would last as long as its preemption.
    pub fn try_observe(&self, t: f64, x: &[f64; NX]) -> bool {
        match try_lock(&self.shared.inbox) {
            Some(g) => {
                self.post(g, t, x);
                true
            }
            None => false,
        }
    }

    fn post(&self, mut g: std::sync::MutexGuard<'_, Inbox<NX, M::Command>>, t: f64, x: &[f64; NX]) {
        g.state = Some((t, *x));
        g.fresh = true;
        drop(g);
        self.shared.wake.notify_one();
    }

    /// Queue a command; it takes effect before the next solve. Beyond [`INBOX_COMMANDS`] queued
    /// the queue grows (an allocation: not for a real-time caller, which uses `try_command`).
    pub fn command(&self, c: M::Command) {
        self.shared.inbox.lock().unwrap_or_else(|e| e.into_inner()).commands.push(c);
    }

    /// [`MpcThread::command`] without waiting and without allocating: false (not queued) when
    /// the MPC thread holds the inbox at this instant (see [`MpcThread::try_observe`]) or when
    /// [`INBOX_COMMANDS`] commands wait already.
    pub fn try_command(&self, c: M::Command) -> bool {
        match try_lock(&self.shared.inbox) {
            Some(mut g) if g.commands.len() < g.commands.capacity() => {
                g.commands.push(c);
                true
            }
            _ => false,
        }
    }

    /// The latest plan.
    pub fn latest_plan(&self) -> Option<Arc<Plan<NX, NU, M::Phase>>> {
        self.shared.plans.latest()
    }

    /// The latest plan without waiting ([`PlanSlot::try_latest`]): `None` when the MPC thread
    /// is publishing at this instant.
    pub fn try_latest_plan(&self) -> Option<Option<Arc<Plan<NX, NU, M::Phase>>>> {
        self.shared.plans.try_latest()
    }

    /// Statistics of the solves so far.
    pub fn stats(&self) -> SolveHistory {
        self.shared.log.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// `f` of the statistics of the solves so far, under the lock (no copy of the window).
    pub fn with_stats<T>(&self, f: impl FnOnce(&SolveHistory) -> T) -> T {
        f(&self.shared.log.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// `f` of the statistics of the solves and the failure count, without waiting: `None` when
    /// the MPC thread holds either at this instant (see [`MpcThread::try_observe`]).
    pub fn try_summary<T>(&self, f: impl FnOnce(&SolveHistory, u64) -> T) -> Option<T> {
        let failures = try_lock(&self.shared.failures)?.count;
        let log = try_lock(&self.shared.log)?;
        Some(f(&log, failures))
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

    /// Stop the thread and get the planner back.
    pub fn stop(mut self) -> Option<M> {
        self.shared.stop.store(true, Ordering::Release);
        self.shared.wake.notify_all();
        self.handle.take().and_then(|h| h.join().ok())
    }
}

fn try_lock<T>(m: &Mutex<T>) -> Option<std::sync::MutexGuard<'_, T>> {
    match m.try_lock() {
        Ok(g) => Some(g),
        Err(std::sync::TryLockError::Poisoned(e)) => Some(e.into_inner()),
        Err(std::sync::TryLockError::WouldBlock) => None,
    }
}

impl<M: RecedingHorizon<NX, NU>, const NX: usize, const NU: usize> Drop for MpcThread<M, NX, NU> {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.shared.wake.notify_all();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
