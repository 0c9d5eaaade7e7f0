//! Issue "hw-driver", checks in MuJoCo (lock-step clock, MPC solved every 10 ms of simulated
//! time, 0.5 s horizon): stand 10 s, step in place 10 s, walk 20 s at 0.5 m/s within 10 % of the
//! command, with the estimated state (not MuJoCo's) feeding the MPC and the controller; the
//! estimation error against MuJoCo's ground truth while walking. With the heuristic reference,
//! and with the HZD reference when `gaits/amber3m.json` exists.

use crate::driver_setup::*;
use hw_driver::driver::{DriverConfig, RunSummary};
use hw_driver::MujocoConfig;
use models::Model;
use mpc_runtime::Mode;

const SPEED: f64 = 0.5;

struct Outcome {
    summary: RunSummary,
    truth: Truth,
    contact: String,
}

/// Stand, step in place (steps of `step_in_place` s), then walk: the commanded speed goes
/// through `ramp` (speed, seconds held) and ends at `SPEED`.
fn run(
    settle: f64,
    mpc: mpc_runtime::Mpc,
    step_in_place: f64,
    ramp: &[(f64, f64)],
    step: f64,
    phases: (f64, f64, f64),
) -> Outcome {
    run_with(settle, mpc, step_in_place, ramp, step, phases, false)
}

/// [`run`], with the controller's Riccati feedback on or off.
fn run_with(
    settle: f64,
    mpc: mpc_runtime::Mpc,
    step_in_place: f64,
    ramp: &[(f64, f64)],
    step: f64,
    (stand, stepping, walking): (f64, f64, f64),
    riccati_feedback: bool,
) -> Outcome {
    let model = Model::amber3m();
    let robot = robot(&model, MujocoConfig::default());
    let contact = contact_line(&robot);
    let t_walk = stand + stepping;
    let mut mode_changes = vec![(stand, Mode::StepInPlace { step_duration: step_in_place })];
    let mut t = t_walk;
    for &(v, hold) in ramp {
        mode_changes.push((t, Mode::Walk { speed: v, step_duration: step }));
        t += hold;
    }
    mode_changes.push((t, Mode::Walk { speed: SPEED, step_duration: step }));
    // The plan's contact (the paper's fixed clock): these runs hold the estimator to millimetres.
    // With contact detection (the default) the touchdown is seen a few milliseconds after the
    // impact on this stiff ground, the lifting stance foot carries the estimate meanwhile, and
    // the x estimate drifts (README, issue 11); `driver_contact_events.rs` runs the default.
    let mut cfg = DriverConfig { mode_changes, contact: None, ..Default::default() };
    cfg.controller.riccati_feedback = riccati_feedback;
    let mut d = driver(&model, robot, mpc, cfg);
    let mut truth = Truth::default();
    let end = t_walk + walking;
    let summary = d
        .run(end, None, |d, rec| {
            if rec.k.is_multiple_of(2500) {
                let q = d.robot.q();
                let ex = rec.estimate.map(|e| e.q[0] - q[0]).unwrap_or(f64::NAN);
                eprintln!(
                    "  t {:6.2} x {:7.3} z {:.3} pitch {:6.3} safety {} estimate x error {:+.4} m",
                    rec.t,
                    q[0],
                    q[1],
                    q[2],
                    rec.safety.name(),
                    ex
                );
            }
            truth.record(&d.robot, rec, (t_walk + settle, end))
        })
        .expect("run");
    Outcome { summary, truth, contact }
}

