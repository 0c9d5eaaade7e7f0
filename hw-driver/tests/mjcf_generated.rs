//! MJCF made from a URDF (`models::mjcf`, `amber model mjcf`) and MJCF of other names: the
//! backend maps them by the URDF's names (or a given `MjcfNames`) and checks them against the
//! model's D(q) and h(q, qdot) (`consistency::check_mjcf_against_model`).
#![cfg(feature = "mujoco")]

use hw_driver::backends::consistency::{check_mjcf_against_model, dynamics_error};
use hw_driver::backends::mujoco::MjcfNames;
use hw_driver::{MujocoConfig, MujocoDynamics, MujocoRobot};
use models::Model;

fn dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("amber-mjcf-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(name: &str, text: &str) -> std::path::PathBuf {
    let p = dir().join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn the_generated_mjcf_of_each_shipped_robot_is_its_model() {
    for name in ["amber3m", "rabbit"] {
        let model = Model::shipped(name).unwrap();
        let path = write(&format!("{name}.xml"), &models::mjcf::mjcf(&model));
        let robot = MujocoRobot::new(MujocoConfig::for_model(&path, &model)).unwrap();
        let report = check_mjcf_against_model(&robot, &model).unwrap();
        println!("{name}: {report}");
        let mut dynamics = MujocoDynamics::load(&path).unwrap();
        let (ed, eh) = dynamics_error(&mut dynamics, &model).unwrap();
        assert!(ed < 1e-12 && eh < 1e-12, "{name}: D {ed:e}, h {eh:e}");
        assert!((dynamics.total_mass() - model.total_mass()).abs() < 1e-12);
        let p = robot.contact_params();
        assert_eq!((p.solref, p.friction, p.foot_radius, p.timestep), ([0.002, 1.0], 0.6, 0.005, 0.001));
        assert_eq!(robot.torque_limits(), [[-model.joints[0].torque_limit, model.joints[0].torque_limit]; 4]);
        // Standing straight, the feet are on the floor (z = 0 at the foot point).
        let feet = robot.foot_positions();
        assert!(feet.iter().all(|f| f[1].abs() < 1e-12), "{name}: feet {feet:?}");
    }
}

#[test]
fn the_shipped_rabbit_mjcf_is_what_amber_model_mjcf_makes() {
    let shipped = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/rabbit.xml")).unwrap();
    assert_eq!(shipped, models::mjcf::mjcf(&Model::shipped("rabbit").unwrap()));
}

#[test]
fn the_shipped_heron_mjcf_is_what_amber_model_mjcf_makes() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tests");
    let shipped = std::fs::read_to_string(format!("{root}/heron.xml")).unwrap();
    let heron = Model::from_urdf_file(format!("{root}/heron.urdf")).unwrap();
    assert_eq!(shipped, models::mjcf::mjcf(&heron));
}

#[test]
fn an_mjcf_of_other_names_and_joint_order_is_mapped_and_checked() {
    let model = Model::shipped("rabbit").unwrap();
    let text = models::mjcf::mjcf(&model);
    // Other names for every joint, motor, foot geom and site, and the legs in the other order.
    let renamed = text
        .replace("\"left_hip\"", "\"LH\"")
        .replace("\"left_knee\"", "\"LK\"")
        .replace("\"right_hip\"", "\"RH\"")
        .replace("\"right_knee\"", "\"RK\"")
        .replace("left_foot", "L_toe")
        .replace("right_foot", "R_toe")
        .replace("_motor", "_drive")
        .replace("root_", "base_");
    let l = renamed.find("      <body name=\"left_femur\"").unwrap();
    let r = renamed.find("      <body name=\"right_femur\"").unwrap();
    let end = renamed.find("    </body>\n  </worldbody>").unwrap();
    let swapped = format!("{}{}{}{}", &renamed[..l], &renamed[r..end], &renamed[l..r], &renamed[end..]);
    let path = write("renamed.xml", &swapped);
    // Without the mapping the names are not found, and the error says which.
    let e = MujocoRobot::new(MujocoConfig::for_model(&path, &model)).err().unwrap().to_string();
    assert!(e.contains("no joint left_hip"), "{e}");
    let names = MjcfNames {
        joints: ["LH", "LK", "RH", "RK"].map(String::from).to_vec(),
        feet: ["L_toe", "R_toe"].map(String::from),
    };
    let cfg = MujocoConfig { names, ..MujocoConfig::with_model_path(&path) };
    let mut robot = MujocoRobot::new(cfg.clone()).unwrap();
    assert_ne!(
        robot.mj_model().jnt_qposadr()
            [robot.mj_model().name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_JOINT, "LH").unwrap()],
        3,
        "the legs were not reordered"
    );
    check_mjcf_against_model(&robot, &model).unwrap();
    let (ed, eh) = dynamics_error(&mut MujocoDynamics::from_config(&cfg).unwrap(), &model).unwrap();
    assert!(ed < 1e-12 && eh < 1e-12, "D {ed:e}, h {eh:e}");
    // q and qdot go through the mapping both ways, and the feet are the model's.
    let q = [0.1, 0.9, 0.05, 0.3, 0.2, -0.25, 0.4];
    let qd = [0.2, -0.1, 0.3, 1.0, -2.0, 0.5, 0.7];
    robot.set_state(&q, &qd).unwrap();
    assert_eq!((robot.q(), robot.qdot()), (q, qd));
    let kin = models::kinematics::forward_kinematics(&model, &q);
    for (k, f) in robot.foot_positions().iter().enumerate() {
        let m = models::kinematics::foot_position(&kin, k);
        assert!((f[0] - m[0]).abs() < 1e-12 && (f[1] - m[1]).abs() < 1e-12, "foot {k}: {f:?} vs {m:?}");
    }
}

