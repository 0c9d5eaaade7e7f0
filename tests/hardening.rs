//! Bad input, faults and signals, end to end through the `amber` binary: a corpus per class,
//! each case asserting the exact error or outcome (message and exit status).
//!
//! - limits: deep XML, huge option values, files over their size limit;
//! - non-physical values: URDF parameters, gait coefficients, empty libraries, duplicate and
//!   negative speeds, an MJCF whose actuators or gravity disagree with the model;
//! - writes: outputs that are not regular files (`/dev/null`, `/dev/full`, a directory),
//!   refused before any work;
//! - integrity: a log whose chunk is corrupted is not "complete";
//! - outcomes and signals: exit statuses, SIGTERM and SIGHUP finish the log and the summary,
//!   `amber synth`'s workers end with it, a lost robot ends the run with status 4.
//!
//! Deterministic: no timing is asserted; waits for a process are bounded polls of what it
//! printed or of /proc.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn amber() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_amber"));
    c.current_dir(env!("CARGO_MANIFEST_DIR"));
    c
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("amber-hardening-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str]) -> Output {
    amber().args(args).output().unwrap()
}

/// Exit status and stderr; asserts that it did not panic.
fn status_and_stderr(o: &Output) -> (i32, String) {
    let stderr = String::from_utf8_lossy(&o.stderr).to_string();
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    (o.status.code().unwrap_or(-1), stderr)
}

/// Runs `args` and asserts exit status 1 with `needle` in the error.
fn refused(args: &[&str], needle: &str) {
    let (code, stderr) = status_and_stderr(&run(args));
    assert_eq!(code, 1, "amber {}: {stderr}", args.join(" "));
    assert!(stderr.contains(needle), "amber {}: expected '{needle}' in: {stderr}", args.join(" "));
}

fn shipped(path: &str) -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).unwrap()
}

#[test]
fn option_values_beyond_their_limits_are_refused_before_any_work() {
    let out = dir("options").join("lib.json");
    let o = out.to_str().unwrap();
    for (args, needle) in [
        (vec!["synth", "--intervals", "100000", "--speeds", "0.3", "-o", o], "the limit is 200"),
        (vec!["synth", "--speeds", "0.1:1.0:0.0000001", "-o", o], "9000001 speeds, more than the limit of 100"),
        (vec!["synth", "--speeds", "0.3,0.3", "-o", o], "0.3 m/s is given twice"),
        (vec!["synth", "--speeds=-0.3", "-o", o], "need finite speeds >= 0"),
        (vec!["synth", "--speeds", "50", "-o", o], "beyond the limit of 5 m/s"),
        (vec!["synth", "--degree", "1000", "--speeds", "0.3", "-o", o], "Bezier degree 1000"),
        (vec!["run", "--horizon", "1e-9"], "--horizon 0.000000001: must be in [0.05, 5] s"),
        (vec!["run", "--duration", "1e12"], "--duration 1000000000000: must be in (0, 86400] s"),
        (vec!["run", "--speed", "NaN"], "--speed NaN: must be in [-5, 5] m/s"),
        (vec!["run", "--log-every", "0"], "--log-every 0: must be in [1, 1000000]"),
        (vec!["run", "--rt-priority", "500"], "--rt-priority 500: must be in [0, 99]"),
        (vec!["run", "--half-split", "3"], "--half-split 3: must be in [0, 0.4] m"),
    ] {
        refused(&args, needle);
    }
    assert!(!out.exists());
}

#[test]
fn deep_and_huge_descriptions_are_refused_before_the_parsers_see_them() {
    let d = dir("xml");
    let deep = d.join("deep.urdf");
    let text = format!("<robot name='x'>{}{}</robot>", "<a>".repeat(20_000), "</a>".repeat(20_000));
    std::fs::write(&deep, text).unwrap();
    refused(&["model", "info", "--urdf", deep.to_str().unwrap()], "XML nested more than 64 levels deep");
    let huge = d.join("huge.urdf");
    let f = std::fs::File::create(&huge).unwrap();
    f.set_len(5 << 20).unwrap();
    refused(&["model", "info", "--urdf", huge.to_str().unwrap()], "more than the limit of 4194304 bytes");
    refused(&["model", "info", "--urdf", "/dev/zero"], "not a regular file");
    let mjcf = d.join("deep.xml");
    std::fs::write(&mjcf, format!("<mujoco>{}{}</mujoco>", "<a>".repeat(5000), "</a>".repeat(5000))).unwrap();
    refused(
        &["run", "--duration", "0.01", "--mjcf", mjcf.to_str().unwrap()],
        "MJCF: XML nested more than 64 levels deep",
    );
}

