//! The robot side of the protocol: [`RobotServer`] serves any [`Robot`] (the MuJoCo robot in
//! tests and in `amber robotd`, the hardware later) to a driver over UDP.
//!
//! One thread, wall-clock paced at the robot's cycle period (1 ms for MuJoCo). Each cycle, on
//! an absolute schedule `t_k = t_0 + k period`:
//! 1. until `t_k`: receive and handle datagrams as they arrive (a command's flags and torques
//!    are applied at once, the robot holds them; heartbeats are answered at once);
//! 2. the robot-side comm-loss safety: enabled and no command for `command_timeout` (default
//!    20 ms) -> safe torque off: disable (zero torque), mode faulted, code COMMAND_TIMEOUT,
//!    a fault message to the driver; latched until a clear-fault command;
//! 3. [`Robot::wait_next_cycle`] (the simulator steps once), [`Robot::read_sample`], one state
//!    datagram to the driver (the last address a valid datagram came from);
//! 4. a heartbeat every `heartbeat_period`.
//!
//! Commands are applied newest-first: one whose command sequence is not newer than the newest
//! accepted is ignored (counted stale). The e-stop latches until clear-fault, and so does a
//! fault message from the driver.
//!
//! Security (the model is in the README and the table in [`crate::net`]):
//! - pairing: the driver whose command enabled the robot is the only one obeyed until the robot
//!   is disabled or its command timeout fires; datagrams from any other address are counted
//!   ([`ServerStats::foreign`], [`ServerStats::last_foreign`]) and dropped;
//! - sequences: without a key, each source address has its own sequences (a datagram from a new
//!   address while unpaired starts them afresh), so one forged datagram from elsewhere cannot
//!   make the driver's look stale; a command or fault whose header stamp (the newest robot
//!   time the driver has seen) is ahead of the robot's clock or older than
//!   [`ServerConfig::freshness`] is refused (counted in [`ServerStats::stale_stamps`]);
//! - authentication ([`ServerConfig::auth`]): with a key, only datagrams with a valid
//!   HMAC-SHA-256 tag are looked at ([`ServerStats::auth_failures`] counts the others) and a
//!   replay is a duplicate of the key holder's one sequence.
//!
//! A server is for a robot of `NJ` joints (`R: Robot<NJ>`; AMBER-3M's four by default): it
//! sends states of `NJ` joints and takes commands of `NJ`; valid commands of another joint count
//! are refused and counted ([`ServerStats::other_joint_count`]).
//!
//! Fault injection ([`ServerConfig::inject_tx`] / `inject_rx`) acts on both directions at this
//! end of the link.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::auth::AuthKey;
use super::inject::{FaultInjection, FaultInjector, InjectionCounts};
use super::proto::{
    command_flags, fault_code, heartbeat_flags, status_flags, CommandMsg, DecodeError, FaultMsg, HeartbeatMsg, Packet,
    Payload, Role, StateMsg, MAX_DATAGRAM,
};
use super::sys::wait_readable;
use super::tracker::{LinkCounters, SeqTracker};
use super::NetError;
use crate::robot::{Fault, Robot, RobotMode, NUM_JOINTS};

/// Set-up of a [`RobotServer`].
#[derive(Clone, Debug, PartialEq)]
pub struct ServerConfig {
    /// Address to listen on (tests: 127.0.0.1:0, an ephemeral port).
    pub listen: SocketAddr,
    /// Safe torque off when enabled and no command arrived for this long.
    pub command_timeout: Duration,
    /// Period of the robot's own heartbeats.
    pub heartbeat_period: Duration,
    /// Faults injected into what the server sends (robot -> driver).
    pub inject_tx: FaultInjection,
    /// Faults injected into what the server receives (driver -> robot).
    pub inject_rx: FaultInjection,
    /// Simulators: do not advance the robot (no [`Robot::wait_next_cycle`]) until it has been
    /// enabled once; states are published all the same (the sample stays the start state).
    /// A simulated robot then waits for its driver standing in its start pose, as a real one
    /// hangs on its gantry, instead of collapsing with its motors off.
    pub freeze_until_enabled: bool,
    /// Sequence number of the first datagram sent (tests start near 2^32 to cross the wrap).
    pub first_seq: u32,
    /// Real-time priority (`SCHED_FIFO`) of the thread that runs the server; `None` = leave
    /// it. Failure to get it is reported in [`ServerStats::realtime`], not an error.
    pub realtime_priority: Option<i32>,
    /// Shared key: authenticate every datagram (protocol version 2); `None` = version 1.
    pub auth: Option<AuthKey>,
    /// Oldest robot time a driver's command or fault may carry in its header stamp, behind the
    /// robot's clock (older ones are replays or useless: the command timeout is shorter).
    pub freshness: Duration,
}

