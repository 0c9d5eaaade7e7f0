//! The driver side of the protocol: [`UdpRobot`], a [`Robot`] whose robot is on the other end
//! of a UDP link (a [`super::RobotServer`], or the real robot's computer).
//!
//! - [`Robot::read_sample`] drains the socket and returns the freshest state (the newest in
//!   sequence order; a late, reordered state never replaces a newer one). It waits only when no
//!   state has ever arrived, at most one cycle. A freshest state older than
//!   [`UdpConfig::state_timeout`] (default 5 ms, by the local clock since it arrived) is
//!   [`RobotError::StaleState`]: communication loss, for the driver's safety layer to act on.
//!   [`UdpRobot::last_state_age`] shows the same age at any time.
//! - [`Robot::write_torques`] sends one command datagram (torques, the next command sequence,
//!   the mode flags the driver wants). Mode requests are sticky: every command carries ENABLE
//!   while the driver wants the motors on, DISABLE while it wants them off, ESTOP from
//!   [`UdpRobot::estop`] until [`Robot::clear_fault`]; CLEAR_FAULT rides on the commands until a
//!   state shows the robot has processed it. So one lost datagram loses no request.
//! - [`Robot::mode`] and [`Robot::fault`] are the robot's, from its newest state, once that
//!   state echoes the command sequence of the driver's last mode request; before that (a round
//!   trip after the request) `mode` answers the mode requested.
//! - [`Robot::wait_next_cycle`] waits for the robot's next state (its tick), at most one cycle
//!   period, and sends a heartbeat when one is due (default every 10 ms).
//!
//! A `UdpRobot<NJ>` is for a robot of `NJ` joints (AMBER-3M's four by default:
//! [`UdpRobot::connect`]; any other: [`UdpRobot::connect_sized`]). States of another joint count
//! are refused and counted ([`LinkStats::other_joint_count`]); connecting to a robot of another
//! joint count fails with [`NetError::JointCount`], which names both.
//!
//! Round trips are measured two ways: heartbeat -> the robot's immediate reply (network and
//! stack only), and command -> the first state that echoes it (adds the wait for the robot's
//! next cycle). See [`LinkStats`].

use std::collections::VecDeque;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use super::auth::AuthKey;
use super::proto::{
    command_flags, fault_code, heartbeat_flags, CommandMsg, DecodeError, FaultMsg, HeartbeatMsg, Packet, Payload, Role,
    StateMsg, MAX_DATAGRAM,
};
use super::sys::wait_readable;
use super::tracker::{Arrival, LinkCounters, SeqTracker};
use super::NetError;
use crate::error::RobotError;
use crate::robot::{Fault, Robot, RobotMode, SensorSample, NUM_JOINTS};

/// Set-up of a [`UdpRobot`].
#[derive(Clone, Debug, PartialEq)]
pub struct UdpConfig {
    /// The robot's address.
    pub robot: SocketAddr,
    /// Local address to bind; `None` = port 0 on 127.0.0.1 for a loopback robot, else on
    /// 0.0.0.0.
    pub local: Option<SocketAddr>,
    /// The robot's control cycle (s).
    pub cycle_period: f64,
    /// Freshest state older than this: [`RobotError::StaleState`] (comm loss).
    pub state_timeout: Duration,
    /// Period of the driver's heartbeats.
    pub heartbeat_period: Duration,
    /// [`UdpRobot::connect`] fails when no state arrives within this time.
    pub connect_timeout: Duration,
    /// Sequence number of the first datagram sent (tests start near 2^32 to cross the wrap).
    pub first_seq: u32,
    /// Shared key: authenticate every datagram (protocol version 2); `None` = version 1.
    pub auth: Option<AuthKey>,
}

