//! `amber eval robust`: the randomized robustness campaign (issue 11, part 3).
//!
//! Every trial draws a plant from the spec (`hw_driver::campaign::spec`: links, joint friction,
//! ground contact, foot radius, encoders, IMU noise and bias, sensor and actuation latency, a
//! push and a kick, standing then walking at a random library speed, a speed change, a stop)
//! and runs each controller on it in MuJoCo, lock-step; the controllers keep the nominal model.
//! Trial i's seed is derived from `--seed` and i, so every controller meets the same plants.
//!
//! Output in `--out`: `trials.csv` (one row per trial and controller, written row by row in
//! trial order: seed, controller, outcomes, every drawn parameter), `campaign.json` (the spec
//! and seed: a rerun into the same folder must match it, then skips the trials already in the
//! CSV and appends the rest, giving the CSV a fresh run would), `summary.json` (per controller:
//! success rate with its 95 % Wilson interval, speed error, step asymmetry, saturation share,
//! failure reasons), `success.svg` (success rate against each randomized parameter, binned) and
//! `failures.svg` (a gallery of failures: the last seconds of each as a stick strip). One trial
//! per core. Exit status 0 when the campaign ran (success rates are results).
//!
//! `--shard K/N` runs only the trials i with i mod N = K (for batch schedulers), and `amber eval
//! merge` ([`merge`]) turns the shards' CSVs, or rows written by any other runner of
//! `Campaign::csv_row` (Python, Ray), into the files of one unsharded run.

use std::collections::{BTreeMap, HashSet};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use clap::Args;
use hw_driver::campaign::report::{self, Row};
use hw_driver::campaign::{trial_seed, Campaign, CampaignSpec, Controller, Shard, TrialResult};
use models::gait::GaitLibrary;
use models::Model;

use crate::cmd::run::ContactSource;
use crate::plot::{Figure, PALETTE};
use crate::runplot::{stick_strip, Trace};

/// Arguments of `amber eval robust`.
#[derive(Args, Clone)]
pub struct RobustArgs {
    /// Trials (plants) per controller.
    #[arg(long, default_value_t = 200)]
    pub trials: u64,
    /// Controllers: mpc-hzd:HORIZON, mpc-heuristic:HORIZON, hzd-pd (default: mpc-hzd:0.5,
    /// mpc-hzd:0.2, mpc-heuristic:1, hzd-pd).
    #[arg(long, value_delimiter = ',')]
    pub controllers: Vec<String>,
    /// Trial duration, s (default: the spec's, 30).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Campaign seed (trial i's seed is derived from it).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Campaign spec (JSON; missing fields take the defaults, see --write-spec).
    #[arg(long)]
    pub spec: Option<PathBuf>,
    /// Write the default spec to this file and exit.
    #[arg(long)]
    pub write_spec: Option<PathBuf>,
    /// Output folder (reruns into it resume).
    #[arg(long, default_value = "out/robust")]
    pub out: PathBuf,
    /// Gait library (the HZD reference, HZD + PD, and the speeds drawn).
    #[arg(long, default_value = "gaits/amber3m.json")]
    pub gait: PathBuf,
    /// The plant's MJCF before perturbation (default models/amber3m.xml).
    #[arg(long)]
    pub mjcf: Option<PathBuf>,
    /// Parallel trials (default: the number of cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Failures shown in failures.svg.
    #[arg(long, default_value_t = 8)]
    pub gallery: usize,
    /// Run only shard K of N (trial i runs in shard i mod N), for batch schedulers; each shard
    /// into its own --out, then `amber eval merge` gives the unsharded run's files.
    #[arg(long, value_parser = Shard::parse)]
    pub shard: Option<Shard>,
    /// The MPC controllers' contacts, as `amber run --contacts`: `robot` (detected from the
    /// measured state; the schedule follows) or `schedule` (the fixed clock).
    #[arg(long, value_enum, default_value_t = ContactSource::default())]
    pub contacts: ContactSource,
    /// The outer speed loop's gain, as `amber run --speed-loop-gain` (0 = off).
    #[arg(long, default_value_t = mpc_runtime::MpcSettings::default().speed_loop_gain)]
    pub speed_loop_gain: f64,
}

