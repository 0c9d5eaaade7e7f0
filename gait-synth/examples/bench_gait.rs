//! Benchmark: one gait (N = 20 Hermite-Simpson, degree 5, steps of at most 0.5 s as `amber synth`
//! makes them) from the default initial guess, exact Hessian against Ipopt's limited-memory
//! approximation, then one continuation step to the next speed as a sweep does it (warm start
//! from the solution and its multipliers, exact Hessian).
//!
//! `cargo run --release -p gait-synth --example bench_gait [speed]`

use std::ops::ControlFlow;

use gait_synth::collocation::GaitOptions;
use gait_synth::ipopt::HessianMode;
use gait_synth::library::{default_settings, solve_gait, sweep};

fn main() {
    let model = models::Model::amber3m();
    let v: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let mut opts = GaitOptions::new(v);
    opts.max_step_duration = Some(0.5);
    for mode in [HessianMode::Exact, HessianMode::LimitedMemory] {
        let mut s = default_settings();
        s.hessian = mode;
        match solve_gait(&model, &opts, None, &s, |_| ControlFlow::Continue(())) {
            Ok(g) => println!(
                "{v} m/s, default guess, {mode:?} Hessian: {} iterations, {:.3} s, objective {:.4}, violation {:.1e}",
                g.iterations, g.time_s, g.objective, g.max_violation
            ),
            Err(e) => println!("{v} m/s, {mode:?}: {e}"),
        }
    }
    let speeds = [v, v + 0.1];
    let r = sweep(&model, &opts, &speeds, &default_settings(), |_, _| {});
    match &r[1] {
        Ok(h) => println!("continuation to {} m/s: {} iterations, {:.3} s", speeds[1], h.iterations, h.time_s),
        Err(e) => println!("continuation: {e}"),
    }
}
