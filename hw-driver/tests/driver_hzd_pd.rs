//! The HZD + PD controller (`hw_driver::hzd_pd`, Table II's last row) through the driver in
//! MuJoCo: from the 0.5 m/s gait's post-impact state it walks the gait, with the designed speed,
//! step length and step duration, its leg swaps matching MuJoCo's touchdowns.

mod driver_setup;

use driver_setup::*;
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
