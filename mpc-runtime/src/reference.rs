//! Reference trajectories of Sec. III-C: the running and terminal costs track x_ref(t), u_ref(t)
//! and the feet references p_ref, v_ref, a_ref.
//!
//! - [`HeuristicReference`] (Sec. III-C b): commanded base pose and velocity, a static nominal joint
//!   configuration, zero joint accelerations, the weight split evenly over the stance feet, and
//!   swing-foot references from a smooth swing between footholds taken below the hip at the middle
//!   of each contact phase.
//! - The HZD reference (Sec. III-C a) is built from a gait of the library; see [`crate::hzd`].

use models::robot_settings::RobotSettings;
use models::{Model, NB, NJ, NLAMBDA, NQ, NX};

use crate::schedule::{ContactSchedule, Mode, Phase};
use models::kinematics::{center_of_mass, foot_position, forward_kinematics};

/// The references at one time, for a robot of `NX` states and `NU` inputs (AMBER-3M's by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeReference<const NX: usize = { models::NX }, const NU: usize = { models::NU }> {
    /// x_ref.
    pub x: [f64; NX],
    /// u_ref = (joint accelerations, contact forces), eq. 15.
    pub u: [f64; NU],
    /// Foot positions (x, z) per foot.
    pub foot_pos: [[f64; 2]; 2],
    /// Foot velocities.
    pub foot_vel: [[f64; 2]; 2],
    /// Foot accelerations.
    pub foot_acc: [[f64; 2]; 2],
}

impl<const NX: usize, const NU: usize> Default for NodeReference<NX, NU> {
    fn default() -> Self {
        NodeReference {
            x: [0.0; NX],
            u: [0.0; NU],
            foot_pos: [[0.0; 2]; 2],
            foot_vel: [[0.0; 2]; 2],
            foot_acc: [[0.0; 2]; 2],
        }
    }
}

/// A source of references for the MPC of a robot of `NX` states and `NU` inputs.
pub trait Reference<const NX: usize = { models::NX }, const NU: usize = { models::NU }>: Send + Sync {
    /// Called once before each solve with the measured state at `t0` (re-anchors the reference).
    fn update(&mut self, t0: f64, x0: &[f64; NX], schedule: &ContactSchedule);
    /// The references at time `t`.
    fn evaluate(&self, t: f64, schedule: &ContactSchedule) -> NodeReference<NX, NU>;
    /// Commanded forward speed (m/s), for reports.
    fn speed(&self) -> f64;
    /// Change the commanded forward speed.
    fn set_speed(&mut self, speed: f64);
    /// The step duration this reference needs for `mode` (an HZD gait fixes it), if any.
    fn step_duration(&self, _mode: &Mode) -> Option<f64> {
        None
    }
}

