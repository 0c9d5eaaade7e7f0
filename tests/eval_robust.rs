//! `amber eval robust` end to end (issue 11, part 3): the default spec is written and read back;
//! bad input is a clear error; a campaign writes its CSV, summary and plots; a rerun into the
//! same folder skips the trials already done and gives the same CSV (also after an interrupted
//! run); another campaign into the same folder is refused; and a small seeded campaign keeps a
//! floor on its success rates. Lock-step MuJoCo trials: deterministic.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn out_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("amber-eval-robust-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn amber(args: &[&str], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_amber"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["eval", "robust"])
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

#[test]
fn write_spec_and_bad_input() {
    let out = out_dir("spec");
    std::fs::create_dir_all(&out).unwrap();
    let spec = out.join("spec.json");
    let o = amber(&["--write-spec", spec.to_str().unwrap()], &out);
    assert!(o.status.success(), "{}", text(&o));
    let written = std::fs::read_to_string(&spec).unwrap();
    let v: serde_json::Value = serde_json::from_str(&written).unwrap();
    assert_eq!(v["plant"]["link_mass"], serde_json::json!([-0.15, 0.15]));
    assert_eq!(v["plant"]["ground_friction"], serde_json::json!([0.4, 1.0]));
    assert_eq!(v["sensors"]["encoder_counts_per_rev"], 8192);
    assert_eq!(v["duration"], 30.0);
    for (args, needle) in [
        (vec!["--controllers", "mpc-foo:1"], "mpc-foo"),
        (vec!["--controllers", "mpc-hzd:-1"], "horizon"),
        (vec!["--trials", "0"], "--trials"),
        (vec!["--duration=-3"], "duration"),
        (vec!["--spec", "/nonexistent/spec.json"], "/nonexistent/spec.json"),
    ] {
        let o = amber(&args, &out.join("bad"));
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(text(&o).contains(needle), "{args:?}: {}", text(&o));
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn campaign_writes_results_and_resumes_to_the_same_csv() {
    let out = out_dir("resume");
    let args = ["--trials", "3", "--controllers", "hzd-pd", "--duration", "3", "--seed", "4", "--gallery", "2"];
    let o = amber(&args, &out);
    assert!(o.status.success(), "{}", text(&o));
    let csv_path = out.join("trials.csv");
    let full = std::fs::read_to_string(&csv_path).unwrap();
    let lines: Vec<&str> = full.lines().collect();
    assert_eq!(lines.len(), 4, "{full}");
    assert!(lines[0].starts_with("trial,seed,controller,survived,failure_time_s,speed_error_m_s"));
    assert!(lines[0].contains("ground_friction") && lines[0].contains("actuation_latency_s"));
    for (i, l) in lines[1..].iter().enumerate() {
        assert!(l.starts_with(&format!("{i},")), "{l}");
    }
    for f in ["summary.json", "success.svg", "failures.svg", "campaign.json"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let c = &summary["controllers"][0];
    assert_eq!(c["controller"], "hzd-pd");
    assert_eq!(c["trials"], 3);
    let (lo, hi) = (c["wilson_95"][0].as_f64().unwrap(), c["wilson_95"][1].as_f64().unwrap());
    let rate = c["success_rate"].as_f64().unwrap();
    assert!(lo <= rate && rate <= hi, "{c}");

    // Nothing left to do: the CSV stays as it is.
    let o = amber(&args, &out);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("3 already in"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&csv_path).unwrap(), full);

    // An interrupted run: the last row gone and the one before it cut in the middle.
    let cut = format!("{}\n{}\n{}", lines[0], lines[1], &lines[2][..lines[2].len() / 2]);
    std::fs::write(&csv_path, cut).unwrap();
    let o = amber(&args, &out);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("1 already in"), "{}", text(&o));
    assert_eq!(std::fs::read_to_string(&csv_path).unwrap(), full, "resumed CSV differs");

    // Another campaign (another seed) into the same folder is refused.
    let mut other = args.to_vec();
    other[7] = "5";
    let o = amber(&other, &out);
    assert!(!o.status.success());
    assert!(text(&o).contains("another campaign"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&out);
}

/// A small seeded campaign: 4 randomized plants (the default spec) of 6 s, MPC + HZD at 0.5 s
/// (from standing straight into walking) and HZD + PD. Measured on this code: MPC + HZD 4 of 4
/// (2 of 4 before the walk start on the rear foot and the IMU calibration), HZD + PD 3 of 4 (the
/// trials are deterministic). Floors: one trial below each (margin one trial of four), so that a
/// change that loses more than one plant fails the test.
#[test]
fn small_seeded_campaign_keeps_its_success_floor() {
    let out = out_dir("floor");
    let args =
        ["--trials", "4", "--controllers", "mpc-hzd:0.5,hzd-pd", "--duration", "6", "--seed", "1", "--gallery", "1"];
    let o = amber(&args, &out);
    assert!(o.status.success(), "{}", text(&o));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let survived = |k: &str| {
        let c = summary["controllers"].as_array().unwrap().iter().find(|c| c["controller"] == k).unwrap().clone();
        assert_eq!(c["trials"], 4);
        c["survived"].as_u64().unwrap()
    };
    let (mpc, pd) = (survived("mpc-hzd:0.5"), survived("hzd-pd"));
    eprintln!("small campaign: mpc-hzd:0.5 {mpc}/4, hzd-pd {pd}/4");
    assert!(mpc >= 3, "MPC + HZD survived {mpc} of 4 (measured 4)");
    assert!(pd >= 2, "HZD + PD survived {pd} of 4 (measured 3)");
    let _ = std::fs::remove_dir_all(&out);
}

fn merge(args: &[&std::ffi::OsStr], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_amber"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["eval", "merge"])
        .args(args)
        .arg("-o")
        .arg(out)
        .output()
        .unwrap()
}

/// `--shard K/N` runs trial i in shard i mod N; `amber eval merge` of the shards (in any order)
/// gives byte for byte the files of the unsharded run; a missing shard, a shard given twice,
/// shards of another campaign and a bad `--shard` are clear errors.
#[test]
fn shards_merge_into_the_unsharded_run() {
    let root = out_dir("shards");
    let args =
        ["--trials", "3", "--controllers", "hzd-pd,mpc-hzd:0.5", "--duration", "2", "--seed", "3", "--jobs", "1"];
    let o = amber(&args, &root.join("all"));
    assert!(o.status.success(), "{}", text(&o));
    let mut csvs = Vec::new();
    for k in 0..2 {
        let dir = root.join(format!("shard{k}"));
        let mut a = args.to_vec();
        let shard = format!("{k}/2");
        a.extend(["--shard", &shard]);
        let o = amber(&a, &dir);
        assert!(o.status.success(), "{}", text(&o));
        let csv = std::fs::read_to_string(dir.join("trials.csv")).unwrap();
        let trials: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
        assert_eq!(trials, if k == 0 { vec!["0", "0", "2", "2"] } else { vec!["1", "1"] }, "{csv}");
        csvs.push(dir.join("trials.csv"));
    }
    let merged = root.join("merged");
    let o = merge(&[csvs[1].as_os_str(), csvs[0].as_os_str()], &merged);
    assert!(o.status.success(), "{}", text(&o));
    for f in ["trials.csv", "campaign.json", "summary.json", "success.svg", "failures.svg"] {
        let (a, b) = (std::fs::read(root.join("all").join(f)).unwrap(), std::fs::read(merged.join(f)).unwrap());
        assert!(a == b, "{f} of the merge differs from the unsharded run's");
    }
    // Shard 0 alone lacks trial 1; shard 1 twice has it twice.
    let o = merge(&[csvs[0].as_os_str()], &root.join("m1"));
    assert!(!o.status.success() && text(&o).contains("trial 1 (hzd-pd) is in none"), "{}", text(&o));
    let o = merge(&[csvs[0].as_os_str(), csvs[1].as_os_str(), csvs[1].as_os_str()], &root.join("m2"));
    assert!(!o.status.success() && text(&o).contains("twice"), "{}", text(&o));
    // Another campaign (another seed).
    let mut other = args.to_vec();
    other[7] = "4";
    other.extend(["--shard", "1/2"]);
    let o = amber(&other, &root.join("other"));
    assert!(o.status.success(), "{}", text(&o));
    let o = merge(&[csvs[0].as_os_str(), root.join("other/trials.csv").as_os_str()], &root.join("m3"));
    assert!(!o.status.success() && text(&o).contains("different campaigns"), "{}", text(&o));
    // A resumed shard must be the same shard.
    let mut a = args.to_vec();
    a.extend(["--shard", "1/3"]);
    let o = amber(&a, &root.join("shard0"));
    assert!(!o.status.success() && text(&o).contains("another campaign"), "{}", text(&o));
    for bad in ["2/2", "x/2", "1"] {
        let mut a = args.to_vec();
        a.extend(["--shard", bad]);
        let o = amber(&a, &root.join("bad"));
        assert!(!o.status.success() && text(&o).contains("--shard"), "{bad}: {}", text(&o));
    }
    let _ = std::fs::remove_dir_all(&root);
}
