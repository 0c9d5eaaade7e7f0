//! The gait commands end to end: `amber synth` with a feasible and an infeasible speed (the
//! infeasible one reported with Ipopt's status, not written, non-zero exit, the other written),
//! `amber stability` on the shipped library, `amber gait show --plot`.

use std::path::PathBuf;
use std::process::Command;

use models::gait::GaitLibrary;
use models::Model;

fn amber() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_amber"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("amber-cli-{name}-{}", std::process::id()))
}

#[test]
fn synth_writes_the_feasible_gait_and_reports_the_infeasible_speed() {
    let out = tmp("synth.json");
    let o = amber()
        .args(["synth", "--speeds", "0.5,3.0", "--intervals", "10", "--jobs", "2", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(!o.status.success(), "an infeasible speed must fail the command");
    assert!(stderr.contains("3 m/s") && stderr.contains("not synthesized"), "{stderr}");
    assert!(stdout.contains("3.00 FAILED (") && stdout.contains("0.50 "), "{stdout}");
    let model = Model::amber3m();
    let lib = GaitLibrary::load(&out, &model).unwrap();
    assert_eq!(lib.gaits.len(), 1);
    assert!((lib.gaits[0].speed - 0.5).abs() < 1e-12);
    assert!(lib.gaits[0].stability.as_ref().is_some_and(|s| s.hzd.stable));
    assert_eq!(lib.failures.len(), 1);
    assert!(lib.failures[0].status.contains('_'), "an Ipopt status name: {}", lib.failures[0].status);
    std::fs::remove_file(&out).unwrap();
}

#[test]
fn stability_of_the_shipped_library_and_gait_show_plot() {
    let o = amber().args(["stability", "gaits/amber3m.json"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("verdict: all 10 gaits stable"), "{stdout}");
    assert_eq!(stdout.matches("STABLE").count(), 10);

    let svg = tmp("gait.svg");
    let o =
        amber().args(["gait", "show", "gaits/amber3m.json", "--speed", "0.5", "--plot"]).arg(&svg).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("stick figures"));
    std::fs::remove_file(&svg).unwrap();
}
