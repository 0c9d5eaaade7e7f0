//! A persistent team of worker threads for the SQP's per-stage work.
//!
//! The solver hands the team one job per phase (linearize, line-search trial) many times per
//! solve, a few hundred microseconds each. Spawning scoped threads for each costs about 50 us on
//! a virtual machine and a condition-variable wake-up about as much; a worker that spins on an
//! atomic counter picks a job up in a few microseconds. So the workers spin for
//! [`TeamSettings::spin`] after each job (long enough to bridge the serial parts of an SQP
//! iteration) and then park, so that an idle MPC (between solves) costs no CPU.
//!
//! [`Team::run`] calls `job(0)` on the calling thread and `job(1)`..`job(threads - 1)` on the
//! workers, and returns when all have finished: the job may borrow from the caller's stack, as
//! with `std::thread::scope`. Which thread runs which index never changes, so a caller that maps
//! indices to fixed ranges of stages keeps each range in one core's cache.

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Busy-wait phase of [`wait_until`] before it starts yielding the CPU.
const BUSY_WAIT: Duration = Duration::from_micros(20);

/// Wait until `ready()`: spin for a few microseconds (a hand-over between the team's threads
/// takes that long), then yield the CPU between checks, so that a thread that waits for one the
/// operating system has preempted (the machine has more runnable threads than cores: the
/// driver's control thread, the simulator) lets it run instead of burning its time slice.
pub fn wait_until(ready: impl Fn() -> bool) {
    let start = Instant::now();
    let mut spins = 0u32;
    while !ready() {
        spins = spins.wrapping_add(1);
        if spins >= 64 && start.elapsed() > BUSY_WAIT {
            std::thread::yield_now();
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Settings of a [`Team`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TeamSettings {
    /// Threads, the caller included (1: no workers; jobs run on the caller).
    pub threads: usize,
    /// How long a worker spins for the next job before it parks.
    pub spin: Duration,
}

impl Default for TeamSettings {
    fn default() -> Self {
        TeamSettings { threads: 2, spin: Duration::from_micros(300) }
    }
}

/// The job of the current round, with its lifetime erased (see the safety note in `run`).
type JobPtr = *const (dyn Fn(usize) + Sync);

struct Shared {
    /// Round counter: a worker runs the job of every round it sees.
    round: AtomicU64,
    /// Workers that have finished the current round.
    finished: AtomicUsize,
    /// The current round's job; written by the caller before `round` is bumped.
    job: UnsafeCell<Option<JobPtr>>,
    /// Per worker: parked (or about to park) and needing an unpark.
    sleeping: Vec<AtomicBool>,
    /// A worker's panic in the current round, re-raised by the caller.
    panic: Mutex<Option<Box<dyn Any + Send>>>,
    shutdown: AtomicBool,
    spin: Duration,
}

// SAFETY: `job` is written only by the caller of `run` while no worker reads it (all workers
// have finished the previous round), and read by workers only between the `round` bump and their
// `finished` increment, during which the caller does not write it.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// A persistent team of threads (see the module documentation). It can move to another thread
/// but not be shared between threads (`!Sync`): one round at a time, from one caller.
pub struct Team {
    shared: Arc<Shared>,
    workers: Vec<JoinHandle<()>>,
    owner: std::thread::ThreadId,
    _one_caller: std::marker::PhantomData<std::cell::Cell<()>>,
}

impl Team {
    /// A team of `settings.threads` threads (the caller and `threads - 1` workers). The workers
    /// are spawned from the calling thread and so inherit its scheduling policy and priority:
    /// create the team on the thread that will call [`run`](Self::run).
    pub fn new(settings: TeamSettings) -> Self {
        let n_workers = settings.threads.max(1) - 1;
        let shared = Arc::new(Shared {
            round: AtomicU64::new(0),
            finished: AtomicUsize::new(0),
            job: UnsafeCell::new(None),
            sleeping: (0..n_workers).map(|_| AtomicBool::new(false)).collect(),
            panic: Mutex::new(None),
            shutdown: AtomicBool::new(false),
            spin: settings.spin,
        });
        let workers = (0..n_workers)
            .map(|w| {
                let shared = Arc::clone(&shared);
                std::thread::Builder::new()
                    .name(format!("sqp-worker-{}", w + 1))
                    .spawn(move || worker(&shared, w))
                    .expect("spawn an SQP worker thread")
            })
            .collect();
        Team { shared, workers, owner: std::thread::current().id(), _one_caller: std::marker::PhantomData }
    }

    /// The thread that created the team (its workers inherited that thread's scheduling policy
    /// and priority).
    pub fn owner(&self) -> std::thread::ThreadId {
        self.owner
    }

    /// Threads of the team, the caller included.
    pub fn threads(&self) -> usize {
        self.workers.len() + 1
    }

    /// Run `job(i)` for every thread index `i` (0 on the caller) and wait for all. A panic in
    /// any of them is re-raised here after all have finished.
    pub fn run<F: Fn(usize) + Sync>(&self, job: F) {
        if self.workers.is_empty() {
            job(0);
            return;
        }
        let s = &*self.shared;
        let dyn_job: &(dyn Fn(usize) + Sync) = &job;
        // SAFETY: the pointer outlives its uses: this function does not return (nor unwind)
        // before every worker has finished the round (the wait below runs even if `job(0)`
        // panics), and the slot is cleared before returning.
        let erased: JobPtr = unsafe { std::mem::transmute::<&(dyn Fn(usize) + Sync), JobPtr>(dyn_job) };
        unsafe { *s.job.get() = Some(erased) };
        s.finished.store(0, Ordering::SeqCst);
        s.round.fetch_add(1, Ordering::SeqCst);
        for (w, handle) in self.workers.iter().enumerate() {
            if s.sleeping[w].load(Ordering::SeqCst) {
                handle.thread().unpark();
            }
        }
        let mine = catch_unwind(AssertUnwindSafe(|| job(0)));
        wait_until(|| s.finished.load(Ordering::Acquire) >= self.workers.len());
        unsafe { *s.job.get() = None };
        if let Err(p) = mine {
            resume_unwind(p);
        }
        if let Some(p) = s.panic.lock().unwrap_or_else(|e| e.into_inner()).take() {
            resume_unwind(p);
        }
    }
}

fn worker(s: &Shared, w: usize) {
    let mut seen = 0u64;
    loop {
        // Wait for the next round: spin, then park.
        let start = Instant::now();
        let mut spins = 0u32;
        loop {
            if s.shutdown.load(Ordering::Acquire) {
                return;
            }
            let r = s.round.load(Ordering::Acquire);
            if r != seen {
                seen = r;
                break;
            }
            spins = spins.wrapping_add(1);
            if spins.is_multiple_of(64) && start.elapsed() > s.spin {
                s.sleeping[w].store(true, Ordering::SeqCst);
                // Re-check after announcing the sleep (the caller bumps `round`, then reads
                // `sleeping`: one of the two sees the other's write).
                if s.round.load(Ordering::SeqCst) == seen && !s.shutdown.load(Ordering::SeqCst) {
                    std::thread::park();
                }
                s.sleeping[w].store(false, Ordering::SeqCst);
            } else if start.elapsed() > BUSY_WAIT {
                std::thread::yield_now();
            } else {
                std::hint::spin_loop();
            }
        }
        // SAFETY: see `Shared`; the caller keeps the job alive until `finished` counts us.
        let job = unsafe { (*s.job.get()).expect("a job for the round") };
        let result = catch_unwind(AssertUnwindSafe(|| unsafe { (*job)(w + 1) }));
        if let Err(p) = result {
            *s.panic.lock().unwrap_or_else(|e| e.into_inner()) = Some(p);
        }
        s.finished.fetch_add(1, Ordering::Release);
    }
}

impl Drop for Team {
    fn drop(&mut self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        for handle in &self.workers {
            handle.thread().unpark();
        }
        for handle in self.workers.drain(..) {
            let _ = handle.join();
        }
    }
}

/// Most parts a slice can be split into by [`Parts`] (and most threads of a [`Team`] the SQP
/// uses).
pub const MAX_PARTS: usize = 8;

/// A slice cut at fixed boundaries into contiguous parts, each taken (mutably) by one thread of
/// a [`Team`] round: `bounds[i]..bounds[i + 1]` is part `i`. Taking a part twice panics, so the
/// parts are disjoint borrows whatever the caller does.
pub struct Parts<'a, T> {
    ptr: *mut T,
    len: usize,
    bounds: [usize; MAX_PARTS + 1],
    parts: usize,
    taken: [AtomicBool; MAX_PARTS],
    _borrow: std::marker::PhantomData<&'a mut [T]>,
}

// SAFETY: `Parts` hands out disjoint `&mut [T]` (checked by `taken`), so sharing it between
// threads is sharing `&mut [T]` pieces, which needs `T: Send`.
unsafe impl<T: Send> Sync for Parts<'_, T> {}

impl<'a, T> Parts<'a, T> {
    /// Cut `slice` at `bounds` (non-decreasing, first 0, last at most `slice.len()`; at most
    /// [`MAX_PARTS`] parts). Elements past the last bound belong to no part.
    pub fn new(slice: &'a mut [T], bounds: &[usize]) -> Self {
        let parts = bounds.len().saturating_sub(1);
        assert!((1..=MAX_PARTS).contains(&parts), "1..={MAX_PARTS} parts, got {parts}");
        assert!(bounds[0] == 0 && bounds.windows(2).all(|w| w[0] <= w[1]) && bounds[parts] <= slice.len());
        let mut b = [0; MAX_PARTS + 1];
        b[..bounds.len()].copy_from_slice(bounds);
        Parts {
            ptr: slice.as_mut_ptr(),
            len: slice.len(),
            bounds: b,
            parts,
            taken: core::array::from_fn(|_| AtomicBool::new(false)),
            _borrow: std::marker::PhantomData,
        }
    }

    /// Part `i` and the index of its first element. Panics if part `i` was taken before.
    #[allow(clippy::mut_from_ref)] // disjoint parts, each handed out once (the `taken` flags)
    pub fn take(&self, i: usize) -> (usize, &mut [T]) {
        assert!(i < self.parts, "part {i} of {}", self.parts);
        assert!(!self.taken[i].swap(true, Ordering::AcqRel), "part {i} taken twice");
        let (lo, hi) = (self.bounds[i], self.bounds[i + 1]);
        debug_assert!(hi <= self.len);
        // SAFETY: parts are disjoint ranges inside the slice, each handed out once.
        (lo, unsafe { std::slice::from_raw_parts_mut(self.ptr.add(lo), hi - lo) })
    }
}

/// Solves between two probes of the thread count not in use ([`ThreadChoice`]).
pub const PROBE_EVERY: u32 = 50;

/// Consecutive solves a probe makes with the other count (the first one also pays for waking
/// the parked workers, so the probe is judged by the median of its solves).
pub const PROBE_SOLVES: usize = 3;

/// Recent solves per count whose median stands for it.
const RECENT: usize = 8;

/// How much faster, as a fraction, the other thread count must have been to be switched to
/// (measurements of single solves on a shared machine scatter; without a margin the choice
/// would flap).
const SWITCH_MARGIN: f64 = 0.1;

/// Which of two thread counts the next solve uses: the whole team, or the calling thread alone.
///
/// On an idle machine a team of two solves the Table I walk 1.3-1.4 times faster than one
/// thread; on a machine that also runs other work it is slower (measured with two builds
/// beside it: 73 against 92 Hz at the 2.0 s horizon, 188 against 604 Hz at 0.5 s), because the
/// pipeline's hand-overs wait for whichever thread the operating system has preempted. Since a
/// solve's result does not depend on how many threads compute it (the parts change who
/// computes what, not the arithmetic), the count can follow the machine: every [`PROBE_EVERY`]
/// solves, [`PROBE_SOLVES`] solves run with the other count, and the choice switches when
/// their median time per SQP iteration beats the median of the last [`RECENT`] solves with the
/// count in use by [`SWITCH_MARGIN`]. Medians, because a host that takes a CPU for a few
/// milliseconds makes single solves several times slower.
#[derive(Clone, Copy, Debug)]
pub struct ThreadChoice {
    /// Seconds per SQP iteration of the latest solves, per count `[alone, team]` (a ring).
    recent: [[f64; RECENT]; 2],
    seen: [usize; 2],
    team: bool,
    since_probe: u32,
    probe_left: usize,
}

impl Default for ThreadChoice {
    fn default() -> Self {
        ThreadChoice { recent: [[0.0; RECENT]; 2], seen: [0; 2], team: true, since_probe: 0, probe_left: 0 }
    }
}

impl ThreadChoice {
    /// Whether the next solve uses the whole team (else the calling thread alone).
    pub fn next_uses_team(&mut self) -> bool {
        if self.probe_left == 0 {
            self.since_probe += 1;
            // The first probe of the other count comes early (after a few solves to warm up).
            let due = if self.seen[!self.team as usize] == 0 { RECENT as u32 } else { PROBE_EVERY };
            if self.since_probe >= due {
                self.since_probe = 0;
                self.probe_left = PROBE_SOLVES;
            }
        }
        self.team != (self.probe_left > 0)
    }

    /// Record a solve's time per SQP iteration (s), made with the team or alone as
    /// [`next_uses_team`](Self::next_uses_team) said; at the end of a probe, choose the count.
    pub fn record(&mut self, team: bool, per_iteration: f64) {
        let probing = self.probe_left > 0;
        if per_iteration.is_finite() && per_iteration > 0.0 {
            let m = team as usize;
            self.recent[m][self.seen[m] % RECENT] = per_iteration;
            self.seen[m] += 1;
        }
        if !probing {
            return;
        }
        self.probe_left -= 1;
        if self.probe_left > 0 {
            return;
        }
        let other = self.median(!self.team, PROBE_SOLVES);
        let current = self.median(self.team, RECENT);
        if other < (1.0 - SWITCH_MARGIN) * current {
            self.team = !self.team;
        }
    }

    /// Median of the latest `n` recorded solves with the team or alone (infinite if none).
    fn median(&self, team: bool, n: usize) -> f64 {
        let m = team as usize;
        let n = n.min(self.seen[m]).min(RECENT);
        if n == 0 {
            return f64::INFINITY;
        }
        let mut v = [0.0; RECENT];
        for (i, slot) in v[..n].iter_mut().enumerate() {
            *slot = self.recent[m][(self.seen[m] - 1 - i) % RECENT];
        }
        v[..n].sort_by(f64::total_cmp);
        v[n / 2]
    }

    /// Whether the team is the count in use (probes aside).
    pub fn prefers_team(&self) -> bool {
        self.team
    }
}

impl std::fmt::Debug for Team {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Team").field("threads", &self.threads()).field("spin", &self.shared.spin).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicUsize;

    /// Drive a [`ThreadChoice`] for `solves` solves with the given times per iteration (s) for
    /// one thread and the team; returns how many used the team.
    fn drive(choice: &mut ThreadChoice, solves: usize, alone: f64, team: f64) -> usize {
        (0..solves)
            .filter(|_| {
                let t = choice.next_uses_team();
                choice.record(t, if t { team } else { alone });
                t
            })
            .count()
    }

    #[test]
    fn the_thread_choice_follows_the_faster_count_and_probes_the_other() {
        let probes = |solves: usize| solves / PROBE_EVERY as usize * PROBE_SOLVES;
        let mut c = ThreadChoice::default();
        // Idle machine: the team is faster; a probe alone after RECENT solves, then one every
        // PROBE_EVERY solves, each of PROBE_SOLVES solves.
        let used = drive(&mut c, 400, 1.0e-3, 0.7e-3);
        assert!(c.prefers_team());
        assert!(used >= 400 - PROBE_SOLVES - probes(400), "{used} of 400 on the team");
        // The first solve of each probe is slow (waking the workers, or the host took a CPU):
        // the median decides, the team stays.
        let mut k = 0;
        for _ in 0..400 {
            let t = c.next_uses_team();
            let slow = if k % PROBE_SOLVES == 0 { 3.0 } else { 1.0 };
            c.record(t, if t { 0.7e-3 } else { 1.0e-3 * slow });
            if !t {
                k += 1;
            }
        }
        assert!(c.prefers_team());
        // The machine gets busy (the team twice as slow as one thread): the next probe alone
        // switches, and the team is then only probed.
        let used = drive(&mut c, 400, 1.0e-3, 2.0e-3);
        assert!(!c.prefers_team());
        assert!(used <= PROBE_EVERY as usize + probes(400), "{used} solves on the team");
        // Idle again, the team's probe solves slow at their start (parked workers wake): back
        // to the team at its next probe all the same.
        let mut first = true;
        for _ in 0..(PROBE_EVERY as usize + PROBE_SOLVES) {
            let t = c.next_uses_team();
            let time = if t && first {
                2.0e-3
            } else if t {
                0.7e-3
            } else {
                1.0e-3
            };
            first &= !t;
            c.record(t, time);
        }
        assert!(c.prefers_team());
        // Within the margin no switch: a team 5 % slower stays (no flapping on noise).
        drive(&mut c, 500, 1.0e-3, 1.05e-3);
        assert!(c.prefers_team());
        // Failed or empty solves (no time) are not recorded.
        let before = (c.recent, c.seen);
        c.record(true, f64::NAN);
        c.record(true, 0.0);
        assert_eq!(format!("{before:?}"), format!("{:?}", (c.recent, c.seen)));
    }

    #[test]
    fn every_index_runs_once_per_round_and_borrows_work() {
        for threads in [1, 2, 3] {
            let team = Team::new(TeamSettings { threads, spin: Duration::from_micros(50) });
            let mut data = vec![0usize; 1000];
            for round in 0..200 {
                let counts: Vec<AtomicUsize> = (0..threads).map(|_| AtomicUsize::new(0)).collect();
                let chunks: Vec<Mutex<&mut [usize]>> =
                    data.chunks_mut(1000usize.div_ceil(threads)).map(Mutex::new).collect();
                team.run(|i| {
                    counts[i].fetch_add(1, Ordering::Relaxed);
                    for v in chunks[i].lock().unwrap().iter_mut() {
                        *v += 1;
                    }
                });
                assert!(counts.iter().all(|c| c.load(Ordering::Relaxed) == 1));
                drop(chunks);
                assert!(data.iter().all(|&v| v == round + 1));
                if round % 50 == 0 {
                    // Let the workers park, then wake them.
                    std::thread::sleep(Duration::from_millis(2));
                }
            }
        }
    }

    #[test]
    fn parts_are_disjoint_and_taken_once() {
        let mut v: Vec<usize> = (0..10).collect();
        let parts = Parts::new(&mut v, &[0, 3, 3, 10]);
        let (lo, a) = parts.take(0);
        assert_eq!((lo, a.len()), (0, 3));
        let (lo, b) = parts.take(2);
        assert_eq!((lo, b.len()), (3, 7));
        a[0] = 100;
        b[0] = 200;
        assert!(parts.take(1).1.is_empty());
        assert!(catch_unwind(AssertUnwindSafe(|| parts.take(0).1.len())).is_err());
        assert!(catch_unwind(AssertUnwindSafe(|| parts.take(3).1.len())).is_err());
        assert_eq!((v[0], v[3]), (100, 200));
    }

    #[test]
    fn a_panic_in_a_worker_reaches_the_caller_and_the_team_goes_on() {
        let team = Team::new(TeamSettings { threads: 2, spin: Duration::from_micros(50) });
        let r = catch_unwind(AssertUnwindSafe(|| team.run(|i| assert!(i == 0, "worker {i} fails"))));
        assert!(r.is_err());
        let r = catch_unwind(AssertUnwindSafe(|| team.run(|i| assert!(i == 1, "caller fails"))));
        assert!(r.is_err());
        let hits = AtomicUsize::new(0);
        team.run(|_| {
            hits.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(hits.load(Ordering::Relaxed), 2);
    }
}
