//! The network transport: the driver (PC) and the robot's computer over UDP.
//!
//! - [`proto`]: the datagrams (below), [`proto::decode`] / [`proto::Packet::encode`];
//! - [`crc`]: CRC-32 (IEEE 802.3);
//! - [`auth`]: HMAC-SHA-256 authentication with a shared key (protocol version 2);
//! - [`tracker`]: receiver-side sequence accounting (lost, duplicated, reordered, corrupted,
//!   stale);
//! - [`client::UdpRobot`]: the driver side, a [`crate::Robot`];
//! - [`server::RobotServer`]: the robot side, in front of any [`crate::Robot`] (`amber robotd`
//!   serves the MuJoCo robot with it);
//! - [`lockstep::LockStepUdpRobot`]: both ends stepped together on a simulated clock (the
//!   lock-step tests of the UDP path);
//! - [`inject`]: seeded fault injection (drop, duplicate, reorder, corrupt) for tests.
//!
//! # Protocol, versions 1 and 2
//!
//! Version 1: the layout below, protected against damage by a CRC-32. Version 2: the same
//! datagram (version byte 2) followed by a 32-byte HMAC-SHA-256 tag, computed with a key shared
//! by the driver and the robot (`amber robotd --key FILE`, `amber run --robot-key FILE`) over
//! every byte before it (header, payload and CRC). A receiver with a key accepts only version
//! 2 datagrams with a valid tag; one without accepts only version 1 ([`proto::decode_with`]).
//!
//! One message per UDP datagram, fixed little-endian layout, no padding between fields, `f64`
//! = IEEE 754 binary64. Angles in rad, rates in rad/s, torques in N m, joints in the model's
//! order (leg 0 from the hip down, then leg 1; AMBER-3M: `left_hip, left_knee, right_hip,
//! right_knee`). Each side keeps one sequence counter for all
//! the datagrams it sends (+1 per datagram, wrapping at 2^32); the receiver detects lost,
//! duplicated and reordered datagrams from it ([`tracker`]) and corrupted ones from the CRC.
//!
//! ## Header (20 bytes) and trailer (4 bytes)
//!
//! | offset | size | type | field |
//! |---|---|---|---|
//! | 0 | 4 | `[u8; 4]` | magic, ASCII `"AMB3"` (0x41 0x4D 0x42 0x33) |
//! | 4 | 1 | `u8` | protocol version: 1, or 2 (authenticated: the tag follows the CRC) |
//! | 5 | 1 | `u8` | message type: 1 state, 2 command, 3 heartbeat, 4 fault |
//! | 6 | 2 | `u16` | payload length N (bytes); the datagram is exactly 24 + N bytes |
//! | 8 | 4 | `u32` | sequence number of the sender |
//! | 12 | 8 | `u64` | time stamp, the robot server's cycle clock (ns; cycles x period since the server started). Robot: time of sending. Driver: the newest robot time it has received (0 before any); the robot refuses a command or fault stamped ahead of its clock or more than 100 ms behind it (a replay) |
//! | 20 | N | | payload |
//! | 20 + N | 4 | `u32` | CRC-32 (IEEE 802.3: reflected poly 0xEDB88320, init 0xFFFFFFFF, final xor 0xFFFFFFFF; `"123456789"` -> 0xCBF43926) of bytes 0 .. 20 + N |
//! | 24 + N | 32 | `[u8; 32]` | version 2 only: HMAC-SHA-256 (RFC 2104) of bytes 0 .. 24 + N with the shared key |
//!
//! A receiver checks, in this order: length >= 24, magic, version (against whether it has a
//! key), N = length - 24 (- 32 in version 2), CRC, tag, type, payload layout (N of its joint
//! count: see Joint counts), and drops the datagram on the first failure
//! ([`proto::DecodeError`]).
//!
//! ## Joint counts
//! States and commands carry `NJ` joints, the robot's (AMBER-3M: 4; 1 to
//! [`proto::MAX_JOINTS`] = 8); their length says how many, nothing else does (AMBER-3M's
//! datagrams are the same bytes as before other joint counts existed). Both ends are built for
//! one joint count (`UdpRobot<NJ>`, `RobotServer<R, NJ>`); a state or command with a valid CRC
//! (and tag) whose length is another joint count's is refused as such
//! ([`proto::DecodeError::JointCount`], counted apart from corrupted datagrams), so a driver and
//! a robot of different joint counts never exchange torques: connecting fails at the robot's
//! first state, naming both counts ([`NetError::JointCount`]).
//!
//! ## Pairing and sequences (robot side, [`server`])
//! The robot obeys only the driver whose command enabled it (its address) until the robot is
//! disabled (by that driver's command, an e-stop or a fault) or its command timeout fires;
//! valid datagrams from any other address are counted and dropped, never applied. Without a
//! key each source address has its own sequences, so one forged datagram from elsewhere
//! cannot make the driver's look stale; a command sequence more than 4096 ahead is refused.
//! With a key, every valid datagram is the key holder's: one sequence, replays are duplicates.
//!
//! ## Clocks
//! Two robot clocks appear: the header stamp is the server's cycle clock (above); the state's
//! sample stamp is the robot backend's measurement clock (MuJoCo: simulated time, 0 at the
//! start and frozen until the first enable). The driver runs on the sample stamps (plans are
//! made for and interpolated at them); its mode changes (`DriverConfig::mode_changes`) are
//! seconds after the run's first sample, so a robot whose measurement clock reads 100 s at the
//! start gets them at the same moments of the run as one whose clock starts at 0.
//!
//! ## State (type 1, robot -> driver, every control cycle), N = 32 + 24 NJ (AMBER-3M: 128)
//!
//! Offsets for `NJ` joints, AMBER-3M's (`NJ` = 4) in brackets.
//!
//! | offset | size | type | field |
//! |---|---|---|---|
//! | 0 | 8 | `f64` | sample stamp: measurement time (s, the robot's measurement clock; see Clocks) |
//! | 8 | 8 NJ [32] | `f64[NJ]` | joint angles (encoders) |
//! | 8 + 8 NJ [40] | 8 NJ [32] | `f64[NJ]` | joint velocities |
//! | 8 + 16 NJ [72] | 8 | `f64` | torso pitch (IMU) |
//! | 16 + 16 NJ [80] | 8 | `f64` | torso pitch rate (IMU) |
//! | 24 + 16 NJ [88] | 1 | `u8` | mode: 0 disabled, 1 enabled, 2 faulted |
//! | 25 + 16 NJ [89] | 1 | `u8` | status bits: 0 e-stop latched, 1 safe torque off by command timeout |
//! | 26 + 16 NJ [90] | 2 | `u16` | fault code (0 none, 1 command timeout, 2 e-stop, 3 simulation diverged, 4 backend, 5 driver fault) |
//! | 28 + 16 NJ [92] | 4 | `u32` | command echo: command sequence of the newest command accepted (0 none) |
//! | 32 + 16 NJ [96] | 8 NJ [32] | `f64[NJ]` | torque command in force during the cycle, as commanded (before the robot saturates it to its limits; 0 when the motors are off) |
//!
//! ## Command (type 2, driver -> robot), N = 8 + 8 NJ (AMBER-3M: 40)
//!
//! | offset | size | type | field |
//! |---|---|---|---|
//! | 0 | 4 | `u32` | command sequence (+1 per command, never 0); not newer than the newest accepted, or more than 4096 ahead of it -> ignored |
//! | 4 | 1 | `u8` | flags: bit 0 enable, bit 1 disable, bit 2 e-stop, bit 3 clear fault (applied in the order e-stop, disable, clear fault, enable; idempotent) |
//! | 5 | 3 | | reserved, 0 |
//! | 8 | 8 NJ [32] | `f64[NJ]` | joint torques, applied when enabled (the robot saturates them to its limits) |
//!
//! ## Heartbeat (type 3, both directions), N = 24
//!
//! | offset | size | type | field |
//! |---|---|---|---|
//! | 0 | 1 | `u8` | sender: 0 driver, 1 robot |
//! | 1 | 1 | `u8` | flags: bit 0 reply |
//! | 2 | 1 | `u8` | mode (robot: its mode; driver: the mode it wants) |
//! | 3 | 1 | | reserved, 0 |
//! | 4 | 2 | `u16` | sender's fault code |
//! | 6 | 2 | | reserved, 0 |
//! | 8 | 4 | `u32` | reply: sequence number of the heartbeat answered; else 0 |
//! | 12 | 4 | | reserved, 0 |
//! | 16 | 8 | `u64` | origin time (ns, the requester's own clock), copied unchanged into the reply |
//!
//! The robot answers every driver heartbeat that is not a reply at once (round-trip time =
//! now - origin time on the driver's clock), and sends its own every 100 ms.
//!
//! ## Fault (type 4, both directions), N = 4 + L
//!
//! | offset | size | type | field |
//! |---|---|---|---|
//! | 0 | 2 | `u16` | fault code (as in the state) |
//! | 2 | 2 | `u16` | text length L, at most 1024 |
//! | 4 | L | UTF-8 | text |
//!
//! The robot sends one when its fault code becomes non-zero (the code stays in every state).
//! A fault from the driver latches an e-stop (code 5) on the robot.
//!
//! ## Timing and safety
//! - Robot: a state every cycle (1 ms); safe torque off (motors off, mode faulted, code 1,
//!   status bit 1) when enabled and no command arrived for the command timeout (default
//!   20 ms); faults and the e-stop latch until a command with the clear-fault flag.
//! - Driver: a command per cycle, a heartbeat every 10 ms; comm loss = no state for 5 ms
//!   ([`crate::RobotError::StaleState`]).

