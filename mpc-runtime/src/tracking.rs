//! The tracking law of Sec. III-E (eq. 23 without the hardware's friction compensation, which
//! the driver adds): the plan interpolated at the current time, converted to a feed-forward torque
//! by eq. 14, optionally with the plan's Riccati feedback, plus joint PD on the planned joint
//! trajectory. Not limited here: the driver's safety layer saturates the torque (one place), and
//! the nominal robot's actuators clip at their limits as a robot's do.

use models::{Model, NB};
use serde::{Deserialize, Serialize};

use crate::plan::{Plan, PlanSample};

/// Gains of the tracking law.
#[derive(Clone, Copy, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackingGains {
    /// Joint PD stiffness, N m / rad.
    pub kp: f64,
    /// Joint PD damping, N m s / rad.
    pub kd: f64,
    /// Add the plan's Riccati feedback u = u* + K (x - x*) before eq. 14.
    pub riccati_feedback: bool,
}

impl Default for TrackingGains {
    fn default() -> Self {
        TrackingGains { kp: 30.0, kd: 3.0, riccati_feedback: false }
    }
}

/// The torque terms of one control step.
#[derive(Clone, Copy, Debug)]
pub struct TrackingTorque<const NJ: usize = { models::NJ }> {
    /// tau_MPC (eq. 14 on the plan).
    pub feedforward: [f64; NJ],
    /// tau_PD.
    pub pd: [f64; NJ],
    /// The sum (not limited; may be non-finite when the plan is).
    pub total: [f64; NJ],
}

/// tau = tau_MPC + tau_PD on the plan interpolated at the current time (`s = plan.sample(t)`,
/// once per control cycle) and the measured (or estimated) state `x`.
pub fn tracking_torque_at<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
    model: &Model,
    plan: &Plan<NX, NU>,
    s: &PlanSample<NX, NU>,
    x: &[f64; NX],
    gains: &TrackingGains,
) -> TrackingTorque<NJ> {
    let feedforward = crate::plan::feedforward_torque::<NQ, NJ, NX, NU>(
        model,
        plan,
        s,
        if gains.riccati_feedback { Some(x) } else { None },
    );
    let mut out = TrackingTorque { feedforward, pd: [0.0; NJ], total: [0.0; NJ] };
    for j in 0..NJ {
        let (iq, iv) = (NB + j, NQ + NB + j);
        out.pd[j] = gains.kp * (s.x[iq] - x[iq]) + gains.kd * (s.x[iv] - x[iv]);
        out.total[j] = out.feedforward[j] + out.pd[j];
    }
    out
}
