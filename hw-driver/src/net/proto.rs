//! The wire format: encoding and decoding of datagrams (see the table in [`crate::net`]).
//!
//! The messages are generic over the robot's joint count `NJ` (AMBER-3M's four by default, at
//! most [`MAX_JOINTS`]): a state's payload is [`state_len`]`(NJ)` = 32 + 24 NJ bytes, a command's
//! [`command_len`]`(NJ)` = 8 + 8 NJ, AMBER-3M's 128 and 40. A receiver tells a valid message of
//! another joint count (its CRC, and tag, hold; its length is that of another `NJ`) from a
//! corrupt one: [`DecodeError::JointCount`] names both counts.
//!
//! [`decode`] never panics, whatever the bytes: every read is bounds-checked and every failure
//! is a [`DecodeError`].

use std::fmt;

use super::auth::{AuthKey, TAG_LEN};
use super::crc::crc32;
use crate::robot::{RobotMode, SensorSample, NUM_JOINTS};

/// The largest joint count the protocol carries (four joints per leg: the most the model
/// loader makes, `models::with_nq!`'s 11 coordinates).
pub const MAX_JOINTS: usize = 8;

/// Payload length of a state message of `nj` joints: stamp, angles, rates, pitch and its rate,
/// mode, status, fault code, command echo, torques (the table in [`crate::net`]).
pub const fn state_len(nj: usize) -> usize {
    8 + 8 * nj + 8 * nj + 8 + 8 + 1 + 1 + 2 + 4 + 8 * nj
}

/// Payload length of a command message of `nj` joints: command sequence, flags, 3 reserved
/// bytes, torques.
pub const fn command_len(nj: usize) -> usize {
    4 + 1 + 3 + 8 * nj
}

/// The joint count whose `msg_type` payload is `len` bytes long, if any in `1..=MAX_JOINTS`
/// (states and commands only: the other messages have no joints).
pub fn joint_count_of(msg_type: MsgType, len: usize) -> Option<usize> {
    (1..=MAX_JOINTS).find(|&nj| match msg_type {
        MsgType::State => len == state_len(nj),
        MsgType::Command => len == command_len(nj),
        MsgType::Heartbeat | MsgType::Fault => false,
    })
}

/// The four magic bytes at offset 0: ASCII "AMB3".
pub const MAGIC: [u8; 4] = *b"AMB3";
/// Protocol version of an unauthenticated datagram.
pub const VERSION: u8 = 1;
/// Protocol version of an authenticated datagram: version 1 followed by an HMAC-SHA-256 tag
/// ([`super::auth`]).
pub const VERSION_AUTH: u8 = 2;
/// Header length (bytes before the payload).
pub const HEADER_LEN: usize = 20;
/// CRC trailer length.
pub const CRC_LEN: usize = 4;
/// Smallest datagram: header and CRC, empty payload.
pub const MIN_DATAGRAM: usize = HEADER_LEN + CRC_LEN;
/// Largest fault text (bytes of UTF-8).
pub const MAX_FAULT_TEXT: usize = 1024;
/// Largest datagram this protocol produces (an authenticated fault message with the longest
/// text; a state of [`MAX_JOINTS`] is shorter).
pub const MAX_DATAGRAM: usize = MIN_DATAGRAM + 4 + MAX_FAULT_TEXT + TAG_LEN;
const _: () = assert!(state_len(MAX_JOINTS) <= 4 + MAX_FAULT_TEXT);

/// Payload length of AMBER-3M's state message (four joints).
pub const STATE_LEN: usize = state_len(NUM_JOINTS);
/// Payload length of AMBER-3M's command message.
pub const COMMAND_LEN: usize = command_len(NUM_JOINTS);
const _: () = assert!(STATE_LEN == 128 && COMMAND_LEN == 40);
/// Payload length of a heartbeat message.
pub const HEARTBEAT_LEN: usize = 24;

/// Message types (header byte 5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum MsgType {
    /// Robot -> driver, every control cycle: the sensor sample, mode, fault code.
    State = 1,
    /// Driver -> robot: the joint torques, command sequence, mode flags.
    Command = 2,
    /// Both directions: liveness, and round-trip time when answered.
    Heartbeat = 3,
    /// Both directions: a fault code and a text (robot: a fault was set; driver: a driver-side
    /// fault, which the robot treats as an e-stop).
    Fault = 4,
}

impl MsgType {
    /// The type for a header byte.
    pub fn from_u8(b: u8) -> Option<Self> {
        Some(match b {
            1 => MsgType::State,
            2 => MsgType::Command,
            3 => MsgType::Heartbeat,
            4 => MsgType::Fault,
            _ => return None,
        })
    }
}

/// Fault codes (state byte 90, heartbeat byte 4, fault byte 0). Unknown codes are passed on.
pub mod fault_code {
    /// No fault.
    pub const NONE: u16 = 0;
    /// Robot side: no command within the command timeout while enabled (safe torque off).
    pub const COMMAND_TIMEOUT: u16 = 1;
    /// E-stop requested (command flag, or a fault message from the driver); latched until a
    /// clear-fault command.
    pub const ESTOP: u16 = 2;
    /// The simulated robot diverged.
    pub const SIM_DIVERGED: u16 = 3;
    /// Any other fault of the robot backend (motor driver, bus).
    pub const BACKEND: u16 = 4;
    /// A fault message from the driver (its safety layer tripped).
    pub const DRIVER: u16 = 5;