/// Arguments of `amber eval merge`.
#[derive(Args, Clone)]
pub struct MergeArgs {
    /// The shards' trials.csv files (each with its campaign.json beside it).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output folder: trials.csv, campaign.json, summary.json, success.svg, failures.svg as
    /// one unsharded `amber eval robust` writes them.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Failures shown in failures.svg.
    #[arg(long, default_value_t = 8)]
    pub gallery: usize,
}

/// Ground-truth traces of this run's failed trials, by (trial, controller key).
type Traces = BTreeMap<(u64, String), Vec<(f64, [f64; models::NQ])>>;

/// The rows of trials.csv at `path` (none when it is missing), checked against the header.
fn read_csv(path: &Path, expect_header: &str) -> Result<Vec<Row>, String> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let (_, rows, cut) = report::parse_csv(&text, Some(expect_header), &path.display().to_string())?;
    for n in cut {
        // A row cut by an interrupted run: it is run again.
        eprintln!("{}: line {n} is incomplete; that trial runs again", path.display());
    }
    Ok(rows)
}

/// Run `amber eval robust`.
pub fn run(a: RobustArgs) -> Result<(), String> {
    if let Some(p) = &a.write_spec {
        let text = CampaignSpec::default().to_json() + "\n";
        std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))?;
        println!("wrote the default campaign spec to {}", p.display());
        return Ok(());
    }
    if a.trials == 0 {
        return Err("--trials must be >= 1".into());
    }
    let mut spec = match &a.spec {
        Some(p) => CampaignSpec::from_file(p)?,
        None => CampaignSpec::default(),
    };
    if let Some(d) = a.duration {
        spec.duration = d;
    }
    spec.validate().map_err(|e| format!("--duration / --spec: {e}"))?;
    let controllers: Vec<Controller> = if a.controllers.is_empty() {
        Controller::DEFAULT.to_vec()
    } else {
        a.controllers.iter().map(|s| Controller::parse(s)).collect::<Result<_, _>>()?
    };
    let model = Model::amber3m();
    let library = GaitLibrary::load(&a.gait, &model).map_err(|e| format!("{}: {e}", a.gait.display()))?;
    let mut campaign = Campaign::new(spec.clone(), library, a.mjcf.clone())?;
    campaign.contact = a.contacts.detector();
    campaign.mpc.speed_loop_gain = a.speed_loop_gain;
    campaign.mpc.validate().map_err(|e| format!("--speed-loop-gain: {e}"))?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    // The campaign's identity: a rerun into the same folder must be the same campaign.
    let shard = a.shard.unwrap_or(Shard::ALL);
    let meta = report::identity(&campaign, a.seed, &a.gait.display().to_string(), shard);
    let meta_path = a.out.join("campaign.json");
    match std::fs::read_to_string(&meta_path) {
        Ok(old) => {
            let old: serde_json::Value =
                serde_json::from_str(&old).map_err(|e| format!("{}: {e}", meta_path.display()))?;
            if old != meta {
                return Err(format!(
                    "{} holds another campaign (seed, spec, MJCF, gait library or shard differ); use another --out or the same settings",
                    meta_path.display()
                ));
            }
        }
        Err(_) => write(&meta_path, &(serde_json::to_string_pretty(&meta).unwrap_or_default() + "\n"))?,
    }
    let head = campaign.csv_header()?;
    let csv_path = a.out.join("trials.csv");
    let previous = read_csv(&csv_path, &head)?;
    let done: HashSet<(u64, String)> = previous.iter().map(|r| (r.trial, r.controller.clone())).collect();
    // Rewrite the complete rows (drops a cut last line), then append.
    {
        let mut text = head.clone() + "\n";
        let old = std::fs::read_to_string(&csv_path).unwrap_or_default();
        for line in old.lines().skip(1) {
            if line.split(',').count() == head.split(',').count() {
                text += line;
                text += "\n";
            }
        }
        write(&csv_path, &text)?;
    }
    let jobs: Vec<(u64, Controller)> = (0..a.trials)
        .filter(|&i| shard.contains(i))
        .flat_map(|i| controllers.iter().map(move |&c| (i, c)))
        .filter(|(i, c)| !done.contains(&(*i, c.key())))
        .collect();
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let workers = a.jobs.unwrap_or(cores).clamp(1, jobs.len().max(1));
    eprintln!(
        "amber eval robust: {} trials{} x {} controllers of {} s, seed {}, {} already in {}, {} to run on {workers} worker(s)",
        a.trials,
        if shard == Shard::ALL { String::new() } else { format!(" (shard {shard}: trial i mod {} = {})", shard.n, shard.k) },
        controllers.len(),
        spec.duration,
        a.seed,
        done.len(),
        csv_path.display(),
        jobs.len()
    );
    let mut file =
        std::fs::OpenOptions::new().append(true).open(&csv_path).map_err(|e| format!("{}: {e}", csv_path.display()))?;
    let started = Instant::now();
    let next = AtomicUsize::new(0);
    let mut traces = Traces::new();
    let (tx, rx) = mpsc::channel::<(usize, Result<TrialResult, String>)>();
    let mut first_error = None;
    std::thread::scope(|sc| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (jobs, next, campaign, seed) = (&jobs, &next, &campaign, a.seed);
            sc.spawn(move || loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(i, c)) = jobs.get(k) else { break };
                let r = campaign.run_trial(trial_seed(seed, i), c);
                if tx.send((k, r)).is_err() {
                    break;
                }
            });
        }
        drop(tx);
        // Rows in job order (a small reorder buffer), so that the CSV does not depend on which
        // worker finished first.
        let mut pending: BTreeMap<usize, Result<TrialResult, String>> = BTreeMap::new();
        let mut written = 0usize;
        let mut failed = 0usize;
        for (k, r) in rx {
            pending.insert(k, r);
            while let Some(r) = pending.remove(&written) {
                let (i, c) = jobs[written];
                match r {
                    Ok(r) => {
                        if let Err(e) = writeln!(file, "{}", report::row(i, &r)).and_then(|_| file.flush()) {
                            first_error.get_or_insert(format!("{}: {e}", csv_path.display()));
                        }
                        if !r.survived {
                            failed += 1;
                            traces.insert((i, c.key()), r.trace);
                        }
                    }
                    Err(e) => {
                        first_error.get_or_insert(format!("trial {i} ({}): {e}", c.key()));
                        next.store(jobs.len(), Ordering::Relaxed);
                    }
                }
                written += 1;
                progress(written, jobs.len(), failed, started, &format!("trial {i} {}", c.key()));
            }
        }
    });
    if !jobs.is_empty() {
        eprintln!();
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    let rows = read_csv(&csv_path, &head)?;
    let rows: Vec<Row> = rows
        .into_iter()
        .filter(|r| {
            r.trial < a.trials && shard.contains(r.trial) && controllers.iter().any(|c| c.key() == r.controller)
        })
        .collect();
    outputs(&a.out, &campaign, &controllers, &rows, &mut traces, a.seed, a.gallery)?;
    println!("wrote {}, summary.json, success.svg, failures.svg in {}", csv_path.display(), a.out.display());
    Ok(())
}

