//! Issue "hw-driver", safety: torque saturation, joint position soft limits, joint speed limit,
//! the plan watchdog (hold, then safe stop, then off), communication loss (safe torque off),
//! e-stop, faults latching until reset; and a property test: whatever the plan and the state,
//! the torque the safety layer lets through is finite and within its limit.
//!
//! The closed-loop cases run the driver in MuJoCo on the lock-step clock with the heuristic
//! MPC (0.5 s horizon), standing.

use std::sync::Arc;
use std::time::Duration;

use crate::driver_setup::*;
use hw_driver::control::{ControllerConfig, FrictionCompensation, FrictionVelocity, LowLevelController};
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, Planner, PlannerSummary, SyncPlanner};
use hw_driver::safety::{Candidate, SafetyConfig, SafetyFault, SafetyInput, SafetyLayer, SafetyState, TorqueSource};
use hw_driver::sensors::Rng;
use hw_driver::{MujocoConfig, MujocoRobot, Robot, RobotError, RobotMode, SensorSample, NUM_JOINTS};
use models::{Model, NU, NX};
use mpc_runtime::runner::MpcCommand;
use mpc_runtime::stats::SolveStats;
use mpc_runtime::Plan;

fn layer() -> SafetyLayer {
    SafetyLayer::new(SafetyConfig::from_model(&Model::amber3m())).unwrap()
}

fn input(now: f64, q: [f64; 4], v: [f64; 4]) -> SafetyInput {
    SafetyInput { now, state_age: Some(0.0), joint_pos: q, joint_vel: v, plan_age: Some(0.0), robot_fault: false }
}

const MID: [f64; 4] = [0.0, 0.7, 0.0, 0.7];

#[test]
fn torques_saturate_at_the_limits_and_non_finite_becomes_zero() {
    let mut s = layer();
    let i = input(0.0, MID, [0.0; 4]);
    assert_eq!(s.decide(&i), TorqueSource::Track);
    let out = s.filter(&i, &Candidate { torque: [250.0, -1e9, f64::NAN, 42.0], source: TorqueSource::Track });
    eprintln!("saturation: requested [250, -1e9, NaN, 42] -> {:?}", out.torque);
    assert_eq!(out.torque, [100.0, -100.0, 0.0, 42.0]);
    assert_eq!(out.saturated, [true, true, true, false]);
    assert!(out.enable);
    assert_eq!(s.stats().non_finite_requests, 1);
}

#[test]
fn position_soft_limits_push_back_and_stop_further_motion() {
    let cfg = SafetyConfig::from_model(&Model::amber3m());
    let mut s = SafetyLayer::new(cfg).unwrap();
    // Knee 1 (index 1): limits [0, 1.5], soft zone 0.05. 0.02 rad from the lower limit,
    // moving towards it at -1 rad/s, the controller pushing it further (-30 N m).
    let q = [0.0, 0.02, 0.0, 0.7];
    let v = [0.0, -1.0, 0.0, 0.0];
    let i = input(0.0, q, v);
    s.decide(&i);
    let out = s.filter(&i, &Candidate { torque: [5.0, -30.0, 5.0, -30.0], source: TorqueSource::Track });
    // pen = 0.03: fade 1 - 0.03/0.05 = 0.4 of -30 = -12, + 300 * 0.03 = 9, + 10 * 1 = 10 -> 7.
    eprintln!("soft limit: knee at 0.02 rad moving at -1 rad/s, request -30 N m -> {:.3} N m", out.torque[1]);
    assert!((out.torque[1] - 7.0).abs() < 1e-9, "{}", out.torque[1]);
    assert!(out.soft_limited[1] && !out.soft_limited[3]);
    assert_eq!(out.torque[3], -30.0, "a joint away from its limits is untouched");
    assert_eq!(out.torque[0], 5.0);
    // At the limit the outward request is removed entirely; inward torque passes.
    let i = input(0.001, [0.0, 1.5, 0.0, 0.7], [0.0; 4]);
    s.decide(&i);
    let out = s.filter(&i, &Candidate { torque: [0.0, 50.0, 0.0, 0.0], source: TorqueSource::Track });
    assert!((out.torque[1] - (-300.0 * 0.05)).abs() < 1e-9, "{}", out.torque[1]);
    let out = s.filter(&i, &Candidate { torque: [0.0, -50.0, 0.0, 0.0], source: TorqueSource::Track });
    assert!((out.torque[1] - (-50.0 - 15.0)).abs() < 1e-9, "{}", out.torque[1]);
}