    /// A short name for a code.
    pub fn name(code: u16) -> &'static str {
        match code {
            NONE => "none",
            COMMAND_TIMEOUT => "command timeout",
            ESTOP => "e-stop",
            SIM_DIVERGED => "simulation diverged",
            BACKEND => "backend",
            DRIVER => "driver fault",
            _ => "unknown",
        }
    }
}

/// Command flag bits (command byte 4). Each is a request, applied on receipt and idempotent,
/// in the order e-stop, disable, clear-fault, enable.
pub mod command_flags {
    /// Switch the motors on (refused while a fault or the e-stop is latched).
    pub const ENABLE: u8 = 1 << 0;
    /// Switch the motors off (zero torque).
    pub const DISABLE: u8 = 1 << 1;
    /// E-stop: motors off, latched (mode faulted, code ESTOP) until CLEAR_FAULT.
    pub const ESTOP: u8 = 1 << 2;
    /// Clear the latched fault / e-stop; the robot goes to disabled.
    pub const CLEAR_FAULT: u8 = 1 << 3;
}

/// State status bits (state byte 89).
pub mod status_flags {
    /// The e-stop is latched.
    pub const ESTOP_LATCHED: u8 = 1 << 0;
    /// Safe torque off because no command arrived within the robot's command timeout.
    pub const COMMAND_TIMEOUT: u8 = 1 << 1;
}

/// Heartbeat flag bits (heartbeat byte 1).
pub mod heartbeat_flags {
    /// This heartbeat answers the peer's heartbeat `echo_seq` (its `origin_ns` is copied).
    pub const REPLY: u8 = 1 << 0;
}

/// Who sent a heartbeat.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// The PC running the driver (byte value 0).
    Driver,
    /// The robot's computer (byte value 1).
    Robot,
}

/// The header fields a sender chooses (magic, version, type and length are implied).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// Per-sender datagram counter, +1 for every datagram of any type, wrapping at 2^32.
    pub seq: u32,
    /// Robot clock (ns). Robot: time of sending. Driver: the newest robot time it has seen
    /// (0 before any state).
    pub stamp_ns: u64,
}

/// Robot -> driver, once per control cycle (a robot of `NJ` joints).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateMsg<const NJ: usize = NUM_JOINTS> {
    /// The sensor sample (its stamp: measurement time, s of the robot clock).
    pub sample: SensorSample<NJ>,
    /// Motor power state.
    pub mode: RobotMode,
    /// [`status_flags`] bits.
    pub status: u8,
    /// Active fault ([`fault_code`]), 0 = none.
    pub fault_code: u16,
    /// Command sequence of the newest command the robot accepted (0 = none yet).
    pub cmd_echo: u32,
    /// The torque command in force during the cycle that produced the sample (N m, as
    /// commanded: before the robot's own saturation to its limits; zero when the motors are
    /// off).
    pub applied_torques: [f64; NJ],
}

/// Driver -> robot (a robot of `NJ` joints).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandMsg<const NJ: usize = NUM_JOINTS> {
    /// Command counter (+1 per command, wrapping, 0 is never sent); the robot ignores a command
    /// not newer than the newest it accepted.
    pub cmd_seq: u32,
    /// [`command_flags`] bits.
    pub flags: u8,
    /// Joint torques (N m), the model's joint order (`JOINT_NAMES` for AMBER-3M).
    pub torques: [f64; NJ],
}

/// Both directions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HeartbeatMsg {
    /// Sender.
    pub role: Role,
    /// [`heartbeat_flags`] bits.
    pub flags: u8,
    /// Robot: its mode. Driver: the mode it wants.
    pub mode: RobotMode,
    /// Sender's active fault code.
    pub fault_code: u16,
    /// In a reply: header `seq` of the heartbeat answered; else 0.
    pub echo_seq: u32,
    /// Requester's local clock (ns); copied unchanged into the reply.
    pub origin_ns: u64,
}

/// Both directions: a fault, with a human-readable text.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultMsg {
    /// [`fault_code`].
    pub code: u16,
    /// UTF-8, at most [`MAX_FAULT_TEXT`] bytes (longer texts are cut at a char boundary).
    pub text: String,
}

/// A message body (states and commands of a robot of `NJ` joints).
#[derive(Clone, Debug, PartialEq)]
pub enum Payload<const NJ: usize = NUM_JOINTS> {
    /// See [`StateMsg`].
    State(StateMsg<NJ>),
    /// See [`CommandMsg`].
    Command(CommandMsg<NJ>),
    /// See [`HeartbeatMsg`].
    Heartbeat(HeartbeatMsg),
    /// See [`FaultMsg`].
    Fault(FaultMsg),
}

impl<const NJ: usize> Payload<NJ> {
    /// Its message type.
    pub fn msg_type(&self) -> MsgType {
        match self {
            Payload::State(_) => MsgType::State,
            Payload::Command(_) => MsgType::Command,
            Payload::Heartbeat(_) => MsgType::Heartbeat,
            Payload::Fault(_) => MsgType::Fault,
        }
    }
}

/// A whole datagram.
#[derive(Clone, Debug, PartialEq)]
pub struct Packet<const NJ: usize = NUM_JOINTS> {
    /// Sequence and time stamp.
    pub header: Header,
    /// Body.
    pub payload: Payload<NJ>,
}

