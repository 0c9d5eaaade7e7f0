//! Test robots of other sizes than AMBER-3M's, for the unit tests of the generic modules.

use models::dynamics::gravity_forces;
use models::kinematics::{contact_jacobian, forward_kinematics};
use models::Model;

/// The heron's sizes: three joints per leg (hip, knee, ankle).
pub const HERON_NQ: usize = 9;
/// See [`HERON_NQ`].
pub const HERON_NJ: usize = 6;
/// See [`HERON_NQ`].
pub const HERON_NX: usize = 18;
/// See [`HERON_NQ`].
pub const HERON_NU: usize = 10;

/// `models/tests/heron.urdf`.
pub fn heron() -> Model {
    Model::from_urdf_str(include_str!("../../models/tests/heron.urdf")).expect("heron.urdf is valid")
}

/// A heron double-support pose at base (0, 0), torso upright, the feet either side of the
/// centre of mass: leg 0 at (hip, knee, ankle) = (-0.45, 0.5, -0.3) (foot forward), leg 1 at
/// (0.05, k, 0.1) with the knee `k` that puts both feet at the same height (secant iterations).
pub fn heron_double_support(m: &Model) -> [f64; HERON_NQ] {
    let pose = |k: f64| [0.0, 0.0, 0.0, -0.45, 0.5, -0.3, 0.05, k, 0.1];
    let gap = |k: f64| {
        let kin = forward_kinematics(m, &pose(k));
        kin.feet[1][1] - kin.feet[0][1]
    };
    let (mut a, mut b) = (0.1, 0.5);
    for _ in 0..50 {
        let (fa, fb) = (gap(a), gap(b));
        if fb.abs() < 1e-14 || fb == fa {
            break;
        }
        (a, b) = (b, b - fb * (b - a) / (fb - fa));
    }
    assert!(gap(b).abs() < 1e-12, "no double-support pose: {}", gap(b));
    pose(b)
}

/// Normal forces (no friction) that hold a robot at rest in `q` against gravity (the base rows
/// z and pitch of eq. 12) and the joint torques that hold the posture with them.
pub fn static_support<const NQ: usize, const NJ: usize>(m: &Model, q: &[f64; NQ]) -> ([f64; 2], [f64; NJ]) {
    let g = gravity_forces(m, q);
    let j = contact_jacobian(m, &forward_kinematics(m, q));
    let (a, b, c, d) = (j[1][1], j[3][1], j[1][2], j[3][2]);
    let det = a * d - b * c;
    let fz0 = (g[1] * d - b * g[2]) / det;
    let fz1 = (a * g[2] - c * g[1]) / det;
    let tau = core::array::from_fn(|k| g[3 + k] - j[1][3 + k] * fz0 - j[3][3 + k] * fz1);
    ([fz0, fz1], tau)
}