pub mod auth;
pub mod client;
pub mod crc;
pub mod inject;
pub mod lockstep;
pub mod proto;
pub mod server;
mod sys;
pub mod tracker;

use std::fmt;
use std::net::SocketAddr;
use std::time::Duration;

pub use crate::realtime::set_realtime_priority;
pub use auth::AuthKey;
pub use client::{LatencyStats, LinkStats, UdpConfig, UdpRobot};
pub use inject::{FaultInjection, FaultInjector};
pub use lockstep::LockStepUdpRobot;
pub use proto::{decode, decode_with, DecodeError, Packet, Payload};
pub use server::{CycleInfo, RobotServer, ServerConfig, ServerHandle, ServerStats};
pub use tracker::{LinkCounters, SeqTracker};

use crate::error::RobotError;

/// Errors of setting up and running the transport (per-call robot errors are
/// [`RobotError`]s).
#[derive(Debug)]
pub enum NetError {
    /// A socket call failed.
    Io {
        /// What was tried.
        op: &'static str,
        /// The OS error.
        error: std::io::Error,
    },
    /// A configuration value is out of range.
    InvalidConfig(String),
    /// The robot has another joint count than the driver (its states are refused).
    JointCount {
        /// The robot's address.
        addr: SocketAddr,
        /// The robot's joint count (of its state messages' length).
        robot: usize,
        /// The driver's joint count.
        driver: usize,
    },
    /// No state arrived from the robot while connecting.
    NoRobot {
        /// The robot's address.
        addr: SocketAddr,
        /// How long it was waited for.
        waited: Duration,
    },
    /// The robot behind a server can no longer run.
    Robot(RobotError),
    /// A server thread panicked.
    Thread(String),
}

impl NetError {
    pub(crate) fn io(op: &'static str, error: std::io::Error) -> Self {
        NetError::Io { op, error }
    }
}

impl fmt::Display for NetError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            NetError::Io { op, error } => write!(f, "{op}: {error}"),
            NetError::InvalidConfig(s) => write!(f, "invalid configuration: {s}"),
            NetError::NoRobot { addr, waited } => {
                write!(f, "no state from the robot at {addr} within {:.0} ms", waited.as_secs_f64() * 1e3)
            }
            NetError::JointCount { addr, robot, driver } => write!(
                f,
                "the robot at {addr} has {robot} joints, this driver is for {driver}: its states are refused \
                 (serve and drive the same robot model)"
            ),
            NetError::Robot(e) => write!(f, "robot: {e}"),
            NetError::Thread(s) => write!(f, "server thread: {s}"),
        }
    }
}

impl std::error::Error for NetError {}
