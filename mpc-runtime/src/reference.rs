//! Reference trajectories of Sec. III-C: the running and terminal costs track x_ref(t), u_ref(t)
//! and the feet references p_ref, v_ref, a_ref.
//!
//! - [`HeuristicReference`] (Sec. III-C b): commanded base pose and velocity, a static nominal joint
//!   configuration, zero joint accelerations, the weight split evenly over the stance feet, and
//!   swing-foot references from a smooth swing between footholds taken below the hip at the middle
//!   of each contact phase.
//! - The HZD reference (Sec. III-C a) is built from a gait of the library; see [`crate::hzd`].

use models::robot_settings::RobotSettings;
use models::{Model, NB, NJ, NQ, NX};

use crate::schedule::{ContactSchedule, Mode, Phase};
use models::kinematics::{foot_position, forward_kinematics};

/// The references at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeReference {
    /// x_ref.
    pub x: [f64; NX],
    /// u_ref = (joint accelerations, contact forces), eq. 15.
    pub u: [f64; 8],
    /// Foot positions (x, z) per foot.
    pub foot_pos: [[f64; 2]; 2],
    /// Foot velocities.
    pub foot_vel: [[f64; 2]; 2],
    /// Foot accelerations.
    pub foot_acc: [[f64; 2]; 2],
}

impl Default for NodeReference {
    fn default() -> Self {
        NodeReference {
            x: [0.0; NX],
            u: [0.0; 8],
            foot_pos: [[0.0; 2]; 2],
            foot_vel: [[0.0; 2]; 2],
            foot_acc: [[0.0; 2]; 2],
        }
    }
}

/// A source of references for the MPC.
pub trait Reference: Send + Sync {
    /// Called once before each solve with the measured state at `t0` (re-anchors the reference).
    fn update(&mut self, t0: f64, x0: &[f64; NX], schedule: &ContactSchedule);
    /// The references at time `t`.
    fn evaluate(&self, t: f64, schedule: &ContactSchedule) -> NodeReference;
    /// Commanded forward speed (m/s), for reports.
    fn speed(&self) -> f64;
    /// Change the commanded forward speed.
    fn set_speed(&mut self, speed: f64);
    /// The step duration this reference needs for `mode` (an HZD gait fixes it), if any.
    fn step_duration(&self, _mode: &Mode) -> Option<f64> {
        None
    }
}

/// The nominal joint configuration with both feet below the hip for a knee angle `knee`, and the
/// hip height it gives: `([hip, knee, hip, knee], height)`.
pub fn nominal_configuration(model: &Model, knee: f64) -> ([f64; NJ], f64) {
    let l1 = model.links[2].joint_origin[1].abs();
    let l2 = model.feet[0].offset[1].abs();
    let hip = -(l2 * knee.sin()).atan2(l1 + l2 * knee.cos());
    let height = l1 * hip.cos() + l2 * (hip + knee).cos();
    ([hip, knee, hip, knee], height)
}

/// Leg inverse kinematics: hip and knee angles (knee folding backward, >= 0) that put the foot at
/// `(dx, -height)` from the hip with the torso upright. `None` when out of reach.
pub fn leg_ik(model: &Model, dx: f64, height: f64) -> Option<(f64, f64)> {
    let l1 = model.links[2].joint_origin[1].abs();
    let l2 = model.feet[0].offset[1].abs();
    let r2 = dx * dx + height * height;
    let c = (l1 * l1 + l2 * l2 - r2) / (2.0 * l1 * l2);
    if !(-1.0..=1.0).contains(&c) {
        return None;
    }
    let knee = std::f64::consts::PI - c.acos();
    let alpha = (l2 * knee.sin()).atan2(l1 + l2 * knee.cos());
    let phi = (-dx).atan2(height);
    Some((phi - alpha, knee))
}