/// Why a datagram was rejected.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// Shorter than header + CRC.
    TooShort {
        /// Datagram length.
        len: usize,
    },
    /// The first four bytes are not "AMB3".
    BadMagic([u8; 4]),
    /// A protocol version this implementation does not speak.
    BadVersion(u8),
    /// The datagram length disagrees with the header's payload length (truncated or padded).
    BadLength {
        /// Payload length in the header.
        declared: usize,
        /// Payload bytes present.
        actual: usize,
    },
    /// An unauthenticated (version 1) datagram at a receiver that has a key.
    Unauthenticated,
    /// An authenticated (version 2) datagram at a receiver that has no key.
    NoKey,
    /// The HMAC-SHA-256 tag does not match: forged, or sent with another key.
    BadTag,
    /// CRC mismatch (corrupted in transit).
    BadCrc {
        /// The CRC in the datagram.
        received: u32,
        /// The CRC of the bytes received.
        computed: u32,
    },
    /// Unknown message type byte.
    UnknownType(u8),
    /// A valid state or command (CRC and tag hold) of a robot of another joint count: its
    /// payload length is that of `found` joints, this end's robot has `expected`.
    JointCount {
        /// The message type.
        msg_type: MsgType,
        /// This end's joint count.
        expected: usize,
        /// The joint count of the message's length.
        found: usize,
    },
    /// The payload does not fit its type (wrong length, invalid enum byte, bad UTF-8).
    BadPayload {
        /// The message type.
        msg_type: MsgType,
        /// What is wrong.
        reason: &'static str,
    },
}

impl DecodeError {
    /// True for a failure of authentication (as opposed to damage in transit).
    pub fn is_auth(&self) -> bool {
        matches!(self, DecodeError::Unauthenticated | DecodeError::NoKey | DecodeError::BadTag)
    }
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DecodeError::TooShort { len } => write!(f, "datagram of {len} bytes is shorter than {MIN_DATAGRAM}"),
            DecodeError::BadMagic(m) => write!(f, "bad magic {m:02x?}"),
            DecodeError::BadVersion(v) => write!(f, "protocol version {v}, expected {VERSION}"),
            DecodeError::BadLength { declared, actual } => {
                write!(f, "payload length {declared} in the header, {actual} bytes present")
            }
            DecodeError::BadCrc { received, computed } => {
                write!(f, "CRC mismatch: datagram says {received:#010x}, bytes give {computed:#010x}")
            }
            DecodeError::Unauthenticated => write!(f, "unauthenticated datagram (version 1) but a key is set"),
            DecodeError::NoKey => write!(f, "authenticated datagram (version 2) but no key is set"),
            DecodeError::BadTag => write!(f, "HMAC-SHA-256 tag mismatch (forged, or another key)"),
            DecodeError::UnknownType(t) => write!(f, "unknown message type {t}"),
            DecodeError::JointCount { msg_type, expected, found } => {
                write!(f, "a {msg_type:?} message of a robot of {found} joints; this end's robot has {expected}")
            }
            DecodeError::BadPayload { msg_type, reason } => write!(f, "bad {msg_type:?} payload: {reason}"),
        }
    }
}

impl std::error::Error for DecodeError {}

fn mode_to_u8(m: RobotMode) -> u8 {
    match m {
        RobotMode::Disabled => 0,
        RobotMode::Enabled => 1,
        RobotMode::Faulted => 2,
    }
}

fn mode_from_u8(b: u8) -> Option<RobotMode> {
    Some(match b {
        0 => RobotMode::Disabled,
        1 => RobotMode::Enabled,
        2 => RobotMode::Faulted,
        _ => return None,
    })
}

fn put_f64s(buf: &mut Vec<u8>, v: &[f64]) {
    for x in v {
        buf.extend_from_slice(&x.to_le_bytes());
    }
}

/// Bounds-checked little-endian reads over a payload of verified length.
struct Rd<'a> {
    b: &'a [u8],
    at: usize,
}

impl Rd<'_> {
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        if let Some(s) = self.b.get(self.at..self.at + N) {
            out.copy_from_slice(s);
        }
        self.at += N;
        out
    }
    fn u8(&mut self) -> u8 {
        self.take::<1>()[0]
    }
    fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.take())
    }
    fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.take())
    }
    fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.take())
    }
    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take())
    }
    fn f64s<const N: usize>(&mut self) -> [f64; N] {
        std::array::from_fn(|_| self.f64())
    }
}