impl Default for ServerConfig {
    fn default() -> Self {
        ServerConfig {
            listen: SocketAddr::from(([127, 0, 0, 1], 0)),
            command_timeout: Duration::from_millis(20),
            heartbeat_period: Duration::from_millis(100),
            inject_tx: FaultInjection::none(),
            inject_rx: FaultInjection::none(),
            freeze_until_enabled: false,
            first_seq: 0,
            realtime_priority: None,
            auth: None,
            freshness: Duration::from_millis(100),
        }
    }
}

/// What a server did (see [`RobotServer::stats`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ServerStats {
    /// Control cycles run.
    pub cycles: u64,
    /// Cycles that started more than half a period after their scheduled time.
    pub late_cycles: u64,
    /// Largest lateness of a cycle start (s).
    pub max_lateness: f64,
    /// What arrived from the driver.
    pub rx: LinkCounters,
    /// Datagrams sent (after injection).
    pub tx_datagrams: u64,
    /// Failed sends.
    pub tx_errors: u64,
    /// State datagrams offered for sending.
    pub states_sent: u64,
    /// Commands accepted (newer than every one before).
    pub commands_accepted: u64,
    /// Commands ignored as not newer than the newest accepted.
    pub commands_stale: u64,
    /// Safe torque offs by the command timeout.
    pub comm_timeouts: u64,
    /// E-stops latched (command flag or driver fault message).
    pub estops: u64,
    /// Longest gap between accepted commands while enabled (s).
    pub max_command_gap: f64,
    /// Injection in the robot -> driver direction.
    pub injected_tx: InjectionCounts,
    /// Injection in the driver -> robot direction.
    pub injected_rx: InjectionCounts,
    /// The driver's address, once known.
    pub peer: Option<SocketAddr>,
    /// Whether the serving thread got its real-time priority (`None`: none was asked for), and
    /// why not.
    pub realtime: Option<Result<(), String>>,
    /// Pairings made (a driver's command enabled the robot).
    pub pairings: u64,
    /// Valid datagrams from an address other than the paired driver's (dropped).
    pub foreign: u64,
    /// The last address such a datagram came from.
    pub last_foreign: Option<SocketAddr>,
    /// Datagrams that failed authentication (no tag, wrong tag, or a tag when no key is set).
    pub auth_failures: u64,
    /// Commands and faults refused for a header stamp ahead of the robot's clock or older than
    /// [`ServerConfig::freshness`].
    pub stale_stamps: u64,
    /// Valid commands (and states) of a robot of another joint count (refused; not in `rx`).
    pub other_joint_count: u64,
    /// The joint count of the last of them.
    pub other_joints: Option<usize>,
}

/// What the per-cycle hook of [`RobotServer::run_with`] sees (a robot of `NJ` joints).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CycleInfo<const NJ: usize = NUM_JOINTS> {
    /// Cycles run, this one included.
    pub cycle: u64,
    /// Robot clock (s): `cycle * period`.
    pub robot_time: f64,
    /// Wall time since the run started.
    pub wall: Duration,
    /// The mode reported to the driver.
    pub mode: RobotMode,
    /// The fault code reported to the driver.
    pub fault_code: u16,
    /// The torque command in force during this cycle (zero when the motors are off).
    pub torques: [f64; NJ],
    /// Datagrams refused so far: from another address while paired, and failing
    /// authentication ([`ServerStats::foreign`], [`ServerStats::auth_failures`]).
    pub refused: (u64, u64),
}

fn fault_to_code(f: &Fault) -> u16 {
    match f {
        Fault::CommandTimeout { .. } => fault_code::COMMAND_TIMEOUT,
        Fault::SimulationDiverged { .. } => fault_code::SIM_DIVERGED,
        Fault::Backend(_) => fault_code::BACKEND,
    }
}

