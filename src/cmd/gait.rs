//! `amber gait show FILE [--speed V] [--plot out.svg]`: a library summary or one gait's details,
//! and an SVG of the gait: joint angles, rates, torques and stance force over a step (rebuilt
//! from the Bezier outputs, the samples marked) and a stick-figure strip over two steps.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use models::gait::{Gait, GaitLibrary};
use models::kinematics::forward_kinematics;
use models::{Model, NB};

use super::model::ModelArgs;
use crate::plot::Figure;

/// Gait library commands.
#[derive(Subcommand)]
pub enum GaitCmd {
    /// Summarise a gait library, or one gait (--speed), and plot it (--plot).
    Show(ShowArgs),
}

/// Arguments of `amber gait show`.
#[derive(Args)]
pub struct ShowArgs {
    /// Gait library.
    pub file: PathBuf,
    /// The gait of this speed (a blend of the two neighbours if it is not stored).
    #[arg(long)]
    pub speed: Option<f64>,
    /// Write an SVG of the gait (default: the gait nearest 0.5 m/s when --speed is not given).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// The torque limit the library was synthesized with (`amber synth --torque-limit`), N m: it is
    /// part of the model identity.
    #[arg(long)]
    pub torque_limit: Option<f64>,
    #[command(flatten)]
    pub model: ModelArgs,
}

/// Run `amber gait ...`.
pub fn run(cmd: GaitCmd) -> Result<(), String> {
    match cmd {
        GaitCmd::Show(a) => show(&a),
    }
}

fn show(a: &ShowArgs) -> Result<(), String> {
    let model = a.model.load()?;
    let model = match a.torque_limit {
        Some(t) => model.with_torque_limit(t),
        None => model,
    };
    let lib = GaitLibrary::load(&a.file, &model).map_err(|e| e.to_string())?;
    println!(
        "{}: format {} v{}, model {} ({}), {} gait(s), {} failure(s)\ngenerator: {}",
        a.file.display(),
        lib.format,
        lib.version,
        lib.model.name,
        lib.model.hash,
        lib.gaits.len(),
        lib.failures.len(),
        lib.generator
    );
    let gait = match a.speed {
        Some(v) => Some(lib.gait_for_speed(v).map_err(|e| e.to_string())?),
        None => {
            println!(
                "{:>6} {:>7} {:>7} {:>8} {:>13} {:>7} {:>6} {:>7} {:>9}",
                "m/s", "step m", "step s", "clear m", "peak Nm/limit", "CoT", "iter", "time s", "|eig|HZD"
            );
            for g in &lib.gaits {
                println!(
                    "{:>6.2} {:>7.3} {:>7.3} {:>8.3} {:>7.1}/{:<5.0} {:>7.3} {:>6} {:>7.3} {:>9}",
                    g.speed,
                    g.step_length,
                    g.step_duration,
                    clearance(&model, g),
                    g.peak_torque,
                    g.torque_limit,
                    g.cost_of_transport,
                    g.solver.iterations,
                    g.solver.time_s,
                    g.stability.as_ref().map(|s| format!("{:.4}", s.hzd.max_abs_eigenvalue)).unwrap_or("-".into())
                );
            }
            for f in &lib.failures {
                println!("{:>6.2} not synthesized ({}): {}", f.speed, f.status, f.message);
            }
            a.plot.as_ref().and_then(|_| lib.nearest(0.5).cloned())
        }
    };
    if let Some(g) = &gait {
        if a.speed.is_some() {
            details(&model, g);
        }
        if let Some(p) = &a.plot {
            let svg = models::with_nq!(model.nq(), N => {
                const NJ: usize = N - NB;
                plot_gait::<N, NJ, { 2 * N }, { NJ + 4 }>(&model, g)
            })
            .to_svg();
            std::fs::write(p, svg).map_err(|e| format!("{}: {e}", p.display()))?;
            println!("wrote {} (gait at {:.3} m/s)", p.display(), g.speed);
        }
    }
    Ok(())
}

/// Largest swing-foot height over the samples, m.
fn clearance(model: &Model, g: &Gait) -> f64 {
    let sw = 1 - g.stance_leg;
    models::with_nq!(model.nq(), N => g
        .samples
        .x
        .iter()
        .map(|x| {
            let q: [f64; N] = core::array::from_fn(|i| x[i]);
            forward_kinematics(model, &q).feet[sw][1] + q[1]
        })
        .fold(f64::NEG_INFINITY, f64::max))
}

fn details(model: &Model, g: &Gait) {
    println!("gait at {:.3} m/s", g.speed);
    println!(
        "  step length {:.4} m, step duration {:.4} s, stance leg {}",
        g.step_length, g.step_duration, g.stance_leg
    );
    println!(
        "  phase {} from {:.4} to {:.4} m; Bezier degree {}",
        g.phase.definition, g.phase.theta_minus, g.phase.theta_plus, g.bezier_degree
    );
    for (j, name) in g.outputs.iter().enumerate() {
        let c: Vec<String> = g.alpha[j].iter().map(|v| format!("{v:.4}")).collect();
        println!("  alpha {name:12} [{}]", c.join(", "));
    }
    println!(
        "  peak torque {:.2} of {:.0} N m, cost of transport {:.4}, {} = {:.4}, max swing height {:.3} m",
        g.peak_torque,
        g.torque_limit,
        g.cost_of_transport,
        g.objective,
        g.objective_value,
        clearance(model, g)
    );
    println!("  impact impulse ({:.3}, {:.3}) N s", g.impact_impulse[0], g.impact_impulse[1]);
    println!(
        "  solver: {} in {} iterations, {:.3} s, {} Hessian, {} N={}, max violation {:.1e}",
        g.solver.status,
        g.solver.iterations,
        g.solver.time_s,
        g.solver.hessian,
        g.solver.scheme,
        g.solver.intervals,
        g.solver.max_violation
    );
    match &g.stability {
        Some(s) => println!(
            "  Poincare: HZD max|eig| {:.4} ({}), zero dynamics {:.4}, HZD+PD max|eig| {}",
            s.hzd.max_abs_eigenvalue,
            if s.hzd.stable { "stable" } else { "UNSTABLE" },
            s.zero_dynamics_eigenvalue,
            s.joint_pd.as_ref().map(|p| format!("{:.4}", p.max_abs_eigenvalue)).unwrap_or("-".into())
        ),
        None => println!("  Poincare: not analysed"),
    }
}