/// A standing configuration with the feet `half_split` in front of and behind the hip (leg 0
/// in front) at hip height `height`: `[hip0, knee0, hip1, knee1]`.
pub fn split_stance(model: &Model, half_split: f64, height: f64) -> Option<[f64; NJ]> {
    let (h0, k0) = leg_ik(model, half_split, height)?;
    let (h1, k1) = leg_ik(model, -half_split, height)?;
    Some([h0, k0, h1, k1])
}

/// The nominal standing state at base position `x`: upright torso, both feet below the hip.
pub fn nominal_stance(model: &Model, knee: f64, x: f64) -> [f64; NX] {
    let (j, h) = nominal_configuration(model, knee);
    let mut s = [0.0; NX];
    s[0] = x;
    s[1] = h;
    s[NB..NQ].copy_from_slice(&j);
    s
}

/// Contact forces that carry the robot's weight, split evenly over the feet in `contact`.
pub fn weight_split(model: &Model, contact: [bool; 2]) -> [f64; 4] {
    let n = contact.iter().filter(|c| **c).count();
    let mut l = [0.0; 4];
    if n > 0 {
        let fz = model.total_mass() * model.gravity / n as f64;
        for (i, &c) in contact.iter().enumerate() {
            if c {
                l[2 * i + 1] = fz;
            }
        }
    }
    l
}

/// A swing whose touchdown has not come by its scheduled end ([`ContactSchedule::extend_swing`])
/// brings its foot down at this speed, below the ground, until it lands (m/s).
pub const LATE_DESCENT_SPEED: f64 = 0.2;

/// How long `t` is past the scheduled end of a swing `phase` that was extended (s; 0 before).
pub(crate) fn late_overrun(phase: &Phase, t: f64) -> f64 {
    (t - (phase.start + phase.duration)).max(0.0)
}

/// The swing foot of a late touchdown goes on down at [`LATE_DESCENT_SPEED`].
pub(crate) fn descend_late_swing(r: &mut NodeReference, swing: usize, overrun: f64) {
    if overrun > 0.0 {
        r.foot_pos[swing][1] = r.foot_pos[swing][1].min(0.0) - LATE_DESCENT_SPEED * overrun;
        r.foot_vel[swing][1] = -LATE_DESCENT_SPEED;
        r.foot_acc[swing][1] = 0.0;
    }
}

/// Minimum-jerk blend s -> (b, b', b'') on [0, 1] with zero rate and curvature at both ends.
pub(crate) fn smoothstep5(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let (s2, s3) = (s * s, s * s * s);
    (s3 * (10.0 - 15.0 * s + 6.0 * s2), 30.0 * s2 * (1.0 - s) * (1.0 - s), 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s))
}

/// Swing-height bump 64 s^3 (1 - s)^3 (peak 1 at mid-swing) and its derivatives in s.
fn swing_bump(s: f64) -> (f64, f64, f64) {
    let s = s.clamp(0.0, 1.0);
    let (a, b) = (s, 1.0 - s);
    let v = 64.0 * a.powi(3) * b.powi(3);
    let d1 = 64.0 * 3.0 * a * a * b * b * (b - a);
    let d2 = 64.0 * 6.0 * a * b * ((b - a) * (b - a) - a * b);
    (v, d1, d2)
}

/// The heuristic reference of Sec. III-C b.
#[derive(Clone, Debug)]
pub struct HeuristicReference {
    model: Model,
    /// Commanded forward speed, m/s.
    pub speed: f64,
    /// The reference speed ramps towards the command at this acceleration, m/s^2 (a step in the
    /// command would ask for an impossible first step).
    pub max_acceleration: f64,
    /// The reference speed at the anchor time (ramping towards `speed`).
    ramp_speed: f64,
    /// Nominal joint configuration while standing.
    pub joints: [f64; NJ],
    /// Nominal joint configuration while stepping: both legs alike, so that neither leg is
    /// favoured (a standing posture with one foot in
    /// front, kept while walking, made every other step 40 % shorter).
    pub gait_joints: [f64; NJ],
    /// Nominal hip height, m.
    pub height: f64,
    /// Swing-foot apex height, m.
    pub swing_height: f64,
    /// The commanded base x runs at the commanded speed from where the robot was; it is pulled
    /// along with the robot only when the robot is more than this far from it, m.
    pub max_position_error: f64,
    /// Raibert-style speed feedback on footholds not yet reached: the foot lands this many
    /// seconds times the speed error further forward (about 1/omega of the linear inverted
    /// pendulum). Our addition to the paper's heuristic; 0 gives the paper's footholds.
    pub foothold_speed_gain: f64,
    measured_speed: f64,
    anchor_t: f64,
    anchor_x: f64,
    anchored: bool,
    /// Standing: the feet's world x where they stand (from the latest state).
    stand_feet: Option<[f64; 2]>,
}

