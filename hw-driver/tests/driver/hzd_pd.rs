//! The HZD + PD controller (`hw_driver::hzd_pd`, Table II's last row) through the driver in
//! MuJoCo: from the 0.5 m/s gait's post-impact state it walks the gait, with the designed speed,
//! step length and step duration, its leg swaps matching MuJoCo's touchdowns.

use crate::driver_setup::*;
use hw_driver::control::ControllerConfig;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock};
use hw_driver::hzd_pd::{HzdPdConfig, HzdPdPlanner};
use hw_driver::{MujocoConfig, MujocoRobot};
use models::gait::GaitLibrary;
use models::{Model, NQ};

#[test]
fn hzd_pd_walks_the_gait_in_mujoco() {
    let path = gait_path();
    if !path.exists() {
        eprintln!("skipped: no gait library at {}", path.display());
        return;
    }
    let model = Model::amber3m();
    let lib = GaitLibrary::load(&path, &model).unwrap();
    let gait = lib.gait_for_speed(0.5).unwrap();
    let start = gait.reference_with(&model, 0.0, 0, 0.0);
    let q0: [f64; NQ] = core::array::from_fn(|i| start.x[i]);
    let qd0: [f64; NQ] = core::array::from_fn(|i| start.x[NQ + i]);
    let mut robot = MujocoRobot::new(MujocoConfig::default()).unwrap();
    robot.reset(&q0, &qd0).unwrap();
    let cfg = DriverConfig {
        initial_x: q0[0],
        controller: ControllerConfig { kp: 1000.0, kd: 40.0, ..Default::default() },
        ..Default::default()
    };
    let planner = HzdPdPlanner::new(&model, gait.clone(), start.stance_leg, HzdPdConfig::default());
    let mut d = Driver::new(robot, LockStepClock::new(0.001), planner, &model, cfg).unwrap();
    let mut truth = Truth::default();
    let s = d.run(8.0, None, |d, rec| truth.record(&d.robot, rec, (0.0, 0.0))).unwrap();
    assert!(truth.fell_at.is_none(), "fell at {:?}", truth.fell_at);
    assert!(s.faults.is_empty(), "{:?}", s.faults);
    let x_at = |t: f64| truth.trace.iter().find(|e| e.0 >= t).map(|e| e.1).unwrap();
    let speed = (x_at(7.9) - x_at(2.0)) / 5.9;
    // MuJoCo's touchdowns after the first 2 s: the designed step duration.
    let td: Vec<f64> = truth.touchdowns.iter().filter(|e| e.0 > 2.0).map(|e| e.0).collect();
    let period = (td[td.len() - 1] - td[0]) / (td.len() - 1) as f64;
    let swaps = d.planner.touchdowns();
    eprintln!(
        "HZD + PD: {speed:.4} m/s (gait {}), step {period:.3} s (gait {:.3}), {} MuJoCo touchdowns, {swaps} leg swaps",
        gait.speed,
        gait.step_duration,
        truth.touchdowns.len()
    );
    assert!((speed - gait.speed).abs() < 0.05 * gait.speed, "speed {speed}");
    assert!((period - gait.step_duration).abs() < 0.05 * gait.step_duration, "step {period}");
    // Every MuJoCo touchdown swapped the legs once (the initial double support may add one).
    assert!((swaps as i64 - truth.touchdowns.len() as i64).abs() <= 1, "{swaps} swaps");
}

/// A plan read after its lookahead (no new plan came: the state was not finite) is read within
/// its bounds: the one-interval plan with two inputs made `Plan::contact_at` and `Plan::sample`
/// index past its vectors (a panic that ended `amber eval robust --trials 100 --seed 1` at trial
/// 92, HZD + PD).
#[test]
fn a_stale_hzd_pd_plan_is_read_within_bounds() {
    use hw_driver::driver::Planner;
    let path = gait_path();
    if !path.exists() {
        eprintln!("skipped: no gait library at {}", path.display());
        return;
    }
    let model = Model::amber3m();
    let gait = GaitLibrary::load(&path, &model).unwrap().gait_for_speed(0.5).unwrap();
    let start = gait.reference_with(&model, 0.0, 0, 0.0);
    let mut planner = HzdPdPlanner::new(&model, gait, start.stance_leg, HzdPdConfig::default());
    planner.observe(1.0, &start.x);
    let mut bad = start.x;
    bad[3] = f64::NAN;
    planner.observe(1.5, &bad);
    let plan = planner.latest().expect("a plan");
    assert_eq!(plan.t0, 1.0, "a non-finite state builds no plan");
    for t in [1.0, 1.01, 1.02, 1.03, 1.5, 10.0] {
        let s = plan.sample(t);
        assert!(s.x.iter().chain(&s.u).all(|v| v.is_finite()), "t = {t}");
        assert_eq!(plan.phase_at(t), s.phase, "t = {t}");
        let _ = plan.feedback_input(&s, &start.x);
    }
    assert_eq!(plan.sample(10.0).x, plan.x[1], "after the lookahead the plan holds its end");
}