fn report(name: &str, o: &Outcome, stand: f64, stepping: f64, walking: f64, settle: f64) -> (f64, f64, f64) {
    let s = &o.summary;
    let t = &o.truth;
    let t_walk = stand + stepping;
    let end = t_walk + walking;
    let stand_drift = (t.x_at(stand) - t.x_at(1.0)).abs();
    let step_drift = (t.x_at(t_walk) - t.x_at(stand + 2.0)).abs();
    let speed = t.speed(t_walk + settle, end);
    eprintln!("{name}: {}", o.contact);
    eprintln!(
        "{name}: ran to t = {:.2} s of {end} s, fell {:?}, stopped {:?}, wall {:.1} s",
        s.t_end, t.fell_at, s.stopped, s.wall
    );
    eprintln!("{name}: MPC {}", s.planner_line());
    eprintln!(
        "{name}: peak torque written {:?} N m (limit 100), peak requested {:?}, saturated cycles {:?}, soft-limit joint-cycles {}, over-speed joint-cycles {}, max joint speed {:.2} rad/s, faults {:?}",
        s.peak_torque.map(|v| (v * 10.0).round() / 10.0),
        s.peak_requested.map(|v| (v * 10.0).round() / 10.0),
        s.saturated_cycles,
        s.soft_limit_cycles,
        s.speed_limit_cycles,
        t.max_joint_speed,
        s.faults
    );
    eprintln!(
        "{name}: stand drift {stand_drift:.4} m, step-in-place drift {step_drift:.3} m, walking speed {speed:.3} m/s over [{:.0}, {end:.0}] s (command {SPEED}), touchdowns {}",
        t_walk + settle,
        t.touchdowns.len()
    );
    if !t.over_limit.is_empty() {
        let first: Vec<String> = t.over_limit.iter().take(12).map(|(a, b)| format!("{a:.3}:{b:.0}")).collect();
        let late = t.over_limit.iter().filter(|(a, _)| *a >= t_walk + 4.0).count();
        let worst = t.over_limit.iter().fold((0.0, 0.0), |w, e| if e.1 > w.1 { *e } else { w });
        let hist: Vec<String> = (0..(end as usize))
            .filter_map(|sec| {
                let n = t.over_limit.iter().filter(|(a, _)| *a >= sec as f64 && *a < sec as f64 + 1.0).count();
                (n > 0).then(|| format!("{sec}s:{n}"))
            })
            .collect();
        eprintln!(
            "{name}: {} cycles requested more than the limit ({late} after t = {:.0} s), worst {:.0} N m at t = {:.3}; per second: {}; first (t:|tau|): {}",
            t.over_limit.len(),
            t_walk + 4.0,
            worst.1,
            worst.0,
            hist.join(" "),
            first.join(" ")
        );
    }
    let slips: f64 = t.big_slips.iter().map(|e| e.2).sum();
    eprintln!(
        "{name}: MuJoCo feet in contact moved {:.3} / {:.3} m in x in total (rolling of the 5 mm spheres included); {} cycles with > 0.5 mm (sum {slips:+.3} m), first {:?}",
        t.slip[0],
        t.slip[1],
        t.big_slips.len(),
        t.big_slips.iter().take(5).map(|e| (format!("{:.3}", e.0), e.1, format!("{:+.4}", e.2))).collect::<Vec<_>>()
    );
    let names = ["x", "z", "xdot", "zdot"];
    let (e0, e1) = t.x_err_window.unwrap_or((f64::NAN, f64::NAN));
    let dist = t.x_at(end) - t.x_at(t_walk + settle);
    eprintln!(
        "{name}: estimation window [{:.0}, {end:.0}] s: x error {e0:+.4} -> {e1:+.4} m, drift {:+.4} m over {dist:.2} m walked",
        t_walk + settle,
        e1 - e0
    );
    for k in 0..4 {
        eprintln!(
            "{name}: estimation error {} while walking (window): RMS {:.4}, max {:.4}",
            names[k],
            t.err[k].rms(),
            t.err[k].max
        );
    }
    (stand_drift, step_drift, speed)
}

/// The check: no fall, no fault, standing and stepping in place without drifting,
/// walking within 10 % of the command, the torque limit kept.
fn assert_stood_stepped_and_walked(o: &Outcome, stand_drift: f64, step_drift: f64, speed: f64) {
    assert_eq!(o.truth.fell_at, None, "fell");
    assert!(o.summary.faults.is_empty(), "faults {:?}", o.summary.faults);
    assert!(stand_drift < 0.02, "stand drift {stand_drift}");
    assert!(step_drift < 0.3, "step-in-place drift {step_drift}");
    assert!((speed - SPEED).abs() <= 0.1 * SPEED, "walking speed {speed}");
    assert!(o.summary.max_torque() <= 100.0);
}

/// The x estimate (not observable; an offset from the walk start is allowed) does not drift over
/// the error window.
fn assert_no_x_estimate_drift(o: &Outcome) {
    let (e0, e1) = o.truth.x_err_window.expect("window");
    assert!((e1 - e0).abs() < 0.02, "x estimate drift {}", e1 - e0);
}

#[test]
fn heuristic_reference_stands_steps_and_walks_in_mujoco() {
    let model = Model::amber3m();
    let (stand, stepping, walking) = (10.0, 10.0, 20.0);
    let o = run(4.0, heuristic_mpc(&model, 0.5), STEP, &[], STEP, (stand, stepping, walking));
    let (stand_drift, step_drift, speed) = report("heuristic h=0.5", &o, stand, stepping, walking, 4.0);
    assert_stood_stepped_and_walked(&o, stand_drift, step_drift, speed);
    // Estimation while walking (20 s, 10 m): millimetres and centimetres per second.
    assert!(o.truth.err[0].rms() < 0.02 && o.truth.err[1].rms() < 0.005, "position errors");
    assert!(o.truth.err[2].rms() < 0.05 && o.truth.err[3].rms() < 0.05, "velocity errors");
    assert_no_x_estimate_drift(&o);
}

