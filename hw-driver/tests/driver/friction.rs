//! Issue "hw-driver", the friction compensation of eq. 23 (tau_FC): a MuJoCo robot with joint
//! friction (Coulomb `frictionloss` 8 N m, viscous damping 2 N m s/rad on every joint) steps in
//! place under the MPC; with the compensation set to those values the joints track the plan
//! better than without, and the robot does not fall either way. Lock-step clock. The MPC
//! replans from the measured state every 10 ms and absorbs much of the friction as a
//! disturbance, so the joint angles track the current plan within 2 mrad either way; the joint
//! rates show it: what the friction adds to their tracking error (against the same robot
//! without friction) the compensation must cut by half at least (measured: 0.23 rad/s of the
//! 0.26 added removed).

use crate::driver_setup::*;
use hw_driver::control::{ControllerConfig, FrictionCompensation};
use hw_driver::driver::{DriverConfig, Planner};
use hw_driver::MujocoConfig;
use models::Model;
use mpc_runtime::Mode;

const COULOMB: f64 = 8.0;
const VISCOUS: f64 = 2.0;

#[test]
fn compensation_values() {
    let fc = FrictionCompensation::new([COULOMB; 4], [VISCOUS; 4]);
    let t = fc.torque(&[1.0, -1.0, 0.0, 0.01]);
    // c tanh(v / 0.05) + b v
    let (c, b) = (COULOMB, VISCOUS);
    let want = [c * (20.0f64).tanh() + b, -c * (20.0f64).tanh() - b, 0.0, c * (0.2f64).tanh() + 0.01 * b];
    for j in 0..4 {
        assert!((t[j] - want[j]).abs() < 1e-12, "{t:?} vs {want:?}");
    }
}

/// RMS tracking errors of the joint angles (rad) and rates (rad/s) against the current plan
/// while stepping in place, whether it fell, and the peak compensation torque.
struct Tracking {
    angles: f64,
    rates: f64,
    fell: Option<f64>,
    peak_fc: f64,
}

fn stepping(joint_friction: bool, compensate: bool) -> Tracking {
    let model = Model::amber3m();
    let mcfg = if joint_friction {
        MujocoConfig { joint_damping: [VISCOUS; 4], joint_frictionloss: [COULOMB; 4], ..Default::default() }
    } else {
        MujocoConfig::default()
    };
    let robot = robot(&model, mcfg);
    let friction =
        if compensate { FrictionCompensation::new([COULOMB; 4], [VISCOUS; 4]) } else { FrictionCompensation::none() };
    let cfg = DriverConfig {
        controller: ControllerConfig { friction, ..Default::default() },
        mode_changes: vec![(1.0, Mode::StepInPlace { step_duration: STEP })],
        // The plan's contact clock: the three runs then differ by the friction and its
        // compensation alone (detected touchdowns re-time each run's schedule differently).
        contact: None,
        ..Default::default()
    };
    let mut d = driver(&model, robot, heuristic_mpc(&model, 0.5), cfg);
    let mut truth = Truth::default();
    let (mut sq, mut sqd, mut n) = (0.0, 0.0, 0usize);
    let mut peak_fc = 0.0f64;
    d.run(5.0, None, |d, rec| {
        if rec.t >= 2.0 {
            if let (Some(p), Some(c)) = (d.planner.latest(), rec.control) {
                let s = p.sample(rec.t);
                let (q, qd) = (d.robot.q(), d.robot.qdot());
                for j in 3..7 {
                    sq += (s.x[j] - q[j]).powi(2);
                    sqd += (s.x[7 + j] - qd[j]).powi(2);
                    n += 1;
                }
                peak_fc = peak_fc.max(c.friction.iter().fold(0.0, |a, v| a.max(v.abs())));
            }
        }
        truth.record(&d.robot, rec, (0.0, 0.0))
    })
    .unwrap();
    let n = n.max(1) as f64;
    Tracking { angles: (sq / n).sqrt(), rates: (sqd / n).sqrt(), fell: truth.fell_at, peak_fc }
}

#[test]
fn friction_compensation_improves_joint_tracking_under_joint_friction() {
    let ideal = stepping(false, false);
    let without = stepping(true, false);
    let with = stepping(true, true);
    eprintln!(
        "joint friction {COULOMB} N m Coulomb + {VISCOUS} N m s/rad viscous in MuJoCo, stepping in place: joint tracking error RMS {:.2} / {:.3} (mrad / rad/s) without compensation, {:.2} / {:.3} with (peak tau_FC {:.2} N m), {:.2} / {:.3} without friction; falls {:?} / {:?}",
        without.angles * 1e3,
        without.rates,
        with.angles * 1e3,
        with.rates,
        with.peak_fc,
        ideal.angles * 1e3,
        ideal.rates,
        without.fell,
        with.fell
    );
    assert_eq!(without.fell, None);
    assert_eq!(with.fell, None);
    assert!(with.peak_fc > 0.5 * COULOMB);
    // The MPC replans from the measured state and absorbs friction in the angles (without
    // compensation they are within a few per cent of the frictionless robot's, either side):
    // with it they stay within 10 % of the frictionless robot's; the rates are what it improves.
    assert!(
        with.angles < 1.1 * ideal.angles,
        "angles: {} with compensation vs {} without friction",
        with.angles,
        ideal.angles
    );
    let added = without.rates - ideal.rates;
    assert!(added > 0.05, "the friction should show in the rates: {added}");
    assert!(
        with.rates - ideal.rates < 0.5 * added,
        "rates: {} vs {} (no friction {})",
        with.rates,
        without.rates,
        ideal.rates
    );
}
