//! The UDP path in lock-step: [`LockStepUdpRobot`] is a [`Robot`] that is a [`UdpRobot`] talking
//! over loopback to a [`RobotServer`] it steps itself, one server cycle per driver cycle, both on
//! the same simulated clock (`t0 + k period`). Every datagram, the protocol, the fault injection
//! and both ends' comm-loss logic are the real ones; only time is simulated, so a run's outcome
//! does not depend on the machine's load (the real-time runs are `make test-realtime`'s).

use std::time::{Duration, Instant};

use super::client::{UdpConfig, UdpRobot};
use super::server::{CycleInfo, RobotServer, ServerConfig};
use super::NetError;
use crate::error::RobotError;
use crate::robot::{Fault, Robot, RobotMode, SensorSample, NUM_JOINTS};

/// How long (wall) one end waits for datagrams the other has sent: loopback delivers them at once;
/// this only bounds a stall of the machine.
const DELIVERY_WAIT: Duration = Duration::from_secs(2);

/// A [`UdpRobot`] and the [`RobotServer`] in front of `R` (a robot of `NJ` joints), stepped
/// together.
pub struct LockStepUdpRobot<R: Robot<NJ>, const NJ: usize = NUM_JOINTS> {
    server: RobotServer<R, NJ>,
    client: UdpRobot<NJ>,
    t0: Instant,
    period: Duration,
    k: u32,
    last: Option<CycleInfo<NJ>>,
}

impl<R: Robot<NJ> + Send, const NJ: usize> LockStepUdpRobot<R, NJ> {
    /// Serve `robot` with `cfg` (which must freeze the robot until it is enabled: connecting
    /// takes wall time, and the robot's time must not run meanwhile) on an ephemeral loopback
    /// port, and connect a [`UdpRobot`] to it.
    pub fn connect(robot: R, cfg: ServerConfig) -> Result<Self, NetError> {
        if !cfg.freeze_until_enabled {
            return Err(NetError::InvalidConfig("lock-step UDP needs freeze_until_enabled".into()));
        }
        let mut server = RobotServer::bind(robot, cfg)?;
        let addr = server.local_addr()?;
        let period = Duration::from_secs_f64(server.robot().cycle_period());
        let t0 = Instant::now();
        // The client's connect blocks until a state arrives: serve it from a second thread, one
        // cycle per datagram received (the robot is frozen: its time does not move).
        let client = std::thread::scope(|sc| {
            let h = sc.spawn(move || UdpRobot::<NJ>::connect_sized(UdpConfig::new(addr)));
            let mut n = 1;
            while !h.is_finished() {
                server.step_at(t0, n, Duration::from_millis(20))?;
                n = server.datagrams_read() + 1;
            }
            h.join().map_err(|_| NetError::InvalidConfig("the connecting thread panicked".into()))?
        })?;
        let mut r = LockStepUdpRobot { server, client, t0, period, k: 0, last: None };
        r.client.set_lockstep_time(t0);
        Ok(r)
    }
}

impl<R: Robot<NJ>, const NJ: usize> LockStepUdpRobot<R, NJ> {
    /// The server (its robot is the ground truth; its statistics).
    pub fn server(&self) -> &RobotServer<R, NJ> {
        &self.server
    }

    /// The driver's end of the link.
    pub fn client(&self) -> &UdpRobot<NJ> {
        &self.client
    }

    /// The driver's end of the link, mutable (e.g. to send an e-stop).
    pub fn client_mut(&mut self) -> &mut UdpRobot<NJ> {
        &mut self.client
    }

    /// What the server's last cycle reported.
    pub fn last_cycle(&self) -> Option<&CycleInfo<NJ>> {
        self.last.as_ref()
    }
}

impl<R: Robot<NJ>, const NJ: usize> Robot<NJ> for LockStepUdpRobot<R, NJ> {
    fn cycle_period(&self) -> f64 {
        self.client.cycle_period()
    }
    fn read_sample(&mut self) -> Result<SensorSample<NJ>, RobotError> {
        self.client.read_sample()
    }
    fn write_torques(&mut self, tau: &[f64; NJ]) -> Result<(), RobotError> {
        self.client.write_torques(tau)
    }
    fn enable(&mut self) -> Result<(), RobotError> {
        self.client.enable()
    }
    fn disable(&mut self) -> Result<(), RobotError> {
        self.client.disable()
    }
    fn mode(&self) -> RobotMode {
        self.client.mode()
    }
    fn fault(&self) -> Option<&Fault> {
        self.client.fault()
    }
    fn clear_fault(&mut self) -> Result<(), RobotError> {
        self.client.clear_fault()
    }
    /// One cycle of both ends at `t0 + k period`: the server takes every datagram the client
    /// sent, steps the robot and sends its state; the client takes every datagram the server
    /// sent (what the injection dropped never comes).
    fn wait_next_cycle(&mut self) -> Result<(), RobotError> {
        self.k += 1;
        let now = self.t0 + self.period * self.k;
        self.client.set_lockstep_time(now);
        let sent = self.client.link_stats().tx_datagrams;
        let info =
            self.server.step_at(now, sent, DELIVERY_WAIT).map_err(|e| RobotError::Backend(format!("server: {e}")))?;
        self.last = Some(info);
        let expected = self.server.stats().tx_datagrams;
        let until = Instant::now() + DELIVERY_WAIT;
        while self.client.datagrams_read() < expected && Instant::now() < until {
            std::thread::sleep(Duration::from_micros(20));
        }
        self.client.wait_next_cycle()
    }
}
