//! `amber synth`: HZD gait synthesis over a list of speeds, written as a gait library.
//!
//! The speeds are solved by continuation (each gait starts from its neighbour's solution and
//! multipliers, with the exact Hessian; the first of a chain from the default guess, see
//! `gait_synth::library::sweep`). With `--jobs N > 1` the speeds are split into N
//! contiguous chains solved by child processes (this binary re-invoked with a hidden `--worker`
//! option, because Ipopt solves are serialised within a process), which report progress on a
//! pipe; the parent merges their gaits and writes the library atomically.

use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::Instant;

use clap::{Args, ValueEnum};
use gait_synth::collocation::{Cost, GaitOptions, Scheme};
use gait_synth::ipopt::HessianMode;
use gait_synth::library::{chain_order, default_settings, merge_gaits, sweep};
use gait_synth::poincare::analyse_gait;
use models::gait::{Failure, Gait, GaitLibrary};
use models::Model;

use super::model::ModelArgs;

/// Collocation scheme option.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum SchemeArg {
    /// Hermite-Simpson.
    HermiteSimpson,
    /// Trapezoidal.
    Trapezoidal,
}

/// Cost option.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum CostArg {
    /// Integral of squared torque.
    Torque,
    /// Cost of transport.
    Cot,
}

/// Hessian option.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum HessianArg {
    /// Exact Hessian of the Lagrangian (second-order AD).
    Exact,
    /// Ipopt's limited-memory quasi-Newton approximation.
    LimitedMemory,
}

/// Arguments of `amber synth`.
#[derive(Args)]
pub struct SynthArgs {
    /// Speeds in m/s: `start:stop:step` (inclusive) or a list `0.3,0.5`.
    #[arg(long, default_value = "0.1:1.0:0.1")]
    pub speeds: String,
    /// Output gait library (default: gaits/NAME.json, NAME = the robot's name).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Collocation intervals N.
    #[arg(long, default_value_t = 20)]
    pub intervals: usize,
    /// Bezier degree of the virtual constraints.
    #[arg(long, default_value_t = 5)]
    pub degree: usize,
    /// Minimum swing-foot height at mid-step, m.
    #[arg(long, default_value_t = 0.05)]
    pub clearance: f64,
    /// Torque limit, N m (default: the model's).
    #[arg(long)]
    pub torque_limit: Option<f64>,
    /// Longest step duration, s (0: free; the torque cost then prefers long slow steps, 0.67 s
    /// at 0.5 m/s, from which the MPC recovers from pushes much worse: `amber eval push`).
    #[arg(long, default_value_t = 0.5)]
    pub max_step_duration: f64,
    /// Collocation scheme.
    #[arg(long, value_enum, default_value = "hermite-simpson")]
    pub scheme: SchemeArg,
    /// Cost.
    #[arg(long, value_enum, default_value = "torque")]
    pub cost: CostArg,
    /// Hessian of the Lagrangian for the first gait of each chain, from the default guess
    /// (limited-memory measured faster there); the continuation steps always use the exact one
    /// (Newton's method from the neighbouring gait and its multipliers: 4..8 iterations).
    #[arg(long, value_enum, default_value = "limited-memory")]
    pub hessian: HessianArg,
    /// Parallel chains in child processes (0: one per core).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Skip the Poincare analysis.
    #[arg(long)]
    pub no_stability: bool,
    #[command(flatten)]
    pub model: ModelArgs,
    /// Internal: run as a worker and write the chain's results to this file.
    #[arg(long, hide = true)]
    pub worker: Option<PathBuf>,
}

/// Most speeds one `amber synth` synthesizes.
pub const MAX_SPEEDS: usize = 100;