#[test]
fn an_mjcf_of_another_robot_is_refused_naming_the_dynamics() {
    let rabbit = Model::shipped("rabbit").unwrap().with_torque_limit(100.0);
    let robot =
        MujocoRobot::new(MujocoConfig::for_model(hw_driver::backends::mujoco::DEFAULT_MODEL_PATH, &rabbit)).unwrap();
    let e = check_mjcf_against_model(&robot, &rabbit).unwrap_err().to_string();
    assert!(e.contains("D(q) / h(q, qdot) differ"), "{e}");
}

#[test]
fn the_generated_mjcf_of_a_robot_of_one_or_three_joints_per_leg_is_its_model() {
    let tests = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tests");
    for (name, nq) in [("heron", 9), ("compass", 5)] {
        let model = Model::from_urdf_file(format!("{tests}/{name}.urdf")).unwrap();
        let path = write(&format!("{name}.xml"), &models::mjcf::mjcf(&model));
        let cfg = MujocoConfig::for_model(&path, &model);
        let report = hw_driver::backends::consistency::check_mjcf(&cfg, &model).unwrap();
        println!("{name}: {report}");
        let mut dynamics = MujocoDynamics::from_config(&cfg).unwrap();
        assert_eq!(dynamics.nq(), nq);
        let (ed, eh) = dynamics_error(&mut dynamics, &model).unwrap();
        assert!(ed < 1e-12 && eh < 1e-12, "{name}: D {ed:e}, h {eh:e}");
        assert!((dynamics.total_mass() - model.total_mass()).abs() < 1e-12);
        let limits = dynamics.torque_limits();
        assert_eq!(limits.len(), model.nj());
        assert!(limits.iter().zip(&model.joints).all(|(l, j)| *l == [-j.torque_limit, j.torque_limit]));
        // MuJoCo's foot sites are the model's feet (the foot sphere's centre, the floor lowered by
        // its radius), at random configurations.
        models::with_nq!(model.nq(), N => {
            let mut rng = models::sampling::Rng::new(7);
            for _ in 0..20 {
                let (q, _) = models::sampling::random_coordinates::<N>(&model, &mut rng);
                let ours = models::kinematics::forward_kinematics(&model, &q);
                let theirs = dynamics.foot_positions(&q).unwrap();
                for (f, t) in theirs.iter().enumerate() {
                    let p = models::kinematics::foot_position(&ours, f);
                    assert!((p[0] - t[0]).abs() < 1e-12 && (p[1] - t[1]).abs() < 1e-12, "{name}: {p:?} vs {t:?}");
                }
            }
        });
        // A state of another size is an error, not a panic.
        assert!(dynamics.mass_matrix(&[0.0; 7]).is_err());
        // AMBER-3M's size of the simulated robot refuses it by its coordinate count; the robot
        // of its own size runs it.
        let e = MujocoRobot::new(cfg.clone()).err().expect("refused").to_string();
        assert!(e.contains("built for 7 coordinates") && e.contains(&format!("this MJCF has {nq}")), "{e}");
        models::with_nq!(model.nq(), N => {
            const NJ: usize = N - 3;
            hold_straight::<N, NJ>(&model, cfg.clone());
        });
    }
    // A user's MJCF of the heron with its motors' ranges too small is refused by name.
    let model = Model::from_urdf_file(format!("{tests}/heron.urdf")).unwrap();
    let text = models::mjcf::mjcf(&model)
        .replace("joint=\"left_ankle\" ctrlrange=\"-60.0 60.0\"", "joint=\"left_ankle\" ctrlrange=\"-6 6\"");
    let path = write("heron-weak.xml", &text);
    let e = hw_driver::backends::consistency::check_mjcf(&MujocoConfig::for_model(&path, &model), &model).unwrap_err();
    assert!(e.to_string().contains("actuator of left_ankle has ctrlrange [-6, 6]"), "{e}");
}

