//! Benchmark: one gait (N = 20 Hermite-Simpson, degree 5) from the default initial guess, exact
//! Hessian against Ipopt's limited-memory approximation, then one continuation step.
//!
//! `cargo run --release -p gait-synth --example bench_gait [speed]`

use std::ops::ControlFlow;

use gait_synth::collocation::GaitOptions;
use gait_synth::initial_guess::continuation_guess;
use gait_synth::ipopt::HessianMode;
use gait_synth::library::{default_settings, solve_gait};

fn main() {
    let model = models::Model::amber3m();
    let v: f64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(0.5);
    let opts = GaitOptions::new(v);
    let mut exact = None;
    for mode in [HessianMode::Exact, HessianMode::LimitedMemory] {
        let mut s = default_settings();
        s.hessian = mode;
        match solve_gait(&model, &opts, None, &s, |_| ControlFlow::Continue(())) {
            Ok(g) => {
                println!(
                    "{v} m/s, default guess, {mode:?} Hessian: {} iterations, {:.3} s, objective {:.4}, violation {:.1e}",
                    g.iterations, g.time_s, g.objective, g.max_violation
                );
                if mode == HessianMode::Exact {
                    exact = Some(g);
                }
            }
            Err(e) => println!("{v} m/s, {mode:?}: {e}"),
        }
    }
    if let Some(g) = exact {
        let o = GaitOptions::new(v + 0.1);
        let x0 = continuation_guess(&g.x, v, &o);
        match solve_gait(&model, &o, Some(x0), &default_settings(), |_| ControlFlow::Continue(())) {
            Ok(h) => println!("continuation to {} m/s: {} iterations, {:.3} s", v + 0.1, h.iterations, h.time_s),
            Err(e) => println!("continuation: {e}"),
        }
    }
}