/// The figure of one gait of a robot of `NQ` coordinates, `NJ` joints (the MPC's references,
/// eqs. 15-16, at the gait's sizes).
pub fn plot_gait<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    model: &Model,
    g: &Gait,
) -> Figure {
    let mut fig = Figure::new(
        &format!("HZD gait at {:.2} m/s (step {:.3} m, {:.3} s)", g.speed, g.step_length, g.step_duration),
        3,
        2,
    );
    fig.full_width_rows = vec![2];
    fig.row_scale = vec![1.0, 1.0, 1.3];
    let n = 200;
    let ts: Vec<f64> = (0..=n).map(|k| g.step_duration * k as f64 / n as f64).collect();
    let reference = |t: f64| g.reference_with_n::<NQ, NJ, NX, NU>(model, t, g.stance_leg, 0.0);
    let refs: Vec<_> = ts.iter().map(|&t| reference(t.min(g.step_duration * (1.0 - 1e-9)))).collect();
    let names: Vec<&str> = g.outputs.iter().map(String::as_str).collect();
    {
        let ax = fig.axes(0, 0);
        ax.title = "joint angles over a step (Bezier outputs; dots: collocation samples)".into();
        ax.xlabel = "t (s)".into();
        ax.ylabel = "rad".into();
        for j in 0..NJ {
            let y: Vec<f64> = refs.iter().map(|r| r.x[NB + j]).collect();
            ax.line(names[j], &ts, &y, None);
        }
        for j in 0..NJ {
            let y: Vec<f64> = g.samples.x.iter().map(|x| x[NB + j]).collect();
            let c = crate::plot::PALETTE[j].to_string();
            let s = ax.line("", &g.samples.t, &y, Some(&c));
            s.markers = true;
        }
    }
    {
        let ax = fig.axes(0, 1);
        ax.title = "joint rates".into();
        ax.xlabel = "t (s)".into();
        ax.ylabel = "rad/s".into();
        for j in 0..NJ {
            let y: Vec<f64> = refs.iter().map(|r| r.x[NQ + NB + j]).collect();
            ax.line(names[j], &ts, &y, None);
        }
    }
    {
        let ax = fig.axes(1, 0);
        ax.title = format!("torques (peak {:.1} of {:.0} N m)", g.peak_torque, g.torque_limit);
        ax.xlabel = "t (s)".into();
        ax.ylabel = "N m".into();
        for j in 0..NJ {
            let y: Vec<f64> = g.samples.tau.iter().map(|t| t[j]).collect();
            ax.line(names[j], &g.samples.t, &y, None);
        }
    }
    {
        let ax = fig.axes(1, 1);
        ax.title = "stance contact force".into();
        ax.xlabel = "t (s)".into();
        ax.ylabel = "N".into();
        let st = g.stance_leg;
        let fx: Vec<f64> = g.samples.lambda.iter().map(|l| l[2 * st]).collect();
        let fz: Vec<f64> = g.samples.lambda.iter().map(|l| l[2 * st + 1]).collect();
        ax.line("f_x", &g.samples.t, &fx, None);
        ax.line("f_z", &g.samples.t, &fz, None);
    }
    {
        let ax = fig.axes(2, 0);
        // Drawn at their true positions the figures of two steps pile up within half a metre;
        // each frame is shifted forward by `spread` (stated in the title), with the swing foot's
        // path over the frame's interval drawn at the same shift.
        let frames = 12;
        let span = 2.0 * g.step_duration;
        let dt = span / (frames - 1) as f64;
        let advance = 2.0 * g.step_length / (frames - 1) as f64;
        let spread = (0.45 - advance).max(0.0);
        ax.title = format!(
            "stick figures over two steps, every {:.3} s (blue: left leg, orange: right leg; frames drawn {spread:.2} m apart beyond their true advance of {advance:.3} m)",
            dt
        );
        ax.xlabel = "x (m), frames spread".into();
        ax.ylabel = "z (m)".into();
        ax.equal_aspect = true;
        let at = |t: f64| reference(t.min(span * (1.0 - 1e-9)));
        for k in 0..frames {
            let t = dt * k as f64;
            let shift = spread * k as f64;
            if k + 1 < frames {
                for f in 0..2 {
                    let path: Vec<[f64; 2]> = (0..=20)
                        .map(|j| at(t + dt * j as f64 / 20.0).feet_pos[f])
                        .map(|p| [p[0] + shift, p[1]])
                        .collect();
                    ax.polyline(&path, if f == 0 { "#9ecae1" } else { "#fdae6b" }, 1.0);
                }
            }
            let r = at(t);
            let mut q: [f64; NQ] = core::array::from_fn(|i| r.x[i]);
            q[0] += shift;
            crate::plot::stick_figure(ax, model, &q);
        }
        let x_end = 2.0 * g.step_length + spread * (frames - 1) as f64 + 0.3;
        ax.polyline(&[[-0.6 * g.step_length, 0.0], [x_end, 0.0]], "#000000", 1.0);
    }
    fig
}