/// The robot-side server, in front of a robot of `NJ` joints.
pub struct RobotServer<R: Robot<NJ>, const NJ: usize = NUM_JOINTS> {
    robot: R,
    sock: UdpSocket,
    cfg: ServerConfig,
    period: Duration,
    peer: Option<SocketAddr>,
    /// The driver that enabled the robot: the only address obeyed while set.
    paired: Option<SocketAddr>,
    /// The address the sequence state (`tracker`, `last_cmd_seq`) belongs to.
    seq_source: Option<SocketAddr>,
    /// Header stamp of the newest command accepted.
    last_cmd_stamp: u64,
    tracker: SeqTracker,
    inject_tx: FaultInjector,
    inject_rx: FaultInjector,
    tx_seq: u32,
    cycle: u64,
    /// Server-side latched fault (e-stop, comm timeout, driver fault): code and text.
    latched: Option<(u16, String)>,
    estop: bool,
    last_cmd_seq: Option<u32>,
    last_cmd_at: Instant,
    torques: [f64; NJ],
    reported_code: u16,
    ever_enabled: bool,
    last_heartbeat: Instant,
    stats: ServerStats,
    buf: Vec<u8>,
    out: Vec<Vec<u8>>,
    /// Lock-step time of the current cycle ([`RobotServer::step_at`]); `None`: the wall clock.
    lockstep_now: Option<Instant>,
    /// Datagrams read off the socket (before injection and checks).
    datagrams_read: u64,
}

impl<R: Robot<NJ>, const NJ: usize> RobotServer<R, NJ> {
    /// Bind the socket in front of `robot`.
    pub fn bind(robot: R, cfg: ServerConfig) -> Result<Self, NetError> {
        const { assert!(NJ >= 1 && NJ <= super::proto::MAX_JOINTS, "the protocol carries 1 to MAX_JOINTS joints") };
        let inject_tx = FaultInjector::new(cfg.inject_tx).map_err(NetError::InvalidConfig)?;
        let inject_rx = FaultInjector::new(cfg.inject_rx).map_err(NetError::InvalidConfig)?;
        if cfg.command_timeout.is_zero() {
            return Err(NetError::InvalidConfig("command_timeout must be > 0".into()));
        }
        if cfg.freshness < cfg.command_timeout {
            return Err(NetError::InvalidConfig("freshness must be at least the command timeout".into()));
        }
        let p = robot.cycle_period();
        if !(p.is_finite() && p > 0.0 && p < 1.0) {
            return Err(NetError::InvalidConfig(format!("robot cycle period {p} s")));
        }
        let sock = UdpSocket::bind(cfg.listen).map_err(|e| NetError::io("bind", e))?;
        sock.set_nonblocking(true).map_err(|e| NetError::io("set_nonblocking", e))?;
        let now = Instant::now();
        let first_seq = cfg.first_seq;
        Ok(RobotServer {
            robot,
            sock,
            period: Duration::from_secs_f64(p),
            cfg,
            peer: None,
            paired: None,
            seq_source: None,
            last_cmd_stamp: 0,
            tracker: SeqTracker::new(),
            inject_tx,
            inject_rx,
            tx_seq: first_seq,
            cycle: 0,
            latched: None,
            estop: false,
            last_cmd_seq: None,
            last_cmd_at: now,
            torques: [0.0; NJ],
            reported_code: 0,
            ever_enabled: false,
            last_heartbeat: now,
            stats: ServerStats::default(),
            buf: Vec::with_capacity(MAX_DATAGRAM),
            out: Vec::with_capacity(4),
            lockstep_now: None,
            datagrams_read: 0,
        })
    }

    /// The bound address (with the port the OS chose for port 0).
    pub fn local_addr(&self) -> Result<SocketAddr, NetError> {
        self.sock.local_addr().map_err(|e| NetError::io("local_addr", e))
    }

    /// The robot.
    pub fn robot(&self) -> &R {
        &self.robot
    }

    /// The robot, mutable (set a state before running).
    pub fn robot_mut(&mut self) -> &mut R {
        &mut self.robot
    }

    /// Give the robot back.
    pub fn into_robot(self) -> R {
        self.robot
    }

    /// The statistics so far.
    pub fn stats(&self) -> ServerStats {
        let mut s = self.stats.clone();
        s.rx = self.tracker.counters();
        s.injected_tx = self.inject_tx.counts();
        s.injected_rx = self.inject_rx.counts();
        s.peer = self.peer;
        s
    }

    /// The mode reported to the driver.
    pub fn reported_mode(&self) -> RobotMode {
        if self.latched.is_some() {
            RobotMode::Faulted
        } else {
            self.robot.mode()
        }
    }

