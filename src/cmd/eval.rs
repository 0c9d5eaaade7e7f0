//! `amber eval ...`: the paper's evaluations from the same front door.
//!
//! - `freq`: Table I (the MPC benchmark, as `amber bench mpc`).
//! - `stability`: besides each gait's own Poincare eigenvalues (from the library), the Poincare
//!   eigenvalues of the MPC + HZD closed loop itself, estimated from finite perturbations of its
//!   step-to-step map in the nominal closed loop (the driver on the nominal robot), with a plot of both in the unit circle.
//! - `push`: Table II, push recovery in MuJoCo (`crate::cmd::push`).
//! - `robust`: the randomized campaign over perturbed plants (`crate::cmd::robust`); `merge`:
//!   its shards into one run's files.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use hw_driver::poincare::closed_loop_poincare;
use models::gait::GaitLibrary;
use mpc_runtime::{MpcSetup, ReferenceSetup};

use crate::plot::Figure;

/// Evaluations.
#[derive(Subcommand)]
pub enum EvalCmd {
    /// Table I: MPC planning frequency (as `amber bench mpc`).
    Freq {
        /// Horizons, s.
        #[arg(long, value_delimiter = ',', default_values_t = [2.0, 1.0, 0.5, 0.2])]
        horizons: Vec<f64>,
        /// Simulated walking time timed per horizon, s.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
    },
    /// Poincare eigenvalues of the gaits and of the MPC + HZD closed loop.
    Stability(StabilityArgs),
    /// Table II: push recovery of the five controllers in MuJoCo (largest force survived, step
    /// range; CSV and plots).
    Push(Box<crate::cmd::push::PushArgs>),
    /// The randomized robustness campaign: each controller on many randomly perturbed plants
    /// in MuJoCo (success rate with Wilson interval, speed error, step asymmetry, saturation;
    /// CSV, JSON, plots; seeded, resumable).
    Robust(Box<crate::cmd::robust::RobustArgs>),
    /// Merge the trials.csv of shards (`amber eval robust --shard K/N`) or of distributed runs
    /// into the CSV, summary and plots of one unsharded run.
    Merge(crate::cmd::robust::MergeArgs),
}

/// Arguments of `amber eval stability`.
#[derive(Args)]
pub struct StabilityArgs {
    /// Gait library; default gaits/NAME.json of the robot.
    #[arg(long)]
    pub gait: Option<PathBuf>,
    #[command(flatten)]
    pub model: crate::cmd::model::ModelArgs,
    /// Speeds whose closed loop is analysed, m/s.
    #[arg(long, value_delimiter = ',', default_values_t = [0.3, 0.5, 0.7])]
    pub speeds: Vec<f64>,
    /// MPC horizon, s.
    #[arg(long, default_value_t = 0.5)]
    pub horizon: f64,
    /// Plot of the eigenvalues (SVG).
    #[arg(long, default_value = "out/eigenvalues.svg")]
    pub plot: PathBuf,
}

/// Run `amber eval ...`.
pub fn run(cmd: EvalCmd) -> Result<(), String> {
    match cmd {
        EvalCmd::Freq { horizons, seconds } => crate::cmd::bench::bench_mpc(&horizons, seconds, false),
        EvalCmd::Stability(a) => stability(&a),
        EvalCmd::Push(a) => crate::cmd::push::run(*a),
        EvalCmd::Robust(a) => crate::cmd::robust::run(*a),
        EvalCmd::Merge(a) => crate::cmd::robust::merge(a),
    }
}

fn stability(a: &StabilityArgs) -> Result<(), String> {
    let model = a.model.load_walking("eval")?;
    let gait = a.model.gait(a.gait.as_deref(), &model);
    let lib = GaitLibrary::load(&gait, &model).map_err(|e| format!("{}: {e}", gait.display()))?;
    let mut fig = Figure::new("Poincare eigenvalues: gaits (HZD controller) and the MPC + HZD closed loop", 1, 2);
    let circle: Vec<[f64; 2]> =
        (0..=128).map(|i| (i as f64) * std::f64::consts::TAU / 128.0).map(|t| [t.cos(), t.sin()]).collect();
    let mut unstable = false;
    println!("{:>6} {:>22} {:>26} {:>8}", "m/s", "gait max|eig| (HZD)", "MPC closed loop max|eig|", "verdict");
    for (col, title) in [(0, "gaits of the library"), (1, "MPC + HZD closed loop (nominal model)")] {
        let ax = fig.axes(0, col);
        ax.title = title.into();
        ax.xlabel = "Re".into();
        ax.ylabel = "Im".into();
        ax.equal_aspect = true;
        ax.polyline(&circle, "#999999", 1.0);
    }
    for (i, &v) in a.speeds.iter().enumerate() {
        let gait = lib.gait_for_speed(v).map_err(|e| e.to_string())?;
        let gait_eig: Vec<(f64, f64)> = gait
            .stability
            .as_ref()
            .map(|s| s.hzd.eigenvalues.iter().map(|e| (e[0], e[1])).collect())
            .unwrap_or_default();
        let gait_max = gait_eig.iter().map(|e| e.0.hypot(e.1)).fold(0.0, f64::max);
        let setup = MpcSetup {
            reference: ReferenceSetup::Hzd { library: lib.clone(), blend_steps: 0.0, foothold_gain: None },
            speed: v,
            start_walking: true,
            ..MpcSetup::heuristic(a.horizon)
        };
        setup.build(&model)?;
        let make = || setup.build(&model).expect("built once above").0;
        let x0 = gait.reference_with(&model, 0.0, 0, 0.0).x;
        eprintln!("analysing the closed loop at {v} m/s ...");
        let p = closed_loop_poincare(&model, &make, &x0, gait.step_duration, 8, 0.05);
        let (mpc_max, verdict) = match &p {
            Some(p) => (p.max_modulus, if p.max_modulus < 1.0 { "stable" } else { "UNSTABLE" }),
            None => (f64::NAN, "fell"),
        };
        unstable |= verdict != "stable";
        println!("{v:>6.2} {gait_max:>22.4} {mpc_max:>26.4} {verdict:>8}");
        let color = crate::plot::PALETTE[i % crate::plot::PALETTE.len()];
        let (gx, gy): (Vec<f64>, Vec<f64>) = gait_eig.iter().copied().unzip();
        let s = fig.axes(0, 0).line(&format!("{v} m/s"), &gx, &gy, Some(color));
        s.markers = true;
        s.width = 0.0;
        if let Some(p) = p {
            let (mx, my): (Vec<f64>, Vec<f64>) = p.eigenvalues.iter().copied().unzip();
            let s = fig.axes(0, 1).line(&format!("{v} m/s"), &mx, &my, Some(color));
            s.markers = true;
            s.width = 0.0;
        }
    }
    if let Some(dir) = a.plot.parent() {
        std::fs::create_dir_all(dir).map_err(|e| e.to_string())?;
    }
    std::fs::write(&a.plot, fig.to_svg()).map_err(|e| format!("{}: {e}", a.plot.display()))?;
    println!("wrote {}", a.plot.display());
    if unstable {
        return Err("a closed loop is not stable".into());
    }
    Ok(())
}
