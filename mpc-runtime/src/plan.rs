//! The biped's plan: the core's [`ocp_core::Plan`] with the feet's contact as each node's phase,
//! and the feed-forward torque of Sec. III-E computed from it. The MPC thread publishes it and
//! the tracking controller consumes it (Fig. 3); they share nothing else.

use models::{dynamics, kinematics, Model};

use crate::schedule::Contact;

/// An optimized trajectory with its Riccati feedback and the contact of every node (a robot of
/// `NX` states and `NU` inputs; AMBER-3M's by default).
pub type Plan<const NX: usize = { models::NX }, const NU: usize = { models::NU }> = ocp_core::Plan<NX, NU, Contact>;
/// The plan interpolated at one time ([`ocp_core::Plan::sample`]).
pub type PlanSample<const NX: usize = { models::NX }, const NU: usize = { models::NU }> =
    ocp_core::PlanSample<NX, NU, Contact>;
/// The slot the MPC thread publishes plans to.
pub type PlanSlot<const NX: usize = { models::NX }, const NU: usize = { models::NU }> =
    ocp_core::PlanSlot<Plan<NX, NU>>;

/// The model-based feed-forward torque tau_MPC of Sec. III-E: the plan interpolated at a time
/// (`sample`, from [`ocp_core::Plan::sample`]) converted by eq. 14. With `feedback = Some(x_meas)`
/// the Riccati feedback is added to the input ([`ocp_core::Plan::feedback_input`]) and eq. 14 is
/// evaluated at the measured state.
pub fn feedforward_torque<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    model: &Model,
    plan: &Plan<NX, NU>,
    sample: &PlanSample<NX, NU>,
    feedback: Option<&[f64; NX]>,
) -> [f64; NJ] {
    match feedback {
        None => joint_torques::<NQ, NJ, NX, NU>(model, &sample.x, &sample.u),
        Some(xm) => {
            let u = plan.feedback_input(sample, xm);
            joint_torques::<NQ, NJ, NX, NU>(model, xm, &u)
        }
    }
}

/// Eq. 14 at the state `x` and input `u` of a robot of `NQ` coordinates: the joint torques.
#[inline]
pub fn joint_torques<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    model: &Model,
    x: &[f64; NX],
    u: &[f64; NU],
) -> [f64; NJ] {
    let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
    let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
    let qdd_j: [f64; NJ] = core::array::from_fn(|i| u[i]);
    let lambda: [f64; 4] = core::array::from_fn(|i| u[NJ + i]);
    let kin = kinematics::forward_kinematics(model, &q);
    let vel = kinematics::forward_velocities(model, &kin, &qd);
    dynamics::joint_torques_of(model, &kin, &vel, &qd, &qdd_j, &lambda).0
}
