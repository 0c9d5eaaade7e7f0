//! The MJCF (models/amber3m.xml) against the URDF (models/amber3m.urdf, the source of truth):
//! it loads, has the URDF's total mass, and MuJoCo's mass matrix (mj_fullM after mj_forward)
//! and bias forces (qfrc_bias) agree to a relative error < 1e-8 on 100 random states with
//! (1) the `models` crate's `D(q)`, `h(q, qdot)` (the dynamics the MPC uses: the check that
//!     matters), with and without the reflected rotor inertia, and
//! (2) a small independent planar model built here from the URDF's numbers (second opinion).
#![cfg(feature = "mujoco")]

mod common;

use common::{mjcf_path, rel_err, Planar};
use hw_driver::sensors::Rng;
use hw_driver::{MujocoConfig, MujocoDynamics, MujocoError, MujocoRobot};

const TOL: f64 = 1e-8;

fn random_state(rng: &mut Rng) -> ([f64; 7], [f64; 7]) {
    let q = [
        rng.uniform_in(-5.0, 5.0),
        rng.uniform_in(-1.0, 2.0),
        rng.uniform_in(-std::f64::consts::PI, std::f64::consts::PI),
        rng.uniform_in(-1.6, 1.6),
        rng.uniform_in(0.0, 1.5),
        rng.uniform_in(-1.6, 1.6),
        rng.uniform_in(0.0, 1.5),
    ];
    let mut qd = [0.0; 7];
    for v in &mut qd {
        *v = rng.uniform_in(-5.0, 5.0);
    }
    (q, qd)
}

#[test]
fn mjcf_loads_and_has_the_urdf_total_mass() {
    let dynamics = MujocoDynamics::load(mjcf_path()).expect("load MJCF");
    let m = dynamics.total_mass();
    assert!((m - 21.55652).abs() < 1e-12, "total mass {m}");
    let reference = Planar::from_urdf(9.81);
    assert!((reference.total_mass() - 21.55652).abs() < 1e-12);
    assert!((dynamics.gravity() - 9.81).abs() < 1e-15);
    let robot = MujocoRobot::new(MujocoConfig::default()).expect("robot");
    assert_eq!(robot.timestep(), 0.001);
    assert_eq!(robot.torque_limits(), [[-100.0, 100.0]; 4]);
    let model = robot.mj_model();
    let arm = model.dof_armature();
    assert_eq!(&arm[..3], &[0.0; 3]);
    for a in &arm[3..] {
        assert!((a - 91.4286f64 * 91.4286 * 5.1e-5).abs() < 1e-15, "armature {a}");
        assert!((a - 0.4263186).abs() < 1e-7);
    }
    let p = robot.contact_params();
    println!("{p}");
    assert_eq!(p.solref, [0.002, 1.0]);
    assert_eq!(p.friction, 0.6);
}

#[test]
fn mass_matrix_and_bias_agree_with_the_urdf_reference() {
    let mut dynamics = MujocoDynamics::load(mjcf_path()).expect("load MJCF");
    let reference = Planar::from_urdf(dynamics.gravity());
    let mut rng = Rng::new(2024);
    let (mut worst_d, mut worst_h) = (0.0f64, 0.0f64);
    for k in 0..100 {
        let (q, qd) = random_state(&mut rng);
        let (d_mj, h_mj) = dynamics.dynamics(&q, &qd).expect("dynamics");
        let d_ref = reference.mass_matrix(&q);
        let h_ref = reference.bias(&q, &qd);
        let ed = rel_err(d_mj.as_flattened(), d_ref.as_flattened());
        let eh = rel_err(&h_mj, &h_ref);
        assert!(ed < TOL, "state {k}: D rel. error {ed:e}\nq = {q:?}\nmujoco {d_mj:?}\nref {d_ref:?}");
        assert!(eh < TOL, "state {k}: h rel. error {eh:e}\nq = {q:?} qd = {qd:?}\nmujoco {h_mj:?}\nref {h_ref:?}");
        // The separate entry points give the same numbers.
        assert_eq!(dynamics.mass_matrix(&q).unwrap(), d_mj);
        assert_eq!(dynamics.bias_forces(&q, &qd).unwrap(), h_mj);
        worst_d = worst_d.max(ed);
        worst_h = worst_h.max(eh);
    }
    println!("worst relative error over 100 states: D {worst_d:e}, h {worst_h:e}");
}

#[test]
fn mass_matrix_and_bias_agree_with_the_models_crate() {
    for rotor in [true, false] {
        let model = models::Model::amber3m().with_rotor_inertia(rotor);
        let cfg = MujocoConfig { armature: if rotor { None } else { Some([0.0; 4]) }, ..MujocoConfig::default() };
        let mut dynamics = MujocoDynamics::from_config(&cfg).expect("load MJCF");
        assert_eq!(dynamics.gravity(), model.gravity);
        assert!((dynamics.total_mass() - model.total_mass()).abs() < 1e-12);
        let mut rng = Rng::new(77);
        let (mut worst_d, mut worst_h) = (0.0f64, 0.0f64);
        for k in 0..100 {
            let (q, qd) = random_state(&mut rng);
            let (d_mj, h_mj) = dynamics.dynamics(&q, &qd).expect("dynamics");
            let d_ref = models::dynamics::mass_matrix(&model, &q);
            let h_ref = models::dynamics::bias_forces(&model, &q, &qd);
            let ed = rel_err(d_mj.as_flattened(), d_ref.as_flattened());
            let eh = rel_err(&h_mj, &h_ref);
            assert!(ed < TOL, "rotor {rotor}, state {k}: D rel. error {ed:e}\nmujoco {d_mj:?}\nmodels {d_ref:?}");
            assert!(eh < TOL, "rotor {rotor}, state {k}: h rel. error {eh:e}\nmujoco {h_mj:?}\nmodels {h_ref:?}");
            worst_d = worst_d.max(ed);
            worst_h = worst_h.max(eh);
        }
        println!("MuJoCo vs models (rotor inertia {rotor}), 100 states: worst D {worst_d:e}, h {worst_h:e}");
    }
}

