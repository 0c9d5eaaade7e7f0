//! The robot link against hostile datagrams, on a lock-step clock: a `RobotServer` in front of
//! the MuJoCo robot is fed datagrams directly ([`RobotServer::receive_at`]) and stepped
//! ([`RobotServer::cycle_at`]) at chosen instants, so every outcome is exact and nothing depends
//! on the machine's timing. The corpus: forged commands from other addresses (with high
//! command and header sequence numbers), replays from the same and other addresses, floods of
//! random and valid-CRC datagrams, stamps ahead of and far behind the robot's clock, and all of
//! it with and without the shared key (HMAC-SHA-256).
#![cfg(feature = "mujoco")]

mod common;

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use hw_driver::net::proto::{command_flags, CommandMsg, FaultMsg, HeartbeatMsg, Packet, Payload, Role};
use hw_driver::net::{AuthKey, RobotServer, ServerConfig};
use hw_driver::{MujocoConfig, MujocoRobot, RobotMode};

const TAU: [f64; 4] = [5.0, -6.0, 7.0, -8.0];
const EVIL: [f64; 4] = [100.0, 100.0, -100.0, -100.0];

/// A server on a lock-step clock, and the driver's side of the conversation.
struct Link {
    server: RobotServer<MujocoRobot>,
    now: Instant,
    /// Where the server's datagrams go (kept open so that sends do not fail).
    _sink: UdpSocket,
    driver: SocketAddr,
    key: Option<AuthKey>,
    tx_seq: u32,
    cmd_seq: u32,
}

fn key() -> AuthKey {
    AuthKey::new(b"a shared key of thirty-two bytes").unwrap()
}

impl Link {
    fn new(key: Option<AuthKey>) -> Self {
        let mut robot = MujocoRobot::new(MujocoConfig::default()).expect("MuJoCo robot");
        robot.reset(&common::standing_q(0.82, 0.12), &[0.0; 7]).unwrap();
        let cfg = ServerConfig { auth: key.clone(), ..ServerConfig::default() };
        let server = RobotServer::bind(robot, cfg).unwrap();
        let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
        let driver = sink.local_addr().unwrap();
        let mut l = Link { server, now: Instant::now(), _sink: sink, driver, key, tx_seq: 0, cmd_seq: 0 };
        // The driver says hello; the robot's clock starts.
        let hb = l.datagram(Payload::Heartbeat(HeartbeatMsg {
            role: Role::Driver,
            flags: 0,
            mode: RobotMode::Disabled,
            fault_code: 0,
            echo_seq: 0,
            origin_ns: 1,
        }));
        l.feed(&hb, driver);
        l.cycle();
        l
    }

    fn robot_ns(&self) -> u64 {
        self.server.stats().cycles * 1_000_000
    }

    /// A datagram of the driver's sequence, stamped with the newest robot time.
    fn datagram(&mut self, payload: Payload) -> Vec<u8> {
        let p = Packet::new(self.tx_seq, self.robot_ns(), payload);
        self.tx_seq = self.tx_seq.wrapping_add(1);
        encode(&p, self.key.as_ref())
    }

    fn command(&mut self, flags: u8, torques: [f64; 4]) -> Vec<u8> {
        self.cmd_seq += 1;
        let c = CommandMsg { cmd_seq: self.cmd_seq, flags, torques };
        self.datagram(Payload::Command(c))
    }

    fn feed(&mut self, d: &[u8], from: SocketAddr) {
        self.server.receive_at(d, from, self.now);
    }

    /// One robot cycle, 1 ms later.
    fn cycle(&mut self) {
        self.now += Duration::from_millis(1);
        self.server.cycle_at(self.now).unwrap();
    }

    /// The driver's command for this cycle, then the cycle.
    fn drive(&mut self, torques: [f64; 4]) {
        let c = self.command(command_flags::ENABLE, torques);
        self.feed(&c, self.driver);
        self.cycle();
    }

    fn enabled(key: Option<AuthKey>) -> Self {
        let mut l = Link::new(key);
        l.drive(TAU);
        assert_eq!(l.server.reported_mode(), RobotMode::Enabled);
        assert_eq!(l.server.paired(), Some(l.driver));
        l.drive(TAU);
        assert_eq!(l.server.torques_in_force(), TAU);
        l
    }
}

