//! The MPC for a robot of another leg length: the heron (`models/tests/heron.urdf`, three joints
//! per leg: hip, knee, ankle) with its gait library (`models/tests/heron-gaits.json`, made by
//! `amber synth --urdf models/tests/heron.urdf --speeds 0.3:0.7:0.2`), built by the one builder
//! (`MpcSetup::build_n`) with the HZD reference and the settings scaled for it.
//!
//! Without a simulator (this crate has none), the MPC walks in its own prediction: each solve
//! starts from the state its previous plan predicted at the solve's time (the model's dynamics
//! under the plan's inputs, touchdowns by the impact map). That checks the whole receding
//! horizon — schedule, HZD reference, problem, SQP, warm start, plans — on the heron's sizes
//! (`NQ = 9`: 18 states, 10 inputs, 14 seeded columns); a plant unlike the model is the
//! driver's job.

use models::gait::GaitLibrary;
use models::robot_settings::RobotSettings;
use models::Model;
use mpc_runtime::{MpcSettings, MpcSetup, ReferenceSetup};

fn heron() -> Model {
    Model::from_urdf_str(include_str!("../../models/tests/heron.urdf")).expect("heron.urdf is valid")
}

fn heron_library(model: &Model) -> GaitLibrary {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tests/heron-gaits.json");
    GaitLibrary::load(&path, model).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn setup(model: &Model, speed: f64, horizon: f64) -> MpcSetup {
    let settings = MpcSettings { horizon, ..MpcSettings::for_robot(model, &RobotSettings::for_model(model)) };
    MpcSetup {
        settings,
        reference: ReferenceSetup::Hzd { library: heron_library(model), blend_steps: 2.0, foothold_gain: None },
        speed,
        start_walking: true,
        ..MpcSetup::heuristic(horizon)
    }
}

/// Walking 2 s (four steps) at each of the library's speeds in the MPC's own prediction, from
/// the gait's state at the start of a step: every solve succeeds with its dynamics met; the base
/// advances at the gait's speed (within 10 %), the hip stays within 3 cm of the gait's height
/// range, the torso within 0.15 rad of upright, the joints within their limits, and the torques
/// of eq. 14 at the plans' first inputs within the motors' limits (5 % margin: the barriers are
/// soft).
#[test]
fn the_heron_walks_in_the_mpcs_own_prediction_at_every_library_speed() {
    const NQ: usize = 9;
    const NJ: usize = 6;
    const NX: usize = 18;
    const NU: usize = 10;
    let model = heron();
    let robot = RobotSettings::for_model(&model);
    for speed in [0.3, 0.5, 0.7] {
        let (mut mpc, step) =
            setup(&model, speed, 0.5).build_n::<NQ, NJ, NX, NU, 7, 14>(&model, &robot).expect("an MPC");
        let gait = heron_library(&model).gait_for_speed(speed).expect("a gait");
        assert_eq!(step, Some(gait.step_duration));
        let heights: Vec<f64> = gait.samples.x.iter().map(|x| x[1]).collect();
        let (lo, hi) = heights.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &h| (a.min(h), b.max(h)));
        let mut x = gait.reference_with_n::<NQ, NJ, NX, NU>(&model, 0.0, 0, 0.0).x;
        let x_start = x[0];
        let (mut t, dt_solve, duration) = (0.0, 0.02, 2.0);
        let mut worst_torque = 0.0f64;
        while t < duration {
            let plan = mpc.solve(t, &x).unwrap_or_else(|e| panic!("{speed} m/s, t = {t:.2}: {e}"));
            assert!(plan.stats.max_defect < 1e-6, "{speed} m/s, t = {t:.2}: defect {:e}", plan.stats.max_defect);
            // Eq. 14 at the first node: the torques the robot would be asked for.
            let s = plan.sample(t);
            let tau = mpc_runtime::plan::feedforward_torque::<NQ, NJ, NX, NU>(&model, &plan, &s, None);
            for (j, (tau, jt)) in tau.iter().zip(&model.joints).enumerate() {
                worst_torque = worst_torque.max(tau.abs() / jt.torque_limit);
                assert!(tau.abs() <= 1.05 * jt.torque_limit, "{speed} m/s, t = {t:.2}: joint {j} {tau:.1} N m");
            }
            t += dt_solve;
            x = plan.sample(t).x;
            assert!(x[1] > lo - 0.03 && x[1] < hi + 0.03, "{speed} m/s, t = {t:.2}: hip at {:.3} m", x[1]);
            assert!(x[2].abs() < 0.15, "{speed} m/s, t = {t:.2}: torso pitch {:.3}", x[2]);
            for (j, jt) in model.joints.iter().enumerate() {
                let q = x[3 + j];
                assert!(q >= jt.lower - 1e-3 && q <= jt.upper + 1e-3, "{speed} m/s, t = {t:.2}: joint {j} at {q:.3}");
            }
        }
        let v = (x[0] - x_start) / t;
        println!(
            "heron {speed} m/s: walked {v:.3} m/s in the MPC's prediction, peak torque {:.0} % of the limit",
            100.0 * worst_torque
        );
        assert!((v - speed).abs() < 0.1 * speed, "{speed} m/s commanded, {v:.3} m/s walked");
    }
}

/// The heuristic reference is built for two joints per leg: for the heron the one builder
/// refuses it with the reason and what to use, and AMBER-3M's weights are refused by size.
#[test]
fn the_heron_refuses_the_heuristic_reference_and_weights_of_another_size() {
    let model = heron();
    let robot = RobotSettings::for_model(&model);
    let heuristic = MpcSetup { settings: MpcSettings::for_robot(&model, &robot), ..MpcSetup::heuristic(0.5) };
    let err = heuristic.build_n::<9, 6, 18, 10, 7, 14>(&model, &robot).err().expect("refused");
    assert!(err.contains("two joints per leg") && err.contains("HZD"), "{err}");
    let mut wrong = setup(&model, 0.5, 0.5);
    wrong.settings.weights = mpc_runtime::settings::Weights::default();
    let err = wrong.build_n::<9, 6, 18, 10, 7, 14>(&model, &robot).err().expect("refused");
    assert!(err.contains("weights.state has 14 entries") && err.contains("18 states"), "{err}");
}
