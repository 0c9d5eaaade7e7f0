//! `amber soak`: a long lock-step walk in MuJoCo (the driver, the MPC every 10 ms, no log) that
//! reports, every `--interval` of simulated time, the process's resident memory (VmRSS of
//! /proc/self/status) and the solve-time percentiles of that interval; at the end, the goals of
//! a robot computer's run: resident memory grows < 1 MB after the first minute, and the p99 solve
//! time of the last 5 minutes is within 10 % of the first 5 (on an idle machine: solve times are
//! wall time). Exit status 1 when the robot fell or the run stopped; with `--strict`, also when a
//! goal is not met.

use std::path::PathBuf;

use clap::Args;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, SyncPlanner};
use hw_driver::MujocoRobot;
use models::NQ;
use mpc_runtime::reference::split_stance;
use mpc_runtime::stats::quantile;
use mpc_runtime::{Mode, MpcSetup};
use serde::Serialize;

/// Walk for a long time in lock-step; report memory and solve times per interval.
#[derive(Args)]
pub struct SoakArgs {
    /// Simulated time (s).
    #[arg(long, default_value_t = 3600.0)]
    pub duration: f64,
    /// Report interval (s of simulated time).
    #[arg(long, default_value_t = 60.0)]
    pub interval: f64,
    /// MPC horizon (s).
    #[arg(long, default_value_t = 0.5)]
    pub horizon: f64,
    /// Walking speed (m/s; heuristic reference), after 1 s standing and 2 s stepping in place.
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// The report as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Exit status 1 when a goal is not met.
    #[arg(long)]
    pub strict: bool,
    #[command(flatten)]
    pub model: crate::cmd::model::ModelArgs,
}

/// One interval of the soak.
#[derive(Clone, Debug, Serialize)]
struct Row {
    /// End of the interval (s, simulated).
    t: f64,
    /// Wall time so far (s).
    wall: f64,
    /// Resident memory at the end of the interval (kB).
    rss_kb: u64,
    solves: usize,
    p50_ms: f64,
    p99_ms: f64,
    max_ms: f64,
    /// Mean SQP iterations per solve (lock-step: the same on every machine, unlike the times).
    iterations: f64,
    /// Base x (m, MuJoCo).
    x: f64,
}

impl Row {
    /// The row of an interval ending at `t` (simulated s) from its solve times (s) and summed
    /// SQP iterations, printed as it is made; `scratch` is the caller's buffer for the quantiles.
    fn of(
        t: f64,
        wall0: std::time::Instant,
        rss_kb: u64,
        (times, iterations): (&[f64], usize),
        scratch: &mut Vec<f64>,
        x: f64,
    ) -> Row {
        scratch.clear();
        scratch.extend_from_slice(times);
        let row = Row {
            t,
            wall: wall0.elapsed().as_secs_f64(),
            rss_kb,
            solves: times.len(),
            p50_ms: quantile(scratch, 0.5) * 1e3,
            p99_ms: quantile(scratch, 0.99) * 1e3,
            max_ms: quantile(scratch, 1.0) * 1e3,
            iterations: iterations as f64 / times.len().max(1) as f64,
            x,
        };
        eprintln!(
            "{:>8.0} {:>8.1} {:>10} {:>7} {:>8.3} {:>8.3} {:>8.3} {:>6.2} {:>9.2}",
            row.t, row.wall, row.rss_kb, row.solves, row.p50_ms, row.p99_ms, row.max_ms, row.iterations, row.x
        );
        row
    }
}

/// Solve times of a 5-minute window: the first one kept, the latest one as a ring.
const WINDOW: f64 = 300.0;

fn rss_kb() -> Result<u64, String> {
    let s = std::fs::read_to_string("/proc/self/status").map_err(|e| format!("/proc/self/status: {e}"))?;
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .ok_or_else(|| "/proc/self/status: no VmRSS".into())
}

