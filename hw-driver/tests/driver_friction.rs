//! Issue "hw-driver", the friction compensation of eq. 23 (tau_FC): a MuJoCo robot with joint
//! friction (Coulomb `frictionloss` 8 N m, viscous damping 2 N m s/rad on every joint) steps in
//! place under the MPC; with the compensation set to those values the joints track the plan
//! better than without (by 10 % at least), and the robot does not fall either way. Lock-step
//! clock. (The MPC replans from the measured state every 10 ms and absorbs much of the friction
//! as a disturbance: the tracking error relative to the current plan is small either way.)

mod driver_setup;

use driver_setup::*;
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

fn stepping(compensate: bool) -> (f64, Option<f64>, f64) {
    let model = Model::amber3m();
    let mcfg = MujocoConfig { joint_damping: [VISCOUS; 4], joint_frictionloss: [COULOMB; 4], ..Default::default() };
    let robot = robot(&model, mcfg);
    let friction =
        if compensate { FrictionCompensation::new([COULOMB; 4], [VISCOUS; 4]) } else { FrictionCompensation::none() };
    let cfg = DriverConfig {
        controller: ControllerConfig { friction, ..Default::default() },
        mode_changes: vec![(1.0, Mode::StepInPlace { step_duration: STEP })],
        ..Default::default()
    };
    let mut d = driver(&model, robot, heuristic_mpc(&model, 0.5), cfg);
    let mut truth = Truth::default();
    let (mut sq, mut n) = (0.0, 0usize);
    let mut peak_fc = 0.0f64;
    d.run(5.0, None, |d, rec| {
        if rec.t >= 2.0 {
            if let (Some(p), Some(c)) = (d.planner.latest(), rec.control) {
                let s = p.sample(rec.t);
                let q = d.robot.q();
                for j in 3..7 {
                    sq += (s.x[j] - q[j]).powi(2);
                    n += 1;
                }
                peak_fc = peak_fc.max(c.friction.iter().fold(0.0, |a, v| a.max(v.abs())));
            }
        }
        truth.record(&d.robot, rec, (0.0, 0.0))
    })
    .unwrap();
    ((sq / n.max(1) as f64).sqrt(), truth.fell_at, peak_fc)
}

#[test]
fn friction_compensation_improves_joint_tracking_under_joint_friction() {
    let (without, fell0, _) = stepping(false);
    let (with, fell1, peak_fc) = stepping(true);
    eprintln!(
        "joint friction {COULOMB} N m Coulomb + {VISCOUS} N m s/rad viscous in MuJoCo, stepping in place: joint tracking error RMS {:.2} mrad without compensation, {:.2} mrad with (peak tau_FC {peak_fc:.2} N m); falls {fell0:?} / {fell1:?}",
        without * 1e3,
        with * 1e3
    );
    assert_eq!(fell0, None);
    assert_eq!(fell1, None);
    assert!(peak_fc > 0.5 * COULOMB);
    assert!(with < 0.9 * without, "compensation: {with} vs {without}");
}
