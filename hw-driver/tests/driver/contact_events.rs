//! Contacts that follow the robot, in MuJoCo (lock-step, deterministic): the MPC + HZD reference
//! with contact detection and the outer speed loop (both opt-in) walks straight from standing
//! on ground much softer than the model's (MuJoCo's default
//! contact, solref 0.02 s, on a 0.5 ms timestep substepped twice per control cycle), at the
//! command and with symmetric steps, its touchdowns detected and its schedule re-timed; and it
//! stops from walking to standing.
#![cfg(feature = "mujoco")]

use crate::driver_setup::{contact_line, driver, gait_path, hzd_mpc, hzd_mpc_with, robot, SimDriver};
use hw_driver::campaign::watch::TouchdownWatch;
use hw_driver::contact::ContactDetectorConfig;
use hw_driver::driver::DriverConfig;
use hw_driver::{MujocoConfig, MujocoRobot};
use models::Model;
use mpc_runtime::Mode;

/// The shipped MJCF with MuJoCo's default contact stiffness and a 0.5 ms timestep.
fn soft_mjcf() -> std::path::PathBuf {
    let text = std::fs::read_to_string(hw_driver::backends::mujoco::DEFAULT_MODEL_PATH).unwrap();
    let soft = text
        .replace(r#"timestep="0.001""#, r#"timestep="0.0005""#)
        .replace(r#"solref="0.002 1""#, r#"solref="0.02 1""#);
    assert!(soft.contains(r#"solref="0.02 1""#) && soft.contains(r#"timestep="0.0005""#));
    let dir = std::env::temp_dir().join(format!("contact-events-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("amber3m_soft.xml");
    std::fs::write(&p, soft).unwrap();
    p
}

/// Ground truth of a walk: MuJoCo's touchdowns, base x every 10 ms, the lowest hip.
#[derive(Default)]
struct Steps {
    watch: TouchdownWatch,
    x: Vec<(f64, f64)>,
    min_hip: f64,
}

impl Steps {
    fn record(&mut self, r: &MujocoRobot, t: f64, k: u64) {
        self.watch.update(t, r);
        if k.is_multiple_of(10) {
            self.x.push((t, r.q()[0]));
        }
        self.min_hip = self.min_hip.min(r.q()[1]);
    }

    fn speed(&self, a: f64, b: f64) -> f64 {
        // The nearest sample at or after t, the last one for the end of the run.
        let at = |t: f64| self.x.iter().find(|s| s.0 >= t - 1e-9).or(self.x.last()).map(|s| s.1).unwrap();
        (at(b) - at(a)) / (b - a)
    }
}

fn walk(d: &mut SimDriver, duration: f64) -> Steps {
    let mut s = Steps { min_hip: f64::INFINITY, ..Default::default() };
    let summary = d
        .run(duration, None, |d, rec| {
            s.record(&d.robot, rec.t, rec.k);
            d.robot.q()[1] > 0.5
        })
        .expect("run");
    assert!(
        summary.t_end > duration - 0.01 || s.min_hip < 0.5,
        "the run stopped at {}: {:?}",
        summary.t_end,
        summary.stopped
    );
    s
}

#[test]
fn hzd_walks_straight_from_standing_on_soft_ground_at_the_command_with_even_steps() {
    if !gait_path().exists() {
        eprintln!("skipped: no gait library at {}", gait_path().display());
        return;
    }
    let model = Model::amber3m();
    let (mpc, step) = hzd_mpc_with(&model, 0.5, 0.5, |s| s.speed_loop_gain = 0.3).expect("library");
    let r = robot(&model, MujocoConfig::with_model_path(soft_mjcf()));
    assert_eq!(r.substeps(), 2);
    println!("{}", contact_line(&r));
    let cfg = DriverConfig {
        mode_changes: vec![(1.0, Mode::Walk { speed: 0.5, step_duration: step })],
        contact: Some(ContactDetectorConfig::default()),
        ..Default::default()
    };
    let mut d = driver(&model, r, mpc, cfg);
    let s = walk(&mut d, 15.0);
    assert!(s.min_hip > 0.7, "fell at {:?}: hip down to {} m", s.x.last(), s.min_hip);
    let v = s.speed(10.0, 15.0);
    let ([left, right], _) = s.watch.step_stats(10.0);
    let cs = d.contact_stats().expect("detector on");
    println!(
        "soft ground: speed {v:.3} m/s over 10-15 s, steps left {left:.3} m right {right:.3} m, lowest hip {:.3} m; \
         detector {cs:?}",
        s.min_hip
    );
    assert!(s.min_hip > 0.7, "fell: hip down to {} m", s.min_hip);
    // Measured 2026-12-20: 0.495 m/s, steps 0.230 / 0.228 m (the fixed schedule walked
    // 0.44 m/s with 0.205 m steps on this plant; without the outer speed loop the same).
    assert!((v - 0.5).abs() < 0.025, "speed {v} m/s not within 5 % of 0.5");
    assert!((left - right).abs() < 0.02, "steps {left} / {right} m differ by 2 cm or more");
    // The soft ground meets the swing foot before the model's ground would: early touchdowns,
    // each one re-timing the schedule.
    assert!(cs.early > 5, "{cs:?}");
}

#[test]
fn hzd_walks_then_stops_and_stands() {
    if !gait_path().exists() {
        eprintln!("skipped: no gait library at {}", gait_path().display());
        return;
    }
    let model = Model::amber3m();
    let (mpc, step) = hzd_mpc(&model, 0.5, 0.5).expect("library");
    let cfg = DriverConfig {
        mode_changes: vec![(1.0, Mode::Walk { speed: 0.5, step_duration: step }), (6.0, Mode::Stand)],
        ..Default::default()
    };
    let mut d = driver(&model, robot(&model, MujocoConfig::default()), mpc, cfg);
    // The stop slows down 0.1 m/s per step (0.5 s steps): standing from about 8.5 s.
    let s = walk(&mut d, 13.0);
    assert!(s.min_hip > 0.7, "fell at {:?}: hip down to {} m", s.x.last(), s.min_hip);
    let (walking, standing) = (s.speed(3.5, 6.0), s.speed(11.0, 13.0));
    println!("walked {walking:.3} m/s, then {standing:.4} m/s standing; lowest hip {:.3} m", s.min_hip);
    assert!(s.min_hip > 0.7, "fell: hip down to {} m", s.min_hip);
    assert!(walking > 0.4, "walked {walking} m/s");
    // Measured: 0.0004 m/s over 11-13 s (standing over the feet's midpoint; -0.013 m/s two
    // seconds after standing began when the standing reference held its posture where the robot
    // happened to be).
    assert!(standing.abs() < 0.01, "still moving at {standing} m/s after the stop");
    assert_eq!(d.robot.foot_in_contact(), [true, true], "both feet down");
}
