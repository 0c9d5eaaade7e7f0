//! `amber model info|eval`.

use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use models::{derivatives, dynamics, impact, kinematics, Model, NQ};

/// Inspect and evaluate the robot model.
#[derive(Subcommand)]
pub enum ModelCmd {
    /// Print the model: links, masses, total mass and leg fraction, limits, rotor inertia.
    Info(InfoArgs),
    /// Write the robot's MuJoCo model (MJCF) made from its URDF, checked against the model's
    /// D(q) and h(q, qd) in MuJoCo before it is written (models/src/mjcf.rs documents what it holds).
    Mjcf(MjcfArgs),
    /// Evaluate D, h, foot positions, contact Jacobians (and eq. 16, eq. 14, the impact maps when
    /// --u is given) at one state, as JSON on stdout.
    Eval(EvalArgs),
}

/// Which robot: one argument struct shared by every command that needs the model.
///
/// The model comes from `--urdf FILE`, or from a shipped robot by `--model NAME` (`amber3m`,
/// the default, or `rabbit`: `models/NAME.urdf`). The robot's other files follow from it unless
/// given: its MJCF (`models/NAME.xml` for a shipped robot, `FILE.xml` beside `FILE.urdf`) and its
/// gait library (`gaits/NAME.json`, NAME = the URDF's robot name). A gait library whose model hash
/// is not this model's is refused (exit status 1).
#[derive(Args, Clone, Debug, Default)]
pub struct ModelArgs {
    /// Robot description (URDF); default: the shipped robot of --model.
    #[arg(long, conflicts_with = "model")]
    pub urdf: Option<PathBuf>,
    /// A shipped robot by name: amber3m (default) or rabbit.
    #[arg(long = "model", value_name = "NAME")]
    pub model: Option<String>,
    /// Leave out the reflected rotor inertia.
    #[arg(long)]
    pub no_rotor_inertia: bool,
    /// The robot's settings (JSON; any subset of the fields `amber settings` writes, the others
    /// scaled from AMBER-3M's to the robot).
    #[arg(long, value_name = "FILE")]
    pub settings: Option<PathBuf>,
}

/// The leg lengths (joints per leg) `amber run` compiles the driver's loop for: each costs the
/// build the MPC, the driver and the simulated robot once more; the library takes every length.
pub const RUNNING_JOINTS_PER_LEG: [usize; 2] = [2, 3];

/// `$f::<NQ, NJ, NX, NU, NA, NS>(args)` at the sizes of `$model`'s leg length, one of
/// [`RUNNING_JOINTS_PER_LEG`] (a model from [`ModelArgs::load_running`]).
#[macro_export]
macro_rules! with_running_sizes {
    ($model:expr, $f:ident($($arg:expr),* $(,)?)) => {
        match $model.joints_per_leg() {
            2 => $f::<7, 4, 14, 8, 5, 10>($($arg),*),
            3 => $f::<9, 6, 18, 10, 7, 14>($($arg),*),
            n => unreachable!("{n} joints per leg: load_running refuses it"),
        }
    };
}

/// Where the shipped robots' files are (this workspace's `models/`).
pub const MODELS_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/models");

impl ModelArgs {
    /// Load the model these arguments name.
    pub fn load(&self) -> Result<Model, String> {
        let m = match (&self.urdf, &self.model) {
            (Some(p), _) => Model::from_urdf_file(p).map_err(|e| e.to_string())?,
            (None, Some(name)) => Model::shipped(name).map_err(|e| format!("--model {name}: {e}"))?,
            (None, None) => Model::amber3m(),
        };
        Ok(m.with_rotor_inertia(!self.no_rotor_inertia))
    }

    /// Load the model for a command that walks it (the MPC, the driver, the simulated robot):
    /// those are built for two joints per leg today, so another leg length is refused here,
    /// naming what works for it.
    pub fn load_walking(&self, command: &str) -> Result<Model, String> {
        let m = self.load()?;
        m.require_nq(NQ, &format!("amber {command} (the driver's loop)")).map_err(|e| {
            format!(
                "{e}. For this robot today: amber model info / eval / mjcf, amber settings, amber synth, \
                 amber stability, amber gait show; its MPC from Python (amber.Mpc, two or three joints per \
                 leg) or Rust (mpc_runtime::MpcSetup::build_n)"
            )
        })?;
        Ok(m)
    }