/// Parse `a:b:c` (inclusive) or a comma-separated list of speeds (at most [`MAX_SPEEDS`], each
/// in [0.01, `models::gait::MAX_SPEED`] m/s, no speed twice).
pub fn parse_speeds(s: &str) -> Result<Vec<f64>, String> {
    let num = |t: &str| t.trim().parse::<f64>().map_err(|_| format!("--speeds: '{}' is not a number", t.trim()));
    let v: Vec<f64> = if s.contains(':') {
        let p: Vec<&str> = s.split(':').collect();
        if p.len() != 3 {
            return Err("--speeds: a range is start:stop:step".into());
        }
        let (a, b, c) = (num(p[0])?, num(p[1])?, num(p[2])?);
        if !(c > 0.0) || b < a || !(a.is_finite() && b.is_finite()) {
            return Err("--speeds: a range needs finite start and stop, step > 0 and stop >= start".into());
        }
        let n = ((b - a) / c + 1e-9).floor() + 1.0;
        if !(n <= MAX_SPEEDS as f64) {
            return Err(format!("--speeds {s}: {n:.0} speeds, more than the limit of {MAX_SPEEDS}"));
        }
        let n = n as usize;
        (0..n).map(|i| ((a + i as f64 * c) * 1e9).round() / 1e9).collect()
    } else {
        s.split(',').map(num).collect::<Result<_, _>>()?
    };
    if v.is_empty() || v.iter().any(|x| !x.is_finite() || *x < 0.0) {
        return Err("--speeds: need finite speeds >= 0".into());
    }
    if v.len() > MAX_SPEEDS {
        return Err(format!("--speeds: {} speeds, more than the limit of {MAX_SPEEDS}", v.len()));
    }
    let most = models::gait::MAX_SPEED;
    if let Some(x) = v.iter().find(|x| **x > most) {
        return Err(format!("--speeds: {x} m/s is beyond the limit of {most} m/s"));
    }
    let mut sorted = v.clone();
    sorted.sort_by(f64::total_cmp);
    if let Some(w) = sorted.windows(2).find(|w| w[1] - w[0] < models::gait::SPEED_RESOLUTION) {
        return Err(format!("--speeds: {} m/s is given twice", w[0]));
    }
    if v.iter().any(|x| *x < 0.01) {
        return Err("--speeds: speed 0 (stepping in place) is not possible in this formulation: the phase \
                    variable (hip x relative to the stance foot, normalised over the step) must increase \
                    strictly over a step, and with zero step length it starts and ends at the same value; \
                    the smallest speed is 0.01 m/s"
            .into());
    }
    Ok(v)
}

impl SynthArgs {
    fn options(&self) -> GaitOptions {
        let mut o = GaitOptions::new(0.0);
        o.intervals = self.intervals;
        o.degree = self.degree;
        o.clearance = self.clearance;
        o.torque_limit = self.torque_limit;
        o.max_step_duration = (self.max_step_duration > 0.0).then_some(self.max_step_duration);
        o.scheme = match self.scheme {
            SchemeArg::HermiteSimpson => Scheme::HermiteSimpson,
            SchemeArg::Trapezoidal => Scheme::Trapezoidal,
        };
        o.cost = match self.cost {
            CostArg::Torque => Cost::SquaredTorque,
            CostArg::Cot => Cost::CostOfTransport,
        };
        o
    }

    fn generator(&self, model: &Model) -> String {
        let o = self.options();
        format!(
            "amber synth (gait-synth {}): {} N={} degree={} clearance={} m torque limit={} N m cost={} hessian={:?} mu={} max step duration={} model={}",
            env!("CARGO_PKG_VERSION"),
            o.scheme.name(),
            o.intervals,
            o.degree,
            o.clearance,
            o.torque_limit.unwrap_or(model.joints[0].torque_limit),
            o.cost.name(),
            self.hessian,
            o.mu,
            o.max_step_duration.map_or("free".to_string(), |t| format!("{t} s")),
            model.name
        )
    }

