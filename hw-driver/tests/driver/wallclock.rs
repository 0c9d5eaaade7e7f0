//! Issue "hw-driver", threads and time (Fig. 3) in real time: the MPC in its own thread
//! (`MpcThread`, at most 100 Hz), the control loop at 1 kHz on absolute wall-clock deadlines,
//! MuJoCo stepped once per cycle; they share only the latest estimate and the latest plan. The
//! controller's jitter and deadline misses are measured and reported; the robot stands 1 s and
//! steps in place 3 s.
//!
//! Real time, so not in `make test`: `make test-realtime` runs it on an idle machine (SCHED_FIFO
//! allowed), with the other real-time runs one at a time, so that no test competes for the two
//! cores while it runs.

use std::time::Duration;

use crate::driver_setup::*;
use hw_driver::driver::{Driver, DriverConfig, ThreadedPlanner, WallClock};
use hw_driver::MujocoConfig;
use models::Model;
use mpc_runtime::Mode;

#[test]
#[ignore = "real time: make test-realtime (idle machine, SCHED_FIFO)"]
fn real_time_loop_with_the_mpc_thread_measures_jitter_and_deadline_misses() {
    check_real_time_run(run_four_seconds_in_real_time());
}

/// One real-time run; `Err` with `stall` when a cycle started at least 10 ms late while no cycle's
/// own work took even 1 ms: the control thread (SCHED_FIFO 20, ~7 us of work per cycle) was not
/// scheduled at all.
fn run_four_seconds_in_real_time() -> Result<(), Failure> {
    let model = Model::amber3m();
    let robot = robot(&model, MujocoConfig::default());
    eprintln!("{}", contact_line(&robot));
    // Real-time policies as on the robot's computer, where permitted: the control thread at
    // SCHED_FIFO 20 with its memory locked (the driver sets it at its start), the MPC thread and
    // its SQP workers below it.
    let (planner, rt_mpc) = ThreadedPlanner::spawn_at(heuristic_mpc(&model, 0.5), Some(100.0), &mpc_policy());
    let cfg = DriverConfig {
        mode_changes: vec![(1.0, Mode::StepInPlace { step_duration: STEP })],
        first_plan_timeout: Duration::from_secs(5),
        realtime: Some(control_policy()),
        ..Default::default()
    };
    let mut d = Driver::new(robot, WallClock::new(0.001, true), planner, &model, cfg).expect("driver");
    let mut truth = Truth::default();
    let mut max_plan_age = 0.0f64;
    let mut control = Timeline::new("control cycle starts", 5000);
    let t0 = mono();
    let steal = Steal::now();
    let s = d
        .run(4.0, None, |d, rec| {
            control.mark();
            if let Some(a) = rec.plan_age {
                if rec.t > 0.1 {
                    max_plan_age = max_plan_age.max(a);
                }
            }
            truth.record(&d.robot, rec, (1.0, 4.0))
        })
        .expect("run");
    eprintln!(
        "real-time policies: control thread {}, MPC thread {rt_mpc}",
        s.realtime.as_ref().map(|r| r.to_string()).unwrap_or_default()
    );
    let steal = steal.report();
    eprintln!("wall clock: {steal}");
    eprintln!("wall clock: {}", control.report(t0, 4));
    let tm = s.timing;
    eprintln!(
        "wall clock: {} cycles in {:.3} s wall (sim time {:.3} s); deadline misses {} ({:.2} %); |start - deadline| mean {:.1} us, p99 {:.1} us, max {:.1} us; period error RMS {:.1} us; work per cycle mean {:.1} us, max {:.1} us; MuJoCo step max {:.1} us; sleeps that woke after the deadline {}, largest wake-up delay {:.1} us",
        tm.cycles,
        s.wall,
        s.t_end - s.t_start,
        tm.deadline_misses,
        100.0 * tm.deadline_misses as f64 / tm.cycles.max(1) as f64,
        tm.mean_abs_jitter * 1e6,
        tm.p99_abs_jitter * 1e6,
        tm.max_abs_jitter * 1e6,
        tm.rms_period_error * 1e6,
        tm.mean_work * 1e6,
        tm.max_work * 1e6,
        tm.max_robot * 1e6,
        tm.late_wakeups,
        tm.max_wakeup_delay * 1e6
    );
    eprintln!(
        "wall clock: MPC thread {} solves ({:.1} Hz), mean solve {:.2} ms, max {:.2} ms; largest plan age {:.1} ms; fell {:?}; faults {:?}; peak torque {:.1} N m; touchdowns {}",
        s.planner.solves,
        s.mpc_rate(),
        s.planner.mean_solve_time * 1e3,
        s.planner.max_solve_time * 1e3,
        max_plan_age * 1e3,
        truth.fell_at,
        s.faults,
        s.max_torque(),
        truth.touchdowns.len()
    );
    let stall = tm.max_abs_jitter >= 0.010 && tm.max_work < 0.001;
    let simulated = s.t_end - s.t_start;
    let misses = tm.deadline_misses as f64;
    // Real time: the run took 4 s of wall time, and the simulation kept up within 2 % (a cycle
    // that starts more than a period late restarts the schedule: those cycles are lost, and
    // counted as deadline misses). A loaded 2-core machine misses some deadlines; more than 2 %
    // means the loop is broken.
    let why = if let Some(t) = truth.fell_at {
        Some(format!("fell at {t} s"))
    } else if !s.faults.is_empty() {
        Some(format!("faults {:?}", s.faults))
    } else if (s.wall - 4.0).abs() >= 0.08 {
        Some(format!("wall {} s", s.wall))
    } else if simulated <= 0.98 * 4.0 {
        Some(format!("simulated {simulated} s (largest late start {:.1} ms)", tm.max_abs_jitter * 1e3))
    } else if s.mpc_rate() < 90.0 {
        Some(format!("MPC rate {} Hz", s.mpc_rate()))
    } else if misses >= 0.02 * tm.cycles as f64 {
        Some(format!("deadline misses {}", tm.deadline_misses))
    } else {
        None
    };
    match why {
        None => Ok(()),
        Some(why) => Err(Failure { why, stall, steal }),
    }
}
