//! Issue "hw-driver", the hardware path on loopback: the same driver loop (estimator, MPC thread,
//! 1 kHz controller, safety) drives the MuJoCo robot behind a `RobotServer` (what `amber robotd`
//! runs) through `UdpRobot`, with 10 % of the datagrams dropped in both directions, in real
//! time: stand, step in place, walk at 0.5 m/s.
//!
//! Real time, so not in `make test`: `make test-realtime` runs these on an idle machine (with
//! permission for SCHED_FIFO). The lock-step UDP tests of `make test` are in `udp_lockstep.rs`.
//! The two real-time runs here take turns (they must not share the two cores). A run
//! that a stall of the machine ended (no state for the 20 ms torque-off time, and the first fault
//! the comm loss or the robot's command timeout it causes) is reported as such. Each run prints
//! its threads' largest gaps (control loop, robot server, new plans; monotonic times, to look up
//! in a trace of `scripts/sched-trace.sh`) and the host's steal time over the run.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::driver_setup::*;
use hw_driver::driver::Planner;
use hw_driver::driver::{Driver, DriverConfig, ThreadedPlanner, WallClock};
use hw_driver::net::{FaultInjection, ServerConfig, ServerHandle, UdpConfig, UdpRobot};
use hw_driver::{MujocoConfig, RobotMode};
use models::Model;
use mpc_runtime::Mode;

struct Seen {
    /// (sim time, x, hip z, pitch) every 10 ms.
    trace: Vec<(f64, f64, f64, f64)>,
    min_z: f64,
    faulted: Option<(f64, u16)>,
    /// The robot server's cycles.
    server: Timeline,
}

