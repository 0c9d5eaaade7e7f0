//! Independent oracle: the whole-body dynamics of `models` against Pinocchio.
//!
//! The test draws random states (seeded, deterministic), computes every quantity with `models`,
//! hands the same states to `pinocchio_oracle.py` (Pinocchio built from the same URDF with a planar
//! floating base PX-PZ-RY, rotor inertia read from the URDF transmissions and added explicitly) by a
//! JSON file in a temporary directory, and compares. Quantities: total mass, reflected rotor
//! inertia, D (CRBA), h (RNEA), foot positions, contact Jacobians, eq. 16, eq. 14 (torques and the
//! full acceleration), the impact map of each foot (eqs. 6-8) and the centre of mass.
//!
//! Interpreter: `<workspace>/target/venv/bin/python`, or `$AMBER_PYTHON`. When it or Pinocchio is
//! missing the test fails (run `make test`, which installs it) unless `AMBER_SKIP_ORACLES=1`.
//! Run with `-- --nocapture` to see the worst error of each quantity.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use models::dynamics::{base_acceleration, bias_forces, joint_torques_of, mass_matrix};
use models::impact::impact_map;
use models::kinematics::{center_of_mass, contact_jacobian, foot_position, forward_kinematics, forward_velocities};
use models::{Model, NJ};
use serde_json::{json, Value};

/// Number of random states.
const N_STATES: usize = 256;
/// Relative tolerance, norm-wise per quantity: max|a - b| / max(1, max|b|), b = Pinocchio.
const TOL: f64 = 1e-9;
/// The oracle must answer within this time.
const ORACLE_TIMEOUT: Duration = Duration::from_secs(300);
/// Our coordinate order q[3..7] as the brief defines it.
const JOINT_ORDER: [&str; NJ] = ["left_hip", "left_knee", "right_hip", "right_knee"];
const FOOT_ORDER: [&str; 2] = ["left_foot", "right_foot"];

/// One random sample: state (q, qd) and MPC input (`qdd_j`, lambda), for `N` coordinates.
struct Sample<const N: usize, const NJ: usize> {
    q: [f64; N],
    qd: [f64; N],
    qdd_j: [f64; NJ],
    lambda: [f64; 4],
}

fn samples<const N: usize, const NJ: usize>(model: &Model) -> Vec<Sample<N, NJ>> {
    let mut rng = models::sampling::Rng::new(0x0A3B_E320_2400_0001);
    (0..N_STATES)
        .map(|_| {
            let mut q = [0.0; N];
            q[0] = rng.range(-10.0, 10.0); // base x
            q[1] = rng.range(-10.0, 10.0); // base z
            q[2] = rng.range(-0.6, 0.6); // pitch
            for (j, jt) in model.joints.iter().enumerate() {
                q[3 + j] = rng.range(jt.lower, jt.upper);
            }
            let qd = core::array::from_fn(|_| rng.range(-4.0, 4.0));
            let qdd_j = core::array::from_fn(|_| rng.range(-30.0, 30.0));
            let lambda = core::array::from_fn(|_| rng.range(-200.0, 200.0));
            Sample { q, qd, qdd_j, lambda }
        })
        .collect()
}

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The interpreter, or `None` (with the reason) when it or Pinocchio is missing.
fn find_python() -> Result<PathBuf, String> {
    let python = match std::env::var_os("AMBER_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => workspace_root().join("target/venv/bin/python"),
    };
    if !python.exists() {
        return Err(format!("Python interpreter {} does not exist", python.display()));
    }
    let probe = Command::new(&python)
        .args(["-c", "import numpy, pinocchio; print(pinocchio.__version__)"])
        .output()
        .map_err(|e| format!("cannot run {}: {e}", python.display()))?;
    if !probe.status.success() {
        return Err(format!(
            "{} cannot import pinocchio/numpy: {}",
            python.display(),
            String::from_utf8_lossy(&probe.stderr).trim().lines().last().unwrap_or("")
        ));
    }
    Ok(python)
}