impl UdpConfig {
    /// Defaults for a robot at `robot`: 1 ms cycle, 5 ms state timeout, 10 ms heartbeat, 1 s
    /// to connect.
    pub fn new(robot: SocketAddr) -> Self {
        UdpConfig {
            robot,
            local: None,
            cycle_period: 1e-3,
            state_timeout: Duration::from_millis(5),
            heartbeat_period: Duration::from_millis(10),
            connect_timeout: Duration::from_secs(1),
            first_seq: 0,
            auth: None,
        }
    }
}

/// Summary of latency samples (s).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LatencyStats {
    /// Number of samples (the last 4096 are kept for the percentiles).
    pub count: u64,
    /// Smallest.
    pub min: f64,
    /// Median.
    pub median: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Largest.
    pub max: f64,
}

#[derive(Clone, Debug, Default)]
struct Latencies {
    count: u64,
    min: f64,
    max: f64,
    recent: VecDeque<f64>,
}

impl Latencies {
    const KEEP: usize = 4096;

    fn add(&mut self, v: f64) {
        if self.count == 0 {
            self.min = v;
            self.max = v;
        }
        self.count += 1;
        self.min = self.min.min(v);
        self.max = self.max.max(v);
        if self.recent.len() == Self::KEEP {
            self.recent.pop_front();
        }
        self.recent.push_back(v);
    }

    fn stats(&self) -> LatencyStats {
        if self.count == 0 {
            return LatencyStats::default();
        }
        let mut v: Vec<f64> = self.recent.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let at = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        LatencyStats { count: self.count, min: self.min, median: at(0.5), p99: at(0.99), max: self.max }
    }
}

/// The driver's view of the link.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkStats {
    /// What arrived from the robot (all datagram types).
    pub rx: LinkCounters,
    /// State datagrams accepted in order (the ones that became the freshest).
    pub states: u64,
    /// Datagrams sent.
    pub tx_datagrams: u64,
    /// Commands sent.
    pub commands_sent: u64,
    /// Heartbeats sent.
    pub heartbeats_sent: u64,
    /// Failed sends.
    pub tx_errors: u64,
    /// Fault messages received.
    pub faults_received: u64,
    /// Valid states and commands of a robot of another joint count (refused; not in `rx`).
    pub other_joint_count: u64,
    /// The joint count of the last of them.
    pub other_joints: Option<usize>,
    /// Times `read_sample` returned [`RobotError::StaleState`].
    pub stale_reads: u64,
    /// Largest gap between consecutive in-order states (s).
    pub max_state_gap: f64,
    /// Heartbeat round trips (s).
    pub heartbeat_rtt: LatencyStats,
    /// Command sent -> first state echoing it (s).
    pub command_to_state: LatencyStats,
}

#[derive(Clone, Copy, Debug)]
struct Latest<const NJ: usize> {
    state: StateMsg<NJ>,
    seq: u32,
    stamp_ns: u64,
    arrived: Instant,
}

/// The robot of `NJ` joints on the other end of a UDP link.
pub struct UdpRobot<const NJ: usize = NUM_JOINTS> {
    sock: UdpSocket,
    cfg: UdpConfig,
    epoch: Instant,
    tx_seq: u32,
    cmd_seq: u32,
    tracker: SeqTracker,
    latest: Option<Latest<NJ>>,
    /// Sequence of the state `wait_next_cycle` last saw.
    tick_seq: Option<u32>,
    want: RobotMode,
    estop: bool,
    clear_pending: bool,
    /// Command sequence of the last mode request (enable, disable, clear, e-stop).
    request_seq: u32,
    fault: Option<Fault>,
    fault_text: Option<(u16, String)>,
    last_sent: Instant,
    last_heartbeat: Instant,
    sent_at: Vec<(u32, Instant)>,
    last_echo: u32,
    stats: LinkStats,
    hb_rtt: Latencies,
    cmd_lat: Latencies,
    buf: Vec<u8>,
    /// Lock-step time ([`UdpRobot::set_lockstep_time`]); `None`: the wall clock.
    lockstep_now: Option<Instant>,
    /// Datagrams read off the socket (before any check).
    datagrams_read: u64,
}

