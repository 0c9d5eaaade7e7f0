//! Issue "mpc-runtime", nominal closed loop: the plan's torques (eq. 14) drive the model's own
//! contact dynamics (stance feet held, impact map at touchdown), the MPC replanning at 100 Hz:
//! stand 10 s, step in place 10 s, walk 10 s at 0.5 m/s, with the heuristic reference at
//! horizons 0.5 s and 1.0 s. (The HZD reference is checked in `hzd_closed_loop.rs`.)

use models::Model;
use mpc_runtime::closed_loop::{run_nominal, ClosedLoopConfig, ClosedLoopResult};
use mpc_runtime::nominal::NominalSim;
use mpc_runtime::reference::{nominal_stance, split_stance};
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcSettings};

const STEP: f64 = 0.35;
const SPEED: f64 = 0.5;

fn stand_step_walk(horizon: f64) -> (ClosedLoopResult, (usize, usize)) {
    let model = Model::amber3m();
    let settings = MpcSettings { horizon, impact_map: std::env::var("NO_IMPACT").is_err(), ..Default::default() };
    let (height, half_split) = (0.82, 0.1);
    let joints = split_stance(&model, half_split, height).expect("reachable stance");
    let mut x0 = nominal_stance(&model, 0.5, 0.0);
    x0[1] = height;
    x0[3..7].copy_from_slice(&joints);
    let reference = HeuristicReference::for_model(&model, 0.0).with_posture(joints, height);
    let schedule = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
    let mut mpc = Mpc::new(&model, settings, Box::new(reference), schedule).expect("valid settings");
    let mut sim = NominalSim::new(&model, &x0, [true, true]);
    let cfg = ClosedLoopConfig {
        duration: 30.0,
        mode_changes: vec![
            (10.0, Mode::StepInPlace { step_duration: STEP }),
            (20.0, Mode::Walk { speed: SPEED, step_duration: STEP }),
        ],
        ..Default::default()
    };
    let r = run_nominal(&model, &mut mpc, &mut sim, &cfg);
    (r, (sim.friction_violations, sim.loaded_steps))
}

fn x_at(r: &ClosedLoopResult, t: f64) -> f64 {
    let i = r.t.iter().position(|&s| s >= t).unwrap_or(r.t.len() - 1);
    r.x[i][0]
}

fn check(horizon: f64) {
    let (r, (slips, loaded)) = stand_step_walk(horizon);
    let report = format!(
        "horizon {horizon}: fell {:?}, solves {}, failures {}, mean solve {:.2} ms, peak torque {:.1}, min normal force {:.1}, max friction ratio {:.2}, early lift-offs {}",
        r.fell_at, r.solves, r.failures, r.mean_solve_time * 1e3, r.peak_torque, r.min_normal_force, r.max_friction_ratio, r.early_liftoffs
    );
    eprintln!("{report}; friction exceeded on {slips} of {loaded} loaded foot-milliseconds");
    for f in r.footholds.iter().filter(|f| (f.0 - r.min_normal_force_at.0).abs() < 0.5) {
        eprintln!("  touchdown {f:?}");
    }
    assert_eq!(r.fell_at, None, "{report}");
    assert_eq!(r.failures, 0, "{report}");
    // Standing: the base stays put.
    let stand_drift = (x_at(&r, 10.0) - x_at(&r, 1.0)).abs();
    // Stepping in place: no net travel over the last 8 s.
    let step_drift = (x_at(&r, 20.0) - x_at(&r, 12.0)).abs();
    // Walking: the mean speed over the last 6 s.
    let speed = (x_at(&r, 30.0) - x_at(&r, 24.0)) / 6.0;
    eprintln!("  stand drift {stand_drift:.4} m, step-in-place drift {step_drift:.3} m, walking speed {speed:.3} m/s");
    // The README's figures (< 1 mm, < 5 mm, 0.499 m/s) with margins for other floating-point
    // orders (measured 2026-12-20, both horizons: 0.6-0.7 mm, 2 mm, 0.499 m/s; the loop is
    // deterministic): 2 mm, 10 mm, 2 % of the command.
    assert!(stand_drift < 0.002, "stand drift {stand_drift}");
    assert!(step_drift < 0.010, "step-in-place drift {step_drift}");
    assert!((speed - SPEED).abs() <= 0.02 * SPEED, "walking speed {speed} vs {SPEED}");
    // The forces were physical: inside the friction cone (mu = 0.6) on loaded feet but for
    // isolated milliseconds of unloading at lift-off (< 0.5 %), and the ground almost never had
    // to pull (a foot it would pull lifts off early; at most at a couple of mode switches).
    assert!((slips as f64) < 0.005 * loaded as f64, "{report}: {slips} of {loaded}");
    assert!(r.early_liftoffs <= 2, "{report}");
    assert!(r.peak_torque <= 100.0 + 1e-9);
    // Footholds: one touchdown per step after the switch to stepping.
    assert!(r.footholds.len() >= 50, "touchdowns {}", r.footholds.len());
}

#[test]
fn heuristic_reference_stands_steps_and_walks_at_horizon_0_5() {
    check(0.5);
}

#[test]
fn heuristic_reference_stands_steps_and_walks_at_horizon_1_0() {
    check(1.0);
}
