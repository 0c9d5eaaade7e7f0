//! `amber bench ...`: the benchmarks whose figures go in the README's performance section.

use clap::Subcommand;
use models::sampling::{random_input, random_state, Rng};
use models::{derivatives, dynamics, impact, kinematics, Model, NQ, NU, NX};

use std::path::Path;

use crate::bench::{instruction_sets, machine, time_calls, Timing};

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
        #[command(flatten)]
        model: crate::cmd::model::ModelArgs,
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
        /// Save the results (JSON, as `--json` prints them) to FILE, as a baseline for `--compare`.
        #[arg(long, value_name = "FILE")]
        save: Option<std::path::PathBuf>,
        /// Compare every row with the same row of a baseline saved by `--save` (Hz and the
        /// linearization and QP times, new against old).
        #[arg(long, value_name = "FILE")]
        compare: Option<std::path::PathBuf>,
        /// The best instruction set the Riccati kernels may use (`auto`: the CPU's best), e.g.
        /// `avx2` to measure the AVX2 + FMA kernels on an AVX-512 CPU.
        #[arg(long, value_enum, default_value_t = SimdCap::Auto)]
        simd: SimdCap,
        /// Threads of the SQP (the solving thread included), e.g. 1 to measure what the second
        /// core gives; default: the settings' (at most 2).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4))]
        threads: Option<u64>,
        /// Let each solve run on the threads or on the solving thread alone, whichever was faster
        /// lately (`SqpSettings::adaptive_threads`; for a machine that runs other work).
        #[arg(long)]
        adaptive_threads: bool,
    },
}

/// `--simd` of `amber bench mpc`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum SimdCap {
    /// The CPU's best.
    Auto,
    /// AVX-512 (+VL, DQ) with FMA, if the CPU has it.
    Avx512,
    /// AVX2 with FMA, if the CPU has it.
    Avx2,
    /// The baseline target (SSE2), no FMA.
    Scalar,
}

/// Run `amber bench ...`.
pub fn run(cmd: BenchCmd) -> Result<(), String> {
    match cmd {
        BenchCmd::Model { seconds, json, model } => bench_model(&model.load_walking("bench model")?, seconds, json),
        BenchCmd::Mpc { horizons, seconds, json, save, compare, simd, threads, adaptive_threads } => {
            use mpc_runtime::qp::SimdLevel;
            SimdLevel::set_cap(match simd {
                SimdCap::Auto | SimdCap::Avx512 => SimdLevel::Avx512,
                SimdCap::Avx2 => SimdLevel::Avx2Fma,
                SimdCap::Scalar => SimdLevel::Scalar,
            });
            let threads = threads.map(|t| t as usize);
            bench_mpc_with(&horizons, seconds, json, save.as_deref(), compare.as_deref(), (threads, adaptive_threads))
        }
    }
}

fn bench_model(model: &Model, seconds: f64, json: bool) -> Result<(), String> {
    let m = model.clone();
    let mut rng = Rng::new(42);
    // A pool of states so that the branch predictor cannot learn one point.
    let pool: Vec<([f64; NX], [f64; NU])> =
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
            // The MPC's form: the Jacobians' non-zero parts (the dense matrices would add their
            // zeros' writes, which the MPC never reads).
            let (x, u) = &pool[next()];
            <derivatives::NodeLinearization>::new(&m, x, u)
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
        println!("{}", serde_json::json!({"machine": machine(), "instruction_sets": instruction_sets(), "results": v}));
        return Ok(());
    }
    println!("amber bench model  ({})", machine());
    println!("instruction sets: {}", instruction_sets());
    println!("{:<34} {:>12} {:>12}", "call", "median", "p95");
    for (n, t) in &results {
        println!("{:<34} {:>9.3} us {:>9.3} us", n, t.median_ns / 1e3, t.p95_ns / 1e3);
    }
    Ok(())
}

/// Table I as `amber bench mpc` prints it (no baseline file).
pub fn bench_mpc(horizons: &[f64], seconds: f64, json: bool) -> Result<(), String> {
    bench_mpc_with(horizons, seconds, json, None, None, (None, false))
}