/// A fresh temporary directory, removed on drop unless the test failed.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> TempDir {
        let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        let dir = std::env::temp_dir().join(format!("amber-pinocchio-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("create temporary directory");
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("oracle data kept in {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// Run the oracle script on `input` and return its parsed output.
fn run_oracle(python: &Path, dir: &TempDir, input: &Value) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/pinocchio_oracle.py");
    let in_path = dir.0.join("states.json");
    let out_path = dir.0.join("pinocchio.json");
    std::fs::write(&in_path, serde_json::to_vec(input).expect("serialize states")).expect("write states");
    let mut child = Command::new(python)
        .arg(&script)
        .arg(&in_path)
        .arg(&out_path)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {} {}: {e}", python.display(), script.display()));
    let start = Instant::now();
    loop {
        match child.try_wait().expect("wait for the oracle") {
            Some(_) => break,
            None if start.elapsed() > ORACLE_TIMEOUT => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the Pinocchio oracle did not finish within {ORACLE_TIMEOUT:?}");
            }
            None => std::thread::sleep(Duration::from_millis(10)),
        }
    }
    let out = child.wait_with_output().expect("collect the oracle's output");
    assert!(
        out.status.success(),
        "the Pinocchio oracle failed ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&out_path).expect("read the oracle's results");
    serde_json::from_str(&text).expect("the oracle's results are valid JSON")
}

/// Flatten a JSON number or (nested) array of numbers.
fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Number(n) => vec![n.as_f64().expect("finite number")],
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        other => panic!("expected numbers, found {other}"),
    }
}

/// Worst relative error of one quantity over all states.
struct Worst {
    name: &'static str,
    err: f64,
    state: usize,
}

impl Worst {
    fn new(name: &'static str) -> Worst {
        Worst { name, err: 0.0, state: 0 }
    }
    /// Record `ours` against the oracle `theirs` for state `s`.
    fn add(&mut self, s: usize, ours: &[f64], theirs: &[f64]) {
        assert_eq!(ours.len(), theirs.len(), "{}: length mismatch", self.name);
        let scale = theirs.iter().fold(1.0_f64, |m, b| m.max(b.abs()));
        let diff = ours.iter().zip(theirs).fold(0.0_f64, |m, (a, b)| m.max((a - b).abs()));
        // NaN anywhere must fail, not compare as small.
        let err = if ours.iter().chain(theirs).all(|v| v.is_finite()) { diff / scale } else { f64::INFINITY };
        if err > self.err {
            self.err = err;
            self.state = s;
        }
    }
}

/// The interpreter with Pinocchio, or `None` when the oracles are skipped (`AMBER_SKIP_ORACLES=1`).
fn oracle_python() -> Option<PathBuf> {
    match find_python() {
        Ok(p) => Some(p),
        Err(why) => {
            if std::env::var("AMBER_SKIP_ORACLES").as_deref() == Ok("1") {
                // Straight to stderr, past libtest's capture, so the skip is never silent.
                let _ = writeln!(std::io::stderr(), "NOTICE: Pinocchio oracle skipped (AMBER_SKIP_ORACLES=1): {why}");
                return None;
            }
            panic!(
                "Pinocchio oracle unavailable: {why}.\nRun `make test` (which installs the Python \
                 virtualenv with Pinocchio at target/venv), or point AMBER_PYTHON at an interpreter \
                 with `pin` and `numpy` installed; set AMBER_SKIP_ORACLES=1 to skip this oracle."
            );
        }
    }
}

#[test]
fn pinocchio_oracle_agrees() {
    let Some(python) = oracle_python() else { return };
    let model = Model::amber3m();
    let joint_names: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
    let foot_names: Vec<&str> = model.feet.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(joint_names, JOINT_ORDER, "models' joint order is not q = (x, z, pitch, lh, lk, rh, rk)");
    assert_eq!(foot_names, FOOT_ORDER, "models' foot order is not (left, right)");
    agrees::<7, NJ>(&python, &model, &Path::new(env!("CARGO_MANIFEST_DIR")).join("amber3m.urdf"));
}

/// The same oracle for the test robots of one and three joints per leg (the algorithms are generic
/// over the leg length; Pinocchio builds each from its URDF alone).
#[test]
fn pinocchio_oracle_agrees_for_one_and_three_joints_per_leg() {
    let Some(python) = oracle_python() else { return };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests");
    let heron = Model::from_urdf_file(dir.join("heron.urdf")).expect("heron.urdf");
    agrees::<9, 6>(&python, &heron, &dir.join("heron.urdf"));
    let compass = Model::from_urdf_file(dir.join("compass.urdf")).expect("compass.urdf");
    agrees::<5, 2>(&python, &compass, &dir.join("compass.urdf"));
}