const SENT_RING: usize = 1024;

impl UdpRobot {
    /// [`UdpRobot::connect_sized`] for AMBER-3M's four joints.
    pub fn connect(cfg: UdpConfig) -> Result<Self, NetError> {
        Self::connect_sized(cfg)
    }
}

impl<const NJ: usize> UdpRobot<NJ> {
    /// Bind, send a heartbeat and wait (at most `connect_timeout`, re-sending the heartbeat
    /// every 10 ms) for the first state of a robot of `NJ` joints. Starts disabled (sends
    /// DISABLE until enabled). A robot of another joint count: [`NetError::JointCount`] at its
    /// first state.
    pub fn connect_sized(cfg: UdpConfig) -> Result<Self, NetError> {
        const { assert!(NJ >= 1 && NJ <= super::proto::MAX_JOINTS, "the protocol carries 1 to MAX_JOINTS joints") };
        if !(cfg.cycle_period.is_finite() && cfg.cycle_period > 0.0 && cfg.cycle_period < 1.0) {
            return Err(NetError::InvalidConfig(format!("cycle_period {} s", cfg.cycle_period)));
        }
        if cfg.state_timeout.is_zero() || cfg.heartbeat_period.is_zero() {
            return Err(NetError::InvalidConfig("state_timeout and heartbeat_period must be > 0".into()));
        }
        let local = cfg.local.unwrap_or_else(|| {
            if cfg.robot.ip().is_loopback() {
                SocketAddr::new(cfg.robot.ip(), 0)
            } else if cfg.robot.is_ipv4() {
                SocketAddr::from(([0, 0, 0, 0], 0))
            } else {
                SocketAddr::from(([0u16; 8], 0))
            }
        });
        let sock = UdpSocket::bind(local).map_err(|e| NetError::io("bind", e))?;
        sock.connect(cfg.robot).map_err(|e| NetError::io("connect", e))?;
        sock.set_nonblocking(true).map_err(|e| NetError::io("set_nonblocking", e))?;
        let now = Instant::now();
        let mut r = UdpRobot {
            sock,
            epoch: now,
            tx_seq: cfg.first_seq,
            cmd_seq: 0,
            tracker: SeqTracker::new(),
            latest: None,
            tick_seq: None,
            want: RobotMode::Disabled,
            estop: false,
            clear_pending: false,
            request_seq: 0,
            fault: None,
            fault_text: None,
            last_sent: now,
            last_heartbeat: now,
            sent_at: vec![(0, now); SENT_RING],
            last_echo: 0,
            stats: LinkStats::default(),
            hb_rtt: Latencies::default(),
            cmd_lat: Latencies::default(),
            buf: Vec::with_capacity(MAX_DATAGRAM),
            lockstep_now: None,
            datagrams_read: 0,
            cfg,
        };
        let deadline = now + r.cfg.connect_timeout;
        while r.latest.is_none() {
            let now = Instant::now();
            if now >= deadline {
                return Err(NetError::NoRobot { addr: r.cfg.robot, waited: r.cfg.connect_timeout });
            }
            r.send_heartbeat();
            let until = (now + Duration::from_millis(10)).min(deadline);
            while r.latest.is_none() && Instant::now() < until {
                wait_readable(&r.sock, until.saturating_duration_since(Instant::now()));
                r.drain();
                // The socket is connected: only the robot's address gets here, so a valid state
                // of another joint count is the robot's own.
                if let (None, Some(robot)) = (r.latest, r.stats.other_joints) {
                    return Err(NetError::JointCount { addr: r.cfg.robot, robot, driver: NJ });
                }
            }
        }
        Ok(r)
    }

    /// Lock-step use (tests): from now on the local clock (state ages, the state timeout,
    /// heartbeats) reads `now` until the next call, e.g. `t0 + k period` from a lock-step driver,
    /// instead of the wall clock. Waiting for datagrams stays bounded by the wall clock.
    pub fn set_lockstep_time(&mut self, now: Instant) {
        self.lockstep_now = Some(now);
    }