    /// The fault code reported to the driver.
    pub fn reported_fault_code(&self) -> u16 {
        match (&self.latched, self.robot.fault()) {
            (Some((c, _)), _) => *c,
            (None, Some(f)) => fault_to_code(f),
            (None, None) => fault_code::NONE,
        }
    }

    /// Serve until `stop` is set or `duration` (wall clock) has passed.
    pub fn run(&mut self, stop: &AtomicBool, duration: Option<Duration>) -> Result<ServerStats, NetError> {
        self.run_with(stop, duration, |_, _| {})
    }

    /// [`RobotServer::run`] with a hook called after every cycle (tests read the simulator's
    /// ground truth there). Errors: the socket failed, or the robot can no longer run.
    pub fn run_with(
        &mut self,
        stop: &AtomicBool,
        duration: Option<Duration>,
        mut hook: impl FnMut(&mut R, &CycleInfo<NJ>),
    ) -> Result<ServerStats, NetError> {
        if let Some(p) = self.cfg.realtime_priority {
            self.stats.realtime = Some(crate::realtime::set_realtime_priority(p));
        }
        let start = Instant::now();
        let end = duration.map(|d| start + d);
        let mut next = start + self.period;
        self.last_cmd_at = start;
        self.last_heartbeat = start;
        loop {
            if stop.load(Ordering::Relaxed) || end.is_some_and(|e| Instant::now() >= e) {
                break;
            }
            self.receive_until(next)?;
            let now = Instant::now();
            let late = now.saturating_duration_since(next).as_secs_f64();
            self.stats.max_lateness = self.stats.max_lateness.max(late);
            if late > 0.5 * self.period.as_secs_f64() {
                self.stats.late_cycles += 1;
            }
            self.cycle_at(now)?;
            let info = CycleInfo {
                cycle: self.cycle,
                robot_time: self.cycle as f64 * self.period.as_secs_f64(),
                wall: now - start,
                mode: self.reported_mode(),
                fault_code: self.reported_fault_code(),
                torques: self.torques,
                refused: (self.stats.foreign, self.stats.auth_failures),
            };
            hook(&mut self.robot, &info);
            next += self.period;
            // Fell far behind (a stall): restart the schedule instead of bursting.
            if Instant::now() > next + 20 * self.period {
                next = Instant::now() + self.period;
            }
        }
        // Datagrams the reorder injection still holds back: deliver them (late).
        if let Some(h) = self.inject_tx.flush() {
            self.send_raw(&h);
        }
        if let (Some(h), Some(peer)) = (self.inject_rx.flush(), self.peer) {
            self.receive_at(&h, peer, Instant::now());
        }
        Ok(self.stats())
    }

    /// Lock-step serving (tests): one cycle at the caller's robot clock `now` (e.g. `t0 + k
    /// period`; the command timeout and heartbeats run on it instead of the wall clock). First
    /// the datagrams that arrived are handled, waiting (at most `wait`, wall) until `sent` have
    /// been read off the socket in all (loopback loses none: what the caller's peer sent,
    /// counted before this end's fault injection); then the cycle as in [`RobotServer::run`]
    /// (command timeout, robot step, state, heartbeat).
    pub fn step_at(&mut self, now: Instant, sent: u64, wait: Duration) -> Result<CycleInfo<NJ>, NetError> {
        let first = self.lockstep_now.is_none();
        self.lockstep_now = Some(now);
        if first {
            self.last_cmd_at = now;
            self.last_heartbeat = now;
        }
        let until = Instant::now() + wait;
        loop {
            self.receive_available()?;
            let left = until.saturating_duration_since(Instant::now());
            if self.datagrams_read >= sent || left.is_zero() {
                break;
            }
            wait_readable(&self.sock, left);
        }
        self.cycle_at(now)?;
        Ok(CycleInfo {
            cycle: self.cycle,
            robot_time: self.cycle as f64 * self.period.as_secs_f64(),
            wall: Duration::ZERO,
            mode: self.reported_mode(),
            fault_code: self.reported_fault_code(),
            torques: self.torques,
            refused: (self.stats.foreign, self.stats.auth_failures),
        })
    }

    /// Datagrams read off the socket so far (before injection and checks).
    pub fn datagrams_read(&self) -> u64 {
        self.datagrams_read
    }