/// The simulated robot of another leg length through the `Robot` interface: standing straight,
/// joint PD to the straight posture for 0.3 s (the feet on the floor carry it); the samples have
/// its joints in the model's order (ideal sensors: the truth), the torques are clipped at its
/// motors' limits, and it stays up.
fn hold_straight<const NQ: usize, const NJ: usize>(model: &Model, cfg: MujocoConfig) {
    use hw_driver::robot::Robot;
    let mut robot = MujocoRobot::<NQ, NJ>::with_sizes(cfg).expect("the robot of its size");
    robot.enable().unwrap();
    for _ in 0..300 {
        let s = robot.read_sample().unwrap();
        let tau: [f64; NJ] = core::array::from_fn(|j| -400.0 * s.joint_pos[j] - 20.0 * s.joint_vel[j]);
        robot.write_torques(&tau).unwrap();
        robot.wait_next_cycle().unwrap();
    }
    let (q, s) = (robot.q(), robot.read_sample().unwrap());
    for j in 0..NJ {
        assert_eq!(s.joint_pos[j], q[3 + j], "{}: joint {j}", model.name);
        assert!(q[3 + j].abs() < 0.05, "{}: joint {} at {:.3} rad", model.name, model.joints[j].name, q[3 + j]);
    }
    assert_eq!(s.torso_pitch, q[2]);
    assert!(
        q[1] > 0.95 * model.leg_length(0),
        "{}: hip at {:.3} m, legs {:.3} m",
        model.name,
        q[1],
        model.leg_length(0)
    );
    let limits = robot.torque_limits();
    assert!(robot.applied_torques().iter().zip(&limits).all(|(t, l)| *t >= l[0] && *t <= l[1]));
    assert_eq!(robot.torque_stats().writes, 300);
}

#[test]
fn a_renamed_reordered_mjcf_of_three_joints_per_leg_is_mapped_and_checked() {
    let model = Model::from_urdf_file(concat!(env!("CARGO_MANIFEST_DIR"), "/../models/tests/heron.urdf")).unwrap();
    let text = models::mjcf::mjcf(&model);
    let mut renamed = text.replace("_motor", "_drive").replace("root_", "base_");
    for (from, to) in [("left_", "L_"), ("right_", "R_")] {
        renamed = renamed.replace(&format!("\"{from}"), &format!("\"{to}"));
    }
    let l = renamed.find("      <body name=\"L_femur\"").unwrap();
    let r = renamed.find("      <body name=\"R_femur\"").unwrap();
    let end = renamed.find("    </body>\n  </worldbody>").unwrap();
    let swapped = format!("{}{}{}{}", &renamed[..l], &renamed[r..end], &renamed[l..r], &renamed[end..]);
    let path = write("heron-renamed.xml", &swapped);
    let plain = MujocoConfig::for_model(&path, &model);
    let e = hw_driver::backends::consistency::check_mjcf(&plain, &model).unwrap_err().to_string();
    assert!(e.contains("no joint left_hip"), "{e}");
    let names = MjcfNames {
        joints: model.joints.iter().map(|j| j.name.replace("left_", "L_").replace("right_", "R_")).collect(),
        feet: ["L_foot", "R_foot"].map(String::from),
    };
    let cfg = MujocoConfig { names, ..MujocoConfig::with_model_path(&path) };
    let report = hw_driver::backends::consistency::check_mjcf(&cfg, &model).unwrap();
    let (ed, eh) = dynamics_error(&mut MujocoDynamics::from_config(&cfg).unwrap(), &model).unwrap();
    assert!(ed < 1e-12 && eh < 1e-12, "{report}");
    // Too few names for this MJCF: its joint count is named.
    let short = MjcfNames { joints: cfg.names.joints[..4].to_vec(), ..cfg.names.clone() };
    let e = MujocoDynamics::from_config(&MujocoConfig { names: short, ..cfg }).err().unwrap().to_string();
    assert!(e.contains("need nq = nv = 7, nu = 4"), "{e}");
}
