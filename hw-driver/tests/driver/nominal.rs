//! The nominal closed loop: the MPC against the controller's own model as the robot
//! (`backends::nominal`: rigid-body dynamics, stance feet held, the impact map at touchdown,
//! physical contacts), through the driver, lock-step, the estimator in the loop.
//! - the heuristic reference: stand 10 s, step in place 10 s, walk 10 s at 0.5 m/s, at horizons
//!   0.5 s and 1.0 s;
//! - the HZD reference (Sec. III-C a, terminal weight rho = `HZD_RHO`) walking at its gait's
//!   speed from the gait's own start state, at horizons 0.5 s and 1.0 s, and following speed
//!   changes 0.3 -> 0.7 -> 0.4 m/s (interpolating between the library's neighbouring gaits);
//! - the Poincare eigenvalues of the MPC + HZD closed loop itself (`hw_driver::poincare`);
//! - real-time iteration (one SQP iteration per solve) standing.

use hw_driver::backends::nominal::NominalRobot;
use hw_driver::driver::{DriverConfig, RunSummary};
use hw_driver::poincare::closed_loop_poincare;
use models::gait::GaitLibrary;
use models::{Model, NX};
use mpc_runtime::hzd::HzdReference;
use mpc_runtime::reference::standing_over_feet;
use mpc_runtime::settings::{SqpSettings, TerminalCost, HZD_RHO};
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcSettings};

const STEP: f64 = 0.35;
const SPEED: f64 = 0.5;

/// What a run saw: (t, base x) every 10 ms from the robot's true state, when it fell, the summary.
struct Walked {
    xs: Vec<(f64, f64)>,
    fell: Option<f64>,
    summary: RunSummary,
    robot: NominalRobot,
    mpc: Mpc,
}

impl Walked {
    fn x_at(&self, t: f64) -> f64 {
        self.xs.iter().find(|p| p.0 >= t - 1e-9).map(|p| p.1).unwrap_or(f64::NAN)
    }

    /// Mean speed over `[from, to]` (m/s).
    fn speed(&self, from: f64, to: f64) -> f64 {
        (self.x_at(to) - self.x_at(from)) / (to - from)
    }

    /// The run ended as planned: no fall, no fault, no stop, no failed solve.
    fn assert_clean(&self) {
        let s = &self.summary;
        assert_eq!(self.fell, None);
        assert!(s.faults.is_empty() && s.stopped.is_none(), "{:?} {:?}", s.faults, s.stopped);
        assert_eq!(s.planner.failures, 0);
    }
}

/// Drive `mpc` on the nominal robot from `x0` (feet `contact`) for `seconds`, lock-step. A run
/// that starts walking (not standing) has no IMU calibration: it needs the robot standing still.
fn walk(
    model: &Model,
    mpc: Mpc,
    x0: &[f64; NX],
    contact: [bool; 2],
    mode_changes: Vec<(f64, Mode)>,
    seconds: f64,
) -> Walked {
    let robot = NominalRobot::new(model, x0, contact, 0.001).expect("robot");
    let mut cfg = DriverConfig { mode_changes, ..NominalRobot::driver_config(x0[0]) };
    if contact != [true, true] {
        cfg.imu_calibration = None;
    }
    let mut d = robot.lock_step(model, mpc, cfg).expect("driver");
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
    Walked { xs, fell, summary, robot: d.robot, mpc: d.planner.into_mpc() }
}

/// The standing start: hip 0.82 m high, feet 0.1 m either side of it, at rest (the state, its
/// joint angles and the height).
fn standing_start(model: &Model) -> ([f64; NX], [f64; 4], f64) {
    // Feet at +-0.1 m, the centre of mass over their middle: the pose the standing reference holds.
    let (height, half_split) = (0.82, 0.1);
    let q = standing_over_feet(model, [half_split, -half_split], height).expect("reachable stance");
    let mut x0 = [0.0; NX];
    x0[..7].copy_from_slice(&q);
    (x0, [q[3], q[4], q[5], q[6]], q[1])
}