    /// The arguments to pass on to a worker (everything but speeds, output, jobs).
    fn worker_args(&self) -> Vec<String> {
        let mut a = vec![
            "--intervals".into(),
            self.intervals.to_string(),
            "--degree".into(),
            self.degree.to_string(),
            "--clearance".into(),
            self.clearance.to_string(),
            "--scheme".into(),
            format!("{:?}", self.scheme).to_lowercase().replace("hermitesimpson", "hermite-simpson"),
            "--cost".into(),
            format!("{:?}", self.cost).to_lowercase(),
            "--hessian".into(),
            match self.hessian {
                HessianArg::Exact => "exact".into(),
                HessianArg::LimitedMemory => "limited-memory".into(),
            },
        ];
        if let Some(t) = self.torque_limit {
            a.extend(["--torque-limit".into(), t.to_string()]);
        }
        a.extend(["--max-step-duration".into(), self.max_step_duration.to_string()]);
        if self.no_stability {
            a.push("--no-stability".into());
        }
        a.extend(self.model.to_args());
        a
    }
}

/// Progress events of a chain.
enum Event {
    Iter { speed: f64, iter: usize, inf_pr: f64 },
    Done { speed: f64, line: String },
}

/// Solve one chain in this process: continuation from the middle speed outward, then the
/// Poincare analysis of every converged gait.
fn run_chain(
    model: &Model,
    args: &SynthArgs,
    speeds: &[f64],
    events: &mut dyn FnMut(Event),
) -> (Vec<Gait>, Vec<Failure>) {
    let order = chain_order(speeds);
    let ordered: Vec<f64> = order.iter().map(|&i| speeds[i]).collect();
    let mut settings = default_settings();
    settings.hessian = match args.hessian {
        HessianArg::Exact => HessianMode::Exact,
        HessianArg::LimitedMemory => HessianMode::LimitedMemory,
    };
    let results = {
        let ordered = ordered.clone();
        sweep(model, &args.options(), &ordered, &settings, |i, s| {
            events(Event::Iter { speed: ordered[i], iter: s.iter, inf_pr: s.inf_pr })
        })
    };
    let mut gaits = Vec::new();
    let mut failures = Vec::new();
    for (v, r) in ordered.iter().zip(results) {
        match r {
            Ok(sol) => {
                let mut g = sol.to_gait(model);
                let mut note = String::new();
                if !args.no_stability {
                    match analyse_gait(model, &g) {
                        Ok(st) => {
                            note = format!(", max |eig| {:.3}", st.hzd.max_abs_eigenvalue);
                            g.stability = Some(st);
                        }
                        Err(e) => note = format!(", Poincare analysis failed: {e}"),
                    }
                }
                events(Event::Done {
                    speed: *v,
                    line: format!("converged in {} iterations, {:.2} s{note}", g.solver.iterations, g.solver.time_s),
                });
                gaits.push(g);
            }
            Err(e) => {
                events(Event::Done { speed: *v, line: format!("FAILED: {}", e.message) });
                failures.push(e.to_failure());
            }
        }
    }
    (gaits, failures)
}

/// Progress display on stderr: a bar per gait.
struct Progress {
    tty: bool,
    active: Vec<(f64, usize, f64)>,
    start: Instant,
}

impl Progress {
    fn bar(frac: f64) -> String {
        let n = 20;
        let k = ((frac.clamp(0.0, 1.0)) * n as f64).round() as usize;
        format!("[{}{}]", "#".repeat(k), ".".repeat(n - k))
    }

    fn handle(&mut self, e: Event) {
        let mut err = std::io::stderr().lock();
        match e {
            Event::Iter { speed, iter, inf_pr } => {
                match self.active.iter_mut().find(|a| (a.0 - speed).abs() < 1e-12) {
                    Some(a) => {
                        a.1 = iter;
                        a.2 = inf_pr;
                    }
                    None => self.active.push((speed, iter, inf_pr)),
                }
                if self.tty {
                    let line: Vec<String> = self
                        .active
                        .iter()
                        .map(|(v, it, pr)| {
                            format!("{v:.2} m/s {} it {it:3} inf {pr:.0e}", Self::bar(*it as f64 / 40.0))
                        })
                        .collect();
                    let _ = write!(err, "\r\x1b[2K{}", line.join(" | "));
                    let _ = err.flush();
                }
            }
            Event::Done { speed, line } => {
                self.active.retain(|a| (a.0 - speed).abs() > 1e-12);
                let full = if line.starts_with("FAILED") { Self::bar(0.0) } else { Self::bar(1.0) };
                let _ = writeln!(
                    err,
                    "{}{speed:.2} m/s {full} {line}  (t+{:.1} s)",
                    if self.tty { "\r\x1b[2K" } else { "" },
                    self.start.elapsed().as_secs_f64()
                );
            }
        }
    }
}