/// The controller's optional Riccati feedback (eq. 23 with u = u* + K (x - x*), off by default):
/// stand, step in place, walk, with the torques in bounds (the feedback is left out next to the
/// plan's contact switches; with it there, 700 N m were asked for at every touchdown).
#[test]
fn heuristic_reference_walks_with_the_riccati_feedback_in_the_controller() {
    let model = Model::amber3m();
    let (stand, stepping, walking) = (3.0, 4.0, 12.0);
    let o = run_with(4.0, heuristic_mpc(&model, 0.5), STEP, &[], STEP, (stand, stepping, walking), true);
    let (stand_drift, step_drift, speed) =
        report("heuristic h=0.5, Riccati feedback", &o, stand, stepping, walking, 4.0);
    assert_stood_stepped_and_walked(&o, stand_drift, step_drift, speed);
    let s = &o.summary;
    let saturated: u64 = s.saturated_cycles.iter().sum();
    assert!(saturated < 20, "saturated joint-cycles {:?}", s.saturated_cycles);
    assert!(s.peak_requested.iter().all(|&t| t < 300.0), "peak requested {:?}", s.peak_requested);
}

#[test]
fn hzd_reference_stands_steps_and_walks_in_mujoco() {
    let model = Model::amber3m();
    let Some((mpc, step)) = hzd_mpc(&model, 0.5, SPEED) else {
        eprintln!("SKIPPED: no gait library at {} (the HZD check needs it)", gait_path().display());
        return;
    };
    let (stand, stepping, walking) = (10.0, 10.0, 20.0);
    // The walk starts with a speed ramp 0.1 -> 0.2 -> 0.3 -> 0.4 -> 0.5 m/s (1.5 s each, the
    // library's gaits at those speeds), as `amber run` does: the start of HZD walking is the
    // fragile part of this closed loop (saturated torques on the first walking plans).
    let (sip, ramp) = (STEP, vec![(0.1, 1.5), (0.2, 1.5), (0.3, 1.5), (0.4, 1.5)]);
    eprintln!("HZD: step in place {sip} s, then walking speed ramp {ramp:?} (speed, s) to {SPEED} m/s");
    let o = run(8.0, mpc, sip, &ramp, step, (stand, stepping, walking));
    let (stand_drift, step_drift, speed) = report("HZD h=0.5", &o, stand, stepping, walking, 8.0);
    assert_stood_stepped_and_walked(&o, stand_drift, step_drift, speed);
    // The estimate in steady walking: x is not observable (the walk start leaves an offset,
    // reported above: the first walking touchdowns come off the schedule, a stance foot lifting
    // early and the next landing late); it must not drift, and the velocities must be right.
    // The offset stays under 2 cm since a stance foot counts as on the ground only within 4 mm
    // of the lower foot (with 15 mm: 2.8 cm, the lifting foot carried the estimate for 18 ms).
    assert_no_x_estimate_drift(&o);
    assert!(o.truth.err[0].rms() < 0.02, "x error (offset)");
    assert!(o.truth.err[1].rms() < 0.005, "z error");
    assert!(o.truth.err[2].rms() < 0.05 && o.truth.err[3].rms() < 0.05, "velocity errors");
}

/// The lock-step clock is deterministic: the same run twice gives bit-identical states.
#[test]
fn lock_step_runs_are_reproducible() {
    let model = Model::amber3m();
    let once = || {
        let cfg =
            DriverConfig { mode_changes: vec![(0.3, Mode::StepInPlace { step_duration: STEP })], ..Default::default() };
        let mut d = driver(&model, robot(&model, MujocoConfig::default()), heuristic_mpc(&model, 0.5), cfg);
        let mut torques = Vec::new();
        d.run(1.2, None, |_, rec| {
            torques.push(rec.output.torque);
            true
        })
        .unwrap();
        (d.robot.q(), d.robot.qdot(), torques)
    };
    let (a, b) = (once(), once());
    eprintln!("reproducibility: final q {:?}", a.0);
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
}