#[test]
fn foot_sites_are_the_shin_ends() {
    let mut dynamics = MujocoDynamics::load(mjcf_path()).unwrap();
    let reference = Planar::from_urdf(9.81);
    let mut rng = Rng::new(5);
    for _ in 0..20 {
        let (q, _) = random_state(&mut rng);
        let mj = dynamics.foot_positions(&q).unwrap();
        let rf = reference.feet(&q, common::SHIN);
        assert!(rel_err(mj.as_flattened(), rf.as_flattened()) < 1e-12, "{mj:?} vs {rf:?}");
    }
}

#[test]
fn armature_is_switchable() {
    let cfg = MujocoConfig { armature: Some([0.0; 4]), ..MujocoConfig::default() };
    let mut without = MujocoDynamics::from_config(&cfg).unwrap();
    let mut with = MujocoDynamics::load(mjcf_path()).unwrap();
    let q = [0.3, 0.8, 0.1, -0.2, 0.4, 0.3, 0.2];
    let a = with.mass_matrix(&q).unwrap();
    let b = without.mass_matrix(&q).unwrap();
    for r in 0..7 {
        for c in 0..7 {
            let expect = if r == c && r >= 3 { 91.4286 * 91.4286 * 5.1e-5 } else { 0.0 };
            assert!((a[r][c] - b[r][c] - expect).abs() < 1e-14, "({r},{c})");
        }
    }
}

fn temp_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hw-driver-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_model_files_are_typed_errors() {
    let missing = MujocoRobot::new(MujocoConfig::with_model_path("/nonexistent/amber.xml"));
    assert!(matches!(missing, Err(MujocoError::ModelNotFound(_))), "{:?}", missing.err());

    let broken = temp_file("broken.xml", "<mujoco><worldbody><body></mujoco>");
    let r = MujocoRobot::new(MujocoConfig::with_model_path(&broken));
    assert!(matches!(r, Err(MujocoError::Load { .. })), "{:?}", r.err());

    let other = temp_file(
        "pendulum.xml",
        r#"<mujoco><worldbody><body><joint type="hinge"/><geom size="0.1"/></body></worldbody></mujoco>"#,
    );
    let r = MujocoRobot::new(MujocoConfig::with_model_path(&other));
    assert!(matches!(r, Err(MujocoError::ModelStructure(_))), "{:?}", r.err());
    println!("{}", r.err().unwrap());
}

#[test]
fn bad_configurations_are_typed_errors() {
    let cases = [
        MujocoConfig { joint_damping: [0.0, -1.0, 0.0, 0.0], ..Default::default() },
        MujocoConfig { joint_frictionloss: [f64::NAN, 0.0, 0.0, 0.0], ..Default::default() },
        MujocoConfig { contact_solref: Some([0.0, 1.0]), ..Default::default() },
        MujocoConfig { friction: Some(f64::INFINITY), ..Default::default() },
        MujocoConfig { armature: Some([-0.1; 4]), ..Default::default() },
        MujocoConfig { command_timeout_cycles: Some(0), ..Default::default() },
    ];
    for cfg in cases {
        let r = MujocoRobot::new(cfg.clone());
        assert!(matches!(r, Err(MujocoError::InvalidConfig(_))), "{cfg:?}");
    }
}

/// The shipped MJCF with another `<option timestep>`.
fn mjcf_with_timestep(dt: &str) -> std::path::PathBuf {
    let text = std::fs::read_to_string(mjcf_path()).unwrap();
    let text = text.replace(r#"timestep="0.001""#, &format!(r#"timestep="{dt}""#));
    assert!(text.contains(&format!(r#"timestep="{dt}""#)));
    temp_file(&format!("amber3m_dt{dt}.xml"), &text)
}

#[test]
fn a_finer_timestep_is_substepped_and_robot_time_is_real_time() {
    use hw_driver::Robot;
    let mut fine = MujocoRobot::new(MujocoConfig::with_model_path(mjcf_with_timestep("0.0005"))).expect("0.5 ms");
    assert_eq!((fine.timestep(), fine.substeps()), (0.001, 2));
    assert_eq!(fine.cycle_period(), 0.001);
    // Free fall from 0.3 m above the standing height for 200 cycles: 0.2 s of robot time, the
    // hip falls g t^2 / 2 = 0.196 m whatever the substeps (implicitfast, no contact yet).
    let mut q = fine.default_q();
    q[1] += 0.3;
    for robot in [&mut fine, &mut MujocoRobot::new(MujocoConfig::default()).unwrap()] {
        robot.reset(&q, &[0.0; 7]).unwrap();
        robot.step_n(200).unwrap();
        assert!((robot.time() - 0.2).abs() < 1e-12, "time {}", robot.time());
        assert!((robot.mj_data().time() - 0.2).abs() < 1e-9);
        let drop = q[1] - robot.q()[1];
        assert!((drop - 0.5 * 9.81 * 0.04).abs() < 2e-3, "dropped {drop} m in 0.2 s");
    }
    // A timestep that does not divide the period is refused.
    let r = MujocoRobot::new(MujocoConfig::with_model_path(mjcf_with_timestep("0.0003")));
    let e = r.err().expect("0.3 ms must be refused");
    assert!(matches!(e, MujocoError::ModelStructure(_)) && e.to_string().contains("does not divide"), "{e}");
}
