//! A steady-state `Mpc::solve` allocates nothing: a counting global allocator (every thread: the
//! MPC's workers too) around the control cycles that solve, in the nominal closed loop (the
//! driver, lock-step, on the nominal robot; the heuristic reference walking at 0.5 m/s, the HZD
//! reference walking at its gait's speed). The plans come from the MPC's pool
//! ([`mpc_runtime::Plan`]s nobody holds any more are refilled in place). The other cycles are
//! counted too: the nominal closed loop as a whole allocates nothing in steady state either
//! (`control_cycle.rs` counts MuJoCo's with the log on).

use std::sync::atomic::Ordering;

use crate::counting::{Counted, ALLOCS};
use hw_driver::backends::nominal::NominalRobot;
use hw_driver::driver::{DriverConfig, Planner};
use models::gait::GaitLibrary;
use models::Model;
use mpc_runtime::reference::nominal_stance;
use mpc_runtime::{Mpc, MpcSetup, ReferenceSetup};

/// Walk `seconds` in the nominal closed loop, solving at 100 Hz; the allocations after the first
/// `warm_up` seconds (solves, allocations of the cycles that solved, most in one, allocations of
/// every cycle).
fn walk(model: &Model, mpc: Mpc, x0: &[f64; models::NX], seconds: f64, warm_up: f64) -> (u64, u64, u64, u64) {
    let robot = NominalRobot::new(model, x0, [true, false], 0.001).expect("robot");
    // Walking from the first sample: no IMU calibration (it needs the robot standing still).
    let cfg = DriverConfig { initial_x: x0[0], imu_calibration: None, ..Default::default() };
    let mut d = robot.lock_step(model, mpc, cfg).expect("driver");
    let (mut solves, mut allocs, mut worst, mut all) = (0, 0, 0, 0);
    for _ in 0..(seconds * 1000.0).round() as usize {
        let solved_before = d.planner.mpc().history.solves();
        let before = ALLOCS.load(Ordering::Relaxed);
        let rec = d.cycle().expect("cycle");
        let n = ALLOCS.load(Ordering::Relaxed) - before;
        assert_eq!(d.robot.fell_at(), None, "the nominal robot fell");
        if let Some(why) = d.planner.last_failure() {
            panic!("a solve failed: {why}");
        }
        if rec.t < warm_up {
            continue;
        }
        all += n;
        if d.planner.mpc().history.solves() > solved_before {
            solves += 1;
            allocs += n;
            worst = worst.max(n);
        }
    }
    (solves, allocs, worst, all)
}

pub fn a_steady_state_solve_allocates_nothing() {
    let _counted = Counted::every_thread();
    let model = Model::amber3m();
    let x0 = nominal_stance(&model, 0.5, 0.0);
    let setup = MpcSetup { speed: 0.5, start_walking: true, ..MpcSetup::heuristic(0.5) };
    let (mpc, _) = setup.build(&model).expect("valid settings");
    let (solves, allocs, worst, all) = walk(&model, mpc, &x0, 4.0, 2.0);
    eprintln!("heuristic reference: {solves} solves, {allocs} allocations (most in one {worst}); {all} in all cycles");
    assert!(solves >= 190, "{solves} solves");
    assert_eq!(allocs, 0, "steady-state solves of the heuristic reference allocated");
    assert_eq!(all, 0, "the nominal closed loop of the heuristic reference allocated");

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../gaits/amber3m.json");
    let library = GaitLibrary::load(&path, &model).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let setup = MpcSetup {
        speed: 0.5,
        start_walking: true,
        reference: ReferenceSetup::Hzd { library: library.clone(), blend_steps: 0.0, foothold_gain: None },
        ..MpcSetup::heuristic(0.5)
    };
    let (mpc, _) = setup.build(&model).expect("valid settings");
    let gait = library.gait_for_speed(0.5).expect("a 0.5 m/s gait");
    let x0 = gait.reference_with(&model, 0.0, 0, 0.0).x;
    let (solves, allocs, worst, all) = walk(&model, mpc, &x0, 4.0, 2.0);
    eprintln!("HZD reference: {solves} solves, {allocs} allocations (most in one {worst}); {all} in all cycles");
    assert!(solves >= 190, "{solves} solves");
    assert_eq!(allocs, 0, "steady-state solves of the HZD reference allocated");
    assert_eq!(all, 0, "the nominal closed loop of the HZD reference allocated");
}
