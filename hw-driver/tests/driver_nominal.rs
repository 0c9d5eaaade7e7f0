//! The nominal closed loop through the driver: the MPC (heuristic reference) against the
//! controller's own model as the robot (`backends::nominal`: rigid-body dynamics, stance feet
//! held, impact map at touchdown, physical contacts), lock-step, the estimator in the loop:
//! stand 10 s, step in place 10 s, walk 10 s at 0.5 m/s, at horizons 0.5 s and 1.0 s.

use hw_driver::backends::nominal::NominalRobot;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, SyncPlanner};
use models::Model;
use mpc_runtime::reference::{nominal_stance, split_stance};
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcSettings};

const STEP: f64 = 0.35;
const SPEED: f64 = 0.5;

fn check(horizon: f64) {
    let model = Model::amber3m();
    let (height, half_split) = (0.82, 0.1);
    let joints = split_stance(&model, half_split, height).expect("reachable stance");
    let mut x0 = nominal_stance(&model, 0.5, 0.0);
    x0[1] = height;
    x0[3..7].copy_from_slice(&joints);
    let reference = HeuristicReference::new(&model, 0.0, 0.5, 0.08).with_posture(joints, height);
    let schedule = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
    let settings = MpcSettings { horizon, ..Default::default() };
    let mpc = Mpc::new(&model, settings, Box::new(reference), schedule).expect("valid settings");
    let robot = NominalRobot::new(&model, &x0, [true, true], 0.001).expect("robot");
    let cfg = DriverConfig {
        initial_x: x0[0],
        mode_changes: vec![
            (10.0, Mode::StepInPlace { step_duration: STEP }),
            (20.0, Mode::Walk { speed: SPEED, step_duration: STEP }),
        ],
        ..Default::default()
    };
    let mut d =
        Driver::new(robot, LockStepClock::new(0.001), SyncPlanner::new(mpc, 0.01), &model, cfg).expect("driver");
    let mut xs: Vec<(f64, f64)> = Vec::new();
    let mut fell = None;
    let s = d
        .run(30.0, None, |d, rec| {
            if rec.k.is_multiple_of(10) {
                xs.push((rec.t, d.robot.sim().q[0]));
            }
            fell = d.robot.fell_at();
            fell.is_none()
        })
        .expect("run");
    let x_at = |t: f64| xs.iter().find(|p| p.0 >= t - 1e-9).map(|p| p.1).unwrap_or(f64::NAN);
    let sim = d.robot.sim();
    let stand_drift = (x_at(10.0) - x_at(1.0)).abs();
    let step_drift = (x_at(20.0) - x_at(12.0)).abs();
    let speed = (xs.last().unwrap().1 - x_at(24.0)) / (xs.last().unwrap().0 - 24.0);
    eprintln!(
        "horizon {horizon}: fell {fell:?}, stopped {:?}, faults {:?}, {}; stand drift {stand_drift:.4} m, step-in-place drift {step_drift:.4} m, walking speed {speed:.3} m/s; touchdowns {}, early lift-offs {}, min normal force {:.1} N, friction exceeded {} of {} loaded foot-ms, peak torque {:.1} N m",
        s.stopped, s.faults, s.planner_line(), sim.touchdowns, sim.early_liftoffs, sim.min_normal_force, sim.friction_violations, sim.loaded_steps, s.max_torque()
    );
    assert_eq!(fell, None);
    assert!(s.faults.is_empty() && s.stopped.is_none(), "{:?} {:?}", s.faults, s.stopped);
    assert_eq!(s.planner.failures, 0);
    assert!(stand_drift < 0.002, "stand drift {stand_drift}");
    assert!(step_drift < 0.010, "step-in-place drift {step_drift}");
    assert!((speed - SPEED).abs() <= 0.02 * SPEED, "walking speed {speed} vs {SPEED}");
}

#[test]
fn heuristic_reference_stands_steps_and_walks_at_horizon_0_5() {
    check(0.5);
}

#[test]
fn heuristic_reference_stands_steps_and_walks_at_horizon_1_0() {
    check(1.0);
}
