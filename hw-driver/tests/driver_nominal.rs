//! The nominal closed loop through the driver: the MPC (heuristic reference) against the
//! controller's own model as the robot (`backends::nominal`: rigid-body dynamics, stance feet
//! held, impact map at touchdown, physical contacts), lock-step, the estimator in the loop:
//! stand 10 s, step in place 10 s, walk 10 s at 0.5 m/s, at horizons 0.5 s and 1.0 s (heuristic
//! reference; the HZD reference's nominal tests are still on `mpc_runtime::closed_loop`, whose
//! simulator follows the controller's contact schedule).

use hw_driver::backends::nominal::NominalRobot;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, RunSummary, SyncPlanner};
use models::{Model, NX};
use mpc_runtime::reference::{nominal_stance, split_stance};
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcSettings};

const STEP: f64 = 0.35;
const SPEED: f64 = 0.5;

/// What a run saw: (t, base x) every 10 ms from the robot's true state, when it fell, the summary.
struct Walked {
    xs: Vec<(f64, f64)>,
    fell: Option<f64>,
    summary: RunSummary,
    robot: NominalRobot,
}

impl Walked {
    fn x_at(&self, t: f64) -> f64 {
        self.xs.iter().find(|p| p.0 >= t - 1e-9).map(|p| p.1).unwrap_or(f64::NAN)
    }

    /// Mean speed over `[from, to]` (m/s).
    fn speed(&self, from: f64, to: f64) -> f64 {
        (self.x_at(to) - self.x_at(from)) / (to - from)
    }
}

/// Drive `mpc` on the nominal robot from `x0` (feet `contact`) for `seconds`, lock-step.
fn walk(
    model: &Model,
    mpc: Mpc,
    x0: &[f64; NX],
    contact: [bool; 2],
    mode_changes: Vec<(f64, Mode)>,
    seconds: f64,
) -> Walked {
    let robot = NominalRobot::new(model, x0, contact, 0.001).expect("robot");
    let cfg = DriverConfig { initial_x: x0[0], mode_changes, ..Default::default() };
    let mut d = Driver::new(robot, LockStepClock::new(0.001), SyncPlanner::new(mpc, 0.01), model, cfg).expect("driver");
    let mut xs: Vec<(f64, f64)> = Vec::new();
    let mut fell = None;
    let summary = d
        .run(seconds, None, |d, rec| {
            if rec.k.is_multiple_of(10) {
                xs.push((rec.t, d.robot.sim().q[0]));
            }
            fell = d.robot.fell_at();
            fell.is_none()
        })
        .expect("run");
    // The last sample, at the end of the run.
    xs.push((d.robot.sim().t, d.robot.sim().q[0]));
    Walked { xs, fell, summary, robot: d.robot }
}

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
    let modes = vec![
        (10.0, Mode::StepInPlace { step_duration: STEP }),
        (20.0, Mode::Walk { speed: SPEED, step_duration: STEP }),
    ];
    let w = walk(&model, mpc, &x0, [true, true], modes, 30.0);
    let (s, sim) = (&w.summary, w.robot.sim());
    let stand_drift = (w.x_at(10.0) - w.x_at(1.0)).abs();
    let step_drift = (w.x_at(20.0) - w.x_at(12.0)).abs();
    let speed = w.speed(24.0, 30.0);
    eprintln!(
        "horizon {horizon}: fell {:?}, stopped {:?}, faults {:?}, {}; stand drift {stand_drift:.4} m, step-in-place drift {step_drift:.4} m, walking speed {speed:.3} m/s; touchdowns {}, early lift-offs {}, min normal force {:.1} N, friction exceeded {} of {} loaded foot-ms, peak torque {:.1} N m",
        w.fell, s.stopped, s.faults, s.planner_line(), sim.touchdowns, sim.early_liftoffs, sim.min_normal_force, sim.friction_violations, sim.loaded_steps, s.max_torque()
    );
    assert_eq!(w.fell, None);
    assert!(s.faults.is_empty() && s.stopped.is_none(), "{:?} {:?}", s.faults, s.stopped);
    assert_eq!(s.planner.failures, 0);
    // The README's figures (stand drift < 1 mm, step-in-place drift < 5 mm, 0.497 m/s; measured
    // 2026-12-20 at both horizons: 0.6 / 0.7 mm, 1.8 / 3.4 mm, 0.497 m/s; the loop is
    // deterministic): margins 30 % on the drifts, 1 % of the command on the speed.
    assert!(stand_drift < 0.001, "stand drift {stand_drift}");
    assert!(step_drift < 0.005, "step-in-place drift {step_drift}");
    assert!((speed - SPEED).abs() <= 0.01 * SPEED, "walking speed {speed} vs {SPEED}");
    // One touchdown per step after the switch to stepping (20 s at 0.35 s per step).
    assert!(sim.touchdowns >= 50, "touchdowns {}", sim.touchdowns);
    // The forces were physical: inside the friction cone (mu = 0.6) on loaded feet but for
    // isolated milliseconds of unloading at lift-off (< 0.5 %).
    assert!((sim.friction_violations as f64) < 0.005 * sim.loaded_steps as f64);
}

#[test]
fn heuristic_reference_stands_steps_and_walks_at_horizon_0_5() {
    check(0.5);
}

#[test]
fn heuristic_reference_stands_steps_and_walks_at_horizon_1_0() {
    check(1.0);
}