#[test]
fn non_physical_urdf_parameters_are_refused_naming_the_parameter() {
    let d = dir("urdf");
    let urdf = shipped("models/amber3m.urdf");
    for (from, to, needle) in [
        (
            "<mass value=\"13.0\"/>",
            "<mass value=\"1e300\"/>",
            "link 'torso' mass (kg) = 1e300 is outside the physical range [0.0, 1000.0]",
        ),
        ("iyy=\"0.1940\"", "iyy=\"1e200\"", "inertia iyy (kg m^2) = 1e200 is outside the physical range [0.0, 100.0]"),
    ] {
        assert!(urdf.contains(from), "{from}");
        let p = d.join("bad.urdf");
        std::fs::write(&p, urdf.replacen(from, to, 1)).unwrap();
        refused(&["model", "info", "--urdf", p.to_str().unwrap()], needle);
    }
}

/// The shipped library as JSON, changed by `f`, written to a file.
fn library_with(d: &Path, name: &str, f: impl FnOnce(&mut serde_json::Value)) -> PathBuf {
    let mut v: serde_json::Value = serde_json::from_str(&shipped("gaits/amber3m.json")).unwrap();
    f(&mut v);
    let p = d.join(name);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
    p
}

#[test]
fn non_physical_and_degenerate_gait_libraries_are_refused_by_every_command() {
    let d = dir("library");
    let huge = library_with(&d, "huge.json", |v| v["gaits"][0]["alpha"][0][1] = serde_json::json!(1e300));
    let empty = library_with(&d, "empty.json", |v| v["gaits"] = serde_json::json!([]));
    let dup = library_with(&d, "dup.json", |v| {
        let s = v["gaits"][0]["speed"].clone();
        v["gaits"][1]["speed"] = s;
    });
    let neg = library_with(&d, "neg.json", |v| v["gaits"][0]["speed"] = serde_json::json!(-0.1));
    for (lib, needle) in [
        (&huge, "gaits[0].alpha[0][1] = 1e300 is outside the physical range"),
        (&empty, "the library has no gaits"),
        (&dup, "gaits[0] and gaits[1] have the same speed"),
        (&neg, "gaits[0].speed = -0.1 is outside the physical range [0.0, 5.0]"),
    ] {
        let l = lib.to_str().unwrap();
        refused(&["gait", "show", l, "--speed", "0.5"], needle);
        refused(&["stability", l], needle);
        refused(&["run", "--reference", "hzd", "--gait", l, "--duration", "0.01"], needle);
    }
}

#[test]
fn an_mjcf_that_disagrees_with_the_model_is_refused() {
    let d = dir("mjcf");
    let xml = shipped("models/amber3m.xml");
    for (from, to, needle) in [
        (
            "ctrlrange=\"-100 100\"",
            "ctrlrange=\"-0.001 0.001\"",
            "ctrlrange [-0.001, 0.001] N m, the model's torque limit",
        ),
        ("gravity=\"0 0 -9.81\"", "gravity=\"0 0 -5\"", "gravity 5 m/s^2, the model's is 9.81"),
        ("timestep=\"0.001\"", "timestep=\"0.01\"", "timestep 0.01 s does not divide the control period 0.001 s"),
    ] {
        assert!(xml.contains(from), "{from}");
        let p = d.join("bad.xml");
        std::fs::write(&p, xml.replacen(from, to, 1)).unwrap();
        refused(&["run", "--duration", "0.01", "--mjcf", p.to_str().unwrap()], needle);
    }
}

#[test]
fn outputs_that_are_not_regular_files_are_refused_before_the_work() {
    let d = dir("outputs");
    let ds = d.to_str().unwrap();
    for target in ["/dev/null", "/dev/full", ds] {
        let msg = "not a regular file (a device, directory, FIFO or socket); refusing to replace it";
        refused(&["synth", "--speeds", "0.3", "-o", target], msg);
        refused(&["run", "--duration", "0.01", "--summary-json", target], msg);
        refused(&["run", "--duration", "0.01", "--log", target], msg);
        refused(&["run", "--duration", "0.01", "--plot", target], msg);
    }
    // The devices are still devices.
    use std::os::unix::fs::FileTypeExt;
    for dev in ["/dev/null", "/dev/full"] {
        assert!(std::fs::metadata(dev).unwrap().file_type().is_char_device(), "{dev}");
    }
    let under_a_file = d.join("file");
    std::fs::write(&under_a_file, "x").unwrap();
    let p = under_a_file.join("summary.json");
    refused(&["run", "--duration", "0.01", "--summary-json", p.to_str().unwrap()], "Not a directory");
}

