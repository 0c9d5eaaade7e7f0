//! The MuJoCo backend as a robot: standing (drop test), pushes, torque saturation, the
//! enable / disable / fault machine, sensor noise, latency and quantization, and the speed.
#![cfg(feature = "mujoco")]

mod common;

use common::standing_q;
use hw_driver::sensors::{EncoderConfig, EncoderVelocity, NoiseConfig, SensorConfig};
use hw_driver::{
    Fault, Integrator, MujocoConfig, MujocoError, MujocoRobot, Push, Robot, RobotError, RobotMode, SensorSample,
};

/// Joint PD about `q_nom` from a sensor sample.
fn pd(s: &SensorSample, q_nom: &[f64; 7], kp: f64, kd: f64) -> [f64; 4] {
    let mut tau = [0.0; 4];
    for j in 0..4 {
        tau[j] = kp * (q_nom[3 + j] - s.joint_pos[j]) - kd * s.joint_vel[j];
    }
    tau
}

fn robot() -> MujocoRobot {
    MujocoRobot::new(MujocoConfig::default()).expect("robot")
}

#[test]
fn drop_test_stands_for_two_seconds_and_feet_carry_the_weight() {
    let mut r = robot();
    let q0 = standing_q(0.82, 0.12);
    // Feet start 2 mm above the ground: a (short) drop onto both feet.
    let mut start = q0;
    start[1] += 0.002;
    r.reset(&start, &[0.0; 7]).unwrap();
    let feet = r.foot_positions();
    assert!((feet[0][0] - 0.12).abs() < 1e-9 && (feet[1][0] + 0.12).abs() < 1e-9, "{feet:?}");
    assert!((feet[0][1] - 0.002).abs() < 1e-9 && (feet[1][1] - 0.002).abs() < 1e-9, "{feet:?}");

    r.enable().unwrap();
    let mg = r.total_mass() * r.gravity();
    let (mut fz_sum, mut fx_sum, mut n) = (0.0, 0.0, 0usize);
    let mut min_z = f64::INFINITY;
    for k in 0..2000 {
        let s = r.read_sample().unwrap();
        let tau = pd(&s, &q0, 800.0, 40.0);
        r.write_torques(&tau).unwrap();
        r.wait_next_cycle().unwrap();
        min_z = min_z.min(r.q()[1]);
        if k >= 1500 {
            let f = r.foot_contact_forces();
            fz_sum += f[0][1] + f[1][1];
            fx_sum += f[0][0] + f[1][0];
            n += 1;
        }
    }
    let q = r.q();
    println!("after 2 s: q = {q:?}; min hip z {min_z:.5}; {}", r.contact_params());
    assert_eq!(r.mode(), RobotMode::Enabled);
    assert!(r.foot_in_contact() == [true, true], "both feet on the ground");
    assert!((q[1] - q0[1]).abs() < 0.01, "hip height {} vs {}", q[1], q0[1]);
    assert!(q[2].abs() < 0.02, "torso pitch {}", q[2]);
    assert!(min_z > 0.7, "the robot fell (min hip z {min_z})");
    let fz = fz_sum / n as f64;
    let fx = fx_sum / n as f64;
    println!("mean normal force over the last 0.5 s: {fz:.4} N (m g = {mg:.4} N), mean Fx {fx:.2e} N");
    assert!((fz - mg).abs() < 0.01 * mg, "normal forces {fz} vs m g {mg}");
    assert!(fx.abs() < 0.01 * mg);
    // The feet did not slide.
    let feet = r.foot_positions();
    assert!((feet[0][0] - 0.12).abs() < 2e-3 && (feet[1][0] + 0.12).abs() < 2e-3, "{feet:?}");
    // The torque bookkeeping saw every write.
    let st = r.torque_stats();
    assert_eq!(st.writes, 2000);
    assert_eq!(st.steps, 2000);
    println!("peak applied torques {:?} N m", st.peak_applied);
}

