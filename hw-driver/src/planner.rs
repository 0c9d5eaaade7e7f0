//! Where the driver's plans come from: the MPC solved in the loop every MPC period of robot time
//! ([`SyncPlanner`], lock-step) or in its own thread ([`ThreadedPlanner`], wall clock).

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mpc_runtime::runner::{MpcCommand, MpcThread};
use mpc_runtime::stats::SolveHistory;
use mpc_runtime::{Mpc, Plan};

use crate::realtime::{RealtimeConfig, RealtimeStatus};

/// Summary of the planner's solves.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PlannerSummary {
    /// Successful solves.
    pub solves: usize,
    /// Failed solves.
    pub failures: usize,
    /// Mean solve time (s, wall).
    pub mean_solve_time: f64,
    /// Largest solve time (s, wall).
    pub max_solve_time: f64,
    /// 99th percentile of the solve time over the last solves (`mpc_runtime::stats::SOLVE_WINDOW`; s, wall).
    pub p99_solve_time: f64,
    /// Mean SQP iterations.
    pub mean_iterations: f64,
}

fn summarize(h: &SolveHistory, failures: u64) -> PlannerSummary {
    PlannerSummary {
        solves: h.solves() as usize,
        failures: failures as usize,
        mean_solve_time: h.mean_time(),
        max_solve_time: h.max_time(),
        p99_solve_time: h.time_quantile(0.99),
        mean_iterations: h.mean_iterations(),
    }
}

/// Where the plans come from: the MPC, solved in the loop or in its own thread.
/// `NX`, `NU`: the robot's state and input sizes (AMBER-3M's by default).
pub trait Planner<const NX: usize = { models::NX }, const NU: usize = { models::NU }> {
    /// The estimated state at robot time `t` (lock-step: solves when a solve is due).
    fn observe(&mut self, t: f64, x: &[f64; NX]);
    /// The latest plan.
    fn latest(&self) -> Option<Arc<Plan<NX, NU>>>;
    /// A command (mode, speed), effective before the next solve.
    fn command(&mut self, t: f64, c: MpcCommand);
    /// Post `x` and wait (at most `timeout`, wall) until a first plan exists.
    fn prime(&mut self, t: f64, x: &[f64; NX], timeout: Duration) -> bool;
    /// Statistics of the solves.
    fn summary(&self) -> PlannerSummary;
    /// The last failure message, if any.
    fn last_failure(&self) -> Option<String>;
}