fn encode(p: &Packet, key: Option<&AuthKey>) -> Vec<u8> {
    let mut b = Vec::new();
    p.encode_into_with(&mut b, key);
    b
}

fn attacker() -> SocketAddr {
    "127.0.0.1:9".parse().unwrap()
}

/// A forged command as the issue found it: another source port, a command sequence far ahead.
fn forged(seq: u32, cmd_seq: u32, stamp_ns: u64, flags: u8, key: Option<&AuthKey>) -> Vec<u8> {
    encode(&Packet::new(seq, stamp_ns, Payload::Command(CommandMsg { cmd_seq, flags, torques: EVIL })), key)
}

#[test]
fn a_forged_command_from_another_address_is_counted_and_never_obeyed() {
    for key in [None, Some(key())] {
        let mut l = Link::enabled(key.clone());
        let stamp = l.robot_ns();
        // Without the key a forger can make a valid CRC; with it, they have the key too here
        // (an insider on another host): pairing alone must hold.
        let f = forged(u32::MAX / 2, u32::MAX / 2, stamp, command_flags::ENABLE, key.as_ref());
        l.feed(&f, attacker());
        assert_eq!(l.server.torques_in_force(), TAU);
        let s = l.server.stats();
        assert_eq!((s.foreign, s.last_foreign), (1, Some(attacker())));
        // The real driver's next commands are not stale: it keeps the robot.
        for k in 0..30 {
            let tau = [k as f64, 0.0, 0.0, 0.0];
            l.drive(tau);
            assert_eq!(l.server.torques_in_force(), tau);
        }
        assert_eq!(l.server.reported_mode(), RobotMode::Enabled);
        assert_eq!(l.server.stats().comm_timeouts, 0);
        // A forged e-stop or fault from elsewhere is not obeyed either.
        let e = forged(7, 7, l.robot_ns(), command_flags::ESTOP, key.as_ref());
        l.feed(&e, attacker());
        let fault =
            encode(&Packet::new(8, l.robot_ns(), Payload::Fault(FaultMsg { code: 9, text: "x".into() })), key.as_ref());
        l.feed(&fault, attacker());
        l.drive(TAU);
        assert_eq!(l.server.reported_mode(), RobotMode::Enabled);
        assert_eq!(l.server.stats().foreign, 3);
    }
}

#[test]
fn a_forged_high_sequence_before_pairing_does_not_poison_the_driver() {
    let mut l = Link::new(None);
    let stamp = l.robot_ns();
    let f = forged(u32::MAX - 5, u32::MAX - 5, stamp, command_flags::DISABLE, None);
    l.feed(&f, attacker());
    // The driver's enable, command sequence 1, header sequence low: accepted.
    l.drive(TAU);
    assert_eq!(l.server.reported_mode(), RobotMode::Enabled);
    assert_eq!(l.server.paired(), Some(l.driver));
    assert_eq!(l.server.torques_in_force(), TAU);
}

#[test]
fn replays_never_change_the_torque() {
    for key in [None, Some(key())] {
        let mut l = Link::enabled(key.clone());
        let old = l.command(command_flags::ENABLE, EVIL);
        // (not fed: the attacker captured it)
        let mut later = Vec::new();
        for _ in 0..5 {
            later.push(l.command(command_flags::ENABLE, TAU));
        }
        for d in &later {
            l.feed(d, l.driver);
        }
        l.cycle();
        // The captured command, replayed from the driver's own address (spoofed) and from another.
        l.feed(&old, l.driver);
        l.feed(&old, attacker());
        for d in &later {
            l.feed(d, l.driver);
        }
        assert_eq!(l.server.torques_in_force(), TAU);
        // 200 ms later the same replay is also too old by its stamp.
        for _ in 0..200 {
            l.drive(TAU);
        }
        let stale_before = l.server.stats().stale_stamps;
        l.feed(&old, l.driver);
        assert_eq!(l.server.torques_in_force(), TAU);
        assert_eq!(l.server.stats().stale_stamps, stale_before + 1);
    }
}

