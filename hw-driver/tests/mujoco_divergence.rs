//! A diverging simulation becomes a typed fault, not a panic or a silent reset.
//! Own test binary: MuJoCo writes its warnings to MUJOCO_LOG.TXT in the current directory, so
//! this test first moves to a temporary one (safe here: the binary runs this single test).
#![cfg(feature = "mujoco")]

use hw_driver::{Fault, MujocoConfig, MujocoRobot, Robot, RobotError, RobotMode};

#[test]
fn divergence_is_a_fault_until_a_new_state_is_set() {
    let dir = std::env::temp_dir().join(format!("hw-driver-divergence-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::env::set_current_dir(&dir).unwrap();

    let mut r = MujocoRobot::new(MujocoConfig::default()).unwrap();
    let q = [0.0, 10.0, 0.0, 0.0, 0.5, 0.0, 0.5];
    let mut qd = [0.0; 7];
    qd[2] = 9.0e5; // the torso spins at 9e5 rad/s: accelerations beyond MuJoCo's bound
    r.reset(&q, &qd).unwrap();
    r.enable().unwrap();
    let mut result = Ok(());
    for _ in 0..10 {
        result = r.step();
        if result.is_err() {
            break;
        }
    }
    println!("{result:?}");
    assert!(matches!(result, Err(RobotError::Faulted(Fault::SimulationDiverged { .. }))), "{result:?}");
    assert_eq!(r.mode(), RobotMode::Faulted);
    assert!(matches!(r.step(), Err(RobotError::Faulted(_))), "no stepping a diverged simulation");
    assert!(matches!(r.clear_fault(), Err(RobotError::CannotClearFault(_))));
    assert!(r.read_sample().unwrap().is_finite(), "the last good sample stays readable");
    r.set_state(&q, &[0.0; 7]).unwrap();
    r.clear_fault().unwrap();
    assert_eq!(r.mode(), RobotMode::Disabled);
    r.step_n(10).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}
