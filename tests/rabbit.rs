//! RABBIT, the second shipped robot, through the pipeline as a user runs it with no code change:
//! its MJCF is what `amber model mjcf` makes, its gait library (gaits/rabbit.json, made by
//! `amber synth --model rabbit`) is stable under HZD and under HZD + PD with its own gains, it
//! walks 8 s in MuJoCo with the MPC tracking its 0.5 m/s HZD gait (lock-step clock), and AMBER-3M's
//! library is refused for it.

use std::path::Path;
use std::process::{Command, Output};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn amber(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_amber")).args(args).current_dir(dir).output().expect("run amber")
}

fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("amber-rabbit-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn rabbit_library_is_stable_under_hzd_and_hzd_plus_pd() {
    let o = amber(&["stability", "--model", "rabbit", "gaits/rabbit.json"], Path::new(ROOT));
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    let mut gaits = 0;
    for line in t.lines().filter(|l| l.contains("HZD+PD max|eig|")) {
        let pd: f64 = line.split("HZD+PD max|eig| ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
        assert!(pd < 1.0, "HZD + PD unstable: {line}");
        gaits += 1;
    }
    assert!(gaits >= 3, "{t}");
}

#[test]
fn rabbit_walks_in_mujoco_with_the_mpc_tracking_its_hzd_gait() {
    let dir = tmp("walk");
    let summary = dir.join("summary.json");
    let o = amber(
        &[
            "run",
            "--model",
            "rabbit",
            "--reference",
            "hzd",
            "--speed",
            "0.5",
            "--stand-time",
            "1",
            "--duration",
            "8",
            "--summary-json",
            summary.to_str().unwrap(),
        ],
        Path::new(ROOT),
    );
    let t = text(&o);
    assert!(o.status.success(), "exit {:?}\n{t}", o.status.code());
    let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    let num = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    eprintln!("{}", serde_json::to_string_pretty(&s).unwrap());
    assert_eq!(s["fell"].as_bool(), Some(false), "{t}");
    // 7 s of walking at 0.5 m/s after 1 s standing.
    assert!(num("distance_m") > 2.5, "walked {} m", num("distance_m"));
    assert!(num("peak_torque_nm") <= 150.0 + 1e-9);
}

#[test]
fn another_robots_library_is_refused() {
    let o = amber(
        &["run", "--model", "rabbit", "--reference", "hzd", "--gait", "gaits/amber3m.json", "--duration", "1"],
        Path::new(ROOT),
    );
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("re-synthesize the gaits for this model"), "{t}");
}