    /// Load the model for a command that runs a robot through the driver's loop (`amber run`):
    /// the leg lengths this binary compiles the loop for ([`RUNNING_JOINTS_PER_LEG`],
    /// [`with_running_sizes!`]); another is refused here, naming what works for it.
    pub fn load_running(&self, command: &str) -> Result<Model, String> {
        let m = self.load()?;
        if RUNNING_JOINTS_PER_LEG.contains(&m.joints_per_leg()) {
            Ok(m)
        } else {
            Err(format!(
                "amber {command} is built for {} joints per leg; {} has {} (the Rust API takes every leg length:                  hw_driver::driver::Driver::with_sizes with mpc_runtime::MpcSetup::build_n)",
                RUNNING_JOINTS_PER_LEG.map(|n| n.to_string()).join(" or "),
                m.name,
                m.joints_per_leg()
            ))
        }
    }

    /// The robot's settings: scaled from AMBER-3M's to `model`, with the fields of `--settings`.
    pub fn settings(&self, model: &Model) -> Result<models::robot_settings::RobotSettings, String> {
        models::robot_settings::RobotSettings::load(model, self.settings.as_deref())
    }

    /// The robot's MJCF: `given` (a command's `--mjcf`), else `models/NAME.xml` of a shipped
    /// robot, else the `.xml` beside the `--urdf` file; an error naming `amber model mjcf` when
    /// there is none.
    pub fn mjcf(&self, given: Option<&Path>) -> Result<PathBuf, String> {
        if let Some(p) = given {
            return Ok(p.to_path_buf());
        }
        let p = match &self.urdf {
            Some(u) => u.with_extension("xml"),
            None => Path::new(MODELS_DIR).join(format!("{}.xml", self.model.as_deref().unwrap_or("amber3m"))),
        };
        if p.is_file() {
            Ok(p)
        } else {
            let urdf = self.urdf.as_ref().map(|u| u.display().to_string()).unwrap_or_default();
            Err(format!(
                "no MJCF for this robot ({} does not exist): make one with `amber model mjcf --urdf {urdf} -o {}` or give --mjcf",
                p.display(),
                p.display()
            ))
        }
    }

    /// The MuJoCo configuration of the robot's MJCF ([`ModelArgs::mjcf`]), its armature switched
    /// off with `--no-rotor-inertia` as the model's is.
    /// Its joints and feet are named as in the model's URDF.
    pub fn mujoco_config(&self, given: Option<&Path>, model: &Model) -> Result<hw_driver::MujocoConfig, String> {
        let mut cfg = hw_driver::MujocoConfig::for_model(self.mjcf(given)?, model);
        if self.no_rotor_inertia {
            cfg.armature = Some([0.0; models::NJ]);
        }
        Ok(cfg)
    }

    /// The robot's gait library: `given` (a command's `--gait`), else `gaits/NAME.json` with the
    /// model's name.
    pub fn gait(&self, given: Option<&Path>, model: &Model) -> PathBuf {
        given.map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from(format!("gaits/{}.json", model.name)))
    }

    /// These arguments as a command line (for child processes).
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(u) = &self.urdf {
            a.extend(["--urdf".into(), u.display().to_string()]);
        }
        if let Some(m) = &self.model {
            a.extend(["--model".into(), m.clone()]);
        }
        if self.no_rotor_inertia {
            a.push("--no-rotor-inertia".into());
        }
        if let Some(s) = &self.settings {
            a.extend(["--settings".into(), s.display().to_string()]);
        }
        a
    }
}

/// Arguments of `model mjcf`.
#[derive(Args)]
pub struct MjcfArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Output MJCF file.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// Arguments of `model info`.
#[derive(Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Arguments of `model eval`.
#[derive(Args)]
pub struct EvalArgs {
    #[command(flatten)]
    pub model: ModelArgs,
    /// Configuration q = (x, z, pitch, the joints of leg 0 from the hip down, then leg 1's; for
    /// AMBER-3M hip0, knee0, hip1, knee1), comma-separated.
    #[arg(long, allow_hyphen_values = true)]
    pub q: String,
    /// Velocity qdot (as many numbers as q), comma-separated; default zero.
    #[arg(long, allow_hyphen_values = true)]
    pub qd: Option<String>,
    /// MPC input u = (joint accelerations (one per joint), contact forces fx0, fz0, fx1, fz1),
    /// comma-separated.
    #[arg(long, allow_hyphen_values = true)]
    pub u: Option<String>,
}