#[test]
fn speed_limit_removes_accelerating_torque_and_overspeed_latches_a_safe_stop() {
    let mut s = layer();
    // 5 rad/s on hip 0 (limit 4.5, fault above 6.75).
    let i = input(0.0, MID, [5.0, 0.0, 0.0, 0.0]);
    assert_eq!(s.decide(&i), TorqueSource::Track);
    let out = s.filter(&i, &Candidate { torque: [20.0, 0.0, 0.0, 0.0], source: TorqueSource::Track });
    assert!((out.torque[0] - (-10.0 * 0.5)).abs() < 1e-9, "{}", out.torque[0]);
    assert!(out.speed_limited[0]);
    let out = s.filter(&i, &Candidate { torque: [-20.0, 0.0, 0.0, 0.0], source: TorqueSource::Track });
    assert!((out.torque[0] - (-25.0)).abs() < 1e-9, "braking torque passes");
    // 7 rad/s: over-speed, latched; damping-only safe stop, then off after 0.5 s.
    let i = input(1.0, MID, [7.0, 0.0, 0.0, 0.0]);
    assert_eq!(s.decide(&i), TorqueSource::Damping);
    assert!(s.has_fault(SafetyFault::OverSpeed));
    assert!(matches!(s.state(), SafetyState::SafeStop { .. }));
    let i = input(1.2, MID, [0.0; 4]);
    assert_eq!(s.decide(&i), TorqueSource::Damping, "latched although the speed is back");
    let i = input(1.5, MID, [0.0; 4]);
    assert_eq!(s.decide(&i), TorqueSource::Off);
    let out = s.filter(&i, &Candidate { torque: [10.0; 4], source: TorqueSource::Track });
    assert!(!out.enable && out.torque == [0.0; 4]);
    assert!(s.has_fault(SafetyFault::OverSpeed), "faults latch");
    assert!(s.reset(Some(0.0), &[7.0, 0.0, 0.0, 0.0]).is_err(), "reset refused while over-speed");
    s.reset(Some(0.0), &[0.0; 4]).unwrap();
    assert!(s.faults().is_empty());
    assert_eq!(s.decide(&input(1.6, MID, [0.0; 4])), TorqueSource::Track);
}

#[test]
fn watchdog_holds_then_resumes_on_a_fresh_plan() {
    let mut s = layer();
    let mut i = input(0.0, MID, [0.0; 4]);
    assert_eq!(s.decide(&i), TorqueSource::Track);
    i.now = 0.1;
    i.plan_age = Some(0.06);
    assert_eq!(s.decide(&i), TorqueSource::Hold);
    i.now = 0.3;
    i.plan_age = Some(0.001);
    assert_eq!(s.decide(&i), TorqueSource::Track, "a fresh plan within the hold resumes tracking");
    assert!(s.faults().is_empty());
}

/// A planner that produces no plans over robot time `[cutoff, until)` (a hung MPC; `until`
/// infinite) or a late one (a stalled MPC thread that comes back).
struct Starved<P> {
    inner: P,
    cutoff: f64,
    until: f64,
}

impl<P: Planner> Planner for Starved<P> {
    fn observe(&mut self, t: f64, x: &[f64; NX]) {
        if t < self.cutoff || t >= self.until {
            self.inner.observe(t, x);
        }
    }
    fn latest(&self) -> Option<Arc<Plan>> {
        self.inner.latest()
    }
    fn command(&mut self, t: f64, c: MpcCommand) {
        self.inner.command(t, c);
    }
    fn prime(&mut self, t: f64, x: &[f64; NX], timeout: Duration) -> bool {
        self.inner.prime(t, x, timeout)
    }
    fn summary(&self) -> PlannerSummary {
        self.inner.summary()
    }
    fn last_failure(&self) -> Option<String> {
        self.inner.last_failure()
    }
}