fn cut_utf8(s: &str, max: usize) -> &str {
    if s.len() <= max {
        return s;
    }
    let mut end = max;
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

impl Packet {
    /// A packet of AMBER-3M's joint count ([`Packet::of`] for any).
    pub fn new(seq: u32, stamp_ns: u64, payload: Payload) -> Self {
        Packet::of(seq, stamp_ns, payload)
    }
}

impl<const NJ: usize> Packet<NJ> {
    /// A packet of a robot of `NJ` joints.
    pub fn of(seq: u32, stamp_ns: u64, payload: Payload<NJ>) -> Self {
        Packet { header: Header { seq, stamp_ns }, payload }
    }

    /// Append the (unauthenticated, version 1) datagram to `buf` (cleared first).
    pub fn encode_into(&self, buf: &mut Vec<u8>) {
        self.encode_into_with(buf, None)
    }

    /// Append the datagram to `buf` (cleared first): version 1 without a key, version 2 (the
    /// HMAC-SHA-256 tag of everything before it appended after the CRC) with one.
    pub fn encode_into_with(&self, buf: &mut Vec<u8>, key: Option<&AuthKey>) {
        const { assert!(NJ >= 1 && NJ <= MAX_JOINTS, "the protocol carries 1 to MAX_JOINTS joints") };
        buf.clear();
        buf.extend_from_slice(&MAGIC);
        buf.push(if key.is_some() { VERSION_AUTH } else { VERSION });
        buf.push(self.payload.msg_type() as u8);
        buf.extend_from_slice(&[0, 0]); // payload length, patched below
        buf.extend_from_slice(&self.header.seq.to_le_bytes());
        buf.extend_from_slice(&self.header.stamp_ns.to_le_bytes());
        match &self.payload {
            Payload::State(s) => {
                buf.extend_from_slice(&s.sample.stamp.to_le_bytes());
                put_f64s(buf, &s.sample.joint_pos);
                put_f64s(buf, &s.sample.joint_vel);
                put_f64s(buf, &[s.sample.torso_pitch, s.sample.torso_pitch_rate]);
                buf.push(mode_to_u8(s.mode));
                buf.push(s.status);
                buf.extend_from_slice(&s.fault_code.to_le_bytes());
                buf.extend_from_slice(&s.cmd_echo.to_le_bytes());
                put_f64s(buf, &s.applied_torques);
            }
            Payload::Command(c) => {
                buf.extend_from_slice(&c.cmd_seq.to_le_bytes());
                buf.extend_from_slice(&[c.flags, 0, 0, 0]);
                put_f64s(buf, &c.torques);
            }
            Payload::Heartbeat(h) => {
                let role = match h.role {
                    Role::Driver => 0,
                    Role::Robot => 1,
                };
                buf.extend_from_slice(&[role, h.flags, mode_to_u8(h.mode), 0]);
                buf.extend_from_slice(&h.fault_code.to_le_bytes());
                buf.extend_from_slice(&[0, 0]);
                buf.extend_from_slice(&h.echo_seq.to_le_bytes());
                buf.extend_from_slice(&[0, 0, 0, 0]);
                buf.extend_from_slice(&h.origin_ns.to_le_bytes());
            }
            Payload::Fault(fm) => {
                let text = cut_utf8(&fm.text, MAX_FAULT_TEXT);
                buf.extend_from_slice(&fm.code.to_le_bytes());
                buf.extend_from_slice(&(text.len() as u16).to_le_bytes());
                buf.extend_from_slice(text.as_bytes());
            }
        }
        let n = (buf.len() - HEADER_LEN) as u16;
        buf[6..8].copy_from_slice(&n.to_le_bytes());
        let crc = crc32(buf);
        buf.extend_from_slice(&crc.to_le_bytes());
        if let Some(k) = key {
            let tag = k.tag(buf);
            buf.extend_from_slice(&tag);
        }
    }

    /// The datagram.
    pub fn encode(&self) -> Vec<u8> {
        let mut buf = Vec::with_capacity(MIN_DATAGRAM + state_len(NJ));
        self.encode_into(&mut buf);
        buf
    }
}

/// Decode one unauthenticated (version 1) datagram of AMBER-3M's joint count; see
/// [`decode_with`].
pub fn decode(bytes: &[u8]) -> Result<Packet, DecodeError> {
    decode_with(bytes, None)
}

/// Decode one datagram of AMBER-3M's joint count ([`Packet::decode`] for any).
pub fn decode_with(bytes: &[u8], key: Option<&AuthKey>) -> Result<Packet, DecodeError> {
    Packet::decode(bytes, key)
}

impl<const NJ: usize> Packet<NJ> {
    /// Decode one datagram of a robot of `NJ` joints. Checks, in this order: length >= 24,
    /// magic, version (1 without a key, 2 with one: a receiver that has a key accepts nothing
    /// unauthenticated, and one that has none cannot check a tag), payload length against the
    /// datagram length, CRC, tag, message type, payload layout (a state or command of another
    /// joint count: [`DecodeError::JointCount`]).
    pub fn decode(bytes: &[u8], key: Option<&AuthKey>) -> Result<Self, DecodeError> {
        decode_n(bytes, key)
    }
}

fn decode_n<const NJ: usize>(bytes: &[u8], key: Option<&AuthKey>) -> Result<Packet<NJ>, DecodeError> {
    const { assert!(NJ >= 1 && NJ <= MAX_JOINTS, "the protocol carries 1 to MAX_JOINTS joints") };
    if bytes.len() < MIN_DATAGRAM {
        return Err(DecodeError::TooShort { len: bytes.len() });
    }
    let mut h = Rd { b: bytes, at: 0 };
    let magic: [u8; 4] = h.take();
    if magic != MAGIC {
        return Err(DecodeError::BadMagic(magic));
    }
    let version = h.u8();
    let tag_len = match (version, key) {
        (VERSION, None) => 0,
        (VERSION_AUTH, Some(_)) => TAG_LEN,
        (VERSION, Some(_)) => return Err(DecodeError::Unauthenticated),
        (VERSION_AUTH, None) => return Err(DecodeError::NoKey),
        _ => return Err(DecodeError::BadVersion(version)),
    };
    let type_byte = h.u8();
    let declared = h.u16() as usize;
    if bytes.len() < MIN_DATAGRAM + tag_len {
        return Err(DecodeError::TooShort { len: bytes.len() });
    }
    let actual = bytes.len() - MIN_DATAGRAM - tag_len;
    if declared != actual {
        return Err(DecodeError::BadLength { declared, actual });
    }
    let seq = h.u32();
    let stamp_ns = h.u64();
    let body_end = HEADER_LEN + declared;
    let received = u32::from_le_bytes([bytes[body_end], bytes[body_end + 1], bytes[body_end + 2], bytes[body_end + 3]]);
    let computed = crc32(&bytes[..body_end]);
    if received != computed {
        return Err(DecodeError::BadCrc { received, computed });
    }
    if let Some(k) = key {
        let signed = body_end + CRC_LEN;
        if !k.verify(&bytes[..signed], &bytes[signed..]) {
            return Err(DecodeError::BadTag);
        }
    }
    let msg_type = MsgType::from_u8(type_byte).ok_or(DecodeError::UnknownType(type_byte))?;
    let body = &bytes[HEADER_LEN..body_end];
    let bad = |reason| DecodeError::BadPayload { msg_type, reason };
    // A wrong length: another robot's message when it is that of another joint count.
    let other_robot = |reason| match joint_count_of(msg_type, body.len()) {
        Some(found) => DecodeError::JointCount { msg_type, expected: NJ, found },
        None => bad(reason),
    };
    let mut r = Rd { b: body, at: 0 };
    let payload = match msg_type {
        MsgType::State => {
            if body.len() != state_len(NJ) {
                return Err(other_robot("state payload not 32 + 24 n bytes for a joint count n of 1 to 8"));
            }
            let stamp = r.f64();
            let joint_pos = r.f64s();
            let joint_vel = r.f64s();
            let torso_pitch = r.f64();
            let torso_pitch_rate = r.f64();
            let mode = mode_from_u8(r.u8()).ok_or(bad("mode byte not 0, 1 or 2"))?;
            let status = r.u8();
            let fault_code = r.u16();
            let cmd_echo = r.u32();
            let applied_torques = r.f64s();
            Payload::State(StateMsg {
                sample: SensorSample { stamp, joint_pos, joint_vel, torso_pitch, torso_pitch_rate },
                mode,
                status,
                fault_code,
                cmd_echo,
                applied_torques,
            })
        }
        MsgType::Command => {
            if body.len() != command_len(NJ) {
                return Err(other_robot("command payload not 8 + 8 n bytes for a joint count n of 1 to 8"));
            }
            let cmd_seq = r.u32();
            let flags = r.u8();
            let _reserved: [u8; 3] = r.take();
            let torques = r.f64s();
            Payload::Command(CommandMsg { cmd_seq, flags, torques })
        }
        MsgType::Heartbeat => {
            if body.len() != HEARTBEAT_LEN {
                return Err(bad("heartbeat payload must be 24 bytes"));
            }
            let role = match r.u8() {
                0 => Role::Driver,
                1 => Role::Robot,
                _ => return Err(bad("role byte not 0 or 1")),
            };
            let flags = r.u8();
            let mode = mode_from_u8(r.u8()).ok_or(bad("mode byte not 0, 1 or 2"))?;
            let _reserved = r.u8();
            let fault_code = r.u16();
            let _reserved = r.u16();
            let echo_seq = r.u32();
            let _reserved = r.u32();
            let origin_ns = r.u64();
            Payload::Heartbeat(HeartbeatMsg { role, flags, mode, fault_code, echo_seq, origin_ns })
        }
        MsgType::Fault => {
            if body.len() < 4 {
                return Err(bad("fault payload shorter than 4 bytes"));
            }
            let code = r.u16();
            let len = r.u16() as usize;
            if len > MAX_FAULT_TEXT {
                return Err(bad("fault text longer than 1024 bytes"));
            }
            if body.len() != 4 + len {
                return Err(bad("fault text length disagrees with the payload length"));
            }
            let text = std::str::from_utf8(&body[4..]).map_err(|_| bad("fault text is not UTF-8"))?;
            Payload::Fault(FaultMsg { code, text: text.to_string() })
        }
    };
    Ok(Packet { header: Header { seq, stamp_ns }, payload })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensors::Rng;

    fn state() -> Packet {
        let sample = SensorSample {
            stamp: 1.234,
            joint_pos: [0.1, -0.2, 0.3, -0.4],
            joint_vel: [1.0, -2.0, 3.0, -4.0],
            torso_pitch: -0.05,
            torso_pitch_rate: 0.7,
        };
        Packet::new(
            7,
            1_234_000_000,
            Payload::State(StateMsg {
                sample,
                mode: RobotMode::Enabled,
                status: status_flags::ESTOP_LATCHED,
                fault_code: fault_code::ESTOP,
                cmd_echo: 41,
                applied_torques: [10.0, -20.0, 30.5, -100.0],
            }),
        )
    }

    fn all() -> Vec<Packet> {
        vec![
            state(),
            Packet::new(
                u32::MAX,
                5,
                Payload::Command(CommandMsg {
                    cmd_seq: 99,
                    flags: command_flags::ENABLE | command_flags::CLEAR_FAULT,
                    torques: [1.5, -2.5, 3.5, f64::MAX],
                }),
            ),
            Packet::new(
                0,
                u64::MAX,
                Payload::Heartbeat(HeartbeatMsg {
                    role: Role::Robot,
                    flags: heartbeat_flags::REPLY,
                    mode: RobotMode::Faulted,
                    fault_code: 1,
                    echo_seq: 12345,
                    origin_ns: 987_654_321,
                }),
            ),
            Packet::new(3, 4, Payload::Fault(FaultMsg { code: 1, text: "no command for 20 ms — torque off".into() })),
            Packet::new(3, 4, Payload::Fault(FaultMsg { code: 0, text: String::new() })),
        ]
    }

    #[test]
    fn round_trip_every_type() {
        for p in all() {
            let bytes = p.encode();
            assert_eq!(decode(&bytes).unwrap(), p);
        }
        let lens: Vec<usize> = all().iter().map(|p| p.encode().len()).collect();
        assert_eq!(&lens[..3], &[MIN_DATAGRAM + STATE_LEN, MIN_DATAGRAM + COMMAND_LEN, MIN_DATAGRAM + HEARTBEAT_LEN]);
    }

    #[test]
    fn layout_matches_the_table() {
        let b = state().encode();
        assert_eq!(&b[0..4], b"AMB3");
        assert_eq!(b[4], 1);
        assert_eq!(b[5], 1);
        assert_eq!(u16::from_le_bytes([b[6], b[7]]), 128);
        assert_eq!(u32::from_le_bytes(b[8..12].try_into().unwrap()), 7);
        assert_eq!(u64::from_le_bytes(b[12..20].try_into().unwrap()), 1_234_000_000);
        let p = &b[20..];
        assert_eq!(f64::from_le_bytes(p[0..8].try_into().unwrap()), 1.234);
        assert_eq!(f64::from_le_bytes(p[8..16].try_into().unwrap()), 0.1);
        assert_eq!(f64::from_le_bytes(p[72..80].try_into().unwrap()), -0.05);
        assert_eq!(p[88], 1);
        assert_eq!(p[89], 1);
        assert_eq!(u16::from_le_bytes([p[90], p[91]]), 2);
        assert_eq!(u32::from_le_bytes(p[92..96].try_into().unwrap()), 41);
        assert_eq!(f64::from_le_bytes(p[120..128].try_into().unwrap()), -100.0);
        assert_eq!(u32::from_le_bytes(b[148..152].try_into().unwrap()), crc32(&b[..148]));
    }

    #[test]
    fn typed_errors() {
        let good = state().encode();
        assert_eq!(decode(&good[..10]), Err(DecodeError::TooShort { len: 10 }));
        let mut b = good.clone();
        b[0] = b'X';
        assert!(matches!(decode(&b), Err(DecodeError::BadMagic(_))));
        let mut b = good.clone();
        b[4] = 3;
        assert_eq!(decode(&b), Err(DecodeError::BadVersion(3)));
        assert_eq!(decode(&good[..good.len() - 1]), Err(DecodeError::BadLength { declared: 128, actual: 127 }));
        let mut b = good.clone();
        b[30] ^= 0x10;
        assert!(matches!(decode(&b), Err(DecodeError::BadCrc { .. })));
        // An unknown type with a valid CRC.
        let mut b = good[..good.len() - 4].to_vec();
        b[5] = 9;
        let crc = crc32(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        assert_eq!(decode(&b), Err(DecodeError::UnknownType(9)));
        // A state with an invalid mode byte and a valid CRC.
        let mut b = good[..good.len() - 4].to_vec();
        b[20 + 88] = 7;
        let crc = crc32(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        assert!(matches!(decode(&b), Err(DecodeError::BadPayload { msg_type: MsgType::State, .. })));
    }

    #[test]
    fn authenticated_datagrams_round_trip_and_every_bit_flip_or_wrong_key_is_refused() {
        let key = AuthKey::new(b"0123456789abcdef0123456789abcdef").unwrap();
        let other = AuthKey::new(b"0123456789abcdef0123456789abcdeF").unwrap();
        for p in all() {
            let mut b = Vec::new();
            p.encode_into_with(&mut b, Some(&key));
            assert_eq!(b[4], VERSION_AUTH);
            assert_eq!(b.len(), p.encode().len() + TAG_LEN);
            assert_eq!(decode_with(&b, Some(&key)).unwrap(), p);
            assert_eq!(decode_with(&b, Some(&other)), Err(DecodeError::BadTag));
            assert_eq!(decode_with(&b, None), Err(DecodeError::NoKey));
            assert_eq!(decode_with(&p.encode(), Some(&key)), Err(DecodeError::Unauthenticated));
            // A forger who fixes the CRC after changing the payload still lacks the tag.
            let mut forged = b.clone();
            let end = forged.len() - TAG_LEN - CRC_LEN;
            forged[end - 1] ^= 1;
            let crc = crc32(&forged[..end]);
            forged[end..end + CRC_LEN].copy_from_slice(&crc.to_le_bytes());
            assert_eq!(decode_with(&forged, Some(&key)), Err(DecodeError::BadTag));
            for bit in 0..b.len() * 8 {
                let mut f = b.clone();
                f[bit / 8] ^= 1 << (bit % 8);
                assert!(decode_with(&f, Some(&key)).is_err(), "flip of bit {bit} accepted");
            }
            for cut in 0..b.len() {
                assert!(decode_with(&b[..cut], Some(&key)).is_err(), "truncation to {cut} accepted");
            }
        }
    }

    #[test]
    fn long_fault_text_is_cut_at_a_char_boundary() {
        let text: String = "é".repeat(700); // 1400 bytes
        let p = Packet::new(1, 2, Payload::Fault(FaultMsg { code: 4, text }));
        let b = p.encode();
        assert!(b.len() <= MAX_DATAGRAM);
        match decode(&b).unwrap().payload {
            Payload::Fault(f) => assert_eq!(f.text.len(), 1024),
            other => panic!("{other:?}"),
        }
    }

    /// Fuzz-style: random bytes, random truncations, random bit flips of valid datagrams. No
    /// panic; every single bit flip is caught (CRC-32 detects all 1-bit errors).
    #[test]
    fn decoding_never_panics_and_catches_every_bit_flip() {
        let mut rng = Rng::new(2026);
        let valid: Vec<Vec<u8>> = all().iter().map(|p| p.encode()).collect();
        let mut rejected = 0usize;
        for _ in 0..20_000 {
            let len = (rng.next_u64() % 1200) as usize;
            let mut b: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
            if len >= 8 && rng.uniform() < 0.5 {
                // Plausible header, random rest: exercises the deeper checks.
                b[..4].copy_from_slice(&MAGIC);
                b[4] = VERSION;
                b[5] = (rng.next_u64() % 6) as u8;
            }
            if decode(&b).is_err() {
                rejected += 1;
            }
        }
        assert!(rejected >= 19_990, "random bytes accepted: {}", 20_000 - rejected);
        for v in &valid {
            for cut in 0..v.len() {
                assert!(decode(&v[..cut]).is_err(), "truncation to {cut} accepted");
            }
            for bit in 0..v.len() * 8 {
                let mut b = v.clone();
                b[bit / 8] ^= 1 << (bit % 8);
                assert!(decode(&b).is_err(), "flip of bit {bit} accepted");
            }
            let mut padded = v.clone();
            padded.push(0);
            assert!(matches!(decode(&padded), Err(DecodeError::BadLength { .. })));
        }
    }

    /// A state and a command of a robot of `NJ` joints, every value distinct.
    fn of_size<const NJ: usize>() -> [Packet<NJ>; 2] {
        let v = |base: f64| -> [f64; NJ] { std::array::from_fn(|j| base + 0.125 * j as f64) };
        let sample = SensorSample {
            stamp: 2.5,
            joint_pos: v(0.1),
            joint_vel: v(-3.0),
            torso_pitch: 0.03,
            torso_pitch_rate: -0.4,
        };
        let state = StateMsg {
            sample,
            mode: RobotMode::Faulted,
            status: status_flags::COMMAND_TIMEOUT,
            fault_code: fault_code::COMMAND_TIMEOUT,
            cmd_echo: 77,
            applied_torques: v(-50.0),
        };
        let command = CommandMsg { cmd_seq: 78, flags: command_flags::ENABLE, torques: v(12.0) };
        [
            Packet::of(u32::MAX - 1, 3_000_000, Payload::State(state)),
            Packet::of(5, 2_000_000, Payload::Command(command)),
        ]
    }

    /// AMBER-3M's datagrams byte for byte as the table in [`crate::net`] lays them out,
    /// assembled here field by field.
    #[test]
    fn amber3m_datagrams_are_the_tables_bytes() {
        fn datagram(msg_type: u8, seq: u32, stamp: u64, payload: &[u8]) -> Vec<u8> {
            let mut b = b"AMB3".to_vec();
            b.extend_from_slice(&[1, msg_type]);
            b.extend_from_slice(&(payload.len() as u16).to_le_bytes());
            b.extend_from_slice(&seq.to_le_bytes());
            b.extend_from_slice(&stamp.to_le_bytes());
            b.extend_from_slice(payload);
            let crc = crc32(&b);
            b.extend_from_slice(&crc.to_le_bytes());
            b
        }
        let f = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let mut p = f(&[1.234, 0.1, -0.2, 0.3, -0.4, 1.0, -2.0, 3.0, -4.0, -0.05, 0.7]);
        p.extend_from_slice(&[1, status_flags::ESTOP_LATCHED]);
        p.extend_from_slice(&fault_code::ESTOP.to_le_bytes());
        p.extend_from_slice(&41u32.to_le_bytes());
        p.extend(f(&[10.0, -20.0, 30.5, -100.0]));
        assert_eq!(p.len(), 128);
        assert_eq!(state().encode(), datagram(1, 7, 1_234_000_000, &p));
        let mut p = 99u32.to_le_bytes().to_vec();
        p.extend_from_slice(&[command_flags::ENABLE | command_flags::CLEAR_FAULT, 0, 0, 0]);
        p.extend(f(&[1.5, -2.5, 3.5, f64::MAX]));
        assert_eq!(p.len(), 40);
        assert_eq!(all()[1].encode(), datagram(2, u32::MAX, 5, &p));
    }

    /// Every joint count round-trips at its own length; a valid message of one joint count is
    /// refused at every other as [`DecodeError::JointCount`] naming both, with and without a key.
    #[test]
    fn round_trip_at_two_four_six_and_eight_joints_and_other_joint_counts_refused_by_name() {
        fn check<const NJ: usize>() -> Vec<(usize, Vec<u8>, Vec<u8>)> {
            let key = AuthKey::new(b"0123456789abcdef0123456789abcdef").unwrap();
            let mut out = Vec::new();
            for (p, len) in of_size::<NJ>().into_iter().zip([state_len(NJ), command_len(NJ)]) {
                let b = p.encode();
                assert_eq!(b.len(), MIN_DATAGRAM + len, "{NJ} joints");
                assert_eq!(usize::from(u16::from_le_bytes([b[6], b[7]])), len);
                assert_eq!(Packet::<NJ>::decode(&b, None).unwrap(), p);
                let mut a = Vec::new();
                p.encode_into_with(&mut a, Some(&key));
                assert_eq!(Packet::<NJ>::decode(&a, Some(&key)).unwrap(), p);
                assert_eq!(joint_count_of(p.payload.msg_type(), len), Some(NJ));
                out.push((NJ, b, a));
            }
            out
        }
        fn refused_at<const NJ: usize>(datagrams: &[(usize, Vec<u8>, Vec<u8>)]) {
            let key = AuthKey::new(b"0123456789abcdef0123456789abcdef").unwrap();
            for (found, b, a) in datagrams.iter().filter(|(n, _, _)| *n != NJ) {
                let msg_type = MsgType::from_u8(b[5]).unwrap();
                let want = DecodeError::JointCount { msg_type, expected: NJ, found: *found };
                assert_eq!(Packet::<NJ>::decode(b, None), Err(want.clone()));
                assert_eq!(Packet::<NJ>::decode(a, Some(&key)), Err(want.clone()));
                let text = want.to_string();
                assert!(text.contains(&format!("{found} joints")) && text.contains(&format!("has {NJ}")), "{text}");
                // Damaged in transit it is corruption, not another robot.
                let mut d = b.clone();
                d[HEADER_LEN + 9] ^= 4;
                assert!(matches!(Packet::<NJ>::decode(&d, None), Err(DecodeError::BadCrc { .. })));
            }
        }
        let mut all = check::<2>();
        all.extend(check::<4>());
        all.extend(check::<6>());
        all.extend(check::<8>());
        refused_at::<2>(&all);
        refused_at::<4>(&all);
        refused_at::<6>(&all);
        refused_at::<8>(&all);
        // AMBER-3M's free functions are the four-joint decoder.
        assert_eq!(decode(&all[2].1), Packet::<4>::decode(&all[2].1, None));
        assert!(matches!(decode(&all[4].1), Err(DecodeError::JointCount { expected: 4, found: 6, .. })));
    }

    /// Lengths of no joint count (valid CRC): a bad payload, not another robot: one byte more or
    /// less than a real size, no joints, more than [`MAX_JOINTS`].
    #[test]
    fn a_valid_crc_on_a_length_of_no_joint_count_is_a_bad_payload() {
        fn with_payload(msg_type: MsgType, n: usize) -> Vec<u8> {
            let mut b = b"AMB3".to_vec();
            b.extend_from_slice(&[VERSION, msg_type as u8]);
            b.extend_from_slice(&(n as u16).to_le_bytes());
            b.extend_from_slice(&[0; 12]);
            b.extend(std::iter::repeat_n(0u8, n));
            let crc = crc32(&b);
            b.extend_from_slice(&crc.to_le_bytes());
            b
        }
        for (t, sizes) in [
            (MsgType::State, [state_len(6) - 1, state_len(6) + 1, state_len(0), state_len(MAX_JOINTS + 1)]),
            (MsgType::Command, [command_len(6) - 1, command_len(6) + 1, command_len(0), command_len(MAX_JOINTS + 1)]),
        ] {
            for n in sizes {
                let b = with_payload(t, n);
                assert!(
                    matches!(Packet::<6>::decode(&b, None), Err(DecodeError::BadPayload { msg_type, .. }) if msg_type == t),
                    "{t:?} of {n} bytes"
                );
                assert!(matches!(decode(&b), Err(DecodeError::BadPayload { .. })), "{t:?} of {n} bytes");
            }
        }
        // The all-zero state of six joints is valid (mode 0 = disabled): the lengths above are
        // refused for their length alone.
        assert!(Packet::<6>::decode(&with_payload(MsgType::State, state_len(6)), None).is_ok());
    }

    /// The fuzz of [`decoding_never_panics_and_catches_every_bit_flip`] at two and six joints:
    /// random bytes (plausible headers, lengths of every joint count), every truncation, every
    /// bit flip and a padded copy of each valid datagram are refused, and nothing panics.
    #[test]
    fn decoding_at_two_and_six_joints_never_panics_and_catches_every_bit_flip() {
        fn fuzz<const NJ: usize>(seed: u64) {
            let mut rng = Rng::new(seed);
            let mut rejected = 0usize;
            for _ in 0..20_000 {
                let len = if rng.uniform() < 0.5 {
                    (rng.next_u64() % 1200) as usize
                } else {
                    // Exactly a state or command of some joint count.
                    let nj = (rng.next_u64() % 9) as usize;
                    MIN_DATAGRAM + if rng.uniform() < 0.5 { state_len(nj) } else { command_len(nj) }
                };
                let mut b: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
                if len >= 8 && rng.uniform() < 0.5 {
                    b[..4].copy_from_slice(&MAGIC);
                    b[4] = VERSION;
                    b[5] = (rng.next_u64() % 6) as u8;
                    let n = (len.saturating_sub(MIN_DATAGRAM) as u16).to_le_bytes();
                    b[6..8].copy_from_slice(&n);
                }
                if Packet::<NJ>::decode(&b, None).is_err() {
                    rejected += 1;
                }
            }
            assert!(rejected >= 19_990, "{NJ} joints: random bytes accepted: {}", 20_000 - rejected);
            for p in of_size::<NJ>() {
                let v = p.encode();
                for cut in 0..v.len() {
                    assert!(Packet::<NJ>::decode(&v[..cut], None).is_err(), "truncation to {cut} accepted");
                }
                for bit in 0..v.len() * 8 {
                    let mut b = v.clone();
                    b[bit / 8] ^= 1 << (bit % 8);
                    assert!(Packet::<NJ>::decode(&b, None).is_err(), "flip of bit {bit} accepted");
                }
                let mut padded = v.clone();
                padded.push(0);
                assert!(matches!(Packet::<NJ>::decode(&padded, None), Err(DecodeError::BadLength { .. })));
            }
        }
        fuzz::<2>(2027);
        fuzz::<6>(2028);
    }
}
