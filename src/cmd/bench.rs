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
}

/// Run `amber bench ...`.
pub fn run(cmd: BenchCmd) -> Result<(), String> {
    match cmd {
        BenchCmd::Model { seconds, json } => bench_model(seconds, json),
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
            let lin = derivatives::linearize_mpc_dynamics(&m, x, u);
            derivatives::node_kinematics(&m, x, u, &lin)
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
