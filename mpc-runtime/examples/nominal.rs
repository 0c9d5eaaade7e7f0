//! Development harness: `cargo run --release -p mpc-runtime --example nominal -- MODE HORIZON SECONDS [SPEED]`
//! with MODE in stand | step | walk; prints the closed-loop summary.

use models::Model;
use mpc_runtime::closed_loop::{run_nominal, ClosedLoopConfig};
use mpc_runtime::nominal::NominalSim;
use mpc_runtime::reference::nominal_stance;
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcSettings};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map(String::as_str).unwrap_or("stand");
    let horizon: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let duration: f64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(3.0);
    let speed: f64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let model = Model::amber3m();
    let mut settings = MpcSettings { horizon, ..Default::default() };
    if let Ok(p) = std::env::var("MPC_SETTINGS") {
        settings = MpcSettings::from_json_file(std::path::Path::new(&p)).unwrap();
        settings.horizon = horizon;
    }
    let step = 0.35;
    let m = match mode {
        "stand" => Mode::Stand,
        "step" => Mode::StepInPlace { step_duration: step },
        _ => Mode::Walk { speed, step_duration: step },
    };
    let split: f64 = std::env::var("SPLIT").ok().and_then(|s| s.parse().ok()).unwrap_or(0.1);
    let mut x0 = nominal_stance(&model, 0.5, 0.0);
    let mut reference = HeuristicReference::new(&model, m.speed(), 0.5, 0.08);
    if mode == "stand" {
        let h = 0.82;
        let j = mpc_runtime::reference::split_stance(&model, split, h).unwrap();
        x0[1] = h;
        x0[3..7].copy_from_slice(&j);
        reference = reference.with_posture(j, h);
    }
    let schedule = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
    let mut mpc = Mpc::new(&model, settings, Box::new(reference), schedule).unwrap();
    let mut sim = NominalSim::new(&model, &x0, [true, true]);
    let cfg = ClosedLoopConfig { duration, mode_changes: vec![(0.5, m)], ..Default::default() };
    let r = run_nominal(&model, &mut mpc, &mut sim, &cfg);
    println!(
        "{mode} h={horizon}: fell {:?}, solves {} failures {}, solve mean {:.2} ms max {:.2} ms, speed {:.3}, peak tau {:.1}, min fz {:.1}, friction {:.2}, touchdowns {}, defect {:.1e} eq {:.1e}",
        r.fell_at,
        r.solves,
        r.failures,
        r.mean_solve_time * 1e3,
        r.max_solve_time * 1e3,
        r.mean_speed(duration / 2.0),
        r.peak_torque,
        r.min_normal_force,
        r.max_friction_ratio,
        r.footholds.len(),
        r.max_defect,
        r.max_equality
    );
    let last = r.x.last().unwrap();
    println!("final x: {:?}", &last[..7]);
    if std::env::var("TRACE").is_ok() {
        for (t, x) in r.t.iter().zip(&r.x).step_by(10) {
            println!("{t:.2} {:?}", x.iter().map(|v| (v * 1000.0).round() / 1000.0).collect::<Vec<_>>());
        }
    }
}