/// The MPC solved synchronously every `period` seconds of robot time, in the loop's thread
/// (the lock-step mode).
pub struct SyncPlanner<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
> {
    mpc: Mpc<NQ, NJ, NX, NU, NA, NS>,
    period: f64,
    next: Option<f64>,
    plan: Option<Arc<Plan<NX, NU>>>,
    failures: u64,
    last_failure: Option<String>,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    SyncPlanner<NQ, NJ, NX, NU, NA, NS>
{
    /// Solve `mpc` every `period` seconds (0.01 = 100 Hz, the paper's).
    pub fn new(mpc: Mpc<NQ, NJ, NX, NU, NA, NS>, period: f64) -> Self {
        SyncPlanner { mpc, period, next: None, plan: None, failures: 0, last_failure: None }
    }

    /// The MPC.
    pub fn mpc(&self) -> &Mpc<NQ, NJ, NX, NU, NA, NS> {
        &self.mpc
    }

    /// The MPC, mutable.
    pub fn mpc_mut(&mut self) -> &mut Mpc<NQ, NJ, NX, NU, NA, NS> {
        &mut self.mpc
    }

    /// The MPC, after the run.
    pub fn into_mpc(self) -> Mpc<NQ, NJ, NX, NU, NA, NS> {
        self.mpc
    }

    fn solve(&mut self, t: f64, x: &[f64; NX]) {
        match self.mpc.solve(t, x) {
            Ok(p) => self.plan = Some(p),
            Err(f) => {
                self.failures += 1;
                self.last_failure = Some(format!("t = {t:.3}: {}", f.error));
            }
        }
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    Planner<NX, NU> for SyncPlanner<NQ, NJ, NX, NU, NA, NS>
{
    fn observe(&mut self, t: f64, x: &[f64; NX]) {
        // Half a control cycle of slack against rounding of the robot's time stamps.
        let due = match self.next {
            None => true,
            Some(n) => t >= n - 5e-4,
        };
        if due {
            self.solve(t, x);
            let n = self.next.unwrap_or(t);
            self.next = Some(if t > n + self.period { t + self.period } else { n + self.period });
        }
    }
    fn latest(&self) -> Option<Arc<Plan<NX, NU>>> {
        self.plan.clone()
    }
    fn command(&mut self, t: f64, c: MpcCommand) {
        match c {
            MpcCommand::SetMode(m) => self.mpc.set_mode(m, t),
            MpcCommand::SetSpeed(v) => self.mpc.set_speed(v, t),
            // A re-timed schedule makes the plan wrong about the contact now: solve at once.
            MpcCommand::Contact(e) => {
                if self.mpc.contact_event(e).is_some() {
                    self.next = None;
                }
            }
        }
    }
    fn prime(&mut self, t: f64, x: &[f64; NX], _timeout: Duration) -> bool {
        if self.plan.is_none() {
            self.solve(t, x);
            self.next = Some(t + self.period);
        }
        self.plan.is_some()
    }
    fn summary(&self) -> PlannerSummary {
        summarize(&self.mpc.history, self.failures)
    }
    fn last_failure(&self) -> Option<String> {
        self.last_failure.clone()
    }
}

/// The MPC in its own thread (`MpcThread`), the wall-clock mode. The control loop and the
/// MPC thread share a state slot, a plan slot and the solve statistics behind mutexes, which the
/// control thread never waits for: it uses `try_lock` and, when the MPC thread holds one at that
/// instant, keeps its commands for the next cycle, drops the state (the next cycle's replaces
/// it), and goes on with the plan and the statistics it has. std's mutex has no priority
/// inheritance: waiting for an MPC thread of lower priority (or of the normal policy),
/// preempted while it holds a slot, would stall the control loop as long as the preemption
/// lasts (measured before: an 18 ms cycle).
pub struct ThreadedPlanner<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
> {
    thread: MpcThread<NQ, NJ, NX, NU, NA, NS>,
    /// The latest plan read from the slot (kept when the slot was busy).
    plan: RefCell<Option<Arc<Plan<NX, NU>>>>,
    /// Commands not handed over yet, in order.
    pending_commands: VecDeque<MpcCommand>,
    /// Hand-overs that found a slot busy and were left for the next cycle.
    busy: Cell<u64>,
    /// The last statistics read (kept when the MPC thread was recording a solve).
    summary: Cell<PlannerSummary>,
}

/// Commands kept for the next cycle when the MPC thread's inbox is busy (more are queued with an
/// allocation: commands come a few times a step).
const PENDING_COMMANDS: usize = 16;

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    ThreadedPlanner<NQ, NJ, NX, NU, NA, NS>
{
    /// Start the MPC thread; it solves at most `rate_hz` times a second (`None`: as fast as new
    /// states arrive). It (and its SQP workers) run at the calling thread's scheduling policy
    /// ([`ThreadedPlanner::spawn_at`] starts it at another).
    pub fn spawn(mpc: Mpc<NQ, NJ, NX, NU, NA, NS>, rate_hz: Option<f64>) -> Self {
        ThreadedPlanner {
            thread: MpcThread::spawn(mpc, rate_hz),
            plan: RefCell::new(None),
            pending_commands: VecDeque::with_capacity(PENDING_COMMANDS),
            busy: Cell::new(0),
            summary: Cell::new(PlannerSummary::default()),
        }
    }

    /// [`ThreadedPlanner::spawn`] with the MPC thread (and the SQP workers it spawns) at `cfg`'s
    /// policy: below the control thread's `SCHED_FIFO`, or the normal policy. The calling
    /// thread keeps its own. Returns what the MPC thread got.
    pub fn spawn_at(
        mpc: Mpc<NQ, NJ, NX, NU, NA, NS>,
        rate_hz: Option<f64>,
        cfg: &RealtimeConfig,
    ) -> (Self, RealtimeStatus) {
        crate::realtime::spawn_at(cfg, || Self::spawn(mpc, rate_hz))
    }

    /// Stop the thread and get the MPC back.
    pub fn stop(self) -> Option<Mpc<NQ, NJ, NX, NU, NA, NS>> {
        self.thread.stop()
    }

    /// Hand-overs (state, command or plan) that found the MPC thread holding the slot and were
    /// left for the next cycle.
    pub fn busy_handovers(&self) -> u64 {
        self.busy.get()
    }

    /// Hand the pending commands over, oldest first, as far as the inbox is free.
    fn flush_commands(&mut self) {
        while let Some(&c) = self.pending_commands.front() {
            if !self.thread.try_command(c) {
                self.busy.set(self.busy.get() + 1);
                return;
            }
            self.pending_commands.pop_front();
        }
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    Planner<NX, NU> for ThreadedPlanner<NQ, NJ, NX, NU, NA, NS>
{
    fn observe(&mut self, t: f64, x: &[f64; NX]) {
        // Commands first: they take effect before the solve from this state. A state that finds
        // the inbox busy is dropped: the next cycle's replaces it.
        self.flush_commands();
        if !self.pending_commands.is_empty() || !self.thread.try_observe(t, x) {
            self.busy.set(self.busy.get() + 1);
        }
    }
    fn latest(&self) -> Option<Arc<Plan<NX, NU>>> {
        match self.thread.try_latest_plan() {
            Some(p) => {
                // Dropped outside the borrow: the last holder of a plan returns it to the pool.
                let old = std::mem::replace(&mut *self.plan.borrow_mut(), p.clone());
                drop(old);
                p
            }
            None => {
                self.busy.set(self.busy.get() + 1);
                self.plan.borrow().clone()
            }
        }
    }
    fn command(&mut self, _t: f64, c: MpcCommand) {
        self.pending_commands.push_back(c);
        self.flush_commands();
    }
    fn prime(&mut self, t: f64, x: &[f64; NX], timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        // Before the loop runs: waiting is fine, and the first plan must see the commands.
        for c in self.pending_commands.drain(..) {
            self.thread.command(c);
        }
        while self.thread.latest_plan().is_none() && Instant::now() < until {
            self.thread.observe(t, x);
            std::thread::sleep(Duration::from_millis(1));
        }
        *self.plan.borrow_mut() = self.thread.latest_plan();
        let failures = self.thread.failure_count();
        self.summary.set(self.thread.with_stats(|h| summarize(h, failures)));
        self.plan.borrow().is_some()
    }
    fn summary(&self) -> PlannerSummary {
        // The MPC thread holds the statistics for the few microseconds of recording a solve:
        // try for about as long, then answer with the last summary read.
        let start = Instant::now();
        loop {
            if let Some(s) = self.thread.try_summary(summarize) {
                self.summary.set(s);
                return s;
            }
            if start.elapsed() > Duration::from_micros(50) {
                return self.summary.get();
            }
            std::hint::spin_loop();
        }
    }
    fn last_failure(&self) -> Option<String> {
        self.thread.last_failure().map(|(t, e)| format!("t = {t:.3}: {e}"))
    }
}