/// Standing still in the posture the robot had when it stopped: the fallback of the HZD
/// reference ([`crate::hzd::HzdReference`]) for the modes without a gait on robots that
/// [`HeuristicReference`] (two joints per leg) does not cover. While not standing it follows the
/// measured posture; once the schedule stands, it holds the last one it saw: that configuration
/// at rest, both feet on the ground where they were, the weight split over the feet in contact.
pub struct HoldReference<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> {
    model: Model,
    /// The held state (zero velocities) and feet.
    held: Option<([f64; NX], [[f64; 2]; 2])>,
    speed: f64,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> HoldReference<NQ, NJ, NX, NU> {
    /// A hold reference for `model` (of `NQ` coordinates).
    pub fn new(model: &Model) -> Self {
        const { assert!(NJ + NB == NQ && NX == 2 * NQ && NU == NJ + NLAMBDA, "the sizes of one robot") };
        assert_eq!(model.nq(), NQ, "a model of {} coordinates for a reference of {NQ}", model.nq());
        HoldReference { model: model.clone(), held: None, speed: 0.0 }
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> Reference<NX, NU>
    for HoldReference<NQ, NJ, NX, NU>
{
    fn update(&mut self, _t0: f64, x0: &[f64; NX], schedule: &ContactSchedule) {
        if self.held.is_some() && schedule.mode() == Mode::Stand {
            return;
        }
        if x0.iter().any(|v| !v.is_finite()) {
            return;
        }
        let q: [f64; NQ] = core::array::from_fn(|i| x0[i]);
        let kin = forward_kinematics(&self.model, &q);
        let feet = [0, 1].map(|f| {
            let p = foot_position(&kin, f);
            [p[0], 0.0]
        });
        // At rest, the lower foot on the ground.
        let mut x = [0.0; NX];
        x[..NQ].copy_from_slice(&q);
        x[1] -= foot_position(&kin, 0)[1].min(foot_position(&kin, 1)[1]);
        self.held = Some((x, feet));
    }

    fn evaluate(&self, t: f64, schedule: &ContactSchedule) -> NodeReference<NX, NU> {
        let contact = schedule.contact_at(t);
        let mut r = NodeReference::default();
        if let Some((x, feet)) = self.held {
            r.x = x;
            r.foot_pos = feet;
        }
        r.u[NJ..].copy_from_slice(&weight_split(&self.model, contact));
        r
    }

    fn speed(&self) -> f64 {
        self.speed
    }

    fn set_speed(&mut self, speed: f64) {
        self.speed = speed;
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

/// Standing on the feet at world x `feet` (legs 0, 1) with the centre of mass above their middle,
/// upright, at hip height `height` or lower if the legs do not reach (down to half of it):
/// `[x, z, pitch, hip0, knee0, hip1, knee1]` (the standing reference's target,
/// [`HeuristicReference`], and the pose to start a robot in that it holds).
pub fn standing_over_feet(model: &Model, [f0, f1]: [f64; 2], height: f64) -> Option<[f64; NQ]> {
    let mid = 0.5 * (f0 + f1);
    let mut hip = mid;
    let mut pose = None;
    // The centre of mass moves with the hip almost one to one: a few fixed-point steps.
    for _ in 0..4 {
        let reach = |h: f64| Some([leg_ik(model, f0 - hip, h)?, leg_ik(model, f1 - hip, h)?]);
        let mut h = height;
        let mut legs = reach(h);
        while legs.is_none() && h > 0.5 * height {
            h -= 0.01;
            legs = reach(h);
        }
        let [(h0, k0), (h1, k1)] = legs?;
        let q = [hip, h, 0.0, h0, k0, h1, k1];
        let com = center_of_mass(model, &forward_kinematics(model, &q))[0];
        pose = Some(q);
        hip += mid - com;
    }
    pose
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

/// The posture the standing poses of any leg length start from: base at the origin, torso
/// upright, each leg's second joint bent by `knee` (with the sign its limits allow, or mid-range
/// when neither sign fits), the other joints straight (within their limits).
pub fn bent_posture<const N: usize>(model: &Model, knee: f64) -> [f64; N] {
    let n = model.joints_per_leg();
    let mut q = [0.0; N];
    for (j, jt) in model.joints.iter().enumerate() {
        let bend = if jt.upper >= knee {
            knee
        } else if jt.lower <= -knee {
            -knee
        } else {
            0.5 * (jt.lower + jt.upper)
        };
        q[NB + j] = if j % n == 1 { bend } else { 0.0f64.clamp(jt.lower, jt.upper) };
    }
    q
}

/// A standing state for a robot of any leg length (`NQ` coordinates): upright torso at base x 0,
/// both feet on the ground below the hip joints. For two joints per leg it is
/// [`nominal_stance`] (knee angle `knee`); for other leg lengths each leg's second joint is bent
/// by `knee` (with the sign its limits allow), the others are straight (within their limits),
/// and the first joint turns the leg until its foot is below its hip joint.
pub fn standing_stance<const N: usize, const N2: usize>(model: &Model, knee: f64) -> [f64; N2] {
    const { assert!(N2 == 2 * N, "the state has twice the coordinates") };
    assert_eq!(model.nq(), N, "a model of {} coordinates for a stance of {N}", model.nq());
    if N == NQ {
        let s = nominal_stance(model, knee, 0.0);
        return core::array::from_fn(|i| if i < NX { s[i] } else { 0.0 });
    }
    let n = (N - NB) / 2;
    let mut q = bent_posture::<N>(model, knee);
    for leg in 0..2 {
        // The foot's x relative to the leg's hip joint, zeroed by Newton's method on the first
        // joint (turning the whole leg: converges in a few steps).
        let hip = NB + leg * n;
        let first = model.leg_links(leg).start;
        let dx = |q: &[f64; N]| {
            let kin = forward_kinematics(model, q);
            kin.feet[leg][0] - kin.joint_pos[first][0]
        };
        for _ in 0..20 {
            let f = dx(&q);
            if f.abs() < 1e-12 {
                break;
            }
            let h = 1e-6;
            let mut qh = q;
            qh[hip] += h;
            let slope = (dx(&qh) - f) / h;
            if slope.abs() < 1e-9 {
                break;
            }
            q[hip] -= f / slope;
        }
    }
    let kin = forward_kinematics(model, &q);
    q[1] = -kin.feet[0][1].min(kin.feet[1][1]);
    core::array::from_fn(|i| if i < N { q[i] } else { 0.0 })
}

/// Contact forces that carry the robot's weight, split evenly over the feet in `contact`.
pub fn weight_split(model: &Model, contact: [bool; 2]) -> [f64; NLAMBDA] {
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
pub(crate) fn descend_late_swing<const NX: usize, const NU: usize>(
    r: &mut NodeReference<NX, NU>,
    swing: usize,
    overrun: f64,
) {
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
    /// Standing: the configuration over the feet where they stand (from the latest state), or
    /// will stand after the last step of a stop.
    stand_target: Option<StandingTarget>,
    /// The feet's distance the last step of a stop opens, m (twice the robot's standing
    /// half split, [`RobotSettings::foot_split`]).
    pub stop_split: f64,
    /// The last step of a stop under way (a single-support phase of a standing schedule).
    stop_step: Option<StopStep>,
    /// The latest non-zero speed asked for (the walk a stop ends), m/s.
    travel: f64,
}

/// The last step of a stop: the swing foot goes from where it lifted off to `to`, the stance
/// foot stays at `stance_x`, the hip goes to rest over the feet
/// ([`HeuristicReference::plan_stop_step`]).
#[derive(Clone, Copy, Debug)]
struct StopStep {
    /// Start and end of the phase, s.
    start: f64,
    end: f64,
    swing: usize,
    /// The swing foot's world x at lift-off and at touchdown, m.
    from: f64,
    to: f64,
    /// The stance foot's world x, m.
    stance_x: f64,
    /// The hip's x and speed when the step began.
    hip: (f64, f64),
    /// The hip's x standing over the feet after the step (the centre of mass over their middle).
    hip_to: f64,
}

impl StopStep {
    /// The hip's reference over the step: a cubic from its state when the step began to rest
    /// at `hip_to` at touchdown (position, velocity).
    fn hip_at(&self, t: f64) -> (f64, f64) {
        let d = (self.end - self.start).max(1e-6);
        let s = ((t - self.start) / d).clamp(0.0, 1.0);
        let (p0, v0, p1) = (self.hip.0, self.hip.1 * d, self.hip_to);
        let (h00, h10, h01) =
            (2.0 * s.powi(3) - 3.0 * s * s + 1.0, s.powi(3) - 2.0 * s * s + s, 3.0 * s * s - 2.0 * s.powi(3));
        let (d00, d10, d01) = (6.0 * s * s - 6.0 * s, 3.0 * s * s - 4.0 * s + 1.0, 6.0 * s - 6.0 * s * s);
        (h00 * p0 + h10 * v0 + h01 * p1, (d00 * p0 + d10 * v0 + d01 * p1) / d)
    }
}

impl HeuristicReference {
    /// The reference of `model` with its knee angle and swing height scaled from AMBER-3M's
    /// (0.5 rad, 0.08 m: [`RobotSettings::for_model`]).
    pub fn for_model(model: &Model, speed: f64) -> Self {
        Self::for_robot(model, speed, &RobotSettings::for_model(model))
    }

    /// The reference of `model` with the knee angle and swing height of `settings`.
    pub fn for_robot(model: &Model, speed: f64, settings: &RobotSettings) -> Self {
        let mut r = Self::new(model, speed, settings.heuristic_knee, settings.swing_height);
        r.stop_split = 2.0 * settings.foot_split;
        r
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
            stand_target: None,
            stop_split: 2.0 * RobotSettings::for_model(model).foot_split,
            stop_step: None,
            travel: if speed != 0.0 { speed } else { 1e-3 },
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

    /// Standing where the feet are: the centre of mass above their midpoint (the middle of the
    /// support polygon) at the standing height, the legs reaching the feet (lower if they are too
    /// far apart), at rest. A stop ends with the feet as the last steps left them, often closer or
    /// wider than the standing posture's split. Holding the standing posture where the robot
    /// happened to be put the hip behind both feet (measured: 6 cm apart, hip 1.3 cm behind the
    /// rear one) and the robot tipped over backwards; the hip above the midpoint put the centre
    /// of mass 2.5 cm ahead of it (the bent knees carry the shins forward), which on feet 8 cm
    /// apart left 1.5 cm to the front foot, and on soft ground the robot crept over it and fell
    /// forwards (`amber eval robust`: 15 of 19 falls, all 2-5 s after a stop).
    fn standing_target(&self, feet: [f64; 2]) -> Option<StandingTarget> {
        let q = standing_over_feet(&self.model, feet, self.height)?;
        Some(StandingTarget { x: q[0], height: q[1], joints: [q[3], q[4], q[5], q[6]], feet })
    }

    /// The last step of a stop, planned when it begins: the swing foot lands [`Self::stop_split`]
    /// beyond the stance foot in the direction of the walk the stop ends, so that the robot comes
    /// to rest over the middle of a stance as wide as the standing one. Letting the foot land
    /// below the hip, as a step of the standing reference does, ended stops with the feet 0-8 cm
    /// apart: balancing on two points that close, without ankles, the robots of `amber eval
    /// robust` fell over 2-5 s later.
    fn plan_stop_step(&self, phase: &Phase, feet: &[f64; 2], x0: &[f64; NX]) -> StopStep {
        let stance = if phase.contact[0] { 0 } else { 1 };
        let swing = 1 - stance;
        // The walk's direction and speed before the stop: the estimated velocity at the touchdown
        // that begins this step is not to be trusted (measured: -0.13 m/s with the robot going
        // +0.21 m/s), and a step the wrong way made the robot fall.
        let (dir, speed) = (self.travel.signum(), self.travel);
        let split = self.stop_split;
        let to = feet[stance] + dir * split;
        StopStep {
            start: phase.start,
            end: phase.end,
            swing,
            from: feet[swing],
            to,
            stance_x: feet[stance],
            hip: (x0[0], speed),
            hip_to: 0.5 * (to + feet[stance]),
        }
    }

    /// The last step of a stop: the hip on its way to standing over the feet, the stance foot
    /// where it is, and the legs reaching both feet's references (the standing posture's legs
    /// point the other way for one of them; on the stops of `amber eval robust` they drew the
    /// swing foot back below the hip).
    fn over_stop_step(&self, st: &StopStep, t: f64, r: &mut NodeReference) {
        let (x, xd) = st.hip_at(t);
        r.x[0] = x;
        r.x[NQ] = xd;
        r.foot_pos[1 - st.swing] = [st.stance_x, 0.0];
        r.foot_vel[1 - st.swing] = [0.0; 2];
        r.foot_acc[1 - st.swing] = [0.0; 2];
        for leg in 0..2 {
            let f = r.foot_pos[leg];
            if let Some((hip, knee)) = leg_ik(&self.model, f[0] - x, r.x[1] - f[1]) {
                r.x[NB + 2 * leg] = hip;
                r.x[NB + 2 * leg + 1] = knee;
            }
        }
    }

    fn stand_over_feet(&self, r: &mut NodeReference) {
        let Some(t) = self.stand_target else { return };
        r.x[0] = t.x;
        r.x[1] = t.height;
        r.x[NB..NQ].copy_from_slice(&t.joints);
        r.x[NQ] = 0.0;
        r.foot_pos = [[t.feet[0], 0.0], [t.feet[1], 0.0]];
    }
}

/// The standing configuration over the feet where they are ([`HeuristicReference::standing_target`]).
#[derive(Clone, Copy, Debug)]
struct StandingTarget {
    /// Base x, m.
    x: f64,
    /// Hip height, m.
    height: f64,
    joints: [f64; NJ],
    /// The feet's world x, m.
    feet: [f64; 2],
}

impl HeuristicReference {
    /// This reference as a reference of a robot of `NX` states and `NU` inputs: itself when those
    /// are AMBER-3M's sizes (the heuristic reference is built for two joints per leg), `None`
    /// otherwise. (For code generic over the leg length.)
    pub fn boxed_as<const NX: usize, const NU: usize>(self) -> Option<Box<dyn Reference<NX, NU>>> {
        let boxed: Box<dyn std::any::Any> = Box::new(Box::new(self) as Box<dyn Reference>);
        boxed.downcast::<Box<dyn Reference<NX, NU>>>().ok().map(|b| *b)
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
        self.stand_target = None;
        let phase = schedule.phase_at(t0);
        let q: [f64; NQ] = core::array::from_fn(|i| x0[i]);
        if schedule.mode() != Mode::Stand || !q.iter().all(|v| v.is_finite()) {
            self.stop_step = None;
            return;
        }
        let kin = forward_kinematics(&self.model, &q);
        let mut feet = [foot_position(&kin, 0)[0], foot_position(&kin, 1)[0]];
        if phase.contact[0] != phase.contact[1] {
            let step = match self.stop_step {
                Some(s) if (s.start - phase.start).abs() < 1e-9 => s,
                _ => self.plan_stop_step(&phase, &feet, x0),
            };
            feet[step.swing] = step.to;
            self.stand_target = self.standing_target(feet);
            self.stop_step = Some(StopStep { hip_to: self.stand_target.map_or(step.hip_to, |t| t.x), ..step });
        } else {
            self.stop_step = None;
            self.stand_target = self.standing_target(feet);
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
                let (x_start, x_end) = match self.stop_step {
                    Some(st) if st.swing == leg && (st.start - phase.start).abs() < 1e-9 => (st.from, st.to),
                    _ => (x_start, x_end),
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
        if let Some(st) = self.stop_step.filter(|st| t >= st.start - 1e-9 && t < st.end) {
            self.over_stop_step(&st, t, &mut r);
        }
        r
    }

    fn speed(&self) -> f64 {
        self.speed
    }

    fn set_speed(&mut self, speed: f64) {
        // The reference speed ramps from where it is; position stays continuous.
        self.speed = speed;
        if speed != 0.0 {
            self.travel = speed;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::kinematics::{foot_position, forward_kinematics};

    fn heron() -> Model {
        Model::from_urdf_str(include_str!("../../models/tests/heron.urdf")).expect("heron.urdf is valid")
    }

    /// The standing stance of every leg length: upright, both feet on the ground (z = 0) below
    /// their hip joints, the joints within their limits; AMBER-3M's is [`nominal_stance`].
    #[test]
    fn the_standing_stance_of_every_leg_length_stands_on_both_feet_below_the_hips() {
        fn check<const N: usize, const N2: usize>(m: &Model) {
            let x = standing_stance::<N, N2>(m, 0.5);
            let q: [f64; N] = core::array::from_fn(|i| x[i]);
            let kin = forward_kinematics(m, &q);
            for leg in 0..2 {
                let foot = foot_position(&kin, leg);
                let hip = kin.joint_pos[m.leg_links(leg).start];
                assert!(foot[1].abs() < 1e-12, "{}: foot {leg} at z {:e}", m.name, foot[1]);
                assert!((foot[0] - (x[0] + hip[0])).abs() < 1e-9, "{}: foot {leg} not below its hip", m.name);
            }
            assert!(x[2] == 0.0 && x[N..].iter().all(|v| *v == 0.0), "{}: upright at rest", m.name);
            for (j, jt) in m.joints.iter().enumerate() {
                assert!(q[3 + j] >= jt.lower && q[3 + j] <= jt.upper, "{}: joint {j}", m.name);
            }
        }
        let amber = Model::amber3m();
        check::<7, 14>(&amber);
        assert_eq!(standing_stance::<7, 14>(&amber, 0.5), nominal_stance(&amber, 0.5, 0.0));
        check::<9, 18>(&heron());
        let compass = Model::from_urdf_str(include_str!("../../models/tests/compass.urdf")).expect("compass.urdf");
        check::<5, 10>(&compass);
    }

    /// The hold reference follows the robot until the schedule stands, then holds the posture it
    /// last saw: at rest, the lower foot on the ground, the weight split over the feet in contact.
    #[test]
    fn the_hold_reference_holds_the_posture_it_stopped_in() {
        let m = heron();
        let mut r = HoldReference::<9, 6, 18, 10>::new(&m);
        let walking = ContactSchedule::new(Mode::Walk { speed: 0.3, step_duration: 0.5 }, 0.0, 0, 0.0);
        let mut x = standing_stance::<9, 18>(&m, 0.5);
        x[0] = 0.7;
        x[1] += 0.02; // both feet 2 cm up
        x[9] = 0.3; // moving
        r.update(0.0, &x, &walking);
        // Standing: the posture of the last update before it is held, whatever comes.
        let standing = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
        let mut later = x;
        later[0] = 0.9;
        r.update(0.1, &later, &standing);
        let n = r.evaluate(0.3, &standing);
        assert!((n.x[0] - 0.7).abs() < 1e-12 && (n.x[1] - (x[1] - 0.02)).abs() < 1e-12, "{:?}", &n.x[..2]);
        assert_eq!(&n.x[2..9], &x[2..9], "the posture");
        assert!(n.x[9..].iter().all(|v| *v == 0.0), "at rest");
        assert!(n.foot_pos.iter().all(|f| f[1] == 0.0), "feet on the ground");
        let weight = m.total_mass() * m.gravity;
        assert!((n.u[6 + 1] + n.u[6 + 3] - weight).abs() < 1e-9 && n.u[..6].iter().all(|v| *v == 0.0));
    }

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

    /// A state standing (or in single support) on feet `dx0`, `dx1` from the hip at `x`.
    fn standing_state(m: &Model, x: f64, dx0: f64, dx1: f64, speed: f64) -> [f64; NX] {
        let (h0, k0) = leg_ik(m, dx0, 0.82).unwrap();
        let (h1, k1) = leg_ik(m, dx1, 0.82).unwrap();
        let mut s = [0.0; NX];
        s[0] = x;
        s[1] = 0.82;
        s[NB..NQ].copy_from_slice(&[h0, k0, h1, k1]);
        s[NQ] = speed;
        s
    }

    fn com_x(m: &Model, x: &[f64; NX]) -> f64 {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        center_of_mass(m, &forward_kinematics(m, &q))[0]
    }

    /// Standing over narrow feet: the centre of mass (not the hip, 2.5 cm behind it in this
    /// posture) over their middle, the legs reaching the feet.
    #[test]
    fn standing_puts_the_centre_of_mass_over_the_middle_of_the_feet() {
        let m = Model::amber3m();
        let mut r = HeuristicReference::for_model(&m, 0.0);
        let s = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
        let x0 = standing_state(&m, 1.0, 0.04, -0.04, 0.0);
        r.update(0.0, &x0, &s);
        let n = r.evaluate(0.2, &s);
        assert!((com_x(&m, &n.x) - 1.0).abs() < 1e-3, "centre of mass at {}", com_x(&m, &n.x));
        assert!(n.x[0] < 1.0 - 0.015, "the hip moves back: {}", n.x[0]);
        let q: [f64; NQ] = core::array::from_fn(|i| n.x[i]);
        let kin = forward_kinematics(&m, &q);
        for (f, x) in [(0, 1.04), (1, 0.96)] {
            let p = foot_position(&kin, f);
            assert!((p[0] - x).abs() < 1e-9 && p[1].abs() < 1e-9, "foot {f}: {p:?}");
        }
    }

    /// The last step of a stop opens the stance to the standing split in the direction of the
    /// walk, whatever the estimated velocity at its start says, and the standing that follows is
    /// over the middle of the feet.
    #[test]
    fn the_last_step_of_a_stop_lands_a_standing_split_ahead_of_the_stance_foot() {
        let m = Model::amber3m();
        let mut r = HeuristicReference::for_model(&m, 0.2);
        let mut s = ContactSchedule::new(Mode::Walk { speed: 0.2, step_duration: 0.4 }, 0.0, 0, 0.0);
        r.set_speed(0.0);
        s.set_mode(Mode::Stand, 0.0);
        // Leg 0 stands 3 cm ahead of the hip, leg 1 lifts 5 cm behind; the estimate says the
        // robot goes backwards (as at a touchdown's impact).
        let x0 = standing_state(&m, 2.0, 0.03, -0.05, -0.15);
        r.update(0.0, &x0, &s);
        assert_eq!(s.phase_at(0.1).contact, [true, false]);
        let land = r.evaluate(0.4 - 1e-9, &s);
        let split = 2.0 * RobotSettings::for_model(&m).foot_split;
        assert!((land.foot_pos[1][0] - (2.03 + split)).abs() < 1e-6, "lands at {:?}", land.foot_pos[1]);
        assert!((land.foot_pos[0][0] - 2.03).abs() < 1e-12, "the stance foot stays");
        let lift = r.evaluate(1e-9, &s);
        assert!((lift.foot_pos[1][0] - 1.95).abs() < 1e-6, "from where it lifted: {:?}", lift.foot_pos[1]);
        let stand = r.evaluate(0.6, &s);
        assert_eq!(s.phase_at(0.6).contact, [true, true]);
        assert!((com_x(&m, &stand.x) - (2.03 + 0.5 * split)).abs() < 1e-3, "{}", com_x(&m, &stand.x));
        // The hip's reference goes from where it is to there, at rest at touchdown.
        assert!((lift.x[0] - 2.0).abs() < 1e-6 && (land.x[0] - stand.x[0]).abs() < 1e-6 && land.x[NQ].abs() < 1e-6);
    }
}
