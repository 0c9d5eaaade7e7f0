//! `amber demo`: the whole pipeline in one command — synthesize the gait library if it is
//! missing, walk AMBER-3M in MuJoCo with the whole-body MPC tracking the 0.5 m/s HZD gait, push
//! it, write an MCAP log and plots, and print the summary.
//!
//! Each stage is the `amber` subcommand a user would run by hand (it runs as a child process, so
//! its own progress and summary are printed as they are).

use std::path::PathBuf;
use std::process::Command;

use clap::Args;

/// Arguments of `amber demo`.
#[derive(Args)]
pub struct DemoArgs {
    /// Gait library (synthesized there if missing).
    #[arg(long, default_value = "gaits/amber3m.json")]
    pub gait: PathBuf,
    /// Output folder for the log and the plots.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Walking speed, m/s.
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// MPC horizon, s.
    #[arg(long, default_value_t = 0.5)]
    pub horizon: f64,
    /// Forward push on the torso, N (for 1 s, 3 s after reaching the speed).
    #[arg(long, default_value_t = 15.0)]
    pub push: f64,
}

fn stage(title: &str, args: &[String]) -> Result<bool, String> {
    eprintln!("\n== {title}: amber {}", args.join(" "));
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let status = Command::new(exe).args(args).status().map_err(|e| format!("{title}: {e}"))?;
    Ok(status.success())
}

/// Run the demo.
pub fn run(a: DemoArgs) -> Result<(), String> {
    if !(a.speed > 0.0 && a.speed.is_finite() && a.horizon > 0.0 && a.push >= 0.0) {
        return Err("--speed and --horizon must be positive, --push non-negative".into());
    }
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let gait = a.gait.display().to_string();
    let started = std::time::Instant::now();
    if !a.gait.exists() {
        if let Some(dir) = a.gait.parent() {
            std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
        }
        let ok = stage(
            "synthesize the gait library",
            &["synth".into(), "--speeds".into(), "0.1:1.0:0.1".into(), "-o".into(), gait.clone()],
        )?;
        if !ok && !a.gait.exists() {
            return Err("gait synthesis failed".into());
        }
    } else {
        eprintln!("== gait library {gait} present (delete it to synthesize it again)");
    }
    // Stand 2 s, step in place 4 s, walk through the library's gaits from 0.1 m/s up (1.5 s
    // each), then at the speed; push 3 s after reaching it.
    let (stand, step, ramp) = (2.0, 4.0, 1.5);
    let ramp_steps = ((a.speed - 0.1) / 0.1).round().max(0.0);
    let t_speed = stand + step + ramp * ramp_steps;
    let t_push = t_speed + 3.0;
    let duration = t_push + 6.0;
    let log = a.out.join("walk.mcap");
    let mut run = vec![
        "run".to_string(),
        "--robot".into(),
        "sim".into(),
        "--reference".into(),
        "hzd".into(),
        "--gait".into(),
        gait.clone(),
        "--speed".into(),
        format!("{}", a.speed),
        "--horizon".into(),
        format!("{}", a.horizon),
        "--stand-time".into(),
        format!("{stand}"),
        "--step-time".into(),
        format!("{step}"),
        "--ramp-time".into(),
        format!("{ramp}"),
        "--duration".into(),
        format!("{duration}"),
        "--log".into(),
        log.display().to_string(),
        "--log-every".into(),
        "10".into(),
    ];
    if a.push > 0.0 {
        run.push("--push".into());
        run.push(format!("{}@{t_push}:1", a.push));
    }
    let walked = stage("walk in MuJoCo with the MPC and the HZD reference, and push", &run)?;
    let _ = stage("the log", &["log".into(), "info".into(), log.display().to_string()])?;
    let plot = a.out.join("gait.svg");
    let _ = stage(
        "the gait: joint trajectories and stick figures",
        &[
            "gait".into(),
            "show".into(),
            gait,
            "--speed".into(),
            format!("{}", a.speed),
            "--plot".into(),
            plot.display().to_string(),
        ],
    )?;
    eprintln!(
        "\n== demo {} in {:.0} s: log {}, plot {} (push {} N at t = {t_push} s for 1 s; the run's summary above says whether the robot stayed up)",
        if walked { "done" } else { "ended with a failed run" },
        started.elapsed().as_secs_f64(),
        log.display(),
        plot.display(),
        a.push
    );
    if walked {
        Ok(())
    } else {
        Err("the walking run failed".into())
    }
}