/// Largest magnitude of a number given to `model eval` (SI units).
pub const MAX_VALUE: f64 = 1e6;

/// Parse exactly `N` comma-separated finite numbers, each within +-[`MAX_VALUE`].
pub fn parse_vec<const N: usize>(name: &str, s: &str) -> Result<[f64; N], String> {
    let v = parse_numbers(name, s, N)?;
    Ok(core::array::from_fn(|i| v[i]))
}

/// Parse exactly `n` comma-separated finite numbers, each within +-[`MAX_VALUE`].
pub fn parse_numbers(name: &str, s: &str, n: usize) -> Result<Vec<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|_| format!("--{name}: '{}' is not a number", t.trim())))
        .collect::<Result<_, _>>()?;
    if v.len() != n {
        return Err(format!("--{name} needs {n} numbers, got {}", v.len()));
    }
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        return Err(format!("--{name}: {bad} is not finite"));
    }
    // Angles, rates, accelerations and forces of a robot: beyond this the dynamics overflow.
    if let Some(bad) = v.iter().find(|x| x.abs() > MAX_VALUE) {
        return Err(format!("--{name}: {bad} is beyond the limit of +-{MAX_VALUE:e}"));
    }
    Ok(v)
}

/// Run `amber model ...`.
pub fn run(cmd: ModelCmd) -> Result<(), String> {
    match cmd {
        ModelCmd::Info(a) => info(&a),
        ModelCmd::Eval(a) => eval(&a),
        ModelCmd::Mjcf(a) => write_mjcf(&a),
    }
}

fn info(a: &InfoArgs) -> Result<(), String> {
    let m = a.model.load()?;
    if a.json {
        let v = serde_json::json!({
            "model": &m,
            "identity": m.identity(),
            "total_mass": m.total_mass(),
            "leg_mass": m.leg_mass(),
            "leg_fraction": m.leg_mass() / m.total_mass(),
        });
        println!("{}", serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?);
        return Ok(());
    }
    let id = m.identity();
    println!("robot {}  (model hash {})", m.name, id.hash);
    let names: Vec<&str> = m.joints.iter().map(|j| j.name.as_str()).collect();
    println!(
        "coordinates q = (x, z, pitch, {}); {} joints per leg; state in R^{}, MPC input in R^{}",
        names.join(", "),
        m.joints_per_leg(),
        2 * m.nq(),
        m.nj() + 4
    );
    println!();
    println!(
        "{:<12} {:>9} {:>10} {:>10} {:>11} {:>11}",
        "link", "mass kg", "com x m", "com z m", "Iyy kg m2", "parent"
    );
    for l in &m.links {
        let parent = l.parent.map(|p| m.links[p].name.as_str()).unwrap_or("(base)");
        println!(
            "{:<12} {:>9.5} {:>10.6} {:>10.6} {:>11.9} {:>11}",
            l.name, l.mass, l.com[0], l.com[1], l.inertia, parent
        );
    }
    println!();
    println!(
        "total mass {:.5} kg, legs {:.5} kg ({:.1} %)",
        m.total_mass(),
        m.leg_mass(),
        100.0 * m.leg_mass() / m.total_mass()
    );
    println!();
    println!(
        "{:<11} {:>15} {:>10} {:>10} {:>8} {:>10} {:>14}",
        "joint", "range rad", "speed r/s", "torque Nm", "gear", "rotor kgm2", "reflected kgm2"
    );
    for (j, jt) in m.joints.iter().enumerate() {
        println!(
            "{:<11} {:>7.3}..{:<6.3} {:>10.2} {:>10.1} {:>8.4} {:>10.2e} {:>14.7}{}",
            jt.name,
            jt.lower,
            jt.upper,
            jt.velocity_limit,
            jt.torque_limit,
            jt.gear_ratio,
            jt.rotor_inertia,
            jt.reflected_inertia(),
            if m.armature(j) == 0.0 { "  (off)" } else { "" }
        );
    }
    println!();
    for f in &m.feet {
        println!("foot {:<11} on {:<11} at ({:.4}, {:.4}) m", f.name, m.links[f.link].name, f.offset[0], f.offset[1]);
    }
    println!("leg length hip-foot {:.4} m, gravity {} m/s^2", m.leg_length(0), m.gravity);
    Ok(())
}

