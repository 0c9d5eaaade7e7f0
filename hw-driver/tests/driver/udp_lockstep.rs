//! The hardware path over loopback in lock-step (`make test`'s; the same runs in real time are
//! `driver_udp.rs`, `make test-realtime`): the driver (estimator, MPC every 10 ms, controller,
//! safety) drives the MuJoCo robot behind a `RobotServer` through `UdpRobot`, every datagram
//! real, with seeded fault injection at the robot's end; both ends run on the simulated clock
//! (`LockStepUdpRobot`), so a busy machine changes nothing but the wall time.

use crate::driver_setup::*;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, SyncPlanner};
use hw_driver::net::{FaultInjection, LockStepUdpRobot, ServerConfig};
use hw_driver::{MujocoConfig, MujocoRobot, RobotMode};
use models::Model;
use mpc_runtime::Mode;

type UdpDriver = Driver<LockStepUdpRobot<MujocoRobot>, LockStepClock, SyncPlanner>;

fn udp_driver(model: &Model, cfg: ServerConfig, mode_changes: Vec<(f64, Mode)>) -> UdpDriver {
    let robot = robot(model, MujocoConfig::default());
    let cfg = ServerConfig { freeze_until_enabled: true, ..cfg };
    let udp = LockStepUdpRobot::connect(robot, cfg).expect("lock-step UDP robot");
    let dcfg = DriverConfig { mode_changes, ..Default::default() };
    let planner = SyncPlanner::new(heuristic_mpc(model, 0.5), 0.01);
    Driver::new(udp, LockStepClock::new(0.001), planner, model, dcfg).expect("driver")
}

/// The server's ground truth every 10 ms: (robot time, x, hip z, pitch); the lowest hip z; the
/// robot's first fault.
#[derive(Default)]
struct Seen {
    trace: Vec<(f64, f64, f64, f64)>,
    min_z: f64,
    faulted: Option<(f64, u16)>,
}

impl Seen {
    fn record(&mut self, r: &LockStepUdpRobot<MujocoRobot>, k: u64) -> bool {
        let m = r.server().robot();
        let q = m.q();
        if k.is_multiple_of(10) {
            self.trace.push((m.time(), q[0], q[1], q[2]));
        }
        self.min_z = self.min_z.min(q[1]);
        if let Some(c) = r.last_cycle() {
            if self.faulted.is_none() && c.mode == RobotMode::Faulted {
                self.faulted = Some((m.time(), c.fault_code));
            }
        }
        self.min_z > 0.5
    }

    fn x_at(&self, t: f64) -> f64 {
        self.trace.iter().find(|e| e.0 >= t).or(self.trace.last()).map(|e| e.1).unwrap_or(f64::NAN)
    }
}

/// Stand 3 s, step in place 5 s, walk at 0.5 m/s 12 s with 10 % of the datagrams dropped each
/// way (the real-time test's run). Measured in lock-step: see the README's table.
#[test]
fn stands_steps_and_walks_through_the_network_with_ten_percent_loss_in_lock_step() {
    let model = Model::amber3m();
    let (stand, stepping, walking) = (3.0, 5.0, 12.0);
    let changes = vec![
        (stand, Mode::StepInPlace { step_duration: STEP }),
        (stand + stepping, Mode::Walk { speed: 0.5, step_duration: STEP }),
    ];
    let cfg = ServerConfig {
        inject_tx: FaultInjection::dropping(0.1, 11),
        inject_rx: FaultInjection::dropping(0.1, 12),
        ..ServerConfig::default()
    };
    let mut d = udp_driver(&model, cfg, changes);
    let mut seen = Seen { min_z: f64::INFINITY, ..Default::default() };
    let s = d.run(stand + stepping + walking, None, |d, rec| seen.record(&d.robot, rec.k)).expect("run");
    let link = d.robot.client().link_stats();
    let server = d.robot.server().stats();
    let t_walk = stand + stepping + 4.0;
    let t_end = seen.trace.last().map(|e| e.0).unwrap_or(0.0);
    let speed = (seen.x_at(t_end) - seen.x_at(t_walk)) / (t_end - t_walk);
    eprintln!(
        "lock-step udp: {:.2} s robot time, {} cycles, stopped {:?}; min hip z {:.3} m; robot fault {:?}; faults {:?}",
        s.t_end - s.t_start,
        s.cycles,
        s.stopped,
        seen.min_z,
        seen.faulted,
        s.faults
    );
    eprintln!(
        "lock-step udp: robot->driver lost {} of {} ({:.1} %), driver->robot lost {} ({:.1} %); largest state gap {:.1} ms; stale cycles {}, comm-lost cycles {}; server comm timeouts {}; walking speed {speed:.3} m/s",
        link.rx.lost,
        link.rx.received + link.rx.lost,
        100.0 * link.rx.loss_fraction(),
        server.rx.lost,
        100.0 * server.rx.loss_fraction(),
        link.max_state_gap * 1e3,
        s.stale_cycles,
        s.comm_lost_cycles,
        server.comm_timeouts
    );
    assert!(s.stopped.is_none(), "stopped: {:?}", s.stopped);
    assert!((link.rx.loss_fraction() - 0.1).abs() < 0.01, "robot -> driver loss {}", link.rx.loss_fraction());
    assert!((server.rx.loss_fraction() - 0.1).abs() < 0.01, "driver -> robot loss {}", server.rx.loss_fraction());
    // What the receivers count is what was injected (nothing else is lost on loopback).
    assert!(server.injected_tx.dropped - link.rx.lost <= 3);
    assert!(server.injected_rx.dropped - server.rx.lost <= 3);
    assert!(s.faults.is_empty(), "faults {:?}", s.faults);
    assert_eq!(seen.faulted, None);
    assert_eq!(server.comm_timeouts, 0);
    assert!(seen.min_z > 0.7, "min hip z {}", seen.min_z);
    assert!((speed - 0.5).abs() < 0.05, "walking speed {speed}");
    // About one cycle in ten has no fresh state (the dropped ones).
    let stale = s.stale_cycles as f64 / s.cycles as f64;
    assert!((stale - 0.1).abs() < 0.02, "stale fraction {stale}");
}