/// Free flight, zero torque: the push's impulse equals the change of the whole robot's linear
/// momentum (gravity's impulse removed).
fn push_impulse_error(integrator: Option<Integrator>) -> (f64, [f64; 2], [f64; 2]) {
    let cfg = MujocoConfig { integrator, ..MujocoConfig::default() };
    let mut r = MujocoRobot::new(cfg).unwrap();
    let q = [0.0, 10.0, 0.1, -0.3, 0.5, 0.2, 0.4];
    let qd = [0.3, -0.2, 0.5, 1.0, -0.5, -0.7, 0.2];
    r.reset(&q, &qd).unwrap();
    let force = [20.0, -7.0];
    r.schedule_push(Push { force, start: 0.050, duration: 0.250, point: None }).unwrap();
    r.step_n(50).unwrap();
    assert!(r.foot_in_contact() == [false, false]);
    assert_eq!(r.push_force(), force);
    let p0 = r.linear_momentum();
    r.step_n(250).unwrap();
    assert_eq!(r.push_force(), [0.0, 0.0], "the push has ended");
    let p1 = r.linear_momentum();
    let t = 0.250;
    let mg = r.total_mass() * r.gravity();
    let measured = [p1[0] - p0[0], p1[1] - p0[1] + mg * t];
    let expected = [force[0] * t, force[1] * t];
    let err = ((measured[0] - expected[0]).powi(2) + (measured[1] - expected[1]).powi(2)).sqrt()
        / (expected[0].powi(2) + expected[1].powi(2)).sqrt();
    (err, measured, expected)
}

#[test]
fn push_applies_the_right_impulse() {
    // RK4: the momentum balance holds to O(dt^4); this checks force, frame and duration.
    let (err, measured, expected) = push_impulse_error(Some(Integrator::Rk4));
    println!("RK4: impulse {measured:?} vs F T {expected:?}: rel. error {err:e}");
    assert!(err < 1e-6, "relative impulse error {err:e}");
    // The model's own integrator (implicitfast = semi-implicit Euler here) is first order:
    // its momentum balance is off by O(dt) with the legs swinging.
    let (err, measured, expected) = push_impulse_error(None);
    println!("implicitfast: impulse {measured:?} vs F T {expected:?}: rel. error {err:e}");
    assert!(err < 1e-2, "relative impulse error {err:e}");
}