/// summary.json (printed too), success.svg and failures.svg of a campaign's rows.
fn outputs(
    out: &Path,
    campaign: &Campaign,
    controllers: &[Controller],
    rows: &[Row],
    traces: &mut Traces,
    seed: u64,
    gallery_count: usize,
) -> Result<(), String> {
    let summary = report::summarize(controllers, rows, &campaign.spec, seed);
    write(&out.join("summary.json"), &(serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n"))?;
    print_summary(&summary);
    let columns: Vec<String> = campaign.draw(0)?.columns().into_iter().map(|(k, _)| k).collect();
    write(&out.join("success.svg"), &success_figure(controllers, rows, &columns).to_svg())?;
    let gallery = gallery(campaign, &campaign.model, rows, traces, seed, gallery_count)?;
    write(&out.join("failures.svg"), &gallery.to_svg())
}

/// Run `amber eval merge`: the shards' rows in the unsharded run's order (trial, then the
/// controllers in their order within a trial), every (trial, controller) of trials
/// 0..=max exactly once, the shards' campaign.json equal but for the shard.
pub fn merge(a: MergeArgs) -> Result<(), String> {
    let mut identity: Option<(serde_json::Value, PathBuf)> = None;
    let mut head: Option<String> = None;
    let mut rows: Vec<Row> = Vec::new();
    for p in &a.inputs {
        let meta_path = p.parent().unwrap_or(Path::new(".")).join("campaign.json");
        let text = std::fs::read_to_string(&meta_path).map_err(|e| {
            format!("{}: {e} (each input needs the campaign.json of its run beside it)", meta_path.display())
        })?;
        let mut meta: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{}: {e}", meta_path.display()))?;
        if let Some(m) = meta.as_object_mut() {
            m.remove("shard");
        }
        match &identity {
            Some((first, from)) if *first != meta => {
                return Err(format!(
                    "{} and {} are different campaigns (seed, spec, MJCF or gait library differ)",
                    from.display(),
                    meta_path.display()
                ))
            }
            Some(_) => {}
            None => identity = Some((meta, meta_path.clone())),
        }
        let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
        let (h, mut r, cut) = report::parse_csv(&text, head.as_deref(), &p.display().to_string())?;
        if let Some(n) = cut.first() {
            return Err(format!("{}: line {n} is incomplete (an interrupted shard: rerun it to resume)", p.display()));
        }
        head.get_or_insert(h);
        rows.append(&mut r);
    }
    let (meta, _) = identity.ok_or("no inputs")?;
    let head = head.unwrap_or_default();
    let seed = meta["seed"].as_u64().ok_or("campaign.json: no seed")?;
    let spec: CampaignSpec =
        serde_json::from_value(meta["spec"].clone()).map_err(|e| format!("campaign.json: spec: {e}"))?;
    let gait = PathBuf::from(meta["gait"].as_str().ok_or("campaign.json: no gait")?);
    let mjcf = PathBuf::from(meta["mjcf"].as_str().ok_or("campaign.json: no mjcf")?);
    // The controllers in their order within a trial (the same in every trial of a run).
    let mut controllers: Vec<String> = Vec::new();
    let first_trial = rows.iter().map(|r| r.trial).min().ok_or("the inputs hold no trials")?;
    for r in rows.iter().filter(|r| r.trial == first_trial) {
        if !controllers.contains(&r.controller) {
            controllers.push(r.controller.clone());
        }
    }
    let position = |c: &str| controllers.iter().position(|k| k == c);
    if let Some(r) = rows.iter().find(|r| position(&r.controller).is_none()) {
        return Err(format!("trial {} has controller {} that trial {first_trial} lacks", r.trial, r.controller));
    }
    rows.sort_by_key(|r| (r.trial, position(&r.controller)));
    let trials = rows.last().map(|r| r.trial + 1).unwrap_or(0);
    let mut expect = (0..trials).flat_map(|i| controllers.iter().map(move |c| (i, c)));
    for r in &rows {
        match expect.next() {
            Some((i, c)) if (i, c) == (r.trial, &r.controller) => {}
            Some((i, c)) if (i, c) < (r.trial, &r.controller) => {
                return Err(format!("trial {i} ({c}) is in none of the inputs"))
            }
            _ => return Err(format!("trial {} ({}) is in the inputs twice", r.trial, r.controller)),
        }
    }
    let model = Model::amber3m();
    let library = GaitLibrary::load(&gait, &model).map_err(|e| format!("{}: {e}", gait.display()))?;
    let campaign = Campaign::new(spec, library, Some(mjcf))?;
    if campaign.csv_header()? != head {
        return Err("the inputs' columns differ from this version's campaign (another version of amber?)".into());
    }
    let controllers: Vec<Controller> = controllers.iter().map(|c| Controller::parse(c)).collect::<Result<_, _>>()?;
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    write(&a.out.join("campaign.json"), &(serde_json::to_string_pretty(&meta).unwrap_or_default() + "\n"))?;
    let csv_path = a.out.join("trials.csv");
    let text: String = std::iter::once(head.as_str())
        .chain(rows.iter().map(|r| r.line.as_str()))
        .map(|l| l.to_string() + "\n")
        .collect();
    write(&csv_path, &text)?;
    eprintln!(
        "amber eval merge: {} rows ({trials} trials x {} controllers) from {} file(s)",
        rows.len(),
        controllers.len(),
        a.inputs.len()
    );
    outputs(&a.out, &campaign, &controllers, &rows, &mut Traces::new(), seed, a.gallery)?;
    println!(
        "wrote {}, campaign.json, summary.json, success.svg, failures.svg in {}",
        csv_path.display(),
        a.out.display()
    );
    Ok(())
}

fn progress(done: usize, total: usize, failed: usize, started: Instant, what: &str) {
    let width = 30;
    let filled = (width * done).checked_div(total).unwrap_or(width);
    let bar: String = (0..width).map(|i| if i < filled { '#' } else { '.' }).collect();
    let el = started.elapsed().as_secs_f64();
    let eta = if done > 0 { el / done as f64 * (total - done) as f64 } else { 0.0 };
    eprint!(
        "\r[{bar}] {done}/{total} trials, {failed} failed, {:.0}:{:02.0} elapsed, ~{:.0}:{:02.0} left  {what:<32}",
        (el / 60.0).floor(),
        el % 60.0,
        (eta / 60.0).floor(),
        eta % 60.0
    );
    let _ = std::io::stderr().flush();
}

fn print_summary(s: &serde_json::Value) {
    println!(
        "\n{:<20} {:>7} {:>9} {:>17} {:>12} {:>12} {:>10}",
        "controller", "trials", "success", "95 % (Wilson)", "speed err", "asymmetry", "saturated"
    );
    let empty = Vec::new();
    for c in s["controllers"].as_array().unwrap_or(&empty) {
        let f = |k: &str| c[k].as_f64().map(|v| format!("{v:.3}")).unwrap_or_else(|| "-".into());
        println!(
            "{:<20} {:>7} {:>8.1}% {:>17} {:>12} {:>12} {:>10}",
            c["controller"].as_str().unwrap_or(""),
            c["trials"].as_u64().unwrap_or(0),
            100.0 * c["success_rate"].as_f64().unwrap_or(f64::NAN),
            format!(
                "{:.1}-{:.1} %",
                100.0 * c["wilson_95"][0].as_f64().unwrap_or(0.0),
                100.0 * c["wilson_95"][1].as_f64().unwrap_or(1.0)
            ),
            f("speed_error_m_s"),
            f("step_asymmetry_m"),
            f("saturation_share")
        );
    }
}

/// Success rate against each randomized parameter (columns that vary), in 5 equal bins.
fn success_figure(controllers: &[Controller], rows: &[Row], columns: &[String]) -> Figure {
    let varying: Vec<&String> = columns
        .iter()
        .filter(|k| {
            let v: Vec<f64> = rows.iter().filter_map(|r| r.num(k)).collect();
            v.iter().any(|x| (x - v[0]).abs() > 1e-12)
        })
        .collect();
    let cols = 4;
    let nrows = varying.len().div_ceil(cols).max(1);
    let mut fig =
        Figure::new("amber eval robust: success rate against each randomized parameter (5 bins)", nrows, cols);
    fig.width = 1600.0;
    fig.row_height = 240.0;
    const BINS: usize = 5;
    for (n, name) in varying.iter().enumerate() {
        let ax = fig.axes(n / cols, n % cols);
        ax.title = name.to_string();
        ax.ylabel = "success".into();
        ax.ylim = Some((-0.05, 1.05));
        ax.legend = n == 0;
        let all: Vec<f64> = rows.iter().filter_map(|r| r.num(name)).collect();
        let (lo, hi) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        for (ci, c) in controllers.iter().enumerate() {
            let mut k = [0usize; BINS];
            let mut n = [0usize; BINS];
            for r in rows.iter().filter(|r| r.controller == c.key()) {
                let (Some(x), Some(s)) = (r.num(name), r.num("survived")) else { continue };
                let b = (((x - lo) / (hi - lo) * BINS as f64) as usize).min(BINS - 1);
                n[b] += 1;
                k[b] += (s == 1.0) as usize;
            }
            let (xs, ys): (Vec<f64>, Vec<f64>) = (0..BINS)
                .filter(|&b| n[b] > 0)
                .map(|b| (lo + (b as f64 + 0.5) * (hi - lo) / BINS as f64, k[b] as f64 / n[b] as f64))
                .unzip();
            let color = PALETTE[ci % PALETTE.len()];
            ax.line(&c.key(), &xs, &ys, Some(color)).markers = true;
        }
    }
    fig
}

/// The first `count` failures (trial order) as stick strips of their last 2 s; a failure of an
/// earlier run (no trace in memory) is run again (trials are deterministic).
fn gallery(
    campaign: &Campaign,
    model: &Model,
    rows: &[Row],
    traces: &mut Traces,
    seed: u64,
    count: usize,
) -> Result<Figure, String> {
    let failed: Vec<&Row> = rows.iter().filter(|r| r.num("survived") != Some(1.0)).take(count).collect();
    let mut fig = Figure::new("amber eval robust: failures (the last 2 s of each)", failed.len().max(1), 1);
    fig.width = 1400.0;
    fig.row_height = 300.0;
    if failed.is_empty() {
        fig.axes(0, 0).title = "no failures".into();
        return Ok(fig);
    }
    let mut strips = Vec::new();
    for r in &failed {
        let key = (r.trial, r.controller.clone());
        let tr = match traces.remove(&key) {
            Some(t) => t,
            None => campaign.run_trial(trial_seed(seed, r.trial), Controller::parse(&r.controller)?)?.trace,
        };
        let mut trace = <Trace>::default();
        for (t, q) in &tr {
            trace.record(*t, *q, [0.0; models::NQ], [0.0; 4], [[0.0; 2]; 2]);
        }
        let end = trace.end();
        let title = format!(
            "trial {} ({}), {}",
            r.trial,
            r.controller,
            r.fields.get("failure").map(String::as_str).unwrap_or("failed")
        );
        let pushes: Vec<(f64, f64)> =
            [("push_start_s", "push_duration_s", "push_force_n"), ("kick_start_s", "kick_duration_s", "kick_force_n")]
                .iter()
                .filter(|(_, _, f)| r.num(f).is_some_and(|f| f != 0.0))
                .filter_map(|(s, d, _)| Some((r.num(s)?, r.num(s)? + r.num(d)?)))
                .collect();
        strips.push(stick_strip(model, &title, &trace, ((end - 2.0).max(0.0), end), 0.1, &pushes));
    }
    // One figure, one strip per row: the strips' axes moved into the gallery.
    for (i, s) in strips.into_iter().enumerate() {
        if let Some(ax) = s.axes_iter().next() {
            let mut ax = ax.clone();
            ax.title = format!("{}: {}", s.title, ax.title);
            *fig.axes(i, 0) = ax;
        }
    }
    Ok(fig)
}

fn write(p: &Path, text: &str) -> Result<(), String> {
    std::fs::write(p, text).map_err(|e| format!("{}: {e}", p.display()))
}