    fn now(&self) -> Instant {
        self.lockstep_now.unwrap_or_else(Instant::now)
    }

    /// Datagrams read off the socket so far (valid or not).
    pub fn datagrams_read(&mut self) -> u64 {
        self.drain();
        self.datagrams_read
    }

    /// The configuration.
    pub fn config(&self) -> &UdpConfig {
        &self.cfg
    }

    /// Local address of the socket.
    pub fn local_addr(&self) -> Result<SocketAddr, NetError> {
        self.sock.local_addr().map_err(|e| NetError::io("local_addr", e))
    }

    /// Time since the freshest state arrived (local clock); `None` before the first. Comm loss
    /// is `last_state_age() > state_timeout`.
    pub fn last_state_age(&mut self) -> Option<Duration> {
        self.drain();
        let now = self.now();
        self.latest.map(|l| now.saturating_duration_since(l.arrived))
    }

    /// True when the freshest state is older than the state timeout (or none arrived).
    pub fn comm_lost(&mut self) -> bool {
        self.last_state_age().is_none_or(|a| a > self.cfg.state_timeout)
    }

    /// The freshest state datagram (sample, mode, fault code, echo, torques in force), and its
    /// robot time stamp (ns).
    pub fn latest_state(&self) -> Option<(StateMsg<NJ>, u64)> {
        self.latest.map(|l| (l.state, l.stamp_ns))
    }

    /// When the last command datagram was sent.
    pub fn last_command_sent(&self) -> Option<Instant> {
        (self.cmd_seq != 0).then(|| self.sent_at[self.cmd_seq as usize % SENT_RING].1)
    }

    /// The last fault message from the robot: code and text.
    pub fn last_fault_message(&self) -> Option<&(u16, String)> {
        self.fault_text.as_ref()
    }

    /// Link statistics.
    pub fn link_stats(&self) -> LinkStats {
        let mut s = self.stats;
        s.rx = self.tracker.counters();
        s.heartbeat_rtt = self.hb_rtt.stats();
        s.command_to_state = self.cmd_lat.stats();
        s
    }

    /// Request an e-stop: every command carries ESTOP until [`Robot::clear_fault`]. Sent at once.
    pub fn estop(&mut self) -> Result<(), RobotError> {
        self.estop = true;
        self.want = RobotMode::Disabled;
        self.send_command([0.0; NJ], true);
        Ok(())
    }

    /// Tell the robot about a driver-side fault (it latches an e-stop).
    pub fn send_fault(&mut self, code: u16, text: &str) {
        self.want = RobotMode::Disabled;
        self.send(Payload::Fault(FaultMsg { code, text: text.to_string() }));
    }

    /// Send a heartbeat now.
    pub fn send_heartbeat(&mut self) {
        let hb = HeartbeatMsg {
            role: Role::Driver,
            flags: 0,
            mode: self.want,
            fault_code: fault_code::NONE,
            echo_seq: 0,
            origin_ns: self.epoch.elapsed().as_nanos() as u64,
        };
        self.last_heartbeat = self.now();
        self.stats.heartbeats_sent += 1;
        self.send(Payload::Heartbeat(hb));
    }

    fn robot_stamp_ns(&self) -> u64 {
        self.latest.map(|l| l.stamp_ns).unwrap_or(0)
    }

    fn send(&mut self, payload: Payload<NJ>) {
        let p = Packet::of(self.tx_seq, self.robot_stamp_ns(), payload);
        self.tx_seq = self.tx_seq.wrapping_add(1);
        p.encode_into_with(&mut self.buf, self.cfg.auth.as_ref());
        match self.sock.send(&self.buf) {
            Ok(_) => self.stats.tx_datagrams += 1,
            Err(_) => self.stats.tx_errors += 1,
        }
        self.last_sent = self.now();
    }