fn check(horizon: f64) {
    let model = Model::amber3m();
    let (x0, joints, height) = standing_start(&model);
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
        "horizon {horizon}: fell {:?}, stopped {:?}, faults {:?}, {}; stand drift {stand_drift:.4} m, step-in-place drift {step_drift:.4} m, walking speed {speed:.3} m/s; touchdowns {}, early lift-offs {}, lift-offs at an impact {}, min normal force {:.1} N, friction exceeded {} of {} loaded foot-ms, peak torque {:.1} N m",
        w.fell, s.stopped, s.faults, s.planner_line(), sim.touchdowns, sim.early_liftoffs, sim.impact_liftoffs, sim.min_normal_force, sim.friction_violations, sim.loaded_steps, s.max_torque()
    );
    w.assert_clean();
    // The README's figures (stand drift < 0.6 mm, step-in-place drift < 8 mm, 0.496 m/s;
    // measured 2026-12-20 at horizons 0.5 / 1.0 s: 0.2 / 0.2 mm, 3.2 / 6.7 mm, 0.496 m/s, from the
    // pose with the centre of mass over the feet that standing holds; with the outer speed loop
    // on (2026-12-21) 0.494 m/s at 1.0 s; the loop is deterministic): margins 30 % on the drifts,
    // 2 % of the command on the speed.
    assert!(stand_drift < 0.0006, "stand drift {stand_drift}");
    assert!(step_drift < 0.008, "step-in-place drift {step_drift}");
    assert!((speed - SPEED).abs() <= 0.02 * SPEED, "walking speed {speed} vs {SPEED}");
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