/// Stand, step in place, then walk (the mode changes given) through `amber robotd`'s server with
/// 10 % of the datagrams dropped each way; `t_speed` is when the final speed is reached.
fn through_the_network(
    name: &str,
    mpc: mpc_runtime::Mpc,
    mode_changes: Vec<(f64, Mode)>,
    total: f64,
    t_speed: f64,
) -> Result<(), Failure> {
    // One real-time run at a time: two of them (four SCHED_FIFO threads) on a 2-core machine
    // starve each other (measured: a 33 ms stall and the robot's command timeout).
    static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let model = Model::amber3m();
    let robot = robot(&model, MujocoConfig::default());
    eprintln!("{}", contact_line(&robot));
    let n = ((total + 12.0) * 1100.0) as usize;
    let seen = Arc::new(Mutex::new(Seen {
        trace: Vec::with_capacity(n / 10),
        min_z: f64::INFINITY,
        faulted: None,
        server: Timeline::new("robot server cycles", n),
    }));
    let seen2 = seen.clone();
    let cfg = ServerConfig {
        inject_tx: FaultInjection::dropping(0.1, 11),
        inject_rx: FaultInjection::dropping(0.1, 12),
        freeze_until_enabled: true,
        realtime_priority: Some(20),
        ..ServerConfig::default()
    };
    let server = ServerHandle::spawn(
        robot,
        cfg,
        Some(Duration::from_secs_f64(total + 10.0)),
        move |r: &mut hw_driver::MujocoRobot, info| {
            let mut s = seen2.lock().unwrap();
            s.server.mark();
            let q = r.q();
            if info.cycle.is_multiple_of(10) {
                s.trace.push((r.time(), q[0], q[1], q[2]));
            }
            s.min_z = s.min_z.min(q[1]);
            if s.faulted.is_none() && info.mode == RobotMode::Faulted {
                s.faulted = Some((r.time(), info.fault_code));
            }
        },
    )
    .expect("server");
    // Real-time policies as on the robot's computer: the control thread at SCHED_FIFO 20 (the
    // driver sets it at its start), the MPC thread and its SQP workers below it.
    let udp = UdpRobot::connect(UdpConfig::new(server.local_addr())).expect("connect");
    let (planner, rt_mpc) = ThreadedPlanner::spawn_at(mpc, Some(100.0), &mpc_policy());
    let dcfg = DriverConfig { mode_changes, realtime: Some(control_policy()), ..Default::default() };
    let mut d = Driver::new(udp, WallClock::new(0.001, false), planner, &model, dcfg).expect("driver");
    let t0 = mono();
    let steal = Steal::now();
    let mut control = Timeline::new("control thread cycles", n);
    let mut plans = Timeline::new("new plans (MPC thread)", n / 5);
    let mut last_seq = 0;
    let mut states: Vec<(f64, &'static str, Option<f64>)> = Vec::with_capacity(64);
    let s = d
        .run(total, None, |_, rec| {
            control.mark();
            if rec.plan_seq != last_seq {
                last_seq = rec.plan_seq;
                plans.mark();
            }
            let name = rec.safety.name();
            if states.last().map(|s| s.1) != Some(name) && states.len() < states.capacity() {
                states.push((mono() - t0, name, rec.plan_age));
            }
            // Stop early once the robot is down (the server's truth).
            seen.lock().map(|s| s.min_z > 0.5).unwrap_or(true)
        })
        .expect("run");
    let link = d.robot.link_stats();
    let _ = hw_driver::Robot::disable(&mut d.robot);
    let (_robot, stats) = server.join().expect("server join");
    eprintln!(
        "{name} udp: real-time policies: control thread {}; MPC thread {rt_mpc}; robot server SCHED_FIFO 20 {:?}",
        s.realtime.as_ref().map(|r| r.to_string()).unwrap_or_default(),
        stats.realtime
    );
    let seen = std::mem::replace(
        &mut *seen.lock().unwrap(),
        Seen { trace: Vec::new(), min_z: 0.0, faulted: None, server: Timeline::new("", 0) },
    );
    let steal = steal.report();
    eprintln!("{name} udp: {steal}");
    eprintln!("{name} udp: {}", control.report(t0, 4));
    eprintln!("{name} udp: {}", seen.server.report(t0, 4));
    eprintln!("{name} udp: {}", plans.report(t0, 4));
    eprintln!(
        "{name} udp: safety states (s after the start, state, plan age) {:?}; server late cycles {} (largest {:.2} ms), largest command gap {:.2} ms; MPC solve max {:.2} ms p99 {:.2} ms, {} failures {:?}; busy hand-overs {}",
        states,
        stats.late_cycles,
        stats.max_lateness * 1e3,
        stats.max_command_gap * 1e3,
        s.planner.max_solve_time * 1e3,
        s.planner.p99_solve_time * 1e3,
        s.planner.failures,
        d.planner.last_failure(),
        d.planner.busy_handovers()
    );
    let x_at = |t: f64| seen.trace.iter().find(|e| e.0 >= t).or(seen.trace.last()).map(|e| e.1).unwrap_or(f64::NAN);
    let t_walk = t_speed;
    let t_end = seen.trace.last().map(|e| e.0).unwrap_or(0.0);
    let speed = (x_at(t_end) - x_at(t_walk + 4.0)) / (t_end - t_walk - 4.0);
    let tm = s.timing;
    eprintln!(
        "{name} udp: ran {:.2} s robot time in {:.2} s wall, {} cycles; stopped {:?}; min hip z {:.3} m; robot fault {:?}",
        s.t_end - s.t_start,
        s.wall,
        s.cycles,
        s.stopped,
        seen.min_z,
        seen.faulted
    );
    eprintln!(
        "{name} udp: link robot->driver lost {} of {} ({:.1} %), driver->robot lost {} ({:.1} %); largest state gap {:.2} ms; driver cycles without a fresh state {} , over the 5 ms comm timeout {}; server comm timeouts {}",
        link.rx.lost,
        link.rx.received + link.rx.lost,
        100.0 * link.rx.loss_fraction(),
        stats.rx.lost,
        100.0 * stats.rx.loss_fraction(),
        link.max_state_gap * 1e3,
        s.stale_cycles,
        s.comm_lost_cycles,
        stats.comm_timeouts
    );
    eprintln!(
        "{name} udp: MPC {} solves ({:.1} Hz), mean solve {:.2} ms; cycle work mean {:.1} us max {:.1} us; peak torque {:.1} N m; faults {:?}; walking speed {speed:.3} m/s over the last {:.1} s",
        s.planner.solves,
        s.mpc_rate(),
        s.planner.mean_solve_time * 1e3,
        tm.mean_work * 1e6,
        tm.max_work * 1e6,
        s.max_torque(),
        s.faults,
        t_end - t_walk - 4.0
    );
    assert!((link.rx.loss_fraction() - 0.1).abs() < 0.02);
    // A stall of the machine: the robot server's or the control thread's cycles stopped for
    // about the 20 ms torque-off time (random 10 % loss cannot do it: 0.1^20), and the first
    // fault is its consequence, the driver's comm loss or the robot's command timeout (what
    // follows the torque-off, e.g. an over-speed while falling, is not a control failure). Told
    // apart from a control failure. (The link's largest state gap counts the start, before the
    // first plan, too.)
    use hw_driver::safety::SafetyFault;
    let first = s.faults.iter().min_by(|a, b| a.0.total_cmp(&b.0)).map(|f| f.1);
    let longest = |t: &Timeline| t.largest_gaps(1).first().map(|g| g.1).unwrap_or(0.0);
    let stall = longest(&control).max(longest(&seen.server)) >= 0.015
        && matches!(first, Some(SafetyFault::CommLoss | SafetyFault::Robot));
    let why = if !s.faults.is_empty() {
        Some(format!("faults {:?} (largest state gap {:.1} ms)", s.faults, link.max_state_gap * 1e3))
    } else if seen.min_z <= 0.7 {
        Some(format!("the robot went down: min hip z {}", seen.min_z))
    } else if let Some(f) = seen.faulted {
        Some(format!("robot fault {f:?}"))
    } else if (speed - 0.5).abs() > 0.05 {
        Some(format!("walking speed {speed}"))
    } else {
        None
    };
    match why {
        None => Ok(()),
        Some(why) => Err(Failure { why, stall, steal }),
    }
}

#[test]
#[ignore = "real time: make test-realtime (idle machine, SCHED_FIFO)"]
fn stands_steps_and_walks_through_the_network_with_ten_percent_loss() {
    let model = Model::amber3m();
    let (stand, stepping, walking) = (3.0, 5.0, 12.0);
    let changes = vec![
        (stand, Mode::StepInPlace { step_duration: STEP }),
        (stand + stepping, Mode::Walk { speed: 0.5, step_duration: STEP }),
    ];
    check_real_time_run(through_the_network(
        "heuristic",
        heuristic_mpc(&model, 0.5),
        changes,
        stand + stepping + walking,
        stand + stepping,
    ));
}

/// The run with the MPC tracking the HZD gait (0.5 s horizon): stand 10 s, step in place
/// 10 s, walk 20 s (through the library's slower gaits first, 0.1 to 0.4 m/s, 1.5 s each, as
/// `amber run` does). Measured (0.5 s-step gaits, rho = 0.1): 0.471-0.515 m/s in 7 real-time
/// runs; the runs that failed were ended by comm-loss stalls of this 2-core machine (one while a
/// compiler ran beside it), none by a fall. (With the old 0.67 s-step library and rho = 10 it
/// fell at the walk start in 2 of 3 runs.)
#[test]
#[ignore = "real time: make test-realtime (idle machine, SCHED_FIFO)"]
fn hzd_reference_stands_steps_and_walks_through_the_network_with_ten_percent_loss() {
    let model = Model::amber3m();
    let (_, step) = hzd_mpc(&model, 0.5, 0.5).expect("gaits/amber3m.json");
    let (stand, stepping, ramp, walking) = (10.0, 10.0, 1.5, 14.0);
    let mut changes = vec![(stand, Mode::StepInPlace { step_duration: STEP })];
    let mut t = stand + stepping;
    for v in [0.1, 0.2, 0.3, 0.4] {
        changes.push((t, Mode::Walk { speed: v, step_duration: step }));
        t += ramp;
    }
    changes.push((t, Mode::Walk { speed: 0.5, step_duration: step }));
    let (mpc, _) = hzd_mpc(&model, 0.5, 0.5).expect("gaits/amber3m.json");
    check_real_time_run(through_the_network("HZD", mpc, changes, t + walking, t));
}