impl HeuristicReference {
    /// The reference of `model` with its knee angle and swing height scaled from AMBER-3M's
    /// (0.5 rad, 0.08 m: [`RobotSettings::for_model`]).
    pub fn for_model(model: &Model, speed: f64) -> Self {
        Self::for_robot(model, speed, &RobotSettings::for_model(model))
    }

    /// The reference of `model` with the knee angle and swing height of `settings`.
    pub fn for_robot(model: &Model, speed: f64, settings: &RobotSettings) -> Self {
        Self::new(model, speed, settings.heuristic_knee, settings.swing_height)
    }

    /// A heuristic reference for `model` with the nominal knee angle `knee` (rad), both feet below
    /// the hip.
    pub fn new(model: &Model, speed: f64, knee: f64, swing_height: f64) -> Self {
        let (joints, height) = nominal_configuration(model, knee);
        HeuristicReference {
            model: model.clone(),
            speed,
            max_acceleration: 1.0,
            ramp_speed: speed,
            joints,
            gait_joints: joints,
            height,
            swing_height,
            max_position_error: 0.1,
            foothold_speed_gain: 0.25,
            measured_speed: speed,
            anchor_t: 0.0,
            anchor_x: 0.0,
            anchored: false,
            stand_feet: None,
        }
    }

    /// The same with another standing joint configuration and hip height (the stepping posture
    /// gives both legs the mean of the standing legs' angles).
    pub fn with_posture(mut self, joints: [f64; NJ], height: f64) -> Self {
        self.joints = joints;
        let (hip, knee) = (0.5 * (joints[0] + joints[2]), 0.5 * (joints[1] + joints[3]));
        self.gait_joints = [hip, knee, hip, knee];
        self.height = height;
        self
    }

    /// Reference speed at `t`: from `ramp_speed` at the anchor time towards `speed`.
    fn base_speed(&self, t: f64) -> f64 {
        let dv = self.speed - self.ramp_speed;
        let reach = self.max_acceleration * (t - self.anchor_t).max(0.0);
        self.ramp_speed + dv.signum() * reach.min(dv.abs())
    }

    fn base_x(&self, t: f64) -> f64 {
        let tau = (t - self.anchor_t).max(0.0);
        let dv = self.speed - self.ramp_speed;
        let t_ramp = if self.max_acceleration > 0.0 { dv.abs() / self.max_acceleration } else { 0.0 };
        let a = if t_ramp > 0.0 { dv / t_ramp } else { 0.0 };
        let tr = tau.min(t_ramp);
        self.anchor_x + self.ramp_speed * tr + 0.5 * a * tr * tr + self.speed * (tau - tr)
    }

    /// Foothold of the stance interval (a, b): below the hip at mid-interval, plus the speed
    /// feedback for stance phases that start after the anchor time.
    fn foothold(&self, a: f64, b: f64, t: f64) -> f64 {
        let mid = match (a.is_finite(), b.is_finite()) {
            (true, true) => 0.5 * (a + b),
            (true, false) => a,
            (false, true) => b,
            (false, false) => t,
        };
        let feedback =
            if a > self.anchor_t { self.foothold_speed_gain * (self.measured_speed - self.speed) } else { 0.0 };
        self.base_x(mid) + feedback
    }

