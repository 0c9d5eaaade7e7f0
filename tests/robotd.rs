//! `amber robotd` end to end: the binary serves the MuJoCo robot on loopback with 10 % of the
//! datagrams dropped, a `UdpRobot` holds it standing with a joint PD, Ctrl-C (SIGINT) stops
//! it, its MCAP log is finished, and `amber log info` reads it back. And the heron (three joints
//! per leg) from its URDF and generated MJCF, served to a `UdpRobot<6>`.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hw_driver::net::{NetError, UdpConfig, UdpRobot};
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

/// The URDF of `models/tests/<name>.urdf`, a fresh temporary directory, and in it the robot's
/// MJCF as `amber model mjcf` writes it.
fn test_robot_mjcf(name: &str) -> (String, std::path::PathBuf, std::path::PathBuf) {
    let urdf = format!("{}/models/tests/{name}.urdf", env!("CARGO_MANIFEST_DIR"));
    let dir = std::env::temp_dir().join(format!("amber-robotd-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mjcf = dir.join(format!("{name}.xml"));
    let out = Command::new(env!("CARGO_BIN_EXE_amber"))
        .args(["model", "mjcf", "--urdf", &urdf, "-o"])
        .arg(&mjcf)
        .output()
        .unwrap();
    assert!(out.status.success(), "amber model mjcf: {}", String::from_utf8_lossy(&out.stderr));
    (urdf, dir, mjcf)
}

/// `amber robotd --urdf models/tests/heron.urdf --mjcf <amber model mjcf's>`: a six-joint
/// driver connects and gets the standing heron's states, its torque commands are the ones the
/// robot reports in force while enabled, a stall of the driver past the command timeout is a
/// safe torque off it recovers from, disabling zeroes the torques; a four-joint driver is refused
/// naming both joint counts; its log holds states of six joints. No timing is asserted (only what
/// arrives, waited for with generous deadlines), so a busy machine passes it too.
#[test]
fn robotd_serves_the_heron_to_a_six_joint_driver() {
    let (urdf, dir, mjcf) = test_robot_mjcf("heron");

    let mut child = Command::new(env!("CARGO_BIN_EXE_amber"))
        // The longest command timeout the server takes (its freshness window, 100 ms): a stalled
        // driver thread rarely trips it, and the loop below recovers when it does.
        .args([
            "robotd",
            "--listen",
            "127.0.0.1:0",
            "--duration",
            "600",
            "--command-timeout-ms",
            "100",
            "--urdf",
            &urdf,
        ])
        .arg("--mjcf")
        .arg(&mjcf)
        .arg("--log")
        .arg(dir.join("heron.mcap"))
        .stderr(Stdio::piped())
        .spawn()
        .expect("amber robotd");
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut first = String::new();
    stderr.read_line(&mut first).unwrap();
    assert!(first.contains("MuJoCo heron (6 joints)"), "{first}");
    let addr = first
        .split("udp://")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .unwrap_or_else(|| panic!("no address in {first:?}"))
        .parse()
        .unwrap();
    let lines = std::thread::spawn(move || stderr.lines().map_while(Result::ok).collect::<Vec<_>>());
    let cfg = UdpConfig { connect_timeout: Duration::from_secs(60), ..UdpConfig::new(addr) };

    let e = UdpRobot::connect(cfg.clone()).err().expect("a four-joint driver is refused");
    assert!(matches!(e, NetError::JointCount { robot: 6, driver: 4, .. }), "{e}");
    assert!(e.to_string().contains("has 6 joints, this driver is for 4"), "{e}");

    let mut r = UdpRobot::<6>::connect_sized(cfg).expect("a six-joint driver connects");
    let (state, _) = r.latest_state().unwrap();
    let q0 = state.sample.joint_pos;
    assert_eq!(state.mode, RobotMode::Disabled);
    assert_eq!(state.applied_torques, [0.0; 6]);
    assert!(state.sample.torso_pitch == 0.0 && q0.iter().all(|v| v.is_finite()), "{state:?}");
    // Frozen until enabled: the standing pose, its knees bent, as long as it is disabled.
    assert!(q0[1] > 0.0 && q0[4] > 0.0, "knees {} {}", q0[1], q0[4]);

    // Enabled, a joint PD to the start pose: every state while enabled reports the torques of
    // one of the commands sent (or the enable's zero command), never anything else.
    r.enable().unwrap();
    let mut sent: std::collections::VecDeque<[f64; 6]> = std::collections::VecDeque::from([[0.0; 6]]);
    let (mut enabled_states, mut last_seq, mut timeouts, mut stalled) = (0, None, 0, false);
    let deadline = Instant::now() + Duration::from_secs(120);
    while enabled_states < 300 && Instant::now() < deadline {
        r.wait_next_cycle().unwrap();
        let Some((s, stamp)) = r.latest_state() else { continue };
        if last_seq != Some(stamp) {
            last_seq = Some(stamp);
            if s.mode == RobotMode::Enabled {
                assert!(sent.contains(&s.applied_torques), "torques in force {:?} never sent", s.applied_torques);
                enabled_states += 1;
            }
            if enabled_states == 100 && !stalled {
                // Once, on purpose: no command for 2.5 command timeouts.
                stalled = true;
                std::thread::sleep(Duration::from_millis(250));
                continue;
            }
        }
        if s.mode == RobotMode::Faulted && r.mode() == RobotMode::Faulted {
            // A stall of the driver past the command timeout (safe torque off): clear, enable again.
            assert_eq!(s.fault_code, hw_driver::net::proto::fault_code::COMMAND_TIMEOUT, "{s:?}");
            timeouts += 1;
            r.clear_fault().unwrap();
            r.enable().ok();
            continue;
        }
        let tau: [f64; 6] =
            std::array::from_fn(|j| 300.0 * (q0[j] - s.sample.joint_pos[j]) - 10.0 * s.sample.joint_vel[j]);
        if r.write_torques(&tau).is_ok() {
            sent.push_back(tau);
            if sent.len() > 4096 {
                sent.pop_front();
            }
        }
    }
    assert_eq!(enabled_states, 300, "states while enabled within 120 s ({timeouts} command timeouts)");
    assert!(timeouts >= 1, "the stall was not a command timeout");

    r.disable().unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    // The robot's own word (its state), not the mode requested that `mode` answers until then.
    while r.latest_state().is_some_and(|(s, _)| s.mode != RobotMode::Disabled) && Instant::now() < deadline {
        r.wait_next_cycle().unwrap();
    }
    let (s, _) = r.latest_state().unwrap();
    assert_eq!((s.mode, s.applied_torques), (RobotMode::Disabled, [0.0; 6]));
    let stats = r.link_stats();
    assert_eq!((stats.other_joint_count, stats.rx.corrupted), (0, 0));
    drop(r);

    let kill = Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap();
    assert!(kill.success(), "kill -INT: {kill}");
    let status = child.wait().unwrap();
    let lines = lines.join().unwrap();
    println!("{}", lines.join("\n"));
    assert!(status.success(), "robotd exited with {status}");
    assert!(lines.iter().any(|l| l.contains("interrupted")), "{lines:?}");
    assert!(lines.iter().any(|l| l.contains("pairings ") && !l.contains("pairings 0")), "{lines:?}");
    assert!(lines.iter().any(|l| l.contains(&format!("comm timeouts {timeouts},"))), "{lines:?}");
    // The robot's log holds the heron's six joints.
    let bytes = std::fs::read(dir.join("heron.mcap")).unwrap();
    let mut states = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/state" {
            let s: hw_driver::log::StateRecord<6> = serde_json::from_slice(&m.data).expect("a state of 6 joints");
            assert!(s.joint_pos.iter().all(|v| v.is_finite()), "{s:?}");
            states += 1;
        }
    }
    assert!(states >= 300, "{states} states logged");
    std::fs::remove_dir_all(&dir).ok();
}

/// A leg of one joint (the compass) cannot set the hip's height: `--stand-height` is refused
/// before anything is served, naming why.
#[test]
fn robotd_refuses_a_stand_height_for_rigid_legs() {
    let (urdf, dir, mjcf) = test_robot_mjcf("compass");
    let out = Command::new(env!("CARGO_BIN_EXE_amber"))
        .args(["robotd", "--listen", "127.0.0.1:0", "--urdf", &urdf, "--stand-height", "0.7", "--mjcf"])
        .arg(&mjcf)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("the split sets it"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