/// The heuristic closed loop with imperfect sensors: joint-side encoders of 8192 counts per
/// revolution, joint velocity noise 0.02 rad/s, IMU noise 1 mrad / 0.01 rad/s, one cycle of
/// latency (seeded): stand 2 s, step in place 3 s, walk 10 s at 0.5 m/s.
#[test]
fn heuristic_reference_walks_with_noisy_quantized_delayed_sensors() {
    use hw_driver::sensors::{EncoderConfig, NoiseConfig, SensorConfig};
    let model = Model::amber3m();
    let sensors = SensorConfig {
        noise: NoiseConfig { joint_pos_std: 0.0, joint_vel_std: 0.02, pitch_std: 1e-3, pitch_rate_std: 0.01 },
        encoder: Some(EncoderConfig::amber_joint_side()),
        latency_cycles: 1,
        seed: 7,
        ..SensorConfig::ideal()
    };
    let mcfg = MujocoConfig { sensors, ..Default::default() };
    let robot = robot(&model, mcfg);
    let contact = contact_line(&robot);
    let (stand, stepping, walking) = (2.0, 3.0, 10.0);
    let t_walk = stand + stepping;
    let cfg = DriverConfig {
        mode_changes: vec![
            (stand, Mode::StepInPlace { step_duration: STEP }),
            (t_walk, Mode::Walk { speed: SPEED, step_duration: STEP }),
        ],
        ..Default::default()
    };
    let mut d = driver(&model, robot, heuristic_mpc(&model, 0.5), cfg);
    let mut truth = Truth::default();
    let end = t_walk + walking;
    let summary = d.run(end, None, |d, rec| truth.record(&d.robot, rec, (t_walk + 4.0, end))).expect("run");
    let o = Outcome { summary, truth, contact };
    let (_, _, speed) = report("heuristic, noisy sensors", &o, stand, stepping, walking, 4.0);
    assert_eq!(o.truth.fell_at, None, "fell");
    assert!(o.summary.faults.is_empty(), "faults {:?}", o.summary.faults);
    assert!((speed - SPEED).abs() <= 0.1 * SPEED, "walking speed {speed}");
    assert_no_x_estimate_drift(&o);
    assert!(o.truth.err[2].rms() < 0.1 && o.truth.err[3].rms() < 0.1, "velocity errors");
}

/// Issue "One pipeline": speed changes while walking, 0.3 -> 0.7 -> 0.4 m/s, the HZD reference
/// following by interpolating between the library's neighbouring gaits, in MuJoCo. The set-up
/// (reference built for 0.5 m/s, walk start through 0.1 and 0.2 m/s) is the one of the test
/// above; measured: building the reference for 0.3 m/s instead fell at the walk start (21.4 s),
/// another sign of how sensitive the HZD walk start is (see the README).
#[test]
fn hzd_reference_follows_speed_changes_in_mujoco() {
    let model = Model::amber3m();
    let Some((mpc, step)) = hzd_mpc(&model, 0.5, SPEED) else {
        eprintln!("SKIPPED: no gait library at {}", gait_path().display());
        return;
    };
    let robot = robot(&model, MujocoConfig::default());
    let (stand, stepping) = (10.0, 10.0);
    let t0 = stand + stepping;
    let walk = |v| Mode::Walk { speed: v, step_duration: step };
    // Up to 0.3 m/s through the slower gaits, then the commanded changes.
    let (t1, t2, end) = (t0 + 3.0 + 8.0, t0 + 3.0 + 16.0, t0 + 3.0 + 24.0);
    let mode_changes = vec![
        (stand, Mode::StepInPlace { step_duration: STEP }),
        (t0, walk(0.1)),
        (t0 + 1.5, walk(0.2)),
        (t0 + 3.0, walk(0.3)),
        (t1, walk(0.7)),
        (t2, walk(0.4)),
    ];
    let mut d = driver(&model, robot, mpc, DriverConfig { mode_changes, ..Default::default() });
    let mut truth = Truth::default();
    let summary = d.run(end, None, |d, rec| truth.record(&d.robot, rec, (t0, end))).expect("run");
    assert_eq!(truth.fell_at, None, "fell; faults {:?}", summary.faults);
    for (a, b, v) in [(t1 - 4.0, t1, 0.3), (t2 - 4.0, t2, 0.7), (end - 4.0, end, 0.4)] {
        let speed = truth.speed(a, b);
        eprintln!("commanded {v} m/s: walked {speed:.3} m/s over [{a:.1}, {b:.1}] s (MuJoCo truth)");
        assert!((speed - v).abs() <= 0.1 * v, "commanded {v}, walked {speed}");
    }
}