pub fn run(a: SoakArgs) -> Result<(), String> {
    if !(a.duration.is_finite() && a.duration > 0.0) {
        return Err(format!("--duration {} must be > 0", a.duration));
    }
    if !(a.interval.is_finite() && a.interval > 0.0 && a.interval <= a.duration) {
        return Err(format!("--interval {} must be in (0, --duration]", a.interval));
    }
    if !(a.speed.is_finite() && a.speed.abs() <= 1.0) {
        return Err(format!("--speed {} must be within +-1 m/s", a.speed));
    }
    let model = a.model.load_walking("soak")?;
    let rs = a.model.settings(&model)?;
    let (half_split, height) = (rs.foot_split, rs.stand_height);
    let joints = split_stance(&model, half_split, height).ok_or("the standing pose is out of reach")?;
    let setup = MpcSetup {
        speed: a.speed,
        posture: Some((joints, height)),
        settings: mpc_runtime::MpcSettings { horizon: a.horizon, ..mpc_runtime::MpcSettings::for_robot(&model, &rs) },
        heuristic_step: rs.heuristic_step,
        ..MpcSetup::heuristic(a.horizon)
    };
    let (mpc, _) = setup.build_with(&model, &rs)?;
    let step = setup.heuristic_step;
    let cfg = DriverConfig {
        mode_changes: vec![
            (1.0, Mode::StepInPlace { step_duration: step }),
            (3.0, Mode::Walk { speed: a.speed, step_duration: step }),
        ],
        ..Default::default()
    };
    let mut robot = MujocoRobot::new(a.model.mujoco_config(None, &model)?).map_err(|e| e.to_string())?;
    robot
        .reset(&hw_driver::campaign::controllers::standing_pose(&model, half_split, height)?, &[0.0; NQ])
        .map_err(|e| e.to_string())?;
    let mut d = Driver::new(robot, LockStepClock::new(0.001), SyncPlanner::new(mpc, 0.01), &model, cfg)
        .map_err(|e| e.to_string())?;
    let stop = hw_driver::log::signal::install_stop_handler();
    // Solve times (s): this interval's, the first 5 minutes', the last 5 minutes' (a ring).
    let per_window = (WINDOW * 100.0) as usize + 16;
    let mut interval: Vec<f64> = Vec::with_capacity((a.interval * 100.0) as usize + 16);
    let mut first: Vec<f64> = Vec::with_capacity(per_window);
    let mut last: Vec<f64> = Vec::with_capacity(per_window);
    let mut last_next = 0usize;
    let mut rows: Vec<Row> = Vec::with_capacity((a.duration / a.interval).ceil() as usize + 1);
    let mut last_seq = 0u64;
    let mut next_report = a.interval;
    let mut fell = None;
    let mut scratch: Vec<f64> = Vec::with_capacity(per_window);
    let mut interval_iterations = 0usize;
    let wall0 = std::time::Instant::now();
    eprintln!(
        "amber soak: {} s lock-step walk at {} m/s, heuristic reference, horizon {} s; a line every {} s",
        a.duration, a.speed, a.horizon, a.interval
    );
    eprintln!(
        "{:>8} {:>8} {:>10} {:>7} {:>8} {:>8} {:>8} {:>6} {:>9}",
        "t s", "wall s", "RSS kB", "solves", "p50 ms", "p99 ms", "max ms", "iter", "x m"
    );
    let mut report_error = None;
    let s = d
        .run(a.duration, Some(stop), |d, rec| {
            if rec.plan_seq != last_seq {
                last_seq = rec.plan_seq;
                if let Some(st) = d.planner.mpc().history.last() {
                    let t = st.total_time;
                    interval.push(t);
                    interval_iterations += st.iterations;
                    if rec.t < WINDOW {
                        first.push(t);
                    }
                    if last.len() < per_window {
                        last.push(t);
                    } else {
                        last[last_next] = t;
                        last_next = (last_next + 1) % per_window;
                    }
                }
            }
            let q = d.robot.q();
            if q[1] < 0.5 || q[2].abs() > 1.0 {
                fell = Some(rec.t);
                return false;
            }
            if rec.t + 1e-9 >= next_report {
                next_report += a.interval;
                let rss = match rss_kb() {
                    Ok(r) => r,
                    Err(e) => {
                        report_error = Some(e);
                        return false;
                    }
                };
                let row = Row::of(rec.t, wall0, rss, (&interval, interval_iterations), &mut scratch, q[0]);
                rows.push(row);
                interval.clear();
                interval_iterations = 0;
            }
            true
        })
        .map_err(|e| e.to_string())?;
    if let Some(e) = report_error {
        return Err(e);
    }
    // The last interval ends with the run (its last cycle is one period short of it).
    if !interval.is_empty() {
        let rss = rss_kb()?;
        let t = s.t_end - s.t_start + hw_driver::driver::Clock::period(&d.clock);
        rows.push(Row::of(t, wall0, rss, (&interval, interval_iterations), &mut scratch, d.robot.q()[0]));
    }
    // Goals: RSS growth after the first minute; p99 of the last 5 minutes vs the first 5.
    let after_minute = rows.iter().find(|r| r.t >= 60.0 - 1e-6).map(|r| r.rss_kb);
    let rss_growth_kb = after_minute.map(|r0| rows.iter().map(|r| r.rss_kb).max().unwrap_or(r0).saturating_sub(r0));
    let simulated = s.t_end - s.t_start;
    let p99_first = quantile(&mut first, 0.99) * 1e3;
    let p99_last = quantile(&mut last, 0.99) * 1e3;
    let windows_apart = simulated >= 2.0 * WINDOW;
    let p99_change = (p99_last - p99_first) / p99_first;
    eprintln!(
        "soak: {simulated:.0} s simulated in {:.0} s wall, {} solves (mean {:.2} ms), fell {fell:?}, faults {:?}, stopped {:?}",
        s.wall,
        s.planner.solves,
        s.planner.mean_solve_time * 1e3,
        s.faults,
        s.stopped
    );
    let rss_met = rss_growth_kb.map(|g| g < 1024);
    match rss_growth_kb {
        Some(g) => eprintln!(
            "goal: resident memory growth after the first minute {g} kB (< 1024 kB): {}",
            if g < 1024 { "met" } else { "NOT met" }
        ),
        None => eprintln!("goal: resident memory growth after the first minute: the run is shorter than a minute"),
    }
    let p99_met = windows_apart.then_some(p99_change.abs() <= 0.10);
    if windows_apart {
        eprintln!(
            "goal: p99 solve time first 5 min {p99_first:.3} ms, last 5 min {p99_last:.3} ms ({:+.1} %, within 10 %): {}",
            100.0 * p99_change,
            if p99_change.abs() <= 0.10 { "met" } else { "NOT met" }
        );
    } else {
        eprintln!(
            "goal: p99 solve time: the run is shorter than two 5-minute windows (first 5 min p99 {p99_first:.3} ms)"
        );
    }
    if let Some(p) = &a.json {
        let v = serde_json::json!({
            "duration": simulated,
            "wall": s.wall,
            "solves": s.planner.solves,
            "fell": fell,
            "faults": s.faults.len(),
            "rows": rows,
            "rss_growth_after_first_minute_kb": rss_growth_kb,
            "p99_first_5min_ms": p99_first,
            "p99_last_5min_ms": p99_last,
        });
        std::fs::write(p, serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?)
            .map_err(|e| format!("{}: {e}", p.display()))?;
    }
    if let Some(t) = fell {
        return Err(format!("the robot fell at t = {t:.2} s"));
    }
    if let Some(w) = s.stopped {
        return Err(format!("the run stopped: {w}"));
    }
    if a.strict && (rss_met == Some(false) || p99_met == Some(false)) {
        return Err("a soak goal is not met".into());
    }
    Ok(())
}
