//! Walking starts from standing on the rear foot: the robot tips forward over it and the front
//! foot steps out (the first step standing on the front foot tipped every start backwards).

use models::{Model, NQ, NX};
use mpc_runtime::reference::split_stance;
use mpc_runtime::setup::MpcSetup;
use mpc_runtime::Mode;

/// The standing state with the feet `half_split` ahead of and behind the hip (leg 0 in front
/// for a positive `half_split`).
fn standing(model: &Model, half_split: f64) -> [f64; NX] {
    let j = split_stance(model, half_split, 0.82).expect("reachable");
    let mut x = [0.0; NX];
    x[1] = 0.82;
    x[3..NQ].copy_from_slice(&j);
    x
}

fn first_stance(half_split: f64, speed: f64) -> [bool; 2] {
    let model = Model::amber3m();
    let (mut mpc, _) = MpcSetup::heuristic(0.5).build(&model).expect("builds");
    let x = standing(&model, half_split);
    mpc.solve(0.0, &x).expect("standing solve");
    mpc.set_mode(Mode::Walk { speed, step_duration: 0.35 }, 0.01);
    mpc.schedule().contact_at(0.05)
}

#[test]
fn the_first_step_stands_on_the_rear_foot_in_the_direction_of_travel() {
    assert_eq!(first_stance(0.1, 0.5), [false, true], "leg 1 is behind: it stands, leg 0 steps");
    assert_eq!(first_stance(-0.1, 0.5), [true, false], "leg 0 is behind");
    assert_eq!(first_stance(0.1, -0.3), [true, false], "walking backwards: leg 0 is behind");
}
