//! The network robot at another joint count: the MuJoCo heron (three joints per leg, six in all,
//! its MJCF generated from `models/tests/heron.urdf`) behind a `RobotServer<_, 6>`, driven by a
//! `UdpRobot<6>` over loopback (lock-step: every datagram real, time simulated, so the outcome
//! does not depend on the machine's load); a driver and a robot of different joint counts refuse
//! each other by name.
#![cfg(feature = "mujoco")]

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use hw_driver::net::proto::{command_flags, CommandMsg, HeartbeatMsg, Packet, Payload, Role};
use hw_driver::net::{LockStepUdpRobot, NetError, RobotServer, ServerConfig, ServerHandle, UdpConfig, UdpRobot};
use hw_driver::{MujocoConfig, MujocoRobot, Robot, RobotError, RobotMode};
use models::Model;

const HERON_NQ: usize = 9;
const HERON_NJ: usize = 6;
type Heron = MujocoRobot<HERON_NQ, HERON_NJ>;

fn heron_model() -> Model {
    Model::from_urdf_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tests/heron.urdf")).unwrap()
}

/// The heron's simulated robot from its generated MJCF (what `amber model mjcf` writes),
/// standing straight, disabled.
fn heron_robot(model: &Model) -> Heron {
    let dir = std::env::temp_dir().join(format!("amber-net-joints-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("heron.xml");
    std::fs::write(&path, models::mjcf::mjcf(model)).unwrap();
    Heron::with_sizes(MujocoConfig::for_model(&path, model)).expect("the heron's MuJoCo robot")
}

/// States of six joints arrive (the simulator's truth: ideal sensors), the torques written are
/// the ones the server applies (in force, echoed in the state, acting in MuJoCo), the joint PD
/// through the link holds the heron up for 0.3 s, and disabling switches the motors off on both
/// ends.
#[test]
fn a_six_joint_robot_is_served_and_driven_over_loopback() {
    let model = heron_model();
    let robot = heron_robot(&model);
    let q0 = robot.q();
    let cfg = ServerConfig { freeze_until_enabled: true, ..ServerConfig::default() };
    let mut r = LockStepUdpRobot::connect(robot, cfg).expect("lock-step UDP heron");
    let s = r.read_sample().unwrap();
    assert_eq!(s.joint_pos, <[f64; HERON_NJ]>::try_from(&q0[3..]).unwrap());
    assert_eq!((s.torso_pitch, s.joint_vel), (q0[2], [0.0; HERON_NJ]));
    assert_eq!(r.write_torques(&[1.0; HERON_NJ]), Err(RobotError::NotEnabled));

    r.enable().unwrap();
    for k in 0..300 {
        let s = r.read_sample().unwrap();
        let tau: [f64; HERON_NJ] = std::array::from_fn(|j| -400.0 * s.joint_pos[j] - 20.0 * s.joint_vel[j] + j as f64);
        r.write_torques(&tau).unwrap();
        r.wait_next_cycle().unwrap();
        let info = *r.last_cycle().unwrap();
        assert_eq!((info.mode, info.fault_code, info.torques), (RobotMode::Enabled, 0, tau), "cycle {k}");
        assert_eq!(r.server().torques_in_force(), tau);
        let limits = r.server().robot().torque_limits();
        let acting: [f64; HERON_NJ] = std::array::from_fn(|j| tau[j].clamp(limits[j][0], limits[j][1]));
        assert_eq!(r.server().robot().applied_torques(), acting, "cycle {k}");
        let (state, _) = r.client().latest_state().unwrap();
        assert_eq!(state.applied_torques, tau, "the state echoes the torques in force");
        // The sample is the simulator's state after the step.
        let q = r.server().robot().q();
        assert_eq!(state.sample.joint_pos, <[f64; HERON_NJ]>::try_from(&q[3..]).unwrap());
    }
    assert_eq!(r.mode(), RobotMode::Enabled);
    let q = r.server().robot().q();
    assert!(q[3..].iter().all(|v| v.abs() < 0.05), "joints {:?}", &q[3..]);
    assert!(q[1] > 0.95 * model.leg_length(0), "hip at {:.3} m", q[1]);
    assert_eq!(r.server().robot().torque_stats().writes, 301, "the enable's zero command and 300 writes");
    let stats = r.client().link_stats();
    assert_eq!((stats.rx.corrupted, stats.other_joint_count), (0, 0));

    r.disable().unwrap();
    r.wait_next_cycle().unwrap();
    let info = *r.last_cycle().unwrap();
    assert_eq!((info.mode, info.torques), (RobotMode::Disabled, [0.0; HERON_NJ]));
    assert_eq!(r.server().robot().applied_torques(), [0.0; HERON_NJ]);
    assert_eq!(r.mode(), RobotMode::Disabled);
    assert_eq!(r.client().latest_state().unwrap().0.applied_torques, [0.0; HERON_NJ]);
    assert_eq!(r.write_torques(&[1.0; HERON_NJ]), Err(RobotError::NotEnabled));
    assert_eq!(r.server().stats().other_joint_count, 0);
}

fn patient(addr: SocketAddr) -> UdpConfig {
    // Generous: the refusal comes with the first state, a busy machine only delays it.
    UdpConfig { connect_timeout: Duration::from_secs(60), ..UdpConfig::new(addr) }
}

/// AMBER-3M's four-joint driver at the heron's server and a six-joint driver at AMBER-3M's: the
/// connection fails at the robot's first state, naming both joint counts.
#[test]
fn a_driver_of_another_joint_count_is_refused_naming_both() {
    let model = heron_model();
    let server =
        ServerHandle::spawn(heron_robot(&model), ServerConfig::default(), Some(Duration::from_secs(120)), |_, _| {})
            .expect("heron server");
    let e = UdpRobot::connect(patient(server.local_addr())).err().expect("a four-joint driver is refused");
    assert!(matches!(e, NetError::JointCount { robot: 6, driver: 4, .. }), "{e:?}");
    let text = e.to_string();
    assert!(text.contains("has 6 joints") && text.contains("for 4"), "{text}");
    let (_, stats) = server.join().unwrap();
    assert_eq!((stats.commands_accepted, stats.pairings), (0, 0));

    let amber = MujocoRobot::new(MujocoConfig::default()).expect("AMBER-3M's MuJoCo robot");
    let server =
        ServerHandle::spawn(amber, ServerConfig::default(), Some(Duration::from_secs(120)), |_, _| {}).expect("server");
    let e = UdpRobot::<HERON_NJ>::connect_sized(patient(server.local_addr())).err().expect("refused");
    assert!(matches!(e, NetError::JointCount { robot: 4, driver: 6, .. }), "{e:?}");
    assert!(e.to_string().contains("has 4 joints") && e.to_string().contains("for 6"), "{e}");
    server.join().unwrap();
}

/// At the server: a valid four-joint command (its CRC right, from the driver that said hello) is
/// refused as another joint count's and counted, never applied; the six-joint command after it
/// enables the robot with its torques.
#[test]
fn a_server_refuses_commands_of_another_joint_count() {
    let model = heron_model();
    let mut server = RobotServer::bind(heron_robot(&model), ServerConfig::default()).unwrap();
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    let driver = sink.local_addr().unwrap();
    let now = Instant::now();
    let hello = Packet::new(
        0,
        0,
        Payload::Heartbeat(HeartbeatMsg {
            role: Role::Driver,
            flags: 0,
            mode: RobotMode::Disabled,
            fault_code: 0,
            echo_seq: 0,
            origin_ns: 1,
        }),
    );
    server.receive_at(&hello.encode(), driver, now);
    server.cycle_at(now).unwrap();
    let four = Packet::new(
        1,
        1_000_000,
        Payload::Command(CommandMsg { cmd_seq: 1, flags: command_flags::ENABLE, torques: [5.0; 4] }),
    );
    server.receive_at(&four.encode(), driver, now);
    let s = server.stats();
    assert_eq!((s.other_joint_count, s.other_joints, s.commands_accepted), (1, Some(4), 0));
    assert_eq!((s.rx.corrupted, server.robot().mode()), (0, RobotMode::Disabled));

    let tau = [1.0, -2.0, 3.0, -4.0, 5.0, -6.0];
    let six = Packet::<HERON_NJ>::of(
        2,
        1_000_000,
        Payload::Command(CommandMsg { cmd_seq: 2, flags: command_flags::ENABLE, torques: tau }),
    );
    server.receive_at(&six.encode(), driver, now);
    assert_eq!(server.stats().commands_accepted, 1);
    assert_eq!(server.robot().mode(), RobotMode::Enabled);
    assert_eq!((server.torques_in_force(), server.robot().applied_torques()), (tau, tau));
}