/// Worker protocol lines on stderr.
fn emit(e: Event) {
    let mut err = std::io::stderr().lock();
    let _ = match e {
        Event::Iter { speed, iter, inf_pr } => writeln!(err, "@iter {speed} {iter} {inf_pr}"),
        Event::Done { speed, line } => writeln!(err, "@done {speed} {line}"),
    };
}

fn parse_event(line: &str) -> Option<Event> {
    let mut it = line.splitn(3, ' ');
    match it.next()? {
        "@iter" => {
            let speed = it.next()?.parse().ok()?;
            let mut rest = it.next()?.split(' ');
            Some(Event::Iter { speed, iter: rest.next()?.parse().ok()?, inf_pr: rest.next()?.parse().ok()? })
        }
        "@done" => Some(Event::Done { speed: it.next()?.parse().ok()?, line: it.next().unwrap_or("").to_string() }),
        _ => None,
    }
}

/// Run `amber synth`.
pub fn run(args: SynthArgs) -> Result<(), String> {
    let model = match args.torque_limit {
        Some(t) => args.model.load()?.with_torque_limit(t),
        None => args.model.load()?,
    };
    let speeds = parse_speeds(&args.speeds)?;
    for &v in &speeds {
        GaitOptions { speed: v, ..args.options() }.validate()?;
    }
    if let Some(out) = &args.worker {
        hw_driver::log::signal::end_with_parent();
        let (gaits, failures) = run_chain(&model, &args, &speeds, &mut emit);
        let mut lib = GaitLibrary::new(&model, args.generator(&model));
        lib.gaits = gaits;
        lib.failures = failures;
        // A chain whose every speed failed still reports its failures.
        return lib.save_with(out, &model, true).map_err(|e| e.to_string());
    }
    // Before the synthesis: an output that cannot be written is found now, not after it.
    let output = args.model.gait(args.output.as_deref(), &model);
    models::files::check_output(&output)?;
    let start = Instant::now();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let jobs = if args.jobs == 0 { cores } else { args.jobs }.min(speeds.len()).max(1);
    let mut progress = Progress { tty: std::io::stderr().is_terminal(), active: Vec::new(), start };
    let (gaits, failures) = if jobs == 1 {
        run_chain(&model, &args, &speeds, &mut |e| progress.handle(e))
    } else {
        run_workers(&args, &model, &speeds, jobs, &mut progress)?
    };
    let wall = start.elapsed().as_secs_f64();
    let gaits = merge_gaits(gaits);
    let mut failures = failures;
    failures.sort_by(|a, b| a.speed.total_cmp(&b.speed));
    print_summary(&gaits, &failures, args.json);
    if !gaits.is_empty() {
        let mut lib = GaitLibrary::new(&model, args.generator(&model));
        lib.gaits = gaits;
        lib.failures = failures.clone();
        lib.save(&output, &model).map_err(|e| e.to_string())?;
        eprintln!("wrote {} gait(s) to {} in {wall:.2} s wall ({jobs} chain(s))", lib.gaits.len(), output.display());
    }
    if failures.is_empty() {
        Ok(())
    } else {
        let list: Vec<String> = failures.iter().map(|f| format!("{} m/s ({})", f.speed, f.status)).collect();
        Err(format!("{} speed(s) not synthesized, not written: {}", failures.len(), list.join(", ")))
    }
}

