//! The 1 kHz cycle allocates nothing in steady state, with the MCAP log on: a counting global
//! allocator around `Driver::cycle` (lock-step, MuJoCo) while the robot steps in place. Only the
//! control thread's allocations are counted: the log writer's thread builds and encodes the
//! records (its allocations are its own), and the MPC's workers are the MPC's. The cycles that
//! solve the MPC (every 10th, in the loop: `SyncPlanner`) are counted apart; they allocate
//! nothing either (`Mpc::solve` reuses its plans: `solve.rs`). The writer is made slow
//! (a source that sleeps at every poll), as on a busy machine: a lock-step run waits for it
//! rather than letting the log hold more plans than the MPC's pool has.

use std::sync::atomic::Ordering;

use crate::counting::{Counted, ALLOCS};
use crate::driver_setup::*;
use hw_driver::driver::{DriverConfig, Planner};
use hw_driver::log::{McapLogger, RecordSink, RecordSource};
use hw_driver::MujocoConfig;
use models::Model;
use mpc_runtime::Mode;

/// A source that writes nothing and sleeps at every poll: the writer falls behind.
struct SlowWriter;

impl RecordSource for SlowWriter {
    fn drain(&mut self, _: &mut RecordSink<'_>) {
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

pub fn a_control_cycle_allocates_nothing_in_steady_state() {
    let model = Model::amber3m();
    let dir = std::env::temp_dir().join(format!("amber-no-alloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("run.mcap");
    let mut logger = McapLogger::create(&path).expect("log");
    logger.handle().attach_source(Box::new(SlowWriter)).expect("slow source");
    let cfg =
        DriverConfig { mode_changes: vec![(0.5, Mode::StepInPlace { step_duration: STEP })], ..Default::default() };
    let mut d = driver(&model, robot(&model, MujocoConfig::default()), heuristic_mpc(&model, 0.5), cfg)
        .with_log(logger.handle())
        .expect("log attached");
    // Warm up: the first plans, the mode change, the first steps (buffers reach their size).
    for _ in 0..2000 {
        d.cycle().expect("cycle");
    }
    let (mut plain, mut plain_allocs, mut solving, mut solving_allocs) = (0u64, 0u64, 0u64, 0u64);
    let mut worst_plain = 0;
    for _ in 0..2000 {
        let seq = d.planner.latest().map(|p| p.seq);
        let before = ALLOCS.load(Ordering::Relaxed);
        let counted = Counted::this_thread();
        d.cycle().expect("cycle");
        drop(counted);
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
    drop(d);
    let summary = logger.finish().expect("log finished");
    let _ = std::fs::remove_dir_all(&dir);
    eprintln!(
        "cycles without a solve: {plain}, {plain_allocs} allocations (most in one {worst_plain}); cycles with an MPC solve: {solving}, {solving_allocs} allocations; log: {} messages, {} dropped",
        summary.messages, summary.dropped
    );
    assert!(plain > 1500 && solving > 150);
    assert_eq!(plain_allocs, 0, "the control cycle allocated");
    assert_eq!(solving_allocs, 0, "the control cycle with an MPC solve allocated");
    // Every cycle's /state, /estimate, /torques and every plan's /plan and /mpc_stats were
    // written (none dropped): the records were built on the writer's thread.
    let count = |topic: &str| summary.channels.iter().find(|c| c.topic == topic).map(|c| c.messages).unwrap_or(0);
    assert_eq!(summary.dropped, 0);
    for topic in ["/state", "/estimate", "/torques"] {
        assert!(count(topic) >= 4000, "{topic}: {}", count(topic));
    }
    assert!(count("/plan") >= 400 && count("/plan") == count("/mpc_stats"), "{:?}", summary.channels);
}

/// The control thread's side of the MPC thread (`ThreadedPlanner`: the driver's planner in real
/// time) allocates nothing: posting states, handing over commands (mode and speed changes,
/// contact events: a few a step) and taking the latest plan, while the MPC thread solves
/// beside it. Deterministic whatever the two threads' timing: a hand-over that finds the inbox
/// busy or full keeps the command in the planner's preallocated queue for the next cycle.
pub fn handing_states_and_commands_to_the_mpc_thread_allocates_nothing() {
    use hw_driver::planner::ThreadedPlanner;
    use mpc_runtime::runner::MpcCommand;
    use std::time::{Duration, Instant};

    let model = Model::amber3m();
    let mut x0 = [0.0; models::NX];
    x0[..models::NQ].copy_from_slice(&standing_q(&model));
    let mut planner = ThreadedPlanner::spawn(heuristic_mpc(&model, 0.5), Some(200.0));
    assert!(planner.prime(0.0, &x0, Duration::from_secs(60)), "a first plan");
    let (mut cycles, mut allocs, mut commands) = (0u64, 0u64, 0u64);
    let start = Instant::now();
    let mut seqs = (u64::MAX, 0u64);
    // At least 2000 cycles and ten new plans (at most 60 s, however busy the machine).
    while (cycles < 2000 || seqs.1 < 10) && start.elapsed() < Duration::from_secs(60) {
        let t = cycles as f64 * 0.001;
        let before = ALLOCS.load(Ordering::Relaxed);
        let counted = Counted::this_thread();
        if cycles % 50 == 0 {
            let speed = if (cycles / 50) % 2 == 0 { 0.0 } else { 0.1 };
            planner.command(t, MpcCommand::SetSpeed(speed));
            commands += 1;
        }
        planner.observe(t, &x0);
        let seq = planner.latest().map(|p| p.seq);
        drop(counted);
        allocs += ALLOCS.load(Ordering::Relaxed) - before;
        if let Some(s) = seq {
            if s != seqs.0 {
                seqs = (s, seqs.1 + 1);
            }
        }
        cycles += 1;
        std::thread::sleep(Duration::from_micros(200));
    }
    let busy = planner.busy_handovers();
    drop(planner);
    eprintln!(
        "{cycles} cycles, {commands} commands, {} new plans, {busy} busy hand-overs: {allocs} allocations",
        seqs.1
    );
    assert!(cycles >= 2000 && seqs.1 >= 10, "cycles {cycles}, new plans {}", seqs.1);
    assert_eq!(allocs, 0, "the control thread's hand-over to the MPC thread allocated");
}