fn write_mjcf(a: &MjcfArgs) -> Result<(), String> {
    let m = a.model.load()?;
    models::files::check_output(&a.output)?;
    let text = models::mjcf::mjcf(&m);
    // Checked in MuJoCo from a temporary file beside the output before the output is replaced.
    let tmp = a.output.with_extension(format!("check.{}.xml", std::process::id()));
    models::files::write_atomic(&tmp, text.as_bytes())?;
    let cfg = hw_driver::MujocoConfig::for_model(&tmp, &m);
    let check = hw_driver::backends::consistency::check_mjcf(&cfg, &m).map_err(|e| e.to_string());
    let _ = std::fs::remove_file(&tmp);
    let report = check?;
    models::files::write_atomic(&a.output, text.as_bytes())?;
    println!("wrote {} ({} of {}); {report}", a.output.display(), m.name, m.identity().hash);
    Ok(())
}

fn rows<const R: usize, const C: usize>(a: &[[f64; C]; R]) -> Vec<Vec<f64>> {
    a.iter().map(|r| r.to_vec()).collect()
}

fn eval(a: &EvalArgs) -> Result<(), String> {
    let m = a.model.load()?;
    let out = models::with_nq!(m.nq(), N => { const NJ: usize = N - models::NB; eval_of::<N, NJ>(a, &m)? });
    println!("{}", serde_json::to_string_pretty(&out).map_err(|e| e.to_string())?);
    Ok(())
}

/// `model eval` for a robot of `N` coordinates and `NJ` joints.
fn eval_of<const N: usize, const NJ: usize>(a: &EvalArgs, m: &Model) -> Result<serde_json::Value, String> {
    let q: [f64; N] = parse_vec("q", &a.q)?;
    let qd: [f64; N] = match &a.qd {
        Some(s) => parse_vec("qd", s)?,
        None => [0.0; N],
    };
    let kin = kinematics::forward_kinematics(m, &q);
    let d = dynamics::crba(m, &kin);
    let h = dynamics::bias_forces(m, &q, &qd);
    let jc = kinematics::contact_jacobian(m, &kin);
    let feet: Vec<[f64; 2]> = (0..2).map(|f| kinematics::foot_position(&kin, f)).collect();
    let mut out = serde_json::json!({
        "identity": m.identity(),
        "q": q.to_vec(), "qd": qd.to_vec(),
        "D": rows(&d),
        "h": h.to_vec(),
        "gravity_forces": dynamics::gravity_forces(m, &q).to_vec(),
        "feet": feet,
        "Jc": rows(&jc),
        "Jc_dot_qd": kinematics::contact_jacobian_dot_times_v(m, &kin, &qd),
        "com": kinematics::center_of_mass(m, &kin),
        "kinetic_energy": dynamics::kinetic_energy(m, &q, &qd),
        "potential_energy": dynamics::potential_energy(m, &q),
    });
    if let Some(s) = &a.u {
        let u = parse_numbers("u", s, NJ + 4)?;
        let qdd_j: [f64; NJ] = core::array::from_fn(|i| u[i]);
        let lambda: [f64; 4] = core::array::from_fn(|i| u[NJ + i]);
        let vel = kinematics::forward_velocities(m, &kin, &qd);
        let (tau, qdd, _) = dynamics::joint_torques_of(m, &kin, &vel, &qd, &qdd_j, &lambda);
        let (f, jx, ju) = derivatives::linearize_eq16(m, &q, &qd, &qdd_j, &lambda);
        let jx: Vec<Vec<f64>> = (0..jx.nrows()).map(|r| jx.row(r).iter().copied().collect()).collect();
        let ju: Vec<Vec<f64>> = (0..ju.nrows()).map(|r| ju.row(r).iter().copied().collect()).collect();
        let f = f.as_slice().to_vec();
        out["u"] = serde_json::json!(u);
        out["xdot_eq16"] = serde_json::json!(f);
        out["A"] = serde_json::json!(jx);
        out["B"] = serde_json::json!(ju);
        out["tau_eq14"] = serde_json::json!(tau.to_vec());
        out["qdd"] = serde_json::json!(qdd.to_vec());
    }
    let impacts: Vec<serde_json::Value> = (0..2)
        .map(|f| match impact::impact_map(m, &q, &qd, f) {
            Some(i) => serde_json::json!({"foot": f, "qd_plus": i.qd_plus.to_vec(), "impulse": i.impulse}),
            None => serde_json::json!({"foot": f, "error": "singular impact system"}),
        })
        .collect();
    out["impact"] = serde_json::json!(impacts);
    Ok(out)
}