fn run_workers(
    args: &SynthArgs,
    model: &Model,
    speeds: &[f64],
    jobs: usize,
    progress: &mut Progress,
) -> Result<(Vec<Gait>, Vec<Failure>), String> {
    let mut sorted = speeds.to_vec();
    sorted.sort_by(f64::total_cmp);
    let exe = std::env::current_exe().map_err(|e| format!("cannot find own executable: {e}"))?;
    let dir = std::env::temp_dir();
    let (tx, rx) = mpsc::channel::<Event>();
    let mut children = Vec::new();
    let per = sorted.len().div_ceil(jobs);
    for (k, chunk) in sorted.chunks(per).enumerate() {
        let out = dir.join(format!("amber-synth-{}-{k}.json", std::process::id()));
        let list: Vec<String> = chunk.iter().map(|v| v.to_string()).collect();
        let mut cmd = Command::new(&exe);
        cmd.arg("synth").arg("--speeds").arg(list.join(",")).arg("--worker").arg(&out).args(args.worker_args());
        let mut child = cmd
            .stderr(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .map_err(|e| format!("cannot start worker: {e}"))?;
        let stderr = child.stderr.take().expect("piped");
        let tx = tx.clone();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                match parse_event(&line) {
                    Some(e) => {
                        let _ = tx.send(e);
                    }
                    None => eprintln!("{line}"),
                }
            }
        });
        children.push((child, out, reader));
    }
    drop(tx);
    for e in rx {
        progress.handle(e);
    }
    let mut gaits = Vec::new();
    let mut failures = Vec::new();
    for (mut child, out, reader) in children {
        let _ = reader.join();
        let status = child.wait().map_err(|e| e.to_string())?;
        if !status.success() {
            return Err(format!("a synthesis worker failed ({status})"));
        }
        let lib =
            GaitLibrary::load_with(&out, model, true).map_err(|e| format!("worker output {}: {e}", out.display()))?;
        let _ = std::fs::remove_file(&out);
        gaits.extend(lib.gaits);
        failures.extend(lib.failures);
    }
    Ok((gaits, failures))
}

fn print_summary(gaits: &[Gait], failures: &[Failure], json: bool) {
    if json {
        let rows: Vec<serde_json::Value> = gaits
            .iter()
            .map(|g| {
                serde_json::json!({
                    "speed": g.speed, "iterations": g.solver.iterations, "time_s": g.solver.time_s,
                    "step_length": g.step_length, "step_duration": g.step_duration,
                    "peak_torque": g.peak_torque, "torque_limit": g.torque_limit,
                    "max_abs_eigenvalue": g.stability.as_ref().map(|s| s.hzd.max_abs_eigenvalue),
                })
            })
            .collect();
        let v = serde_json::json!({ "gaits": rows, "failures": failures.iter().map(|f| serde_json::json!({"speed": f.speed, "status": f.status, "message": f.message})).collect::<Vec<_>>() });
        println!("{}", serde_json::to_string_pretty(&v).unwrap_or_default());
        return;
    }
    println!(
        "{:>6} {:>5} {:>7} {:>7} {:>7} {:>13} {:>9} {:>9} {:>8}",
        "m/s", "iter", "time s", "step m", "step s", "peak Nm/limit", "|eig|HZD", "|eig|PD", "zero-dyn"
    );
    for g in gaits {
        let (h, p, z) = match &g.stability {
            Some(s) => (
                format!("{:.4}", s.hzd.max_abs_eigenvalue),
                s.joint_pd.as_ref().map(|p| format!("{:.4}", p.max_abs_eigenvalue)).unwrap_or("-".into()),
                format!("{:.4}", s.zero_dynamics_eigenvalue),
            ),
            None => ("-".into(), "-".into(), "-".into()),
        };
        println!(
            "{:>6.2} {:>5} {:>7.3} {:>7.3} {:>7.3} {:>7.1}/{:<5.0} {:>9} {:>9} {:>8}",
            g.speed,
            g.solver.iterations,
            g.solver.time_s,
            g.step_length,
            g.step_duration,
            g.peak_torque,
            g.torque_limit,
            h,
            p,
            z
        );
    }
    for f in failures {
        println!("{:>6.2} FAILED ({}): {}", f.speed, f.status, f.message);
    }
}
