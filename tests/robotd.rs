//! `amber robotd` end to end: the binary serves the MuJoCo robot on loopback with 10 % of the
//! datagrams dropped, a `UdpRobot` holds it standing with a joint PD, Ctrl-C (SIGINT) stops
//! it, its MCAP log is finished, and `amber log info` reads it back.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hw_driver::net::{UdpConfig, UdpRobot};
use hw_driver::{Robot, RobotMode};

#[test]
#[ignore = "real time (wall-clock UDP, stale-read share): make test-realtime"]
fn robotd_serves_the_simulated_robot_and_finishes_its_log_on_ctrl_c() {
    let dir = std::env::temp_dir().join(format!("amber-robotd-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let log = dir.join("robotd.mcap");
    let mut child = Command::new(env!("CARGO_BIN_EXE_amber"))
        .args([
            "robotd",
            "--listen",
            "127.0.0.1:0",
            "--drop",
            "0.1",
            "--duration",
            "30",
            "--rt-priority",
            "20",
            "--log",
        ])
        .arg(&log)
        .stderr(Stdio::piped())
        .spawn()
        .expect("amber robotd");
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut first = String::new();
    stderr.read_line(&mut first).unwrap();
    let addr = first
        .split("udp://")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .unwrap_or_else(|| panic!("no address in {first:?}"))
        .parse()
        .unwrap();
    let lines = std::thread::spawn(move || stderr.lines().map_while(Result::ok).collect::<Vec<_>>());

    // Real-time priority on both ends, as on a robot (root here and in CI); without it a loaded
    // 2-core machine stalls a 1 kHz loop for several ms now and then.
    if let Err(e) = hw_driver::net::set_realtime_priority(20) {
        println!("driver thread without real-time priority: {e}");
    }
    let mut r = UdpRobot::connect(UdpConfig::new(addr)).expect("connect");
    let q0 = r.read_sample().unwrap().joint_pos;
    r.enable().unwrap();
    let start = Instant::now();
    let (mut stale, mut cycles) = (0, 0);
    while start.elapsed() < Duration::from_millis(1500) {
        match r.read_sample() {
            Ok(s) => {
                let tau: [f64; 4] = std::array::from_fn(|j| 800.0 * (q0[j] - s.joint_pos[j]) - 40.0 * s.joint_vel[j]);
                r.write_torques(&tau).unwrap();
            }
            Err(_) => stale += 1,
        }
        r.wait_next_cycle().unwrap();
        cycles += 1;
    }
    let end = r.read_sample().unwrap();
    assert_eq!(r.mode(), RobotMode::Enabled, "{:?}", r.fault());
    let drift = (0..4).map(|j| (end.joint_pos[j] - q0[j]).abs()).fold(0.0, f64::max);
    assert!(drift < 0.05 && end.torso_pitch.abs() < 0.05, "joints drifted {drift} rad, pitch {}", end.torso_pitch);
    let loss = r.link_stats().rx.loss_fraction();
    assert!((loss - 0.1).abs() < 0.03, "loss {loss}");
    println!("driver: {cycles} cycles, {stale} stale reads, {}", r.link_stats().rx);
    assert!(stale * 50 < cycles, "{stale} stale reads in {cycles} cycles");

    let kill = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(kill.success(), "kill -INT: {kill}");
    let status = child.wait().unwrap();
    let lines = lines.join().unwrap();
    println!("{}", lines.join("\n"));
    assert!(status.success(), "robotd exited with {status}");
    assert!(lines.iter().any(|l| l.contains("interrupted")), "{lines:?}");
    assert!(lines.iter().any(|l| l.contains("comm timeouts 0")), "{lines:?}");

    let out = Command::new(env!("CARGO_BIN_EXE_amber")).args(["log", "info", "--json"]).arg(&log).output().unwrap();
    assert!(out.status.success(), "log info: {}", String::from_utf8_lossy(&out.stderr));
    let info: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(info["complete"], true, "{info}");
    let state = info["channels"].as_array().unwrap().iter().find(|c| c["topic"] == "/state").unwrap();
    let n = state["messages"].as_u64().unwrap();
    assert!(n > 1000, "{n} state messages");
    assert!((state["rate"].as_f64().unwrap() - 1000.0).abs() < 1.0, "{state}");
    std::fs::remove_dir_all(&dir).ok();
}