#[test]
fn watchdog_in_mujoco_holds_the_last_plan_then_stops_safely_then_disables() {
    let model = Model::amber3m();
    let robot = robot(&model, MujocoConfig::default());
    eprintln!("{}", contact_line(&robot));
    let planner =
        Starved { inner: SyncPlanner::new(heuristic_mpc(&model, 0.5), 0.01), cutoff: 1.0, until: f64::INFINITY };
    let mut d = Driver::new(robot, LockStepClock::new(0.001), planner, &model, DriverConfig::default()).unwrap();
    let mut states: Vec<(f64, &'static str)> = Vec::new();
    let mut z_hold_end = f64::NAN;
    let mut enabled_at_end = true;
    d.run(2.5, None, |d, rec| {
        let name = rec.safety.name();
        if states.last().map(|s| s.1) != Some(name) {
            states.push((rec.t, name));
        }
        if (rec.t - 1.5).abs() < 5e-4 {
            z_hold_end = d.robot.q()[1];
        }
        assert!(rec.output.torque.iter().all(|t| t.abs() <= 100.0));
        enabled_at_end = d.robot.mode() == RobotMode::Enabled;
        true
    })
    .unwrap();
    eprintln!("watchdog: safety states {states:?}; hip height at the end of the hold {z_hold_end:.3} m");
    // The last plan was made at t = 0.99; stale 50 ms later.
    let names: Vec<&str> = states.iter().map(|s| s.1).collect();
    assert_eq!(names, ["normal", "hold", "safe_stop", "off"]);
    assert!((states[1].0 - 1.041).abs() < 2e-3, "hold at {}", states[1].0);
    assert!((states[2].0 - (states[1].0 + 0.5)).abs() < 2e-3, "safe stop at {}", states[2].0);
    assert!((states[3].0 - (states[2].0 + 0.5)).abs() < 2e-3, "off at {}", states[3].0);
    assert!(z_hold_end > 0.75, "the hold keeps the robot up: hip at {z_hold_end}");
    assert!(!enabled_at_end, "motors disabled at the end");
    assert!(d.safety().has_fault(SafetyFault::Watchdog));
}

/// A late MPC (no plan for 80 ms, then plans again) is bridged by the hold: the driver goes on
/// feeding the MPC fresh states while it holds, the first new plan ends the hold, no fault.
/// (It fed the MPC only in normal tracking, so that any plan 50 ms late led to the safe stop:
/// the real-time UDP walks' watchdog faults.)
#[test]
fn watchdog_hold_ends_when_a_late_mpc_plans_again() {
    let model = Model::amber3m();
    let robot = robot(&model, MujocoConfig::default());
    let planner = Starved { inner: SyncPlanner::new(heuristic_mpc(&model, 0.5), 0.01), cutoff: 1.0, until: 1.08 };
    let mut d = Driver::new(robot, LockStepClock::new(0.001), planner, &model, DriverConfig::default()).unwrap();
    let mut states: Vec<(f64, &'static str)> = Vec::new();
    d.run(2.0, None, |_, rec| {
        let name = rec.safety.name();
        if states.last().map(|s| s.1) != Some(name) {
            states.push((rec.t, name));
        }
        true
    })
    .unwrap();
    eprintln!("late MPC: safety states {states:?}");
    let names: Vec<&str> = states.iter().map(|s| s.1).collect();
    assert_eq!(names, ["normal", "hold", "normal"], "{states:?}");
    // Stale 50 ms after the last plan (t = 0.99), tracking again at the first solve from 1.08 s.
    assert!((states[1].0 - 1.041).abs() < 2e-3, "hold at {}", states[1].0);
    assert!((states[2].0 - 1.08).abs() < 2e-3, "normal again at {}", states[2].0);
    assert!(d.safety().faults().is_empty(), "faults {:?}", d.safety().faults());
    assert_eq!(d.robot.mode(), RobotMode::Enabled);
    assert!(d.robot.q()[1] > 0.75, "standing: hip at {}", d.robot.q()[1]);
}

/// A robot whose sensor stream freezes (the same sample over and over, as a link that delivers
/// nothing new) over `[from, to)` of simulated time.
struct Frozen {
    inner: MujocoRobot,
    from: f64,
    to: f64,
    held: Option<SensorSample>,
    stale_error: bool,
}

impl Robot for Frozen {
    fn cycle_period(&self) -> f64 {
        self.inner.cycle_period()
    }
    fn read_sample(&mut self) -> Result<SensorSample, RobotError> {
        let t = self.inner.time();
        if t >= self.from && t < self.to {
            if self.stale_error && t > self.from + 0.005 {
                return Err(RobotError::StaleState { age: Some(t - self.from), timeout: 0.005 });
            }
            if let Some(s) = self.held {
                return Ok(s);
            }
        }
        let s = self.inner.read_sample()?;
        self.held = Some(s);
        Ok(s)
    }
    fn write_torques(&mut self, tau: &[f64; NUM_JOINTS]) -> Result<(), RobotError> {
        self.inner.write_torques(tau)
    }
    fn enable(&mut self) -> Result<(), RobotError> {
        self.inner.enable()
    }
    fn disable(&mut self) -> Result<(), RobotError> {
        self.inner.disable()
    }
    fn mode(&self) -> RobotMode {
        self.inner.mode()
    }
    fn fault(&self) -> Option<&hw_driver::Fault> {
        self.inner.fault()
    }
    fn clear_fault(&mut self) -> Result<(), RobotError> {
        self.inner.clear_fault()
    }
    fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
        self.inner.wait_next_cycle()
    }
}

fn comm_loss_case(stale_error: bool, torque_off_after: f64) {
    let model = Model::amber3m();
    let robot = Frozen { inner: robot(&model, MujocoConfig::default()), from: 1.0, to: 1.3, held: None, stale_error };
    let planner = SyncPlanner::new(heuristic_mpc(&model, 0.5), 0.01);
    let mut safety = SafetyConfig::from_model(&model);
    safety.comm_torque_off_after = torque_off_after;
    // The run goes on through the loss: the link comes back later.
    let cfg = DriverConfig { safety: Some(safety), end_on_comm_loss: None, ..Default::default() };
    let mut d = Driver::new(robot, LockStepClock::new(0.001), planner, &model, cfg).unwrap();
    let mut lost_at = None;
    let mut off_at = None;
    let mut torque_after_off = 0.0f64;
    d.run(1.2, None, |d, rec| {
        // Times by the simulation (the robot's time stands still in the frozen samples).
        let now = d.robot.inner.time();
        if lost_at.is_none() && d.safety().comm_lost() {
            lost_at = Some(now);
        }
        if off_at.is_none() && rec.safety == SafetyState::Off {
            off_at = Some(now);
            assert!(!rec.output.enable && rec.output.torque == [0.0; 4]);
        }
        if off_at.is_some() {
            torque_after_off =
                torque_after_off.max(d.robot.inner.applied_torques().iter().fold(0.0, |a, t| a.max(t.abs())));
        }
        true
    })
    .unwrap();
    let lost = lost_at.expect("comm loss detected");
    let off = off_at.expect("safe torque off");
    eprintln!(
        "comm loss (stale error {stale_error}, torque off after {:.0} ms): last fresh sample 0.999 s, comm loss flagged at sim time {lost:.3} s, safe torque off at {off:.3} s",
        torque_off_after * 1e3
    );
    // (The record's times are taken after the cycle's physics step: +1 ms.)
    assert!(lost > 0.999 + 0.005 && lost <= 0.999 + 0.005 + 0.0025, "lost at {lost}");
    assert!(off > 0.999 + torque_off_after && off <= 0.999 + torque_off_after + 0.0025, "off at {off}");
    assert_eq!(torque_after_off, 0.0);
    assert_eq!(d.robot.mode(), RobotMode::Disabled);
    assert!(d.safety().has_fault(SafetyFault::CommLoss));
    // Still frozen: a reset is refused.
    assert!(d.reset_faults().is_err());
    // The stream comes back at 1.3 s; the fault stays latched until reset.
    d.run(0.15, None, |_, _| true).unwrap();
    assert!(!d.safety().comm_lost());
    assert!(d.safety().has_fault(SafetyFault::CommLoss), "latched after the link came back");
    assert_eq!(d.robot.mode(), RobotMode::Disabled);
    // Back on its feet at rest, the reset is accepted.
    let q = standing_q(&model);
    d.robot.inner.set_state(&q, &[0.0; 7]).unwrap();
    d.run(0.003, None, |_, _| true).unwrap();
    d.reset_faults().expect("reset once fresh states arrive");
    assert_eq!(d.robot.mode(), RobotMode::Enabled);
    assert!(d.safety().faults().is_empty());
}

#[test]
fn communication_loss_is_flagged_after_5_ms_and_switches_the_torque_off_after_the_timeout() {
    comm_loss_case(false, 0.02);
    comm_loss_case(true, 0.02);
    comm_loss_case(false, 0.005);
}

#[test]
fn estop_disables_at_once_and_latches_until_reset() {
    let model = Model::amber3m();
    let robot = robot(&model, MujocoConfig::default());
    let planner = SyncPlanner::new(heuristic_mpc(&model, 0.5), 0.01);
    let mut d = Driver::new(robot, LockStepClock::new(0.001), planner, &model, DriverConfig::default()).unwrap();
    d.run(0.5, None, |_, _| true).unwrap();
    assert_eq!(d.robot.mode(), RobotMode::Enabled);
    d.estop();
    assert_eq!(d.robot.mode(), RobotMode::Disabled, "disabled in the e-stop call");
    let mut max_applied = 0.0f64;
    d.run(2.0, None, |d, rec| {
        assert_eq!(rec.source, TorqueSource::Off);
        max_applied = max_applied.max(d.robot.applied_torques().iter().fold(0.0, |a, t| a.max(t.abs())));
        true
    })
    .unwrap();
    assert_eq!(max_applied, 0.0);
    assert!(d.safety().has_fault(SafetyFault::EStop));
    assert_eq!(d.safety().state(), SafetyState::Off);
    // Motors off, the robot has collapsed (only the feet collide in the MJCF, so it is still
    // falling): a reset is refused while the joints move faster than their limits.
    let v = d.robot.qdot();
    if v[3..].iter().any(|w| w.abs() > 4.5) {
        assert!(d.reset_faults().is_err(), "reset refused while moving at {v:?}");
    }
    // Put it back on its feet at rest (as a person would); a few cycles later the reset is
    // accepted and tracking resumes.
    let q = standing_q(&model);
    d.robot.set_state(&q, &[0.0; 7]).unwrap();
    d.run(0.005, None, |_, rec| {
        assert_eq!(rec.source, TorqueSource::Off, "still latched");
        true
    })
    .unwrap();
    d.reset_faults().expect("reset at rest");
    assert_eq!(d.robot.mode(), RobotMode::Enabled);
    assert!(d.safety().faults().is_empty());
    let rec = d.cycle().unwrap();
    assert_eq!(rec.safety, SafetyState::Normal);
    assert_eq!(rec.source, TorqueSource::Track);
}

fn random_value(rng: &mut Rng, scale: f64) -> f64 {
    match rng.next_u64() % 16 {
        0 => f64::NAN,
        1 => f64::INFINITY,
        2 => f64::NEG_INFINITY,
        3 => 1e300 * if rng.uniform() < 0.5 { 1.0 } else { -1.0 },
        4 => f64::MIN_POSITIVE,
        5 => 0.0,
        6 | 7 => rng.gaussian() * 1e6,
        _ => rng.gaussian() * scale,
    }
}

fn random_plan(rng: &mut Rng, t0: f64) -> Plan {
    let n = 1 + (rng.next_u64() % 40) as usize;
    let x: Vec<[f64; NX]> = (0..=n).map(|_| core::array::from_fn(|_| random_value(rng, 1.0))).collect();
    let u: Vec<[f64; NU]> = (0..n).map(|_| core::array::from_fn(|_| random_value(rng, 100.0))).collect();
    let gains = (0..n).map(|_| nalgebra::SMatrix::<f64, NU, NX>::from_fn(|_, _| random_value(rng, 10.0))).collect();
    let contact = (0..=n).map(|_| [rng.uniform() < 0.5, rng.uniform() < 0.5]).collect();
    let dt = if rng.uniform() < 0.1 { random_value(rng, 0.01) } else { 0.015 };
    let times =
        (0..=n).map(|k| if rng.uniform() < 0.05 { random_value(rng, 1.0) } else { t0 + k as f64 * dt }).collect();
    Plan { t0, dt, times, x, u, gains, phase: contact, stats: SolveStats::default(), seq: rng.next_u64() }
}

#[test]
fn property_the_torque_never_exceeds_its_limit_whatever_the_plan_says() {
    let model = Model::amber3m();
    let mut rng = Rng::new(20261213);
    let cases = 20_000;
    let mut seen = [0usize; 4];
    let mut max_ratio = 0.0f64;
    for case in 0..cases {
        // Random (valid) limits, gains and friction compensation.
        let limits: [f64; 4] = core::array::from_fn(|_| rng.uniform_in(1.0, 150.0));
        let ccfg = ControllerConfig {
            kp: rng.uniform_in(0.0, 1e4),
            kd: rng.uniform_in(0.0, 1e3),
            riccati_feedback: rng.uniform() < 0.5,
            friction: FrictionCompensation {
                coulomb: core::array::from_fn(|_| rng.uniform_in(0.0, 50.0)),
                viscous: core::array::from_fn(|_| rng.uniform_in(0.0, 50.0)),
                velocity_epsilon: rng.uniform_in(1e-3, 1.0),
                source: if rng.uniform() < 0.5 { FrictionVelocity::Planned } else { FrictionVelocity::Measured },
            },
            torque_limits: Some(limits),
            hold_kp: rng.uniform_in(0.0, 1e3),
            hold_kd: rng.uniform_in(0.0, 1e2),
        };
        let mut ctl = LowLevelController::new(&model, ccfg).unwrap();
        let mut scfg = SafetyConfig::from_model(&model);
        scfg.torque_limits = limits;
        let mut s = SafetyLayer::new(scfg).unwrap();
        let t = rng.uniform_in(-10.0, 10.0);
        let t0 = t - rng.uniform_in(-1.0, 1.0);
        let plan = random_plan(&mut rng, t0);
        // States: mostly plausible, sometimes absurd.
        let wild = rng.uniform() < 0.2;
        let x: [f64; NX] =
            core::array::from_fn(|_| if wild { random_value(&mut rng, 2.0) } else { rng.gaussian() * 2.0 });
        let i = SafetyInput {
            now: t,
            state_age: Some(rng.uniform_in(0.0, 0.004)),
            joint_pos: core::array::from_fn(|j| x[3 + j]),
            joint_vel: core::array::from_fn(|j| x[10 + j]),
            plan_age: if rng.uniform() < 0.9 { Some(random_value(&mut rng, 0.05)) } else { None },
            robot_fault: false,
        };
        let source = s.decide(&i);
        let candidate = match source {
            TorqueSource::Track => ctl.compute(&plan, t, &x).requested,
            TorqueSource::Hold => ctl.hold(&plan, t, &x).requested,
            TorqueSource::Damping => s.damping_torque(&i.joint_vel),
            TorqueSource::Off => [0.0; 4],
        };
        seen[source as usize] += 1;
        let out = s.filter(&i, &Candidate { torque: candidate, source });
        for j in 0..4 {
            let tq = out.torque[j];
            assert!(tq.is_finite() && tq.abs() <= limits[j], "case {case}: joint {j} torque {tq} limit {}", limits[j]);
            max_ratio = max_ratio.max(tq.abs() / limits[j]);
        }
    }
    eprintln!(
        "property: {cases} random plans / states / limits (NaN, +-inf, 1e300 entries): sources track {} hold {} damping {} off {}; largest |tau| / limit = {max_ratio:.6}",
        seen[0], seen[1], seen[2], seen[3]
    );
    assert!(seen[0] > 3000 && seen[1] > 1000 && seen[2] > 1000 && seen[3] > 1000, "every path exercised: {seen:?}");
    assert!(max_ratio <= 1.0);
}

#[test]
fn an_orderly_stop_damps_then_switches_off_without_a_fault() {
    let mut s = layer();
    assert_eq!(s.decide(&input(0.0, MID, [0.0; 4])), TorqueSource::Track);
    s.request_stop(0.1);
    let i = input(0.2, MID, [1.0, -2.0, 0.0, 0.5]);
    assert_eq!(s.decide(&i), TorqueSource::Damping);
    assert_eq!(s.damping_torque(&i.joint_vel), [-8.0, 16.0, -0.0, -4.0]);
    assert_eq!(s.decide(&input(0.6, MID, [0.0; 4])), TorqueSource::Off);
    assert!(s.faults().is_empty());
}

/// A mode change the schedule cannot follow (steps of no duration, a NaN speed) is a typed
/// configuration error of the driver, not a hang: the schedule would never advance.
#[test]
fn mode_changes_that_cannot_work_are_configuration_errors() {
    use hw_driver::driver::DriverError;
    use mpc_runtime::Mode;
    let model = Model::amber3m();
    for (t, mode) in [
        (1.0, Mode::StepInPlace { step_duration: 0.0 }),
        (1.0, Mode::Walk { speed: 0.5, step_duration: f64::NAN }),
        (1.0, Mode::Walk { speed: f64::INFINITY, step_duration: 0.35 }),
        (f64::NAN, Mode::Stand),
    ] {
        let cfg = DriverConfig { mode_changes: vec![(t, mode)], ..Default::default() };
        let r = Driver::new(
            robot(&model, MujocoConfig::default()),
            LockStepClock::new(0.001),
            SyncPlanner::new(heuristic_mpc(&model, 0.5), 0.01),
            &model,
            cfg,
        );
        assert!(matches!(r, Err(DriverError::Config(_))), "{mode:?} at {t}");
    }
    assert_eq!(Mode::Walk { speed: 0.5, step_duration: 0.35 }.validate(), Ok(()));
}