    /// Standing where the feet are: the hip above their midpoint (the middle of the support
    /// polygon) at the standing height, the legs reaching the feet (lower if they are too far
    /// apart), at rest. A stop ends with the feet as the last steps left them, often closer or
    /// wider than the standing posture's split: holding that posture and the base where the
    /// robot happened to be put the hip behind both feet (measured: 6 cm apart, hip 1.3 cm behind
    /// the rear one) and the robot tipped over backwards.
    fn stand_over_feet(&self, r: &mut NodeReference) {
        let Some([f0, f1]) = self.stand_feet else { return };
        let mid = 0.5 * (f0 + f1);
        let reach = |h: f64| Some([leg_ik(&self.model, f0 - mid, h)?, leg_ik(&self.model, f1 - mid, h)?]);
        let mut height = self.height;
        let mut legs = reach(height);
        while legs.is_none() && height > 0.5 * self.height {
            height -= 0.01;
            legs = reach(height);
        }
        let Some([(h0, k0), (h1, k1)]) = legs else { return };
        r.x[0] = mid;
        r.x[1] = height;
        r.x[NB..NQ].copy_from_slice(&[h0, k0, h1, k1]);
        r.x[NQ] = 0.0;
        r.foot_pos = [[f0, 0.0], [f1, 0.0]];
    }
}

impl Reference for HeuristicReference {
    fn update(&mut self, t0: f64, x0: &[f64; NX], schedule: &ContactSchedule) {
        let expected = self.base_x(t0);
        let err = x0[0] - expected;
        if !self.anchored || !err.is_finite() {
            self.anchor_x = x0[0];
            self.anchored = true;
        } else if err.abs() > self.max_position_error {
            self.anchor_x = x0[0] - err.signum() * self.max_position_error;
        } else {
            self.anchor_x = expected;
        }
        self.ramp_speed = self.base_speed(t0);
        self.anchor_t = t0;
        self.measured_speed = if x0[NQ].is_finite() { x0[NQ] } else { self.speed };
        self.stand_feet = None;
        if schedule.mode() == Mode::Stand && schedule.phase_at(t0).contact == [true, true] {
            let q: [f64; NQ] = core::array::from_fn(|i| x0[i]);
            if q.iter().all(|v| v.is_finite()) {
                let kin = forward_kinematics(&self.model, &q);
                self.stand_feet = Some([foot_position(&kin, 0)[0], foot_position(&kin, 1)[0]]);
            }
        }
    }

    fn evaluate(&self, t: f64, schedule: &ContactSchedule) -> NodeReference {
        let mut r = NodeReference::default();
        r.x[0] = self.base_x(t);
        r.x[1] = self.height;
        let posture = if schedule.mode() == Mode::Stand { &self.joints } else { &self.gait_joints };
        r.x[NB..NQ].copy_from_slice(posture);
        r.x[NQ] = self.base_speed(t);
        let contact = schedule.contact_at(t);
        r.u[NJ..].copy_from_slice(&weight_split(&self.model, contact));
        for leg in 0..2 {
            if contact[leg] {
                let (a, b) = schedule.leg_interval(leg, t, true);
                r.foot_pos[leg] = [self.foothold(a, b, t), 0.0];
            } else {
                let (lo, td) = schedule.leg_interval(leg, t, false);
                // An extended swing keeps the pace of its scheduled duration, then descends.
                let phase = schedule.phase_at(t);
                let extended = phase.end - phase.start > phase.duration + 1e-9;
                let dur = if extended { phase.duration } else { td - lo }.max(1e-6);
                let s = (t - lo) / dur;
                // Previous stance ended at `lo`; the next begins at `td`.
                let (pa, pb) = schedule.leg_interval(leg, lo - 1e-9, true);
                let x_start = self.foothold(pa, pb, lo);
                let x_end = match schedule.next_stance(leg, t) {
                    Some((a, b)) => self.foothold(a, b, td),
                    None => self.base_x(td),
                };
                let (b0, b1, b2) = smoothstep5(s);
                let (h0, h1, h2) = swing_bump(s);
                let dx = x_end - x_start;
                r.foot_pos[leg] = [x_start + dx * b0, self.swing_height * h0];
                r.foot_vel[leg] = [dx * b1 / dur, self.swing_height * h1 / dur];
                r.foot_acc[leg] = [dx * b2 / (dur * dur), self.swing_height * h2 / (dur * dur)];
                if extended {
                    descend_late_swing(&mut r, leg, late_overrun(&phase, t));
                }
            }
        }
        if schedule.mode() == Mode::Stand && contact == [true, true] {
            self.stand_over_feet(&mut r);
        }
        r
    }

