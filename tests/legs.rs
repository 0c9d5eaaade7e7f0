//! Robots of other leg lengths through the commands that take them today: the heron (three
//! joints per leg, `models/tests/heron.urdf`) and the compass (one): `amber model info`, `model
//! eval` (eqs. 14 and 16 with their Jacobians), `model mjcf` (checked in MuJoCo against D and h),
//! `amber settings`, `amber synth`, `amber stability`, `amber gait show`, `amber run` (the heron
//! walks in MuJoCo); the commands not built for a leg length refuse it with exit status 1, naming
//! what works.

use std::path::Path;
use std::process::{Command, Output};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn amber(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_amber")).args(args).current_dir(ROOT).output().expect("run amber")
}

fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn tmp() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("amber-legs-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

const HERON: &str = "models/tests/heron.urdf";
const COMPASS: &str = "models/tests/compass.urdf";

#[test]
fn model_info_eval_and_mjcf_take_any_leg_length() {
    let o = amber(&["model", "info", "--urdf", HERON]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("3 joints per leg; state in R^18, MPC input in R^10"), "{t}");
    assert!(t.contains("left_ankle") && t.contains("foot left_foot   on left_tarsus"), "{t}");

    // Eq. 16 at a state: xdot's joint rows are the commanded accelerations, A's top right is I.
    let o = amber(&[
        "model",
        "eval",
        "--urdf",
        HERON,
        "--q",
        "0,0.7,0.1,0.2,0.3,-0.1,-0.2,0.4,0.1",
        "--qd",
        "0.5,0,0,0,0,0,0,0,0",
        "--u",
        "1,2,3,4,5,6,0,140,0,0",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let xdot: Vec<f64> = v["xdot_eq16"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    assert_eq!(xdot.len(), 18);
    assert_eq!(&xdot[12..], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    assert_eq!(xdot[0], 0.5);
    let a = v["A"].as_array().unwrap();
    assert_eq!((a.len(), v["B"].as_array().unwrap()[0].as_array().unwrap().len()), (18, 10));
    assert_eq!(a[3][12].as_f64(), Some(1.0));
    assert_eq!(v["tau_eq14"].as_array().unwrap().len(), 6);
    // Wrong sizes are named.
    let o = amber(&["model", "eval", "--urdf", HERON, "--q", "0,0.7,0,0,0,0,0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("--q needs 9 numbers, got 7"), "{}", text(&o));

    let dir = tmp();
    for (urdf, name) in [(HERON, "heron"), (COMPASS, "compass")] {
        let out = dir.join(format!("{name}.xml"));
        let o = amber(&["model", "mjcf", "--urdf", urdf, "-o", out.to_str().unwrap()]);
        let t = text(&o);
        assert!(o.status.success(), "{t}");
        assert!(t.contains("agree with the model to"), "{t}");
        assert!(out.is_file());
        let o = amber(&["settings", "--urdf", urdf, "-o", dir.join(format!("{name}.json")).to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
    }
}

#[test]
fn amber_run_walks_the_heron_in_mujoco_and_refuses_a_leg_length_it_is_not_built_for() {
    let dir = tmp();
    let mjcf = dir.join("heron-run.xml");
    assert!(amber(&["model", "mjcf", "--urdf", HERON, "-o", mjcf.to_str().unwrap()]).status.success());
    let summary = dir.join("heron-run.json");
    let o = amber(&[
        "run",
        "--urdf",
        HERON,
        "--mjcf",
        mjcf.to_str().unwrap(),
        "--gait",
        "models/tests/heron-gaits.json",
        "--speed",
        "0.5",
        "--stand-time",
        "1",
        "--duration",
        "6",
        "--summary-json",
        summary.to_str().unwrap(),
    ]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(0), "{t}");
    assert!(t.contains("amber run: heron") && t.contains("walked as asked"), "{t}");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    // 5 s of walking at 0.5 m/s after 1 s standing: MuJoCo's truth, 20 % margin.
    let distance = v["distance_m"].as_f64().unwrap();
    assert!((2.0..3.0).contains(&distance), "walked {distance} m: {v}");
    assert_eq!(v["mpc_failures"], 0, "{v}");
    // One joint per leg is not compiled into `amber run` or `amber demo`.
    let o = amber(&["run", "--urdf", COMPASS, "--duration", "1"]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("amber run is built for 2 or 3 joints per leg; compass has 1"), "{t}");
    assert!(t.contains("Driver::with_sizes"), "{t}");
    let o = amber(&["demo", "--urdf", COMPASS, "--out", dir.join("demo").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("amber demo is built for 2 or 3 joints per leg; compass has 1"), "{}", text(&o));
    assert!(Path::new(ROOT).join(HERON).is_file());
}

#[test]
fn synth_stability_and_gait_show_take_a_robot_of_three_joints_per_leg() {
    let dir = tmp();
    let lib = dir.join("heron.json");
    let o = amber(&["synth", "--urdf", HERON, "--speeds", "0.5", "-o", lib.to_str().unwrap()]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("wrote 1 gait(s)"), "{t}");
    let o = amber(&["stability", "--urdf", HERON, lib.to_str().unwrap()]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("0.50 m/s  STABLE") && t.contains("verdict: all 1 gaits stable"), "{t}");
    let o = amber(&["gait", "show", "--urdf", HERON, lib.to_str().unwrap(), "--speed", "0.5"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("alpha left_ankle") && t.contains("alpha right_ankle"), "{t}");
    // The library is the heron's: AMBER-3M refuses it.
    let o = amber(&["stability", lib.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("re-synthesize"), "{}", text(&o));
}
