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
    /// Gait library (synthesized there if missing); default gaits/NAME.json of the robot.
    #[arg(long)]
    pub gait: Option<PathBuf>,
    #[command(flatten)]
    pub model: crate::cmd::model::ModelArgs,
    /// Output folder for the log and the plots.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Walking speed, m/s.
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// MPC horizon, s.
    #[arg(long, default_value_t = 0.5)]
    pub horizon: f64,
    /// Forward push on the torso, N (for 1 s, 8 s after walking starts); default 30 N for
    /// AMBER-3M, scaled by the robot's mass (the same push per kilogram: 44.5 N for RABBIT).
    #[arg(long)]
    pub push: Option<f64>,
}

/// The demo's push on AMBER-3M (N); other robots get it per kilogram.
const AMBER3M_PUSH: f64 = 30.0;

fn stage(title: &str, args: &[String]) -> Result<bool, String> {
    eprintln!("\n== {title}: amber {}", args.join(" "));
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    let status = Command::new(exe).args(args).status().map_err(|e| format!("{title}: {e}"))?;
    Ok(status.success())
}

/// Run the demo.
pub fn run(a: DemoArgs) -> Result<(), String> {
    let model = a.model.load_running("demo")?;
    let push = a.push.unwrap_or(AMBER3M_PUSH * model.total_mass() / models::Model::amber3m().total_mass());
    if !(a.speed > 0.0 && a.speed.is_finite() && a.horizon > 0.0 && push >= 0.0 && push.is_finite()) {
        return Err("--speed and --horizon must be positive, --push non-negative".into());
    }
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let gait_path = a.model.gait(a.gait.as_deref(), &model);
    let gait = gait_path.display().to_string();
    let started = std::time::Instant::now();
    if !gait_path.exists() {
        if let Some(dir) = gait_path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
        }
        let ok = stage(
            "synthesize the gait library",
            &[
                ["synth".into(), "--speeds".into(), "0.1:1.0:0.1".into(), "-o".into(), gait.clone()].to_vec(),
                a.model.to_args(),
            ]
            .concat(),
        )?;
        if !ok && !gait_path.exists() {
            return Err("gait synthesis failed".into());
        }
    } else {
        eprintln!("== gait library {gait} present (delete it to synthesize it again)");
    }
    // Stand 2 s, walk straight into the library's gait of the speed (no stepping in place, no
    // ramp), push 8 s later, watch 6 s.
    let stand = 2.0;
    let t_push = stand + 8.0;
    let duration = t_push + 6.0;
    let log = a.out.join("walk.mcap");
    let walk_plot = a.out.join("walk.svg");
    let summary_path = a.out.join("summary.json");
    let _ = std::fs::remove_file(&summary_path);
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
        "--duration".into(),
        format!("{duration}"),
        "--log".into(),
        log.display().to_string(),
        "--log-every".into(),
        "10".into(),
        "--plot".into(),
        walk_plot.display().to_string(),
        "--summary-json".into(),
        summary_path.display().to_string(),
    ];
    run.extend(a.model.to_args());
    if push > 0.0 {
        run.push("--push".into());
        run.push(format!("{push:.1}@{t_push}:1"));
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
        ]
        .into_iter()
        .chain(a.model.to_args())
        .collect::<Vec<_>>(),
    )?;
    let summary: Option<serde_json::Value> =
        std::fs::read_to_string(&summary_path).ok().and_then(|t| serde_json::from_str(&t).ok());
    // The run did not get as far as its summary (bad library, bad option): nothing to report.
    if summary.is_none() {
        return Err(format!("the walking run failed before writing {}: see its error above", summary_path.display()));
    }
    let num = |k: &str| summary.as_ref().and_then(|s| s[k].as_f64()).unwrap_or(f64::NAN);
    let survived = summary.as_ref().and_then(|s| s["push_survived"].as_bool());
    let fell = summary.as_ref().and_then(|s| s["fell"].as_bool()).unwrap_or(true);
    println!("\n== demo summary (MuJoCo truth; {} s in {:.0} s wall)", duration, started.elapsed().as_secs_f64());
    println!("  distance walked        {:.2} m", num("distance_m"));
    println!("  speed, last 5 s        {:.3} m/s (command {} m/s)", num("speed_last_5s_m_s"), a.speed);
    println!("  peak torque            {:.1} N m (limit {})", num("peak_torque_nm"), model.joints[0].torque_limit);
    println!(
        "  MPC                    {:.1} Hz, mean solve {:.2} ms, horizon {} s",
        num("mpc_rate_hz"),
        num("mpc_mean_solve_ms"),
        a.horizon
    );
    println!("  lowest hip             {:.3} m", num("lowest_hip_m"));
    match survived {
        Some(s) if push > 0.0 => {
            println!("  push {push:.1} N at {t_push} s  {}", if s { "survived" } else { "NOT survived" })
        }
        _ => println!("  push                   none"),
    }
    let files: Vec<String> =
        [log.clone(), walk_plot.clone(), walk_plot.with_file_name("walk_sticks.svg"), plot, summary_path.clone()]
            .iter()
            .filter(|p| p.is_file())
            .map(|p| p.display().to_string())
            .collect();
    println!("  files                  {}", files.join(", "));
    let walked = walked && !fell;
    if walked {
        Ok(())
    } else {
        Err("the walking run failed".into())
    }
}
