//! The 1 kHz cycle allocates nothing in steady state: a counting global allocator around
//! `Driver::cycle` (lock-step, MuJoCo, no log) while the robot steps in place. The cycles that
//! solve the MPC (every 10th, in the loop: `SyncPlanner`) are counted apart: on the robot the MPC
//! has its own thread. One test in this binary (the counter is global).

mod driver_setup;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use driver_setup::*;
use hw_driver::driver::{DriverConfig, Planner};
use hw_driver::MujocoConfig;
use models::Model;
use mpc_runtime::Mode;

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` came from `alloc` above with the same layout.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as for `dealloc`; `n` is the caller's new size.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn a_control_cycle_allocates_nothing_in_steady_state() {
    let model = Model::amber3m();
    let cfg =
        DriverConfig { mode_changes: vec![(0.5, Mode::StepInPlace { step_duration: STEP })], ..Default::default() };
    let mut d = driver(&model, robot(&model, MujocoConfig::default()), heuristic_mpc(&model, 0.5), cfg);
    // Warm up: the first plans, the mode change, the first steps (buffers reach their size).
    for _ in 0..2000 {
        d.cycle().expect("cycle");
    }
    let (mut plain, mut plain_allocs, mut solving, mut solving_allocs) = (0u64, 0u64, 0u64, 0u64);
    let mut worst_plain = 0;
    for _ in 0..2000 {
        let seq = d.planner.latest().map(|p| p.seq);
        let before = ALLOCS.load(Ordering::Relaxed);
        d.cycle().expect("cycle");
        let n = ALLOCS.load(Ordering::Relaxed) - before;
        if d.planner.latest().map(|p| p.seq) == seq {
            plain += 1;
            plain_allocs += n;
            worst_plain = worst_plain.max(n);
        } else {
            solving += 1;
            solving_allocs += n;
        }
    }
    eprintln!(
        "cycles without a solve: {plain}, {plain_allocs} allocations (most in one {worst_plain}); cycles with an MPC solve: {solving}, {:.1} allocations each",
        solving_allocs as f64 / solving.max(1) as f64
    );
    assert!(plain > 1500 && solving > 150);
    assert_eq!(plain_allocs, 0, "the control cycle allocated");
}
