//! The driver's loop for a robot of another leg length: the heron (`models/tests/heron.urdf`,
//! three joints per leg) in MuJoCo (its MJCF made from the URDF, `models::mjcf`), lock-step,
//! with the MPC of its gait library (`models/tests/heron-gaits.json`) and the settings scaled
//! for it, the MCAP log attached: the same `Driver` as AMBER-3M's at `NQ = 9`, `NJ = 6`.
#![cfg(feature = "mujoco")]

use hw_driver::backends::consistency::check_mjcf;
use hw_driver::campaign::controllers::standing_pose_n;
use hw_driver::control::ControllerConfig;
use hw_driver::driver::{Driver, DriverConfig, LockStepClock, SyncPlanner};
use hw_driver::log::{McapLogger, PlanRecord, StateRecord, TorqueRecord};
use hw_driver::{MujocoConfig, MujocoRobot};
use models::gait::GaitLibrary;
use models::robot_settings::RobotSettings;
use models::Model;
use mpc_runtime::{Mode, MpcSettings, MpcSetup, ReferenceSetup};

const NQ: usize = 9;
const NJ: usize = 6;
const NX: usize = 18;
const NU: usize = 10;

fn heron() -> Model {
    Model::from_urdf_str(include_str!("../../../models/tests/heron.urdf")).expect("heron.urdf is valid")
}

