//! `amber bench ...`: the benchmarks whose figures go in the README's performance section.

use clap::Subcommand;
use models::sampling::{random_input, random_state, Rng};
use models::{derivatives, dynamics, impact, kinematics, Model, NQ, NX};

use crate::bench::{machine, time_calls, Timing};

/// Benchmarks.
#[derive(Subcommand)]
pub enum BenchCmd {
    /// The model's hot paths: eq. 16, its linearization (A, B), eq. 14, the impact map, CRBA, RNEA.
    Model {
        /// Seconds per measurement.
        #[arg(long, default_value_t = 0.5)]
        seconds: f64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Table I: MPC planning frequency while walking (0.5 m/s, heuristic reference, 15 ms
    /// intervals), warm-started receding-horizon solves, 10 SQP iterations per solve and until
    /// converged, at horizons 2.0, 1.0, 0.5, 0.2 s.
    Mpc {
        /// Horizons to run, s.
        #[arg(long, value_delimiter = ',', default_values_t = [2.0, 1.0, 0.5, 0.2])]
        horizons: Vec<f64>,
        /// Simulated walking time timed per horizon, s (100 solves per second).
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Run `amber bench ...`.
pub fn run(cmd: BenchCmd) -> Result<(), String> {
    match cmd {
        BenchCmd::Model { seconds, json } => bench_model(seconds, json),
        BenchCmd::Mpc { horizons, seconds, json } => bench_mpc(&horizons, seconds, json),
    }
}

fn bench_model(seconds: f64, json: bool) -> Result<(), String> {
    let m = Model::amber3m();
    let mut rng = Rng::new(42);
    // A pool of states so that the branch predictor cannot learn one point.
    let pool: Vec<([f64; NX], [f64; 8])> =
        (0..64).map(|_| (random_state(&m, &mut rng), random_input(&mut rng))).collect();
    let mut i = 0usize;
    let mut next = move || {
        i = (i + 1) & 63;
        i
    };
    let q = |x: &[f64; NX]| -> [f64; NQ] { core::array::from_fn(|k| x[k]) };
    let qd = |x: &[f64; NX]| -> [f64; NQ] { core::array::from_fn(|k| x[NQ + k]) };
    let mut results: Vec<(&str, Timing)> = Vec::new();
    results.push((
        "eq. 16 f(x, u)",
        time_calls(seconds, 1000, || {
            let (x, u) = &pool[next()];
            dynamics::mpc_dynamics(&m, x, u)
        }),
    ));
    results.push((
        "eq. 16 linearization (f, A, B)",
        time_calls(seconds, 1000, || {
            let (x, u) = &pool[next()];
            derivatives::linearize_mpc_dynamics(&m, x, u)
        }),
    ));
    results.push((
        "eq. 14 torques",
        time_calls(seconds, 1000, || {
            let (x, u) = &pool[next()];
            dynamics::joint_torques(&m, x, u)
        }),
    ));
    results.push((
        "node: eq. 16 + tau + feet, all Jacobians",
        time_calls(seconds, 1000, || {
            let (x, u) = &pool[next()];
            derivatives::linearize_node(&m, x, u)
        }),
    ));
    results.push((
        "impact map (eqs. 6-8)",
        time_calls(seconds, 1000, || {
            let (x, _) = &pool[next()];
            impact::impact_map(&m, &q(x), &qd(x), 0)
        }),
    ));
    results.push((
        "impact map Jacobian",
        time_calls(seconds, 200, || {
            let (x, _) = &pool[next()];
            derivatives::impact_map_jacobian(&m, &q(x), &qd(x), 0)
        }),
    ));
    results.push((
        "CRBA D(q)",
        time_calls(seconds, 1000, || {
            let (x, _) = &pool[next()];
            dynamics::crba(&m, &kinematics::forward_kinematics(&m, &q(x)))
        }),
    ));
    results.push((
        "RNEA h(q, qd)",
        time_calls(seconds, 1000, || {
            let (x, _) = &pool[next()];
            dynamics::bias_forces(&m, &q(x), &qd(x))
        }),
    ));
    if json {
        let v: Vec<serde_json::Value> =
            results.iter().map(|(n, t)| serde_json::json!({"name": n, "timing": t})).collect();
        println!("{}", serde_json::json!({"machine": machine(), "results": v}));
        return Ok(());
    }
    println!("amber bench model  ({})", machine());
    println!("{:<34} {:>12} {:>12}", "call", "median", "p95");
    for (n, t) in &results {
        println!("{:<34} {:>9.3} us {:>9.3} us", n, t.median_ns / 1e3, t.p95_ns / 1e3);
    }
    Ok(())
}

pub fn bench_mpc(horizons: &[f64], seconds: f64, json: bool) -> Result<(), String> {
    if let Some(h) = horizons.iter().find(|h| !(h.is_finite() && **h > 0.0)) {
        return Err(format!("--horizons: {h} is not a positive horizon"));
    }
    let mut rows = Vec::new();
    for &h in horizons {
        for fixed in [true, false] {
            let r = mpc_runtime::bench::run(h, fixed, seconds);
            if !json {
                eprintln!(
                    "  horizon {h} s ({}): {:.0} Hz",
                    if fixed { "10 iterations" } else { "converged" },
                    r.frequency
                );
            }
            rows.push(r);
        }
    }
    if json {
        println!("{}", serde_json::json!({"machine": machine(), "rows": rows}));
        return Ok(());
    }
    println!("amber bench mpc  ({})", machine());
    println!(
        "{:>8} {:>4} {:>11} {:>9} {:>9} {:>8} {:>8} {:>9} {:>9} {:>9} {:>10}",
        "horizon", "N", "iterations", "median", "p95", "Hz", "paper", "lin", "QP", "LS", "mean iter"
    );
    for r in &rows {
        println!(
            "{:>7.1}s {:>4} {:>11} {:>6.2} ms {:>6.2} ms {:>8.0} {:>8} {:>6.2} ms {:>6.2} ms {:>6.2} ms {:>10.1}",
            r.horizon,
            r.intervals,
            if r.fixed_iterations { "10" } else { "converged" },
            r.median * 1e3,
            r.p95 * 1e3,
            r.frequency,
            r.paper.map(|p| format!("{p:.0}")).unwrap_or_default(),
            r.linearization * 1e3,
            r.qp * 1e3,
            r.line_search * 1e3,
            r.mean_iterations
        );
    }
    Ok(())
}