    fn robot_time_ns(&self) -> u64 {
        self.cycle.saturating_mul(self.period.as_nanos() as u64)
    }

    fn receive_until(&mut self, deadline: Instant) -> Result<(), NetError> {
        loop {
            self.receive_available()?;
            let now = Instant::now();
            if now >= deadline {
                return Ok(());
            }
            wait_readable(&self.sock, deadline - now);
        }
    }

    /// The torque command in force (N m; zero when the motors are off), as the state reports.
    pub fn torques_in_force(&self) -> [f64; NJ] {
        self.torques
    }

    /// The driver paired with the robot (the one whose command enabled it), if any.
    pub fn paired(&self) -> Option<SocketAddr> {
        self.paired
    }

    fn unpair(&mut self) {
        self.paired = None;
    }

    /// Handle every datagram queued on the socket (at the lock-step time, if one is set).
    fn receive_available(&mut self) -> Result<(), NetError> {
        let mut rx = [0u8; 2048];
        loop {
            match self.sock.recv_from(&mut rx) {
                Ok((n, from)) => {
                    self.datagrams_read += 1;
                    let mut out = std::mem::take(&mut self.out);
                    self.inject_rx.apply(&rx[..n], &mut out);
                    let now = self.lockstep_now.unwrap_or_else(Instant::now);
                    for d in &out {
                        self.receive_at(d, from, now);
                    }
                    self.out = out;
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(()),
                // ICMP errors of earlier sends (peer gone), interrupted calls: go on.
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::ConnectionRefused
                            | std::io::ErrorKind::ConnectionReset
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(NetError::io("recv_from", e)),
            }
        }
    }

    /// Handle one datagram that arrived from `from` at `now` (the serving loop calls it for
    /// everything it receives; tests call it on a lock-step clock together with
    /// [`RobotServer::cycle_at`]).
    pub fn receive_at(&mut self, datagram: &[u8], from: SocketAddr, now: Instant) {
        let packet = match Packet::<NJ>::decode(datagram, self.cfg.auth.as_ref()) {
            Ok(p) => p,
            Err(DecodeError::JointCount { found, .. }) => {
                self.stats.other_joint_count += 1;
                self.stats.other_joints = Some(found);
                return;
            }
            Err(e) if e.is_auth() => {
                self.stats.auth_failures += 1;
                return;
            }
            Err(_) => {
                self.tracker.record_corrupt();
                return;
            }
        };
        match self.paired {
            Some(p) if p != from => {
                self.stats.foreign += 1;
                self.stats.last_foreign = Some(from);
                return;
            }
            Some(_) => {}
            // Without a key anyone can forge anything: keep each sender's sequences apart so
            // that one forged datagram cannot make the driver's look stale. With a key every
            // valid datagram is the key holder's: one sequence, and a replay from elsewhere is a
            // duplicate of it.
            None if self.cfg.auth.is_none() && self.seq_source != Some(from) => {
                self.tracker.restart();
                self.last_cmd_seq = None;
                self.last_cmd_stamp = 0;
            }
            None => {}
        }
        self.seq_source = Some(from);
        if matches!(packet.payload, Payload::Command(_) | Payload::Fault(_)) {
            let robot_now = self.robot_time_ns();
            let oldest = robot_now.saturating_sub(self.cfg.freshness.as_nanos() as u64);
            if packet.header.stamp_ns > robot_now || packet.header.stamp_ns < oldest {
                self.stats.stale_stamps += 1;
                return;
            }
        }
        self.tracker.set_pinned(self.paired.is_some());
        if !self.tracker.record(packet.header.seq).accepted() {
            return;
        }
        self.peer = Some(from);
        match packet.payload {
            Payload::Command(c) => self.handle_command(&c, packet.header.stamp_ns, from, now),
            Payload::Heartbeat(h) => {
                if h.flags & heartbeat_flags::REPLY == 0 {
                    let reply = HeartbeatMsg {
                        role: Role::Robot,
                        flags: heartbeat_flags::REPLY,
                        mode: self.reported_mode(),
                        fault_code: self.reported_fault_code(),
                        echo_seq: packet.header.seq,
                        origin_ns: h.origin_ns,
                    };
                    self.send(Payload::Heartbeat(reply));
                }
            }
            Payload::Fault(f) => {
                let text = format!("driver fault {}: {}", f.code, f.text);
                self.latch(fault_code::DRIVER, text);
                self.stats.estops += 1;
            }
            // A robot does not take states.
            Payload::State(_) => {}
        }
    }

    fn latch(&mut self, code: u16, text: String) {
        let _ = self.robot.disable();
        self.torques = [0.0; NJ];
        if self.latched.is_none() {
            self.latched = Some((code, text));
        }
    }

    fn handle_command(&mut self, c: &CommandMsg<NJ>, stamp_ns: u64, from: SocketAddr, now: Instant) {
        if let Some(last) = self.last_cmd_seq {
            let d = c.cmd_seq.wrapping_sub(last) as i32 as i64;
            // Not newer, or a jump no driver makes. Unpaired, a command stamped with a robot
            // time newer than the last accepted one's is a restarted driver (a replay carries
            // an older stamp, the one it was sent with).
            let restarted = self.paired.is_none() && stamp_ns > self.last_cmd_stamp;
            if (d <= 0 || d > super::tracker::MAX_JUMP) && !restarted {
                self.stats.commands_stale += 1;
                return;
            }
        }
        if self.robot.mode() == RobotMode::Enabled && self.latched.is_none() {
            let gap = now.saturating_duration_since(self.last_cmd_at).as_secs_f64();
            self.stats.max_command_gap = self.stats.max_command_gap.max(gap);
        }
        self.last_cmd_seq = Some(c.cmd_seq);
        self.last_cmd_stamp = stamp_ns;
        self.last_cmd_at = now;
        self.stats.commands_accepted += 1;
        let f = c.flags;
        if f & command_flags::ESTOP != 0 {
            if !self.estop {
                self.stats.estops += 1;
            }
            self.estop = true;
            self.latch(fault_code::ESTOP, "e-stop".into());
            return;
        }
        if f & command_flags::DISABLE != 0 {
            let _ = self.robot.disable();
            self.torques = [0.0; NJ];
            self.unpair();
        }
        if f & command_flags::CLEAR_FAULT != 0 {
            self.estop = false;
            self.latched = None;
            if self.robot.fault().is_some() || self.robot.mode() == RobotMode::Faulted {
                if let Err(e) = self.robot.clear_fault() {
                    let code = self.reported_fault_code();
                    self.send(Payload::Fault(FaultMsg { code, text: e.to_string() }));
                }
            }
        }
        if f & command_flags::ENABLE != 0
            && f & command_flags::DISABLE == 0
            && self.latched.is_none()
            && self.robot.mode() == RobotMode::Disabled
        {
            match self.robot.enable() {
                Ok(()) => {
                    self.paired = Some(from);
                    self.stats.pairings += 1;
                }
                Err(e) => {
                    let code = self.reported_fault_code();
                    self.send(Payload::Fault(FaultMsg { code, text: format!("enable refused: {e}") }));
                }
            }
            self.torques = [0.0; NJ];
        }
        if self.robot.mode() == RobotMode::Enabled && self.latched.is_none() {
            match self.robot.write_torques(&c.torques) {
                Ok(()) => self.torques = c.torques,
                Err(e) => {
                    let code = self.reported_fault_code();
                    self.send(Payload::Fault(FaultMsg { code, text: format!("torque command refused: {e}") }));
                }
            }
        }
    }

    /// One control cycle at `now`: the command timeout, one step of the robot, the state (and
    /// a heartbeat when due) to the driver. The serving loop calls it once per period; tests on
    /// a lock-step clock call it directly.
    pub fn cycle_at(&mut self, now: Instant) -> Result<(), NetError> {
        if self.robot.mode() == RobotMode::Enabled
            && self.latched.is_none()
            && now.saturating_duration_since(self.last_cmd_at) > self.cfg.command_timeout
        {
            let ms = now.saturating_duration_since(self.last_cmd_at).as_secs_f64() * 1e3;
            self.stats.comm_timeouts += 1;
            self.latch(fault_code::COMMAND_TIMEOUT, format!("no command for {ms:.1} ms: safe torque off"));
        }
        if self.robot.mode() != RobotMode::Enabled {
            self.torques = [0.0; NJ];
            // Disabled, timed out, e-stopped or faulted: the pairing ends.
            self.unpair();
        }
        self.ever_enabled |= self.robot.mode() == RobotMode::Enabled;
        let step = self.ever_enabled || !self.cfg.freeze_until_enabled;
        match if step { self.robot.wait_next_cycle() } else { Ok(()) } {
            Ok(()) => {}
            // A faulted robot (e.g. a diverged simulation) is reported, not fatal: the driver sees
            // the fault code and can reset it.
            Err(crate::RobotError::Faulted(_)) => {}
            Err(e) => return Err(NetError::Robot(e)),
        }
        self.cycle += 1;
        let code = self.reported_fault_code();
        if code != self.reported_code {
            self.reported_code = code;
            if code != fault_code::NONE {
                let text = match (&self.latched, self.robot.fault()) {
                    (Some((_, t)), _) => t.clone(),
                    (None, Some(f)) => f.to_string(),
                    (None, None) => String::new(),
                };
                self.send(Payload::Fault(FaultMsg { code, text }));
            }
        }
        if let Ok(sample) = self.robot.read_sample() {
            let mut status = 0;
            if self.estop {
                status |= status_flags::ESTOP_LATCHED;
            }
            if matches!(self.latched, Some((fault_code::COMMAND_TIMEOUT, _))) {
                status |= status_flags::COMMAND_TIMEOUT;
            }
            let state = StateMsg {
                sample,
                mode: self.reported_mode(),
                status,
                fault_code: code,
                cmd_echo: self.last_cmd_seq.unwrap_or(0),
                applied_torques: self.torques,
            };
            self.stats.states_sent += 1;
            self.send(Payload::State(state));
        }
        if now.saturating_duration_since(self.last_heartbeat) >= self.cfg.heartbeat_period {
            self.last_heartbeat = now;
            let hb = HeartbeatMsg {
                role: Role::Robot,
                flags: 0,
                mode: self.reported_mode(),
                fault_code: code,
                echo_seq: 0,
                origin_ns: self.robot_time_ns(),
            };
            self.send(Payload::Heartbeat(hb));
        }
        self.stats.cycles = self.cycle;
        Ok(())
    }

    fn send(&mut self, payload: Payload<NJ>) {
        if self.peer.is_none() {
            return;
        }
        let p = Packet::of(self.tx_seq, self.robot_time_ns(), payload);
        self.tx_seq = self.tx_seq.wrapping_add(1);
        let mut buf = std::mem::take(&mut self.buf);
        p.encode_into_with(&mut buf, self.cfg.auth.as_ref());
        let mut out = std::mem::take(&mut self.out);
        self.inject_tx.apply(&buf, &mut out);
        for d in &out {
            self.send_raw(d);
        }
        self.out = out;
        self.buf = buf;
    }

    fn send_raw(&mut self, d: &[u8]) {
        if let Some(peer) = self.peer {
            match self.sock.send_to(d, peer) {
                Ok(_) => self.stats.tx_datagrams += 1,
                Err(_) => self.stats.tx_errors += 1,
            }
        }
    }
}

/// A [`RobotServer`] running on its own thread.
pub struct ServerHandle<R: Robot<NJ>, const NJ: usize = NUM_JOINTS> {
    stop: Arc<AtomicBool>,
    addr: SocketAddr,
    thread: Option<JoinHandle<Result<(R, ServerStats), NetError>>>,
}

impl<R: Robot<NJ> + Send + 'static, const NJ: usize> ServerHandle<R, NJ> {
    /// Bind (on the calling thread, so the address is known at once) and run on a new thread
    /// for at most `duration`, calling `hook` after every cycle.
    pub fn spawn(
        robot: R,
        cfg: ServerConfig,
        duration: Option<Duration>,
        hook: impl FnMut(&mut R, &CycleInfo<NJ>) + Send + 'static,
    ) -> Result<Self, NetError> {
        let mut server = RobotServer::bind(robot, cfg)?;
        let addr = server.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::Builder::new()
            .name("robot-server".into())
            .spawn(move || {
                let stats = server.run_with(&flag, duration, hook)?;
                Ok((server.into_robot(), stats))
            })
            .map_err(|e| NetError::io("spawn", e))?;
        Ok(ServerHandle { stop, addr, thread: Some(thread) })
    }

    /// The server's address.
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Ask the server to stop (it finishes its cycle).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Stop, wait for the thread, and get the robot and the statistics back.
    pub fn join(mut self) -> Result<(R, ServerStats), NetError> {
        self.stop();
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(NetError::Thread("panicked".into())),
            None => Err(NetError::Thread("already joined".into())),
        }
    }
}

impl<R: Robot<NJ>, const NJ: usize> Drop for ServerHandle<R, NJ> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