/// Spawn `amber args` with stderr read on a thread; lines come through the channel.
fn spawn(args: &[&str]) -> (Child, mpsc::Receiver<String>) {
    let mut child = amber().args(args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap();
    let err = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        // Lines end in '\n', the status line is rewritten after '\r': split on both, as the
        // bytes arrive.
        let mut r = err;
        let mut line = Vec::new();
        let mut buf = [0u8; 4096];
        while let Ok(n) = std::io::Read::read(&mut r, &mut buf) {
            if n == 0 {
                break;
            }
            for &b in &buf[..n] {
                if b == b'\n' || b == b'\r' {
                    let _ = tx.send(String::from_utf8_lossy(&line).to_string());
                    line.clear();
                } else {
                    line.push(b);
                }
            }
        }
        let _ = tx.send(String::from_utf8_lossy(&line).to_string());
    });
    (child, rx)
}

/// Wait (at most `limit`) for a line containing `needle`; everything seen so far.
fn wait_for(rx: &mpsc::Receiver<String>, needle: &str, limit: Duration) -> (bool, String) {
    let end = Instant::now() + limit;
    let mut seen = String::new();
    while Instant::now() < end {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(l) => {
                seen.push_str(&l);
                seen.push('\n');
                if l.contains(needle) {
                    return (true, seen);
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
    }
    (false, seen)
}

fn drain(rx: &mpsc::Receiver<String>) -> String {
    rx.iter().collect::<Vec<_>>().join("\n")
}

fn kill(pid: u32, sig: &str) {
    let ok = Command::new("kill").args([format!("-{sig}"), pid.to_string()]).status().unwrap();
    assert!(ok.success());
}

fn summary(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn log_info(p: &Path) -> serde_json::Value {
    let o = run(&["log", "info", "--json", "--verify", p.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn sigterm_and_sighup_finish_the_log_and_the_summary_like_sigint() {
    let d = dir("signals");
    for (sig, status) in [("TERM", 143), ("HUP", 129), ("INT", 130)] {
        let log = d.join(format!("{sig}.mcap"));
        let sum = d.join(format!("{sig}.json"));
        let args = [
            "run",
            "--mode",
            "stand",
            "--duration",
            "600",
            "--log",
            log.to_str().unwrap(),
            "--summary-json",
            sum.to_str().unwrap(),
        ];
        let (mut child, rx) = spawn(&args);
        // The status line: the driver loop is running.
        let (running, seen) = wait_for(&rx, "MPC", Duration::from_secs(120));
        assert!(running, "no status line: {seen}");
        kill(child.id(), sig);
        let st = child.wait().unwrap();
        let rest = drain(&rx);
        assert_eq!(st.code(), Some(status), "SIG{sig}: {seen}{rest}");
        assert!(rest.contains(&format!("outcome: interrupted by SIG{sig} (exit {status})")), "{rest}");
        let s = summary(&sum);
        assert_eq!(s["outcome"], "interrupted");
        assert_eq!(s["exit_status"], status);
        let info = log_info(&log);
        assert_eq!(info["complete"], true, "{info}");
        assert!(info["messages"].as_u64().unwrap() > 0);
    }
}

#[test]
fn a_corrupted_chunk_is_reported_not_called_complete() {
    let d = dir("mcap");
    let log = d.join("run.mcap");
    let o = run(&["run", "--mode", "stand", "--duration", "0.3", "--log", log.to_str().unwrap()]);
    let (code, stderr) = status_and_stderr(&o);
    assert_eq!(code, 0, "{stderr}");
    let good = log_info(&log);
    assert!(good["chunks_verified"].as_u64().unwrap() >= 1, "{good}");
    // Flip a byte inside the first chunk's records (past the header and the chunk's own
    // header): a message body, which only the chunk CRC covers.
    let mut bytes = std::fs::read(&log).unwrap();
    let at = bytes.windows(5).position(|w| w == b"stamp").expect("a JSON message") + 2;
    bytes[at] ^= 0x20;
    let bad = d.join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();
    let o = run(&["log", "info", "--json", bad.to_str().unwrap()]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["complete"], false, "{v}");
    let damaged = v["damaged_chunks"].as_array().unwrap();
    assert_eq!(damaged.len(), 1, "{v}");
    assert!(
        damaged[0].as_str().unwrap().starts_with("chunk 1 ") && damaged[0].as_str().unwrap().contains("CRC mismatch")
    );
    refused(&["log", "info", "--verify", bad.to_str().unwrap()], "CRC mismatch");
}

fn children(pid: u32) -> Vec<u32> {
    std::fs::read_to_string(format!("/proc/{pid}/task/{pid}/children"))
        .unwrap_or_default()
        .split_whitespace()
        .filter_map(|s| s.parse().ok())
        .collect()
}

/// Gone, or a zombie nobody has reaped yet: no longer running.
fn ended(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(s) => s.rsplit(')').next().is_some_and(|r| r.trim_start().starts_with('Z')),
    }
}

#[test]
fn synth_workers_end_with_their_parent() {
    let out = dir("synth").join("lib.json");
    let args =
        ["synth", "--speeds", "0.3,0.4,0.5,0.6", "--jobs", "2", "--intervals", "30", "-o", out.to_str().unwrap()];
    let (mut child, _rx) = spawn(&args);
    let end = Instant::now() + Duration::from_secs(60);
    let mut workers = Vec::new();
    while workers.len() < 2 && Instant::now() < end {
        workers = children(child.id());
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(workers.len(), 2, "workers of {}", child.id());
    kill(child.id(), "KILL");
    child.wait().unwrap();
    let end = Instant::now() + Duration::from_secs(30);
    while !workers.iter().all(|&w| ended(w)) && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(20));
    }
    for w in workers {
        assert!(ended(w), "worker {w} still running after its parent was killed");
    }
    assert!(!out.exists());
}

#[test]
fn a_lost_robot_ends_the_run_with_status_4_and_a_summary() {
    let d = dir("commloss");
    let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let listen = format!("127.0.0.1:{port}");
    let (mut robotd, rrx) = spawn(&["robotd", "--listen", &listen]);
    let (up, seen) = wait_for(&rrx, "Ctrl-C to stop", Duration::from_secs(60));
    assert!(up, "robotd did not start: {seen}");
    let sum = d.join("summary.json");
    let robot = format!("udp://{listen}");
    let args =
        ["run", "--robot", &robot, "--mode", "stand", "--duration", "600", "--summary-json", sum.to_str().unwrap()];
    let (mut driver, drx) = spawn(&args);
    // The driver runs the robot (its status line); then the robot goes away.
    let (running, seen) = wait_for(&drx, "MPC", Duration::from_secs(120));
    assert!(running, "the driver did not start: {seen}");
    kill(robotd.id(), "KILL");
    robotd.wait().unwrap();
    let code = driver.wait().unwrap().code();
    let stderr = format!("{seen}{}", drain(&drx));
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(code, Some(4), "{stderr}");
    assert!(stderr.contains("communication with the robot lost"), "{stderr}");
    let s = summary(&sum);
    assert_eq!(s["outcome"], "comm_lost", "{s}");
    assert_eq!(s["exit_status"], 4);
    assert_eq!(s["hip_height_source"], "estimator");
}

#[test]
fn a_fall_exits_3_and_says_so_in_the_summary() {
    let d = dir("fall");
    let sum = d.join("summary.json");
    // A 400 N shove for 0.3 s while standing.
    let o = run(&[
        "run",
        "--mode",
        "stand",
        "--duration",
        "3",
        "--push",
        "400@0.5:0.3",
        "--summary-json",
        sum.to_str().unwrap(),
    ]);
    let (code, stderr) = status_and_stderr(&o);
    assert_eq!(code, 3, "{stderr}");
    let s = summary(&sum);
    assert_eq!(s["exit_status"], 3, "{s}");
    assert!(s["outcome"] == "fell" || s["outcome"] == "fault", "{s}");
    assert_eq!(s["push_survived"], false);
}

#[test]
fn help_documents_the_exit_statuses() {
    for args in [vec!["--help"], vec!["run", "--help"]] {
        let o = run(&args);
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(out.contains("Exit status: 0 walked as asked"), "{out}");
        assert!(out.contains("4 communication with the robot lost"), "{out}");
    }
}

#[test]
fn a_log_that_cannot_be_written_stops_the_run_at_once() {
    let d = dir("fulldisk");
    let log = d.join("run.mcap");
    // A 256 KiB file-size limit stands in for a full disk: the log's writes fail (EFBIG) within
    // the first second of logging every cycle.
    let o = Command::new("prlimit")
        .arg("--fsize=262144")
        .arg(env!("CARGO_BIN_EXE_amber"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["run", "--mode", "stand", "--duration", "30", "--log", log.to_str().unwrap()])
        .output()
        .unwrap();
    let (code, stderr) = status_and_stderr(&o);
    assert_eq!(code, 1, "{stderr}");
    assert!(stderr.contains("the log could not be written") && stderr.contains("File too large"), "{stderr}");
    // It stopped when the write failed, not at the end of the 30 s.
    let t: f64 = stderr
        .split("t = ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no time in: {stderr}"));
    assert!(t < 10.0, "stopped only at t = {t} s: {stderr}");
}