    fn flags(&self) -> u8 {
        let mut f = 0;
        if self.estop {
            f |= command_flags::ESTOP;
        }
        if self.clear_pending {
            f |= command_flags::CLEAR_FAULT;
        }
        f |= match self.want {
            RobotMode::Enabled => command_flags::ENABLE,
            _ => command_flags::DISABLE,
        };
        f
    }

    fn send_command(&mut self, torques: [f64; NJ], mode_request: bool) {
        self.cmd_seq = self.cmd_seq.wrapping_add(1);
        if self.cmd_seq == 0 {
            self.cmd_seq = 1;
        }
        if mode_request {
            self.request_seq = self.cmd_seq;
        }
        let c = CommandMsg { cmd_seq: self.cmd_seq, flags: self.flags(), torques };
        self.sent_at[self.cmd_seq as usize % SENT_RING] = (self.cmd_seq, self.now());
        self.stats.commands_sent += 1;
        self.send(Payload::Command(c));
    }

    /// True when the freshest state reflects the last mode request.
    fn confirmed(&self) -> bool {
        match self.latest {
            Some(l) => (l.state.cmd_echo.wrapping_sub(self.request_seq) as i32) >= 0,
            None => false,
        }
    }

    /// Read everything queued on the socket.
    fn drain(&mut self) {
        let mut rx = [0u8; 2048];
        loop {
            match self.sock.recv(&mut rx) {
                Ok(n) => {
                    self.datagrams_read += 1;
                    self.handle(&rx[..n])
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                // ICMP port unreachable (no server yet / any more), interrupted: nothing to read.
                Err(_) => break,
            }
        }
        if self.now().saturating_duration_since(self.last_heartbeat) >= self.cfg.heartbeat_period {
            self.send_heartbeat();
        }
    }

    fn handle(&mut self, datagram: &[u8]) {
        let now = self.now();
        let p = match Packet::<NJ>::decode(datagram, self.cfg.auth.as_ref()) {
            Ok(p) => p,
            Err(DecodeError::JointCount { found, .. }) => {
                self.stats.other_joint_count += 1;
                self.stats.other_joints = Some(found);
                return;
            }
            Err(_) => {
                self.tracker.record_corrupt();
                return;
            }
        };
        let arrival = self.tracker.record(p.header.seq);
        if !arrival.accepted() {
            return;
        }
        match p.payload {
            Payload::State(s) => {
                if arrival != Arrival::InOrder {
                    return;
                }
                if let Some(prev) = self.latest {
                    let gap = (now - prev.arrived).as_secs_f64();
                    self.stats.max_state_gap = self.stats.max_state_gap.max(gap);
                }
                self.stats.states += 1;
                if s.cmd_echo != 0 && (s.cmd_echo.wrapping_sub(self.last_echo) as i32) > 0 {
                    self.last_echo = s.cmd_echo;
                    let (seq, at) = self.sent_at[s.cmd_echo as usize % SENT_RING];
                    if seq == s.cmd_echo {
                        self.cmd_lat.add((now - at).as_secs_f64());
                    }
                }
                self.latest = Some(Latest { state: s, seq: p.header.seq, stamp_ns: p.header.stamp_ns, arrived: now });
                if self.confirmed() {
                    self.clear_pending = false;
                    self.fault = match s.fault_code {
                        fault_code::NONE if s.mode != RobotMode::Faulted => None,
                        code => {
                            let text = match &self.fault_text {
                                Some((c, t)) if *c == code => format!(": {t}"),
                                _ => String::new(),
                            };
                            Some(Fault::Backend(format!("robot fault {code} ({}){text}", fault_code::name(code))))
                        }
                    };
                }
            }
            Payload::Heartbeat(h) => {
                if h.flags & heartbeat_flags::REPLY != 0 {
                    let sent = Duration::from_nanos(h.origin_ns);
                    let rtt = self.epoch.elapsed().saturating_sub(sent);
                    self.hb_rtt.add(rtt.as_secs_f64());
                }
            }
            Payload::Fault(f) => {
                self.stats.faults_received += 1;
                self.fault_text = Some((f.code, f.text));
            }
            Payload::Command(_) => {}
        }
    }
}

/// Leaving: a driver that drops its robot while the motors are on switches them off (one
/// DISABLE command; the robot's command timeout covers a lost one).
impl<const NJ: usize> Drop for UdpRobot<NJ> {
    fn drop(&mut self) {
        if self.want == RobotMode::Enabled {
            self.want = RobotMode::Disabled;
            self.send_command([0.0; NJ], true);
        }
    }
}

impl<const NJ: usize> Robot<NJ> for UdpRobot<NJ> {
    fn cycle_period(&self) -> f64 {
        self.cfg.cycle_period
    }