#[test]
fn a_stamp_ahead_of_the_robot_clock_is_refused() {
    let mut l = Link::enabled(None);
    l.cmd_seq += 1;
    let ahead = forged(l.tx_seq, l.cmd_seq, l.robot_ns() + 1_000_000, command_flags::ENABLE, None);
    l.feed(&ahead, l.driver);
    assert_eq!(l.server.torques_in_force(), TAU);
    assert_eq!(l.server.stats().stale_stamps, 1);
}

#[test]
fn a_flood_during_a_walk_never_changes_a_torque() {
    for key in [None, Some(key())] {
        let mut l = Link::enabled(key.clone());
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for k in 0..200 {
            let tau = [0.1 * k as f64, 1.0, -1.0, 0.5];
            let c = l.command(command_flags::ENABLE, tau);
            l.feed(&c, l.driver);
            for _ in 0..50 {
                let r = next();
                let stamp = l.robot_ns();
                let d = match r % 4 {
                    // Random bytes.
                    0 => (0..(r >> 8) % 200).map(|_| next() as u8).collect(),
                    // Valid commands (plain or keyed) with random sequences, from elsewhere.
                    1 => forged(next() as u32, next() as u32, stamp, command_flags::ENABLE, key.as_ref()),
                    // Unkeyed forgeries claiming the driver's own address.
                    2 => forged(next() as u32, next() as u32, stamp, command_flags::ENABLE, None),
                    // Keyed with the wrong key, from the driver's address.
                    _ => forged(next() as u32, next() as u32, stamp, command_flags::ESTOP, Some(&wrong_key())),
                };
                let from = if r % 4 == 1 { attacker() } else { l.driver };
                l.feed(&d, from);
            }
            l.cycle();
            if key.is_some() {
                // Authenticated: nothing but the driver's own datagrams changes anything.
                assert_eq!(l.server.torques_in_force(), tau, "cycle {k}");
            }
            assert_eq!(l.server.reported_mode(), RobotMode::Enabled, "cycle {k}");
        }
        let s = l.server.stats();
        assert!(s.foreign > 2000, "{s:?}");
        if key.is_some() {
            assert!(s.auth_failures > 4000, "{s:?}");
            assert_eq!(s.commands_accepted, 202);
        }
    }
}

fn wrong_key() -> AuthKey {
    AuthKey::new(b"another key, also thirty-two b..").unwrap()
}

#[test]
fn with_a_key_unauthenticated_and_wrongly_keyed_datagrams_are_refused_before_pairing() {
    let mut l = Link::new(Some(key()));
    let stamp = l.robot_ns();
    l.feed(&forged(1, 1, stamp, command_flags::ENABLE, None), l.driver);
    l.feed(&forged(2, 2, stamp, command_flags::ENABLE, Some(&wrong_key())), l.driver);
    l.cycle();
    assert_eq!(l.server.reported_mode(), RobotMode::Disabled);
    assert_eq!(l.server.paired(), None);
    assert_eq!(l.server.stats().auth_failures, 2);
    assert_eq!(l.server.stats().commands_accepted, 0);
    // And a server without a key cannot check a tag: it refuses keyed datagrams.
    let mut plain = Link::new(None);
    let stamp = plain.robot_ns();
    plain.feed(&forged(1, 1, stamp, command_flags::ENABLE, Some(&key())), plain.driver);
    assert_eq!(plain.server.stats().auth_failures, 1);
}

#[test]
fn the_pairing_ends_on_disable_and_on_the_command_timeout() {
    let mut l = Link::enabled(None);
    let d = l.command(command_flags::DISABLE, [0.0; 4]);
    l.feed(&d, l.driver);
    l.cycle();
    assert_eq!(l.server.paired(), None);
    // Another driver may now enable it.
    let other: SocketAddr = "127.0.0.1:7".parse().unwrap();
    let e = forged(0, 1, l.robot_ns(), command_flags::ENABLE, None);
    l.feed(&e, other);
    l.cycle();
    assert_eq!(l.server.paired(), Some(other));
    // It falls silent: 21 ms later the robot switches off and the pairing ends.
    for _ in 0..22 {
        l.cycle();
    }
    assert_eq!(l.server.reported_mode(), RobotMode::Faulted);
    assert_eq!(l.server.stats().comm_timeouts, 1);
    assert_eq!(l.server.paired(), None);
    assert_eq!(l.server.stats().pairings, 2);
}
