//! Issue "mpc-runtime", nominal closed loop with the HZD reference: the MPC tracks a gait of the
//! library (Sec. III-C a, terminal weight rho = `HZD_RHO`) and walks at the gait's speed; stand and
//! step-in-place use the heuristic reference (the library has no speed-0 gait).

use models::gait::GaitLibrary;
use models::Model;
use mpc_runtime::closed_loop::{run_nominal, ClosedLoopConfig, ClosedLoopResult};
use mpc_runtime::hzd::HzdReference;
use mpc_runtime::nominal::NominalSim;
use mpc_runtime::settings::TerminalCost;
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcSettings};

fn library(model: &Model) -> GaitLibrary {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../gaits/amber3m.json");
    let path = std::env::var("AMBER_GAITS").map(std::path::PathBuf::from).unwrap_or(path);
    GaitLibrary::load(&path, model).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn walk_hzd(horizon: f64, speed: f64, seconds: f64) -> (ClosedLoopResult, f64) {
    let model = Model::amber3m();
    let lib = library(&model);
    let fallback = HeuristicReference::for_model(&model, speed);
    let reference = HzdReference::new(&model, lib, speed, fallback).expect("gait for the speed");
    let gait = reference.gait().clone();
    let x0 = gait.reference_with(&model, 0.0, 0, 0.0).x;
    let settings = MpcSettings {
        horizon,
        terminal: TerminalCost::Lqr { rho: mpc_runtime::settings::HZD_RHO },
        ..Default::default()
    };
    let schedule = ContactSchedule::new(Mode::Walk { speed, step_duration: gait.step_duration }, 0.0, 0, 0.0);
    let mut mpc = Mpc::new(&model, settings, Box::new(reference), schedule).expect("valid settings");
    let mut sim = NominalSim::new(&model, &x0, [true, false]);
    let cfg = ClosedLoopConfig { duration: seconds, ..Default::default() };
    (run_nominal(&model, &mut mpc, &mut sim, &cfg), gait.step_duration)
}

fn check(horizon: f64) {
    let speed = 0.5;
    let (r, step) = walk_hzd(horizon, speed, 10.0);
    let i = r.t.iter().position(|&t| t >= 4.0).unwrap();
    let v = (r.x.last().unwrap()[0] - r.x[i][0]) / (r.t.last().unwrap() - r.t[i]);
    eprintln!(
        "HZD horizon {horizon}: fell {:?}, failures {}, speed {v:.3} (gait step {step:.3} s), mean solve {:.2} ms, peak torque {:.1}, min normal {:.1}, friction {:.2}, touchdowns {}",
        r.fell_at, r.failures, r.mean_solve_time * 1e3, r.peak_torque, r.min_normal_force, r.max_friction_ratio, r.footholds.len()
    );
    for (t, f, x) in &r.footholds {
        eprintln!("  touchdown t {t:.3} (phase {:.3}) foot {f} x {x:.3}", t / step);
    }
    assert_eq!(r.fell_at, None);
    assert!((v - speed).abs() <= 0.1 * speed, "speed {v}");
    assert!(r.early_liftoffs <= 2, "early lift-offs {}", r.early_liftoffs);
}

#[test]
fn hzd_reference_walks_at_horizon_0_5() {
    check(0.5);
}

#[test]
fn hzd_reference_walks_at_horizon_1_0() {
    check(1.0);
}

/// Issue "One pipeline": speed changes 0.3 -> 0.7 -> 0.4 m/s while walking, the HZD reference
/// following by interpolating between the library's neighbouring gaits (nominal model here; the
/// MuJoCo run is the driver's).
#[test]
fn hzd_reference_follows_speed_changes() {
    let model = Model::amber3m();
    let lib = library(&model);
    let v0 = 0.3;
    let fallback = HeuristicReference::for_model(&model, v0);
    let reference = HzdReference::new(&model, lib, v0, fallback).unwrap();
    let gait = reference.gait().clone();
    let x0 = gait.reference_with(&model, 0.0, 0, 0.0).x;
    let settings = MpcSettings {
        horizon: 0.5,
        terminal: TerminalCost::Lqr { rho: mpc_runtime::settings::HZD_RHO },
        ..Default::default()
    };
    let schedule = ContactSchedule::new(Mode::Walk { speed: v0, step_duration: gait.step_duration }, 0.0, 0, 0.0);
    let mut mpc = Mpc::new(&model, settings, Box::new(reference), schedule).unwrap();
    let mut sim = NominalSim::new(&model, &x0, [true, false]);
    // The step duration in the Mode is replaced by the gait's for the new speed.
    let cfg = ClosedLoopConfig {
        duration: 24.0,
        mode_changes: vec![
            (8.0, Mode::Walk { speed: 0.7, step_duration: 0.0 }),
            (16.0, Mode::Walk { speed: 0.4, step_duration: 0.0 }),
        ],
        ..Default::default()
    };
    let r = run_nominal(&model, &mut mpc, &mut sim, &cfg);
    for (t, f, x) in r.footholds.iter().filter(|f| f.0 > 14.0) {
        eprintln!("  touchdown {t:.3} foot {f} x {x:.3}");
    }
    assert_eq!(r.fell_at, None);
    let at = |t: f64| {
        let i = r.t.iter().position(|&s| s >= t).unwrap_or(r.t.len() - 1);
        r.x[i][0]
    };
    for (from, to, v) in [(4.0, 8.0, 0.3), (12.0, 16.0, 0.7), (20.0, 24.0, 0.4)] {
        let speed = (at(to) - at(from)) / (to - from);
        eprintln!("commanded {v} m/s: walked {speed:.3} m/s over [{from}, {to}] s");
        assert!((speed - v).abs() <= 0.1 * v, "commanded {v}, walked {speed}");
    }
}

/// Issue "One pipeline": the Poincare eigenvalues of the MPC + HZD closed loop itself (finite
/// perturbations of the step-to-step map in the nominal simulation): the loop is stable.
#[test]
fn mpc_hzd_closed_loop_is_orbitally_stable() {
    let model = Model::amber3m();
    let speed = 0.5;
    let gait = library(&model).gait_for_speed(speed).unwrap();
    let make = || {
        let fallback = HeuristicReference::for_model(&model, speed);
        let reference = HzdReference::new(&model, library(&model), speed, fallback).unwrap();
        let settings = MpcSettings {
            horizon: 0.5,
            terminal: TerminalCost::Lqr { rho: mpc_runtime::settings::HZD_RHO },
            ..Default::default()
        };
        let schedule = ContactSchedule::new(Mode::Walk { speed, step_duration: gait.step_duration }, 0.0, 0, 0.0);
        Mpc::new(&model, settings, Box::new(reference), schedule).unwrap()
    };
    let x0 = gait.reference_with(&model, 0.0, 0, 0.0).x;
    let p = mpc_runtime::closed_loop::closed_loop_poincare(&model, &make, &x0, gait.step_duration, 8, 0.05)
        .expect("the closed loop walks");
    eprintln!(
        "MPC+HZD closed loop: fixed-point residual {:.1e}, {} experiments, max |eig| {:.3}, eigenvalues {:?}",
        p.fixed_point_residual, p.experiments, p.max_modulus, p.eigenvalues
    );
    assert!(p.experiments >= 10);
    assert!(p.max_modulus < 1.0, "max |eig| {}", p.max_modulus);
}