    fn speed(&self) -> f64 {
        self.speed
    }

    fn set_speed(&mut self, speed: f64) {
        // The reference speed ramps from where it is; position stays continuous.
        self.speed = speed;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::kinematics::{foot_position, forward_kinematics};

    #[test]
    fn nominal_stance_puts_both_feet_on_the_ground_below_the_hip() {
        let m = Model::amber3m();
        let x = nominal_stance(&m, 0.5, 0.3);
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let kin = forward_kinematics(&m, &q);
        for f in 0..2 {
            let p = foot_position(&kin, f);
            assert!((p[0] - 0.3).abs() < 1e-12 && p[1].abs() < 1e-12, "{p:?}");
        }
        let l = weight_split(&m, [true, false]);
        assert!((l[1] - m.total_mass() * m.gravity).abs() < 1e-9 && l[3] == 0.0);
    }

    #[test]
    fn leg_ik_reaches_the_target() {
        let m = Model::amber3m();
        let j = split_stance(&m, 0.12, 0.82).unwrap();
        let mut q = [0.0; NQ];
        q[1] = 0.82;
        q[NB..].copy_from_slice(&j);
        let kin = forward_kinematics(&m, &q);
        let (p0, p1) = (foot_position(&kin, 0), foot_position(&kin, 1));
        assert!((p0[0] - 0.12).abs() < 1e-12 && p0[1].abs() < 1e-12, "{p0:?}");
        assert!((p1[0] + 0.12).abs() < 1e-12 && p1[1].abs() < 1e-12, "{p1:?}");
        assert!(j[1] > 0.0 && j[3] > 0.0);
        assert!(leg_ik(&m, 0.0, 2.0).is_none());
    }

    #[test]
    fn swing_references_are_smooth_and_land_below_the_hip() {
        let m = Model::amber3m();
        let mut r = HeuristicReference::for_model(&m, 0.5);
        let s = ContactSchedule::new(Mode::Walk { speed: 0.5, step_duration: 0.4 }, 0.0, 0, 0.0);
        let mut x0 = nominal_stance(&m, 0.5, 0.0);
        x0[NQ] = 0.5; // walking at the commanded speed: no foothold correction
        r.update(0.0, &x0, &s);
        // Leg 1 swings on [0, 0.4] and lands for [0.4, 0.8]: foothold below the hip at t = 0.6.
        let end = r.evaluate(0.4 - 1e-9, &s);
        assert!((end.foot_pos[1][0] - 0.3).abs() < 1e-6 && end.foot_pos[1][1].abs() < 1e-6);
        let mid = r.evaluate(0.2, &s);
        assert!((mid.foot_pos[1][1] - 0.08).abs() < 1e-12);
        // Velocity and acceleration are the derivatives of the position.
        let h = 1e-5;
        for t in [0.05, 0.13, 0.27, 0.36] {
            let (a, b, c) = (r.evaluate(t - h, &s), r.evaluate(t, &s), r.evaluate(t + h, &s));
            for k in 0..2 {
                let v = (c.foot_pos[1][k] - a.foot_pos[1][k]) / (2.0 * h);
                let acc = (c.foot_vel[1][k] - a.foot_vel[1][k]) / (2.0 * h);
                assert!((v - b.foot_vel[1][k]).abs() < 1e-6, "{t} {k}");
                assert!((acc - b.foot_acc[1][k]).abs() < 1e-4, "{t} {k}");
            }
        }
    }
}