/// `models` against Pinocchio on `N_STATES` random states of `model` (loaded from `urdf`).
fn agrees<const N: usize, const NJ: usize>(python: &Path, model: &Model, urdf: &Path) {
    let t_start = Instant::now();
    assert_eq!(model.nq(), N);
    let joint_names: Vec<&str> = model.joints.iter().map(|j| j.name.as_str()).collect();
    let foot_names: Vec<&str> = model.feet.iter().map(|f| f.name.as_str()).collect();
    let samples = samples::<N, NJ>(model);
    let states: Vec<Value> = samples
        .iter()
        .map(|s| json!({ "q": &s.q[..], "qd": &s.qd[..], "qdd_j": &s.qdd_j[..], "lambda": &s.lambda[..] }))
        .collect();
    let input = json!({
        "urdf": urdf,
        "joint_names": joint_names,
        "foot_names": foot_names,
        "states": states,
    });
    let dir = TempDir::new();
    let t_oracle = Instant::now();
    let oracle = run_oracle(python, &dir, &input);
    let oracle_time = t_oracle.elapsed();
    let results = oracle["results"].as_array().expect("results array");
    assert_eq!(results.len(), N_STATES, "the oracle answered for {} of {N_STATES} states", results.len());

    let mut total_mass = Worst::new("total mass");
    total_mass.add(0, &[model.total_mass()], &flat(&oracle["total_mass"]));
    let mut armature = Worst::new("rotor inertia N^2 I");
    let ours_arm: Vec<f64> = (0..NJ).map(|j| model.armature(j)).collect();
    armature.add(0, &ours_arm, &flat(&oracle["armature"]));

    let names = [
        "D (mass matrix)",
        "h (bias forces)",
        "foot positions",
        "contact Jacobian",
        "eq. 16 xdot",
        "eq. 14 tau",
        "eq. 14 qdd",
        "impact qd+ (foot 0)",
        "impact F (foot 0)",
        "impact qd+ (foot 1)",
        "impact F (foot 1)",
        "centre of mass",
    ];
    let mut worst: Vec<Worst> = names.iter().map(|n| Worst::new(n)).collect();
    let t_rust = Instant::now();
    for (s, (sample, r)) in samples.iter().zip(results).enumerate() {
        let (q, qd) = (&sample.q, &sample.qd);
        let kin = forward_kinematics(model, q);
        let d = mass_matrix(model, q);
        worst[0].add(s, d.as_flattened(), &flat(&r["D"]));
        worst[1].add(s, &bias_forces(model, q, qd), &flat(&r["h"]));
        let feet = [foot_position(&kin, 0), foot_position(&kin, 1)];
        worst[2].add(s, feet.as_flattened(), &flat(&r["feet"]));
        worst[3].add(s, contact_jacobian(model, &kin).as_flattened(), &flat(&r["J"]));
        let qdd_b = base_acceleration(model, &kin, qd, &sample.qdd_j, &sample.lambda);
        let xdot: Vec<f64> = qd.iter().chain(&qdd_b).chain(&sample.qdd_j).copied().collect();
        worst[4].add(s, &xdot, &flat(&r["xdot"]));
        let vel = forward_velocities(model, &kin, qd);
        let (tau, qdd, _) = joint_torques_of(model, &kin, &vel, qd, &sample.qdd_j, &sample.lambda);
        worst[5].add(s, &tau, &flat(&r["tau"]));
        worst[6].add(s, &qdd, &flat(&r["qdd"]));
        for foot in 0..2 {
            let imp = impact_map(model, q, qd, foot)
                .unwrap_or_else(|| panic!("state {s}: models' impact map of foot {foot} found a singular KKT system"));
            worst[7 + 2 * foot].add(s, &imp.qd_plus, &flat(&r["impact"][foot]["qd_plus"]));
            worst[8 + 2 * foot].add(s, &imp.impulse, &flat(&r["impact"][foot]["impulse"]));
        }
        worst[11].add(s, &center_of_mass(model, &kin), &flat(&r["com"]));
    }
    let rust_time = t_rust.elapsed();

    println!(
        "{}: Pinocchio {} oracle, {N_STATES} states (coordinate map {}), self-check {}",
        model.name,
        oracle["pinocchio_version"].as_str().unwrap_or("?"),
        oracle["coordinate_map"],
        oracle["self_check"]
    );
    println!("{:<22} {:>12}  worst state", "quantity", "rel. error");
    let all: Vec<&Worst> = [&total_mass, &armature].into_iter().chain(worst.iter()).collect();
    for w in &all {
        println!("{:<22} {:>12.3e}  {}", w.name, w.err, w.state);
    }
    println!(
        "oracle (Python) {:.3} s, models {:.3} ms, total {:.3} s",
        oracle_time.as_secs_f64(),
        rust_time.as_secs_f64() * 1e3,
        t_start.elapsed().as_secs_f64()
    );

    let bad: Vec<String> = all
        .iter()
        .filter(|w| w.err.is_nan() || w.err >= TOL)
        .map(|w| format!("{}: {:.3e} at state {}", w.name, w.err, w.state))
        .collect();
    assert!(bad.is_empty(), "{}: models disagrees with Pinocchio beyond {TOL:e}:\n  {}", model.name, bad.join("\n  "));
}
