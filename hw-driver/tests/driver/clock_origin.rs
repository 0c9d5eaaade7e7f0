//! The driver's mode changes are times from the run's first sample, whatever the robot's
//! measurement clock reads then: a robot whose clock reads 100 s at the start stands, then steps,
//! at the same moments of the run as one whose clock starts at 0 (it made every change due at
//! once).
#![cfg(feature = "mujoco")]

use crate::driver_setup::{driver, heuristic_mpc, robot};
use hw_driver::driver::{DriverConfig, LockStepClock, SyncPlanner};
use hw_driver::{Fault, MujocoConfig, MujocoRobot, Robot, RobotError, RobotMode, SensorSample};
use models::Model;
use mpc_runtime::Mode;

/// The simulated robot with its measurement clock 100 s ahead.
struct LateClock(MujocoRobot);

impl Robot for LateClock {
    fn cycle_period(&self) -> f64 {
        self.0.cycle_period()
    }
    fn read_sample(&mut self) -> Result<SensorSample, RobotError> {
        self.0.read_sample().map(|s| SensorSample { stamp: s.stamp + 100.0, ..s })
    }
    fn write_torques(&mut self, tau: &[f64; 4]) -> Result<(), RobotError> {
        self.0.write_torques(tau)
    }
    fn enable(&mut self) -> Result<(), RobotError> {
        self.0.enable()
    }
    fn disable(&mut self) -> Result<(), RobotError> {
        self.0.disable()
    }
    fn mode(&self) -> RobotMode {
        self.0.mode()
    }
    fn fault(&self) -> Option<&Fault> {
        self.0.fault()
    }
    fn clear_fault(&mut self) -> Result<(), RobotError> {
        self.0.clear_fault()
    }
    fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
        self.0.wait_next_cycle()
    }
}

#[test]
fn mode_changes_count_from_the_first_sample() {
    let model = Model::amber3m();
    let cfg =
        DriverConfig { mode_changes: vec![(0.5, Mode::StepInPlace { step_duration: 0.35 })], ..Default::default() };
    let late = LateClock(robot(&model, MujocoConfig::default()));
    let mut d = hw_driver::driver::Driver::new(
        late,
        LockStepClock::new(0.001),
        SyncPlanner::new(heuristic_mpc(&model, 0.5), 0.01),
        &model,
        cfg.clone(),
    )
    .expect("driver");
    d.run(0.4, None, |_, _| true).expect("run");
    assert_eq!(d.planner.mpc().schedule().mode(), Mode::Stand, "at 100.4 s on the robot's clock, 0.4 s into the run");
    d.run(0.2, None, |_, _| true).expect("run");
    assert!(matches!(d.planner.mpc().schedule().mode(), Mode::StepInPlace { .. }), "0.6 s into the run");
    // The same on a clock that starts at 0.
    let mut d0 = driver(&model, robot(&model, MujocoConfig::default()), heuristic_mpc(&model, 0.5), cfg);
    d0.run(0.4, None, |_, _| true).expect("run");
    assert_eq!(d0.planner.mpc().schedule().mode(), Mode::Stand);
}