#[test]
fn push_at_an_offset_point_adds_the_moment() {
    // A push at the torso COM vs. the same push 0.2 m above it: the offset one spins the robot
    // forward (positive pitch rate) more.
    let q = [0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let run = |point: Option<[f64; 2]>| {
        let mut r = robot();
        r.reset(&q, &[0.0; 7]).unwrap();
        r.schedule_push(Push { force: [30.0, 0.0], start: 0.0, duration: 0.1, point }).unwrap();
        r.step_n(100).unwrap();
        r.qdot()[2]
    };
    let at_com = run(None);
    let above = run(Some([0.0, 0.48507]));
    println!("pitch rate after push at COM {at_com:.4}, 0.2 m above {above:.4}");
    assert!(above > at_com + 0.1);
}

#[test]
fn bad_pushes_are_typed_errors() {
    let mut r = robot();
    r.step_n(10).unwrap();
    let bad = [
        Push { force: [f64::NAN, 0.0], start: 0.02, duration: 0.1, point: None },
        Push { force: [1.0, 0.0], start: 0.0, duration: 0.1, point: None }, // in the past
        Push { force: [1.0, 0.0], start: 0.02, duration: 0.0, point: None },
        Push { force: [1.0, 0.0], start: 0.02, duration: 0.0004, point: None },
        Push { force: [1.0, 0.0], start: 0.02, duration: 0.1, point: Some([f64::INFINITY, 0.0]) },
    ];
    for p in bad {
        assert!(matches!(r.schedule_push(p), Err(MujocoError::InvalidPush(_))), "{p:?}");
    }
    assert!(r.push([5.0, 0.0], -1.0).is_err());
    assert!(r.push([5.0, 0.0], 0.01).is_ok());
}

#[test]
fn torques_are_saturated_to_the_ctrlrange() {
    let mut r = robot();
    r.reset(&[0.0, 10.0, 0.0, 0.0, 0.5, 0.0, 0.5], &[0.0; 7]).unwrap();
    assert_eq!(r.write_torques(&[1.0; 4]), Err(RobotError::NotEnabled));
    r.enable().unwrap();
    r.write_torques(&[500.0, -500.0, 50.0, -1e9]).unwrap();
    assert_eq!(r.applied_torques(), [100.0, -100.0, 50.0, -100.0]);
    r.step().unwrap();
    let d = r.mj_data();
    assert_eq!(d.ctrl(), &[100.0, -100.0, 50.0, -100.0]);
    assert_eq!(&d.qfrc_actuator()[3..], &[100.0, -100.0, 50.0, -100.0]);
    assert_eq!(&d.qfrc_actuator()[..3], &[0.0; 3]);
    let st = r.torque_stats();
    assert_eq!(st.saturated_writes, [1, 1, 0, 1]);
    assert_eq!(st.peak_requested, [500.0, 500.0, 50.0, 1e9]);
    assert_eq!(st.peak_applied, [100.0, 100.0, 50.0, 100.0]);

    // A non-finite torque is refused and the previous command stays.
    let e = r.write_torques(&[0.0, 0.0, f64::NAN, 0.0]);
    assert!(matches!(e, Err(RobotError::NonFiniteTorque { joint: 2, .. })), "{e:?}");
    assert_eq!(r.applied_torques(), [100.0, -100.0, 50.0, -100.0]);
    // Disabling zeroes the torque.
    r.disable().unwrap();
    assert_eq!(r.applied_torques(), [0.0; 4]);
    r.step().unwrap();
    assert_eq!(r.mj_data().ctrl(), &[0.0; 4]);
}

#[test]
fn watchdog_faults_and_fault_must_be_cleared() {
    let cfg = MujocoConfig { command_timeout_cycles: Some(5), ..MujocoConfig::default() };
    let mut r = MujocoRobot::new(cfg).unwrap();
    r.reset(&[0.0, 10.0, 0.0, 0.0, 0.5, 0.0, 0.5], &[0.0; 7]).unwrap();
    r.enable().unwrap();
    r.write_torques(&[10.0; 4]).unwrap();
    r.step_n(5).unwrap();
    assert_eq!(r.mode(), RobotMode::Enabled);
    r.step().unwrap();
    assert_eq!(r.mode(), RobotMode::Faulted);
    assert!(matches!(r.fault(), Some(Fault::CommandTimeout { cycles: 6, .. })), "{:?}", r.fault());
    assert_eq!(r.applied_torques(), [0.0; 4]);
    assert!(matches!(r.write_torques(&[1.0; 4]), Err(RobotError::Faulted(_))));
    assert!(matches!(r.enable(), Err(RobotError::Faulted(_))));
    r.disable().unwrap();
    assert_eq!(r.mode(), RobotMode::Faulted);
    r.step().unwrap(); // the simulation goes on with the motors off
    r.clear_fault().unwrap();
    assert_eq!(r.mode(), RobotMode::Disabled);
    assert!(r.fault().is_none());
    r.enable().unwrap();
}

#[test]
fn invalid_states_are_refused() {
    let mut r = robot();
    let good = r.q();
    let mut q = good;
    q[3] = f64::NAN;
    assert!(matches!(r.set_state(&q, &[0.0; 7]), Err(MujocoError::InvalidState(_))));
    let mut v = [0.0; 7];
    v[0] = f64::INFINITY;
    assert!(matches!(r.reset(&good, &v), Err(MujocoError::InvalidState(_))));
    assert_eq!(r.q(), good, "a refused state changes nothing");
}

#[test]
fn runtime_damping_and_friction() {
    // A swinging leg in free flight loses energy with joint damping and stops with friction.
    let q = [0.0, 10.0, 0.0, 0.0, 0.5, 0.0, 0.5];
    let mut qd = [0.0; 7];
    qd[3] = 3.0;
    let run = |damping: [f64; 4], friction: [f64; 4]| {
        let mut r = robot();
        r.reset(&q, &qd).unwrap();
        r.set_joint_damping(damping).unwrap();
        r.set_joint_frictionloss(friction).unwrap();
        r.step_n(300).unwrap();
        let v = r.qdot();
        (v[3] - v[5]).abs() // relative hip speed between the legs
    };
    let free = run([0.0; 4], [0.0; 4]);
    let damped = run([5.0; 4], [0.0; 4]);
    let stuck = run([0.0; 4], [20.0; 4]);
    println!("relative hip speed after 0.3 s: free {free:.3}, damped {damped:.3}, friction {stuck:.3}");
    assert!(damped < 0.5 * free);
    assert!(stuck < 0.05);
    let mut r = robot();
    assert!(r.set_joint_damping([-1.0; 4]).is_err());
    assert!(r.set_joint_frictionloss([f64::NAN; 4]).is_err());
}

fn flight_robot(sensors: SensorConfig) -> MujocoRobot {
    let cfg = MujocoConfig { sensors, ..MujocoConfig::default() };
    let mut r = MujocoRobot::new(cfg).unwrap();
    // Free fall at rest: no internal motion, the joint angles stay put.
    r.reset(&[0.0, 10.0, 0.05, -0.3, 0.4, 0.25, 0.6], &[0.0; 7]).unwrap();
    r
}

#[test]
fn sensor_noise_is_seeded_and_deterministic() {
    let noise = NoiseConfig { joint_pos_std: 1e-3, joint_vel_std: 0.05, pitch_std: 2e-3, pitch_rate_std: 0.01 };
    let sensors = |seed| SensorConfig { noise, seed, ..SensorConfig::ideal() };
    let mut a = flight_robot(sensors(11));
    let mut b = flight_robot(sensors(11));
    let mut c = flight_robot(sensors(12));
    let mut err_pos = Vec::new();
    let mut err_pitch = Vec::new();
    for _ in 0..4000 {
        a.step().unwrap();
        b.step().unwrap();
        c.step().unwrap();
        let (sa, sb, sc) = (a.read_sample().unwrap(), b.read_sample().unwrap(), c.read_sample().unwrap());
        assert_eq!(sa, sb);
        assert_ne!(sa, sc);
        err_pos.push(sa.joint_pos[1] - a.q()[4]);
        err_pitch.push(sa.torso_pitch - a.q()[2]);
    }
    let std = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    println!("measured noise std: joint {:.3e}, pitch {:.3e}", std(&err_pos), std(&err_pitch));
    assert!((std(&err_pos) / 1e-3 - 1.0).abs() < 0.05);
    assert!((std(&err_pitch) / 2e-3 - 1.0).abs() < 0.05);
}

#[test]
fn latency_delays_samples_by_k_cycles() {
    let sensors = SensorConfig { latency_cycles: 7, ..SensorConfig::ideal() };
    let mut r = MujocoRobot::new(MujocoConfig { sensors, ..MujocoConfig::default() }).unwrap();
    r.reset(&[0.0, 10.0, 0.0, 0.0, 0.5, 0.0, 0.5], &[0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]).unwrap();
    let mut history = vec![r.q()[2]];
    for k in 1..=50u64 {
        r.step().unwrap();
        history.push(r.q()[2]);
        let s = r.read_sample().unwrap();
        let delayed = k.saturating_sub(7);
        assert!((s.stamp - delayed as f64 * 1e-3).abs() < 1e-12, "stamp {} at step {k}", s.stamp);
        assert_eq!(s.torso_pitch, history[delayed as usize]);
    }
}

#[test]
fn encoder_quantization() {
    for enc in [EncoderConfig::amber_joint_side(), EncoderConfig::amber_motor_side(91.4286)] {
        let sensors = SensorConfig { encoder: Some(enc), ..SensorConfig::ideal() };
        let mut r = flight_robot(sensors);
        r.step_n(3).unwrap();
        let s = r.read_sample().unwrap();
        let res = enc.resolution();
        for j in 0..4 {
            let counts = s.joint_pos[j] / res;
            assert!((counts - counts.round()).abs() < 1e-6, "joint {j}: {counts} counts");
            assert!((s.joint_pos[j] - r.q()[3 + j]).abs() <= 0.5 * res + 1e-12);
        }
        assert_eq!(s.torso_pitch, r.q()[2], "the IMU is not quantized");
    }
    // Velocity by differencing counts.
    let enc = EncoderConfig { velocity: EncoderVelocity::Difference, ..EncoderConfig::amber_joint_side() };
    let sensors = SensorConfig { encoder: Some(enc), ..SensorConfig::ideal() };
    let mut r = MujocoRobot::new(MujocoConfig { sensors, ..MujocoConfig::default() }).unwrap();
    let mut qd = [0.0; 7];
    qd[4] = 2.0;
    r.reset(&[0.0, 10.0, 0.0, 0.0, 0.5, 0.0, 0.5], &qd).unwrap();
    let res = enc.resolution();
    let mut sum = 0.0;
    for _ in 0..100 {
        r.step().unwrap();
        let v = r.read_sample().unwrap().joint_vel[1];
        let counts = v * 1e-3 / res;
        assert!((counts - counts.round()).abs() < 1e-6, "{counts}");
        sum += v;
    }
    println!("mean differenced knee velocity {:.3} rad/s (true about {:.3})", sum / 100.0, r.qdot()[4]);
}

#[test]
fn simulation_speed() {
    let mut r = robot();
    let q0 = standing_q(0.82, 0.12);
    r.reset(&q0, &[0.0; 7]).unwrap();
    r.enable().unwrap();
    let n = 10_000;
    let t = std::time::Instant::now();
    for _ in 0..n {
        let s = r.read_sample().unwrap();
        r.write_torques(&pd(&s, &q0, 800.0, 40.0)).unwrap();
        r.step().unwrap();
    }
    let el = t.elapsed().as_secs_f64();
    println!(
        "MujocoRobot, standing with 2 foot contacts: {n} steps in {el:.3} s = {:.0} steps/s ({:.1}x real time)",
        n as f64 / el,
        n as f64 * 1e-3 / el
    );
    // Raw MuJoCo (mujoco-rs MjData::step only), same state.
    let model = mujoco_rs::prelude::MjModel::from_xml(common::MJCF_PATH).unwrap();
    let mut d = mujoco_rs::prelude::MjData::new(&model);
    d.qpos_mut().copy_from_slice(&q0);
    let t = std::time::Instant::now();
    for _ in 0..n {
        d.step();
    }
    let el = t.elapsed().as_secs_f64();
    println!("raw mj_step (falling, contacts): {n} steps in {el:.3} s = {:.0} steps/s", n as f64 / el);
}

#[test]
fn robot_is_send_and_usable_as_a_trait_object() {
    fn assert_send<T: Send>() {}
    assert_send::<MujocoRobot>();
    let mut r: Box<dyn Robot + Send> = Box::new(robot());
    assert_eq!(r.cycle_period(), 0.001);
    r.enable().unwrap();
    r.write_torques(&[0.0; 4]).unwrap();
    r.wait_next_cycle().unwrap();
    let s = r.read_sample().unwrap();
    assert!((s.stamp - 0.001).abs() < 1e-15);
    // A control loop on another thread, as the driver runs it.
    let handle = std::thread::spawn(move || {
        for _ in 0..10 {
            r.wait_next_cycle().unwrap();
        }
        r.read_sample().unwrap().stamp
    });
    assert!((handle.join().unwrap() - 0.011).abs() < 1e-12);
}

#[test]
fn contact_overrides_show_in_contact_params() {
    let cfg = MujocoConfig {
        contact_solref: Some([0.02, 1.0]),
        friction: Some(0.3),
        integrator: Some(Integrator::Euler),
        ..MujocoConfig::default()
    };
    let r = MujocoRobot::new(cfg).unwrap();
    let p = r.contact_params();
    assert_eq!(p.solref, [0.02, 1.0]);
    assert_eq!(p.friction, 0.3);
    assert_eq!(p.integrator, Some(Integrator::Euler));
    assert_eq!(p.cone, "elliptic");
    assert_eq!(p.foot_radius, 0.005);
    let d = robot().contact_params();
    assert_eq!(d.integrator, Some(Integrator::ImplicitFast));
    assert_eq!(d.impratio, 10.0);
}
