//! End to end, as a user runs it: synthesize one gait (`amber synth`), walk AMBER-3M in MuJoCo
//! with the whole-body MPC tracking it (`amber run --reference hzd`), and read the MCAP log back:
//! the channels are there at their rates, and the estimated base walked forward without falling.

use std::path::Path;
use std::process::Command;

fn amber(args: &[&str], dir: &Path) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_amber")).args(args).current_dir(dir).output().expect("run amber");
    if !out.status.success() {
        panic!(
            "amber {} failed:\n{}\n{}",
            args.join(" "),
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    out
}

#[test]
fn synthesis_library_mpc_mujoco_and_log() {
    let dir = std::env::temp_dir().join(format!("amber-pipeline-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    amber(&["synth", "--speeds", "0.5", "-o", "lib.json"], &dir);
    assert!(dir.join("lib.json").exists());
    let run = amber(
        &[
            "run",
            "--robot",
            "sim",
            "--reference",
            "hzd",
            "--gait",
            "lib.json",
            "--speed",
            "0.5",
            "--stand-time",
            "1",
            "--step-time",
            "2",
            "--blend-steps",
            "2",
            "--duration",
            "9",
            "--log",
            "run.mcap",
            "--log-every",
            "10",
        ],
        &dir,
    );
    let stderr = String::from_utf8_lossy(&run.stderr);
    eprintln!("{}", stderr.lines().filter(|l| !l.starts_with('\r')).collect::<Vec<_>>().join("\n"));
    assert!(!stderr.contains("fell"), "the robot fell");

    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let info = hw_driver::log::inspect(&bytes);
    for topic in ["/state", "/estimate", "/plan", "/torques", "/contact_forces", "/mpc_stats", "/events"] {
        assert!(info.channel(topic).is_some(), "missing channel {topic}");
    }
    // 9 s of walking, then the driver's 0.5 s damping safe stop.
    assert!(info.duration() > 9.0 && info.duration() < 10.0, "log duration {}", info.duration());
    let count = |t: &str| info.channel(t).map(|c| c.messages).unwrap_or(0);
    assert!(
        count("/state") >= 850 && count("/mpc_stats") >= 850,
        "state {}, stats {}",
        count("/state"),
        count("/mpc_stats")
    );

    // The estimate: the robot walked (base x advanced) and stayed up (hip height).
    let (mut x_end, mut z_min) = (f64::NAN, f64::INFINITY);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/estimate" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let q = v["q"].as_array().unwrap();
            x_end = q[0].as_f64().unwrap();
            z_min = z_min.min(q[1].as_f64().unwrap());
        }
    }
    eprintln!("estimated base x at the end {x_end:.3} m, lowest hip height {z_min:.3} m");
    assert!(x_end > 1.5, "walked only to x = {x_end}");
    assert!(z_min > 0.6, "hip height fell to {z_min}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn soak_reports_memory_and_iterations_per_interval_and_refuses_bad_input() {
    // A short `amber soak` (lock-step, so its iterations are the same on every machine): one
    // row per interval with the resident memory and the mean SQP iterations per solve, no fall.
    let dir = std::env::temp_dir().join(format!("amber-soak-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    amber(&["soak", "--duration", "8", "--interval", "4", "--json", "soak.json"], &dir);
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("soak.json")).unwrap()).unwrap();
    assert!(v["fell"].is_null(), "{v}");
    assert_eq!(v["faults"], 0, "{v}");
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2, "{v}");
    for r in rows {
        let it = r["iterations"].as_f64().expect("iterations");
        // Converged solves with the cap of 10 (the walk takes several per solve).
        assert!(it > 1.0 && it <= 10.0, "{r}");
        assert!(r["rss_kb"].as_u64().is_some_and(|kb| kb > 1000), "{r}");
        assert!(r["solves"].as_u64().is_some_and(|n| n >= 390), "{r}");
    }
    let bad = Command::new(env!("CARGO_BIN_EXE_amber"))
        .args(["soak", "--duration", "10", "--interval", "20"])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--interval"), "{}", String::from_utf8_lossy(&bad.stderr));
    std::fs::remove_dir_all(&dir).ok();
}