    fn read_sample(&mut self) -> Result<SensorSample<NJ>, RobotError> {
        self.drain();
        if self.latest.is_none() {
            let until = Instant::now() + Duration::from_secs_f64(self.cfg.cycle_period);
            while self.latest.is_none() && Instant::now() < until {
                wait_readable(&self.sock, until.saturating_duration_since(Instant::now()));
                self.drain();
            }
        }
        let timeout = self.cfg.state_timeout.as_secs_f64();
        match self.latest {
            None => {
                self.stats.stale_reads += 1;
                Err(RobotError::StaleState { age: None, timeout })
            }
            Some(l) => {
                let age = self.now().saturating_duration_since(l.arrived);
                if age > self.cfg.state_timeout {
                    self.stats.stale_reads += 1;
                    Err(RobotError::StaleState { age: Some(age.as_secs_f64()), timeout })
                } else {
                    Ok(l.state.sample)
                }
            }
        }
    }

    fn write_torques(&mut self, tau: &[f64; NJ]) -> Result<(), RobotError> {
        self.drain();
        if self.confirmed() {
            if let Some(f) = &self.fault {
                return Err(RobotError::Faulted(f.clone()));
            }
        }
        if self.want != RobotMode::Enabled {
            return Err(RobotError::NotEnabled);
        }
        if let Some((joint, &value)) = tau.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RobotError::NonFiniteTorque { joint, value });
        }
        self.send_command(*tau, false);
        Ok(())
    }

    fn enable(&mut self) -> Result<(), RobotError> {
        self.drain();
        if self.estop {
            return Err(RobotError::Faulted(Fault::Backend("e-stop requested: clear the fault first".into())));
        }
        if self.confirmed() {
            if let Some(f) = &self.fault {
                return Err(RobotError::Faulted(f.clone()));
            }
        }
        self.want = RobotMode::Enabled;
        self.send_command([0.0; NJ], true);
        Ok(())
    }

    fn disable(&mut self) -> Result<(), RobotError> {
        self.want = RobotMode::Disabled;
        self.send_command([0.0; NJ], true);
        Ok(())
    }

    fn mode(&self) -> RobotMode {
        match self.latest {
            Some(l) if self.confirmed() => l.state.mode,
            _ => {
                if self.estop {
                    RobotMode::Faulted
                } else {
                    self.want
                }
            }
        }
    }

    fn fault(&self) -> Option<&Fault> {
        if self.confirmed() {
            self.fault.as_ref()
        } else {
            None
        }
    }

    fn clear_fault(&mut self) -> Result<(), RobotError> {
        self.estop = false;
        self.clear_pending = true;
        self.want = RobotMode::Disabled;
        self.fault = None;
        self.send_command([0.0; NJ], true);
        Ok(())
    }

    fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
        let until = Instant::now() + Duration::from_secs_f64(self.cfg.cycle_period);
        loop {
            self.drain();
            let seq = self.latest.map(|l| l.seq);
            if seq.is_some() && seq != self.tick_seq {
                self.tick_seq = seq;
                return Ok(());
            }
            let now = Instant::now();
            if now >= until {
                return Ok(());
            }
            wait_readable(&self.sock, until - now);
        }
    }
}