fn library(model: &Model) -> GaitLibrary {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../gaits/amber3m.json");
    let path = std::env::var("AMBER_GAITS").map(std::path::PathBuf::from).unwrap_or(path);
    GaitLibrary::load(&path, model).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The MPC with the HZD reference of the library's gait at `speed` (the heuristic reference as
/// its fallback), walking from t = 0 with leg 0 in stance, and the gait's start state and step.
fn hzd_mpc(model: &Model, horizon: f64, speed: f64) -> (Mpc, [f64; NX], f64) {
    let fallback = HeuristicReference::for_model(model, speed);
    let reference = <HzdReference>::new(model, library(model), speed, Box::new(fallback)).expect("gait for the speed");
    let gait = reference.gait().clone();
    let x0 = gait.reference_with(model, 0.0, 0, 0.0).x;
    let settings = MpcSettings { horizon, terminal: TerminalCost::Lqr { rho: HZD_RHO }, ..Default::default() };
    let schedule = ContactSchedule::new(Mode::Walk { speed, step_duration: gait.step_duration }, 0.0, 0, 0.0);
    let mpc = Mpc::new(model, settings, Box::new(reference), schedule).expect("valid settings");
    (mpc, x0, gait.step_duration)
}

fn check_hzd(horizon: f64) {
    let model = Model::amber3m();
    let (mpc, x0, step) = hzd_mpc(&model, horizon, SPEED);
    let w = walk(&model, mpc, &x0, [true, false], Vec::new(), 10.0);
    let (s, sim) = (&w.summary, w.robot.sim());
    let speed = w.speed(4.0, 10.0);
    eprintln!(
        "HZD horizon {horizon}: fell {:?}, {}; speed {speed:.4} m/s (gait step {step:.3} s), peak torque {:.1} N m, min normal force {:.1} N, touchdowns {}, early lift-offs {}, lift-offs at an impact {}",
        w.fell, s.planner_line(), s.max_torque(), sim.min_normal_force, sim.touchdowns, sim.early_liftoffs, sim.impact_liftoffs
    );
    for (t, f, x) in sim.footholds.iter().filter(|f| f.0 > 8.0) {
        eprintln!("  touchdown t {t:.3} (phase {:.3}) foot {f} x {x:.3}", t / step);
    }
    w.assert_clean();
    // The README's figures (measured 2026-12-20 at horizons 0.5 / 1.0 s: 0.505 / 0.511 m/s, no
    // early lift-off, every touchdown an impact that lifts the old stance foot, as in the gait):
    // 3 % of the gait's speed.
    assert!((speed - SPEED).abs() <= 0.03 * SPEED, "speed {speed}");
    assert_eq!(sim.early_liftoffs, 0, "early lift-offs");
    assert!(sim.touchdowns >= 19, "touchdowns {}", sim.touchdowns);
    assert_eq!(sim.impact_liftoffs, sim.touchdowns, "touchdowns that kept the old stance foot down");
}

#[test]
fn hzd_reference_walks_at_horizon_0_5() {
    check_hzd(0.5);
}

#[test]
fn hzd_reference_walks_at_horizon_1_0() {
    check_hzd(1.0);
}

/// Speed changes 0.3 -> 0.7 -> 0.4 m/s while walking, the HZD reference following by
/// interpolating between the library's neighbouring gaits (the MuJoCo run is
/// `driver_closed_loop.rs`'s).
#[test]
fn hzd_reference_follows_speed_changes() {
    let model = Model::amber3m();
    let (mpc, x0, step) = hzd_mpc(&model, 0.5, 0.3);
    // The step duration in the Mode is replaced by the gait's for the new speed.
    let walk_at = |speed| Mode::Walk { speed, step_duration: step };
    let modes = vec![(8.0, walk_at(0.7)), (16.0, walk_at(0.4))];
    let w = walk(&model, mpc, &x0, [true, false], modes, 24.0);
    w.assert_clean();
    for (from, to, v) in [(4.0, 8.0, 0.3), (12.0, 16.0, 0.7), (20.0, 24.0, 0.4)] {
        let speed = w.speed(from, to);
        eprintln!("commanded {v} m/s: walked {speed:.4} m/s over [{from}, {to}] s");
        // The README's figures (0.304 / 0.704 / 0.405 m/s, measured 2026-12-20): 3 %.
        assert!((speed - v).abs() <= 0.03 * v, "commanded {v}, walked {speed}");
    }
}

/// The Poincare eigenvalues of the MPC + HZD closed loop itself (finite perturbations of its
/// step-to-step map, through the driver on the nominal robot): the loop is stable.
#[test]
fn mpc_hzd_closed_loop_is_orbitally_stable() {
    let model = Model::amber3m();
    let (_, x0, step) = hzd_mpc(&model, 0.5, SPEED);
    let make = || hzd_mpc(&model, 0.5, SPEED).0;
    let p = closed_loop_poincare(&model, &make, &x0, step, 8, 0.05).expect("the closed loop walks");
    eprintln!(
        "MPC+HZD closed loop: fixed-point residual {:.1e}, {} experiments, max |eig| {:.4}, eigenvalues {:?}",
        p.fixed_point_residual, p.experiments, p.max_modulus, p.eigenvalues
    );
    // Every perturbation walked; the README's figure (max |eig| 0.618, measured 2026-12-20),
    // margin 20 %.
    assert_eq!(p.experiments, 2 * models::NQ);
    assert!(p.max_modulus < 0.75, "max |eig| {}", p.max_modulus);
}

/// Real-time iteration (one SQP iteration per solve) stands 3 s from rest.
#[test]
fn real_time_iteration_does_one_sqp_iteration_per_solve_and_still_stands() {
    let model = Model::amber3m();
    let (x0, joints, height) = standing_start(&model);
    let reference = HeuristicReference::for_model(&model, 0.0).with_posture(joints, height);
    let sqp = SqpSettings { real_time_iteration: true, ..Default::default() };
    let settings = MpcSettings { horizon: 0.5, sqp, ..Default::default() };
    let mpc = Mpc::new(&model, settings, Box::new(reference), ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0))
        .expect("valid settings");
    let w = walk(&model, mpc, &x0, [true, true], Vec::new(), 3.0);
    let drift = (w.x_at(3.0) - x0[0]).abs();
    eprintln!("RTI standing 3 s: {}, base drift {drift:.5} m", w.summary.planner_line());
    w.assert_clean();
    assert_eq!(w.mpc.history.iteration_range(), (1, 1), "RTI does one iteration per solve");
    assert!(drift < 0.01, "drift {drift}");
}