/// Table I, saved to `save` and compared with the baseline `compare` when given, with the SQP on
/// `threads` threads (`None`: the settings' default), adaptive or not.
pub fn bench_mpc_with(
    horizons: &[f64],
    seconds: f64,
    json: bool,
    save: Option<&Path>,
    compare: Option<&Path>,
    (threads, adaptive): (Option<usize>, bool),
) -> Result<(), String> {
    if let Some(h) = horizons.iter().find(|h| !(h.is_finite() && **h > 0.0)) {
        return Err(format!("--horizons: {h} is not a positive horizon"));
    }
    // Read the baseline before the long run, so that a bad file fails at once.
    let baseline = compare.map(read_baseline).transpose()?;
    let mut rows = Vec::new();
    for &h in horizons {
        for fixed in [true, false] {
            let mut setup = mpc_runtime::bench::setup(h, fixed);
            if let Some(t) = threads {
                setup.settings.sqp.threads = t;
            }
            setup.settings.sqp.adaptive_threads = adaptive;
            let r = hw_driver::bench::run_with(&setup, seconds)?;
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
    let isa = instruction_sets();
    let sqp_threads = threads.unwrap_or(mpc_runtime::settings::SqpSettings::default().threads);
    let adaptive = adaptive && sqp_threads > 1;
    let report = serde_json::json!({"machine": machine(), "instruction_sets": isa, "sqp_threads": sqp_threads, "adaptive_threads": adaptive, "rows": rows});
    if let Some(path) = save {
        let text = serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("--save {}: {e}", path.display()))?;
    }
    let comparison = baseline.as_ref().map(|b| compare_rows(&rows, b));
    if json {
        let mut report = report;
        if let Some(c) = &comparison {
            report["compare"] = serde_json::json!(c);
        }
        println!("{report}");
        return Ok(());
    }
    let mode = if adaptive { " (adaptive: per solve the team or the solving thread alone)" } else { "" };
    println!("amber bench mpc  ({}; SQP threads: {sqp_threads}{mode})", machine());
    println!("instruction sets: {isa}");
    println!(
        "{:>8} {:>4} {:>11} {:>9} {:>9} {:>8} {:>8} {:>9} {:>9} {:>9} {:>10} {:>6} {:>6} {:>6}",
        "horizon",
        "N",
        "iterations",
        "median",
        "p95",
        "Hz",
        "paper",
        "lin",
        "QP",
        "LS",
        "mean iter",
        "team",
        "busy",
        "chain"
    );
    for r in &rows {
        println!(
            "{:>7.1}s {:>4} {:>11} {:>6.2} ms {:>6.2} ms {:>8.0} {:>8} {:>6.2} ms {:>6.2} ms {:>6.2} ms {:>10.1} {:>5.0}% {:>5.0}% {:>5.0}%",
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
            r.mean_iterations,
            100.0 * r.team_share,
            100.0 * r.round_busy,
            100.0 * r.recursion_share
        );
    }
    println!(
        "team: solves on more than one thread; busy: the SQP threads' work over threads x wall time in \
         the linearization rounds; chain: the Riccati recursion (one sequential chain behind the \
         linearization) over a round's wall time"
    );
    if let (Some(c), Some(path), Some(b)) = (&comparison, compare, &baseline) {
        println!("against {} ({}):", path.display(), b.machine);
        println!(
            "{:>8} {:>11} {:>8} {:>8} {:>7} {:>17} {:>17}",
            "horizon", "iterations", "old Hz", "new Hz", "ratio", "lin old/new ms", "QP old/new ms"
        );
        for r in c {
            match &r.old {
                Some(o) => println!(
                    "{:>7.1}s {:>11} {:>8.0} {:>8.0} {:>6.2}x {:>8.2}/{:<8.2} {:>8.2}/{:<8.2}",
                    r.horizon,
                    if r.fixed_iterations { "10" } else { "converged" },
                    o.frequency,
                    r.new_frequency,
                    r.new_frequency / o.frequency,
                    o.linearization * 1e3,
                    r.new_linearization * 1e3,
                    o.qp * 1e3,
                    r.new_qp * 1e3
                ),
                None => println!(
                    "{:>7.1}s {:>11} {:>8} {:>8.0}   (not in the baseline)",
                    r.horizon,
                    if r.fixed_iterations { "10" } else { "converged" },
                    "-",
                    r.new_frequency
                ),
            }
        }
    }
    Ok(())
}

/// A baseline saved by `amber bench mpc --save`.
struct Baseline {
    machine: String,
    rows: Vec<(f64, bool, BaselineRow)>,
}

/// The figures of one saved row that `--compare` reports.
#[derive(Clone, Copy, Debug, serde::Serialize)]
struct BaselineRow {
    frequency: f64,
    linearization: f64,
    qp: f64,
}

/// One row of the comparison: this run's figures and the baseline's (if it has the row).
#[derive(Debug, serde::Serialize)]
struct ComparedRow {
    horizon: f64,
    fixed_iterations: bool,
    new_frequency: f64,
    new_linearization: f64,
    new_qp: f64,
    old: Option<BaselineRow>,
}

fn read_baseline(path: &Path) -> Result<Baseline, String> {
    let bad = |what: &str| format!("--compare {}: {what}", path.display());
    let text = std::fs::read_to_string(path).map_err(|e| bad(&e.to_string()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(&format!("not a saved `amber bench mpc` result: {e}")))?;
    let rows = v["rows"].as_array().ok_or_else(|| bad("no \"rows\" array (save one with --save)"))?;
    let num =
        |r: &serde_json::Value, k: &str| r[k].as_f64().ok_or_else(|| bad(&format!("a row without a number \"{k}\"")));
    let rows = rows
        .iter()
        .map(|r| {
            let fixed = r["fixed_iterations"].as_bool().ok_or_else(|| bad("a row without \"fixed_iterations\""))?;
            let row = BaselineRow {
                frequency: num(r, "frequency")?,
                linearization: num(r, "linearization")?,
                qp: num(r, "qp")?,
            };
            Ok((num(r, "horizon")?, fixed, row))
        })
        .collect::<Result<Vec<_>, String>>()?;
    Ok(Baseline { machine: v["machine"].as_str().unwrap_or("unknown machine").to_string(), rows })
}

fn compare_rows(rows: &[mpc_runtime::bench::BenchRow], baseline: &Baseline) -> Vec<ComparedRow> {
    rows.iter()
        .map(|r| ComparedRow {
            horizon: r.horizon,
            fixed_iterations: r.fixed_iterations,
            new_frequency: r.frequency,
            new_linearization: r.linearization,
            new_qp: r.qp,
            old: baseline
                .rows
                .iter()
                .find(|(h, f, _)| (h - r.horizon).abs() < 1e-9 && *f == r.fixed_iterations)
                .map(|(_, _, o)| *o),
        })
        .collect()
}