/// Stand 1 s, then walk at 0.5 m/s (the library's middle gait) for 7 s, in MuJoCo through the
/// driver: the estimator's state feeds the MPC and the controller. MuJoCo's truth: the base
/// advances at the gait's speed (within 15 % over the last 5 s); the hip stays above 0.5 m (the
/// step from standing, knees bent, into the gait dips it to about 0.56 m; the outcome's fall line
/// is 0.41 m) and, walking (the last 5 s), within 8 cm of the gait's lowest; the torso within
/// 0.25 rad of upright; no fault, no failed solve, the torques within the motors' limits. The log holds the heron's records: 6
/// joints in `/state` and `/torques`, 9 coordinates and 6 torques per node in `/plan`.
#[test]
fn the_heron_walks_in_mujoco_through_the_drivers_loop() {
    let model = heron();
    let robot_settings = RobotSettings::for_model(&model);
    let dir = std::env::temp_dir().join(format!("amber-driver-legs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mjcf = dir.join("heron.xml");
    std::fs::write(&mjcf, models::mjcf::mjcf(&model)).unwrap();
    let library_path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tests/heron-gaits.json");
    let library = GaitLibrary::load(&library_path, &model).expect("the heron's library");

    let mcfg = MujocoConfig::for_model(&mjcf, &model);
    check_mjcf(&mcfg, &model).expect("the generated MJCF is the model");
    let mut robot = MujocoRobot::<NQ, NJ>::with_sizes(mcfg).expect("the heron in MuJoCo");
    let q0 = standing_pose_n::<NQ>(
        &model,
        robot_settings.foot_split,
        robot_settings.stand_height,
        robot_settings.heuristic_knee,
    )
    .expect("a standing pose");
    robot.reset(&q0, &[0.0; NQ]).unwrap();

    let setup = MpcSetup {
        settings: MpcSettings::for_robot(&model, &robot_settings),
        reference: ReferenceSetup::Hzd { library, blend_steps: 2.0, foothold_gain: None },
        speed: 0.5,
        ..MpcSetup::heuristic(0.5)
    };
    let (mpc, gait_step) = setup.build_n::<NQ, NJ, NX, NU, 7, 14>(&model, &robot_settings).expect("an MPC");
    let step_duration = gait_step.expect("the gait's step");
    let [kp, kd] = robot_settings.tracking_pd;
    let [hold_kp, hold_kd] = robot_settings.hold_pd;
    let cfg = DriverConfig::<NJ> {
        mode_changes: vec![(1.0, Mode::Walk { speed: 0.5, step_duration })],
        controller: ControllerConfig { kp, kd, hold_kp, hold_kd, ..Default::default() },
        log_every: 10,
        ..Default::default()
    };
    let mut logger = McapLogger::create(dir.join("heron.mcap")).unwrap();
    let mut d = Driver::<_, _, _, NQ, NJ, NX, NU>::with_sizes(
        robot,
        LockStepClock::new(0.001),
        SyncPlanner::new(mpc, 0.01),
        &model,
        cfg,
    )
    .expect("a driver")
    .with_log(logger.handle())
    .expect("the log");

    let (mut lowest, mut lowest_walking, mut worst_pitch, mut x_at_3) = (f64::INFINITY, f64::INFINITY, 0.0f64, None);
    let s = d
        .run(8.0, None, |d, rec| {
            let q = d.robot.q();
            if rec.t > 1.0 {
                lowest = lowest.min(q[1]);
                worst_pitch = worst_pitch.max(q[2].abs());
            }
            if rec.t >= 3.0 {
                lowest_walking = lowest_walking.min(q[1]);
            }
            if rec.t >= 3.0 && x_at_3.is_none() {
                x_at_3 = Some((rec.t, q[0]));
            }
            true
        })
        .expect("the run");
    let (t3, x3) = x_at_3.expect("reached 3 s");
    let q = d.robot.q();
    let speed = (q[0] - x3) / (s.t_end - t3);
    println!(
        "heron: {:.3} m/s over the last {:.1} s, lowest hip {lowest:.3} m ({lowest_walking:.3} m walking), \
         |pitch| <= {worst_pitch:.3} rad, \
         peak torques {:?} N m; {}",
        speed,
        s.t_end - t3,
        s.peak_torque,
        s.planner_line()
    );
    assert!(s.stopped.is_none() && s.faults.is_empty(), "{:?} {:?}", s.stopped, s.faults);
    assert_eq!(s.planner.failures, 0);
    assert!((speed - 0.5).abs() < 0.075, "walked {speed} m/s");
    let gait_low = setup_low_hip(&model);
    assert!(lowest > 0.5, "hip down to {lowest} m");
    assert!(
        lowest_walking > gait_low - 0.08,
        "hip down to {lowest_walking} m walking (the gait's lowest {gait_low} m)"
    );
    assert!(worst_pitch < 0.25, "torso pitch {worst_pitch} rad");
    for (j, joint) in model.joints.iter().enumerate() {
        assert!(s.peak_torque[j] <= joint.torque_limit + 1e-9, "{}: {} N m", joint.name, s.peak_torque[j]);
    }
    drop(d);

    let summary = logger.finish().unwrap();
    let bytes = std::fs::read(&summary.path).unwrap();
    let (mut states, mut plans, mut torques) = (0, 0, 0);
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/state" => {
                let r: StateRecord<NJ> = serde_json::from_slice(&m.data).expect("6 joints");
                assert!(r.joint_pos.iter().all(|v| v.is_finite()));
                states += 1;
            }
            "/torques" => {
                let _: TorqueRecord<NJ> = serde_json::from_slice(&m.data).expect("6 torques");
                torques += 1;
            }
            "/plan" => {
                let p: PlanRecord<NQ, NJ> = serde_json::from_slice(&m.data).expect("9 coordinates, 6 torques");
                assert_eq!(p.q.len(), p.tau.len() + 1);
                plans += 1;
            }
            _ => {}
        }
    }
    assert!(states >= 790 && torques >= 790 && plans >= 790, "{states} states, {torques} torques, {plans} plans");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The lowest hip height of the heron's 0.5 m/s gait.
fn setup_low_hip(model: &Model) -> f64 {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/tests/heron-gaits.json");
    let library = GaitLibrary::load(&path, model).unwrap();
    let gait = library.gait_for_speed(0.5).unwrap();
    gait.samples.x.iter().map(|x| x[1]).fold(f64::INFINITY, f64::min)
}
