//! State estimation: the base position (x, z) and velocity, which AMBER-3M does not measure,
//! from the torso angle (IMU) and the stance-leg kinematics, filtered.
//!
//! Each cycle, from one [`SensorSample`] and the feet in contact (the contact detector's,
//! [`crate::contact`], or the plan's at the sample's time):
//! 1. Leg kinematics at the measured `(pitch, joints)`: every foot's position `r_i` and velocity
//!    `w_i` relative to the base point (the hip axis), in world axes. They do not depend on the
//!    base position or velocity.
//! 2. Stance: the feet in contact that the kinematics confirm are on the ground (at most
//!    [`EstimatorConfig::contact_height`] above the lower foot); if none is confirmed (a late
//!    touchdown, an early lift-off), the lower foot. When the base velocity a stance foot
//!    implies is further than [`EstimatorConfig::velocity_gate`] from the filter's prediction
//!    (the foot is landing, lifting off, the robot hops), the velocity measurement is
//!    de-weighted like right after a stance change.
//! 3. A foot that enters the stance set gets an anchor: its world x from the current estimate,
//!    its world z = 0 (flat ground; [`EstimatorConfig::flat_ground`]) or from the estimate.
//! 4. Measurements: base position `p = mean_i(foot_i - r_i)`, base velocity
//!    `v = mean_i(foot_vel_i - w_i)` over the stance feet. A point foot is at rest
//!    (`foot_i = anchor_i`); a round foot of radius `rho` ([`EstimatorConfig::foot_radius`]; the
//!    MJCF's feet are spheres of 5 mm) rolls without slipping, so its centre, the foot point of
//!    the kinematics, moves forward by `rho * (theta - theta_0)` as the shin turns from its angle
//!    at touchdown `theta_0`, at `rho * omega_shin`. (Ignoring it under-estimates the distance by
//!    about 2 mm per step, 0.6 % of the distance walked.)
//! 5. A small Kalman filter per axis (state: position, velocity; constant-velocity model with
//!    white acceleration noise; both measurements), so that the velocity combines the direct
//!    kinematic velocity (noisy with encoder noise, disturbed at impacts) with the derivative of
//!    the drift-free position. Right after a stance change the velocity measurement is
//!    de-weighted for [`EstimatorConfig::impact_blanking`] (the impact transient).
//!
//! The estimated state `x = (q, qdot)` (measured pitch and joints, estimated base) is what the
//! MPC and the controller see.
//!
//! Generic over the robot's sizes, `NQ = 3 + NJ` coordinates, `NJ` joints (`n` per leg, from the
//! hip down), `NX = 2 NQ`, with AMBER-3M's as defaults; each size is its own parameter (stable
//! Rust has no `[f64; 3 + NJ]` in generic code), checked together at compile time.

use models::kinematics::{foot_jacobian, forward_kinematics};
use models::{Model, NB, NFEET};

use crate::robot::SensorSample;

/// Whether `(nq, nj, nx)` are the sizes of one planar biped: `q = (x, z, pitch, joints)`, the
/// joints split evenly between the two legs, `x = (q, qdot)`.
pub const fn sizes_agree(nq: usize, nj: usize, nx: usize) -> bool {
    nq == 3 + nj && nj >= 2 && nj.is_multiple_of(2) && nx == 2 * nq
}

/// Set-up of the [`Estimator`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorConfig {
    /// A scheduled stance foot counts as on the ground when it is at most this much (m) above
    /// the lower foot. Tight, so that a stance foot that lifts before the schedule says so stops
    /// carrying the estimate within a few millimetres of rise (measured in MuJoCo at the HZD
    /// walk start: with 15 mm the lifting foot carried it for 18 ms and left a 2.8 cm offset,
    /// with 4 mm 1.3 cm); above the kinematic noise of the feet's height difference (from the
    /// sensor figures, not measured: 1 mrad of pitch noise over 0.4 m between the feet is 0.4 mm,
    /// an encoder step of 0.77 mrad at a 0.8 m leg 0.6 mm).
    pub contact_height: f64,
    /// Anchor a new stance foot at z = 0 (flat ground) instead of at the estimated height.
    pub flat_ground: bool,
    /// White acceleration noise density of the base (m^2/s^3): how fast the filter follows.
    pub accel_noise: f64,
    /// Variance of the kinematic position measurement (m^2).
    pub position_noise: f64,
    /// Variance of the kinematic velocity measurement ((m/s)^2).
    pub velocity_noise: f64,
    /// After a stance change, the velocity measurement variance is multiplied by
    /// `impact_factor` for this long (s).
    pub impact_blanking: f64,
    /// See `impact_blanking`.
    pub impact_factor: f64,
    /// Radius of the (round) feet, rolling on the ground (m); 0 = point feet.
    pub foot_radius: f64,
    /// When a stance foot's implied base velocity differs from the predicted one by more than
    /// this (m/s), the velocity measurement is de-weighted (the foot moves).
    pub velocity_gate: f64,
    /// A foot that has just entered the stance and moves (beyond `velocity_gate`) slides: a swing
    /// foot lands with its forward speed and skids a centimetre or two before it stops. For at
    /// most this long (s) after it entered the stance, such a foot says nothing of the base: it
    /// is re-anchored each cycle and gives no measurement. (Anchored at touchdown, the skid went
    /// into the position estimate: in MuJoCo trials of `amber eval robust` the estimate lost
    /// 1-2 cm per step, 4 % of the distance walked.)
    pub slide_window: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            contact_height: 0.004,
            flat_ground: true,
            accel_noise: 50.0,
            position_noise: 1e-6,
            velocity_noise: 4e-3,
            impact_blanking: 0.02,
            impact_factor: 100.0,
            foot_radius: 0.005,
            velocity_gate: 0.5,
            slide_window: 0.02,
        }
    }
}

impl EstimatorConfig {
    /// Check the numbers.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |n: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("estimator {n} = {v} (must be finite, > 0)"))
            }
        };
        pos("contact_height", self.contact_height)?;
        pos("accel_noise", self.accel_noise)?;
        pos("position_noise", self.position_noise)?;
        pos("velocity_noise", self.velocity_noise)?;
        pos("impact_factor", self.impact_factor)?;
        pos("velocity_gate", self.velocity_gate)?;
        if !(self.foot_radius.is_finite() && self.foot_radius >= 0.0) {
            return Err(format!("estimator foot_radius = {} (must be >= 0)", self.foot_radius));
        }
        if !(self.slide_window.is_finite() && self.slide_window >= 0.0) {
            return Err(format!("estimator slide_window = {} (must be >= 0)", self.slide_window));
        }
        if !(self.impact_blanking.is_finite() && self.impact_blanking >= 0.0) {
            return Err(format!("estimator impact_blanking = {} (must be >= 0)", self.impact_blanking));
        }
        Ok(())
    }
}

/// One axis of the filter: state (p, v), covariance P.
#[derive(Clone, Copy, Debug)]
struct Axis {
    p: f64,
    v: f64,
    cov: [[f64; 2]; 2],
}

impl Axis {
    fn new(p: f64, v: f64) -> Self {
        Axis { p, v, cov: [[1e-4, 0.0], [0.0, 1e-2]] }
    }

    fn predict(&mut self, dt: f64, q: f64) {
        self.p += self.v * dt;
        let c = self.cov;
        // P = F P F^T + Q, F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]].
        let p00 = c[0][0] + dt * (c[1][0] + c[0][1]) + dt * dt * c[1][1] + q * dt * dt * dt / 3.0;
        let p01 = c[0][1] + dt * c[1][1] + q * dt * dt / 2.0;
        let p11 = c[1][1] + q * dt;
        self.cov = [[p00, p01], [p01, p11]];
    }

    /// Update with the measurement (p, v), variances (rp, rv).
    fn update(&mut self, zp: f64, zv: f64, rp: f64, rv: f64) {
        let c = self.cov;
        // S = P + R, K = P S^-1.
        let s = [[c[0][0] + rp, c[0][1]], [c[1][0], c[1][1] + rv]];
        let det = s[0][0] * s[1][1] - s[0][1] * s[1][0];
        if !(det.is_finite() && det > 0.0) {
            return;
        }
        let si = [[s[1][1] / det, -s[0][1] / det], [-s[1][0] / det, s[0][0] / det]];
        let k = [
            [c[0][0] * si[0][0] + c[0][1] * si[1][0], c[0][0] * si[0][1] + c[0][1] * si[1][1]],
            [c[1][0] * si[0][0] + c[1][1] * si[1][0], c[1][0] * si[0][1] + c[1][1] * si[1][1]],
        ];
        let (ep, ev) = (zp - self.p, zv - self.v);
        self.p += k[0][0] * ep + k[0][1] * ev;
        self.v += k[1][0] * ep + k[1][1] * ev;
        // P = (I - K) P.
        let ik = [[1.0 - k[0][0], -k[0][1]], [-k[1][0], 1.0 - k[1][1]]];
        let p00 = ik[0][0] * c[0][0] + ik[0][1] * c[1][0];
        let p01 = ik[0][0] * c[0][1] + ik[0][1] * c[1][1];
        let p11 = ik[1][0] * c[0][1] + ik[1][1] * c[1][1];
        self.cov = [[p00, p01], [p01, p11]];
    }
}

/// What the estimator produced for one sample (`NQ` coordinates, state of `NX = 2 NQ`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate<const NQ: usize = { models::NQ }, const NX: usize = { models::NX }> {
    /// Time of the sample (s).
    pub t: f64,
    /// Estimated generalized coordinates.
    pub q: [f64; NQ],
    /// Estimated velocities.
    pub qdot: [f64; NQ],
    /// Feet used as stance feet.
    pub stance: [bool; NFEET],
    /// The contact given to the estimator.
    pub contact: [bool; NFEET],
    /// Raw kinematic base measurement (x, z, xdot, zdot) before filtering.
    pub kinematic: [f64; 4],
}

impl<const NQ: usize, const NX: usize> Estimate<NQ, NX> {
    /// The full state `x = (q, qdot)`.
    pub fn x(&self) -> [f64; NX] {
        const { assert!(NX == 2 * NQ, "x = (q, qdot)") };
        let mut x = [0.0; NX];
        x[..NQ].copy_from_slice(&self.q);
        x[NQ..].copy_from_slice(&self.qdot);
        x
    }

    /// "left", "right", "double" or "flight" (for logs).
    pub fn stance_name(&self) -> &'static str {
        match self.stance {
            [true, true] => "double",
            [true, false] => "left",
            [false, true] => "right",
            [false, false] => "flight",
        }
    }
}

/// The base state estimator of a robot of `NQ` coordinates, `NJ` joints. See the module doc.
#[derive(Clone, Debug)]
pub struct Estimator<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
> {
    model: Model,
    cfg: EstimatorConfig,
    axes: Option<[Axis; 2]>,
    /// Per stance foot: world (x, z) of the foot point at touchdown and the shin angle then.
    anchors: [Option<[f64; 3]>; NFEET],
    stance: [bool; NFEET],
    /// When each stance foot entered the stance.
    entered: [f64; NFEET],
    last_t: f64,
    last_switch: f64,
    initial_x: f64,
    switches: u64,
    last: Option<Estimate<NQ, NX>>,
}

impl Estimator {
    /// An estimator for AMBER-3M ([`Estimator::with_sizes`] at its sizes); the base starts at
    /// world x = `initial_x` (the robot's first stance feet are anchored from it).
    pub fn new(model: &Model, cfg: EstimatorConfig, initial_x: f64) -> Result<Self, String> {
        Self::with_sizes(model, cfg, initial_x)
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize> Estimator<NQ, NJ, NX> {
    /// An estimator for a robot of these sizes (`Estimator::<NQ, NJ, NX>::with_sizes`); the base
    /// starts at world x = `initial_x` (the robot's first stance feet are anchored from it).
    /// Errors on an invalid configuration or a model of other sizes.
    pub fn with_sizes(model: &Model, cfg: EstimatorConfig, initial_x: f64) -> Result<Self, String> {
        const { assert!(sizes_agree(NQ, NJ, NX), "the sizes of one robot") };
        cfg.validate()?;
        if model.nq() != NQ {
            return Err(format!("estimator for {NQ} coordinates, model {} has {}", model.name, model.nq()));
        }
        Ok(Estimator {
            model: model.clone(),
            cfg,
            axes: None,
            anchors: [None; NFEET],
            stance: [false; NFEET],
            entered: [f64::NEG_INFINITY; NFEET],
            last_t: 0.0,
            last_switch: f64::NEG_INFINITY,
            initial_x,
            switches: 0,
            last: None,
        })
    }

    /// Start over from base x = `initial_x`.
    pub fn reset(&mut self, initial_x: f64) {
        self.axes = None;
        self.anchors = [None; NFEET];
        self.stance = [false; NFEET];
        self.entered = [f64::NEG_INFINITY; NFEET];
        self.last_switch = f64::NEG_INFINITY;
        self.initial_x = initial_x;
        self.switches = 0;
        self.last = None;
    }

    /// The last estimate.
    pub fn last(&self) -> Option<&Estimate<NQ, NX>> {
        self.last.as_ref()
    }

    /// Number of stance changes seen.
    pub fn stance_changes(&self) -> u64 {
        self.switches
    }

    /// One estimate from a sensor sample and the feet in contact at its time (the contact
    /// detector's, or the plan's). A non-finite sample leaves the estimate unchanged (the last
    /// one is returned, or `None` before any).
    pub fn update(&mut self, s: &SensorSample<NJ>, contact: [bool; NFEET]) -> Option<Estimate<NQ, NX>> {
        if !s.is_finite() {
            return self.last;
        }
        let LegKinematics { feet: r, vel: w, shin } = leg_kinematics_of::<NQ, NJ>(&self.model, s);
        let rho = self.cfg.foot_radius;
        let lowest = r[0][1].min(r[1][1]);
        let on_ground: [bool; NFEET] = core::array::from_fn(|f| r[f][1] - lowest <= self.cfg.contact_height);
        // Predict.
        let q_acc = self.cfg.accel_noise;
        let predicted = self.axes.map(|mut a| {
            let dt = (s.stamp - self.last_t).clamp(0.0, 0.1);
            for ax in &mut a {
                ax.predict(dt, q_acc);
            }
            a
        });
        // The base velocity each foot implies if it were the stance foot, and how far that is
        // from the prediction (a foot that is landing or lifting off moves: it disagrees).
        let implied: [[f64; 2]; NFEET] = core::array::from_fn(|f| [rho * shin[f][1] - w[f][0], -w[f][1]]);
        let innovation: [f64; NFEET] = core::array::from_fn(|f| match predicted {
            Some(a) => (implied[f][0] - a[0].v).hypot(implied[f][1] - a[1].v),
            None => 0.0,
        });
        let mut stance: [bool; NFEET] = core::array::from_fn(|f| contact[f] && on_ground[f]);
        if !stance.iter().any(|&c| c) {
            let lower = if r[0][1] <= r[1][1] { 0 } else { 1 };
            stance = [false; NFEET];
            stance[lower] = true;
        }
        for f in 0..NFEET {
            if stance[f] && !self.stance[f] {
                self.entered[f] = s.stamp;
            }
        }
        let sliding: [bool; NFEET] = core::array::from_fn(|f| {
            stance[f]
                && predicted.is_some()
                && innovation[f] > self.cfg.velocity_gate
                && s.stamp - self.entered[f] < self.cfg.slide_window
        });
        let measured: [bool; NFEET] = core::array::from_fn(|f| stance[f] && !sliding[f]);
        // A stance foot that moves (landing, lifting off, a hop) gives a poor velocity: then the
        // velocity measurement is de-weighted.
        let trusted = (0..NFEET).all(|f| !measured[f] || innovation[f] <= self.cfg.velocity_gate);
        let (mut axes, first) = match predicted {
            Some(a) => (a, false),
            None => {
                let z0 = -mean_over(&stance, |f| r[f][1]);
                ([Axis::new(self.initial_x, 0.0), Axis::new(z0, 0.0)], true)
            }
        };
        // Anchors of feet entering the stance.
        if stance != self.stance && !first {
            self.switches += 1;
            self.last_switch = s.stamp;
        }
        for f in 0..NFEET {
            if stance[f] && (!self.stance[f] || self.anchors[f].is_none() || sliding[f]) {
                let z = if self.cfg.flat_ground { 0.0 } else { axes[1].p + r[f][1] };
                self.anchors[f] = Some([axes[0].p + r[f][0], z, shin[f][0]]);
            }
            if !stance[f] {
                self.anchors[f] = None;
            }
        }
        self.stance = stance;
        let anchor = |f: usize, k: usize| self.anchors[f].map(|a| a[k]).unwrap_or(0.0);
        let roll = |f: usize| rho * (shin[f][0] - anchor(f, 2));
        let px = mean_over(&measured, |f| anchor(f, 0) + roll(f) - r[f][0]);
        let pz = mean_over(&measured, |f| anchor(f, 1) - r[f][1]);
        let vx = mean_over(&measured, |f| implied[f][0]);
        let vz = mean_over(&measured, |f| implied[f][1]);
        let rv = if !trusted || s.stamp - self.last_switch < self.cfg.impact_blanking {
            self.cfg.velocity_noise * self.cfg.impact_factor
        } else {
            self.cfg.velocity_noise
        };
        if first {
            axes[0].v = vx;
            axes[1].v = vz;
        }
        // Every stance foot sliding: the prediction alone.
        if measured.iter().any(|&m| m) {
            axes[0].update(px, vx, self.cfg.position_noise, rv);
            axes[1].update(pz, vz, self.cfg.position_noise, rv);
        }
        self.axes = Some(axes);
        self.last_t = s.stamp;
        let mut q = [0.0; NQ];
        let mut qdot = [0.0; NQ];
        q[0] = axes[0].p;
        q[1] = axes[1].p;
        qdot[0] = axes[0].v;
        qdot[1] = axes[1].v;
        s.write_measured(&mut q, &mut qdot);
        let e = Estimate { t: s.stamp, q, qdot, stance, contact, kinematic: [px, pz, vx, vz] };
        self.last = Some(e);
        Some(e)
    }
}

/// The legs seen from the base: feet positions relative to the base point (world axes), their
/// velocities, and the shins' world angles and rates, from the measured pitch and joints only
/// (the unmeasured base position and velocity do not enter).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LegKinematics {
    /// Foot point relative to the base, world (x, z), per foot.
    pub feet: [[f64; 2]; NFEET],
    /// Its velocity relative to the base.
    pub vel: [[f64; 2]; NFEET],
    /// Shin world angle and angular rate, per foot.
    pub shin: [[f64; 2]; NFEET],
}

/// [`LegKinematics`] of an AMBER-3M sample ([`leg_kinematics_of`] at AMBER-3M's sizes).
pub fn leg_kinematics(model: &Model, s: &SensorSample) -> LegKinematics {
    leg_kinematics_of::<{ models::NQ }, { models::NJ }>(model, s)
}

/// [`LegKinematics`] of a sample of a robot of `NQ = 3 + NJ` coordinates (`NJ / 2` joints per
/// leg).
pub fn leg_kinematics_of<const NQ: usize, const NJ: usize>(model: &Model, s: &SensorSample<NJ>) -> LegKinematics {
    const { assert!(NQ == 3 + NJ && NJ.is_multiple_of(2), "q = (x, z, pitch, joints), n joints per leg") };
    debug_assert_eq!(model.nq(), NQ, "model and coordinate count differ");
    let (q, qd) = s.measured_state::<NQ>();
    let kin = forward_kinematics(model, &q);
    let mut vel = [[0.0; 2]; NFEET];
    for (f, v) in vel.iter_mut().enumerate() {
        let j = foot_jacobian(model, &kin, f);
        // Columns 0, 1 (base x, z) are the identity; the base velocity is not known.
        for k in 2..NQ {
            v[0] += j[0][k] * qd[k];
            v[1] += j[1][k] * qd[k];
        }
    }
    let shin: [[f64; 2]; NFEET] = core::array::from_fn(|f| {
        let link = model.feet[f].link;
        // The foot link's world angle and rate: pitch + the leg's joints from the hip down, each
        // with the sign of its axis (+y or -y; AMBER-3M's are all +y).
        let mut rate = qd[2];
        for l in model.leg_links(f) {
            rate += model.links[l].axis_sign * qd[NB + l - 1];
        }
        [kin.angle[link], rate]
    });
    LegKinematics { feet: kin.feet, vel, shin }
}

fn mean_over(sel: &[bool; NFEET], f: impl Fn(usize) -> f64) -> f64 {
    let mut sum = 0.0;
    let mut n = 0.0;
    for (i, &c) in sel.iter().enumerate() {
        if c {
            sum += f(i);
            n += 1.0;
        }
    }
    if n > 0.0 {
        sum / n
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mpc_runtime::reference::leg_ik;

    const HIP: f64 = 0.8;

    /// Feet at world `(x, z)` under a hip at world x `base`, height [`HIP`], torso upright.
    fn joints(m: &Model, base: f64, feet: [[f64; 2]; 2]) -> [f64; 4] {
        let (h0, k0) = leg_ik(m, feet[0][0] - base, HIP - feet[0][1]).unwrap();
        let (h1, k1) = leg_ik(m, feet[1][0] - base, HIP - feet[1][1]).unwrap();
        [h0, k0, h1, k1]
    }

    /// A step at 0.5 m/s: stance on foot 0 until 0.1 s, then foot 1 lands at x = 0.15 m moving
    /// 1.3 m/s forward and skids 13 mm in 20 ms; returns the estimated base x at 0.3 s (truth:
    /// 0.15 m).
    fn skid(cfg: EstimatorConfig) -> f64 {
        let m = Model::amber3m();
        let feet = |t: f64| -> [[f64; 2]; 2] {
            if t < 0.1 {
                [[0.0, 0.0], [-0.15 + 3.0 * t, if t < 0.09 { 0.03 } else { 0.03 * (0.1 - t) / 0.01 }]]
            } else {
                let tau = (t - 0.1).min(0.02);
                [[0.0, (0.01 + 0.5 * (t - 0.1)).min(0.05)], [0.15 + 1.3 * tau - 32.5 * tau * tau, 0.0]]
            }
        };
        let mut e = Estimator::new(&m, cfg, 0.0).unwrap();
        let mut last = 0.0;
        for k in 0..=300 {
            let t = k as f64 * 1e-3;
            let q = joints(&m, 0.5 * t, feet(t));
            let q1 = joints(&m, 0.5 * (t + 1e-3), feet(t + 1e-3));
            let s = SensorSample {
                stamp: t,
                joint_pos: q,
                joint_vel: core::array::from_fn(|i| (q1[i] - q[i]) / 1e-3),
                torso_pitch: 0.0,
                torso_pitch_rate: 0.0,
            };
            last = e.update(&s, [t < 0.1, t >= 0.1]).unwrap().q[0];
        }
        last
    }

    #[test]
    fn a_landing_foot_that_skids_does_not_drag_the_base_estimate() {
        let cfg = EstimatorConfig { foot_radius: 0.0, ..Default::default() };
        let with = skid(cfg) - 0.15;
        let without = skid(EstimatorConfig { slide_window: 0.0, ..cfg }) - 0.15;
        println!("base x error at 0.3 s: {with:+.4} m (anchored at touchdown: {without:+.4} m)");
        assert!(with.abs() < 0.004, "{with}");
        assert!(without < -0.008, "the skid should show when the foot is anchored at touchdown: {without}");
    }

    use crate::test_robots::{heron, HERON_NJ, HERON_NQ, HERON_NX};

    /// The heron swaying on its round foot 0 (rolling without slipping from world x = 0), foot 1
    /// lifted: pitch and the six joints are sinusoids at 1.5 Hz; the true base is where foot 0's
    /// kinematics put it, its velocity the central difference of that.
    #[test]
    fn the_heron_swaying_on_one_foot_gives_its_base_position_and_velocity_back() {
        let m = heron();
        let cfg = EstimatorConfig::default();
        let rho = cfg.foot_radius;
        let w = 2.0 * std::f64::consts::PI * 1.5;
        let mean = [0.0, 0.1, 0.4, -0.2, 0.4, 1.2, 0.3];
        let amp = [0.05, 0.15, 0.2, 0.1, 0.05, 0.1, 0.1];
        let phase = [0.0, 0.3, 0.5, 1.0, 0.2, 0.7, 1.3];
        // (pitch, joints) and their rates.
        let coords = |t: f64| -> ([f64; 7], [f64; 7]) {
            (
                core::array::from_fn(|i| mean[i] + amp[i] * (w * t + phase[i]).sin()),
                core::array::from_fn(|i| amp[i] * w * (w * t + phase[i]).cos()),
            )
        };
        let relative = |t: f64| -> [f64; HERON_NQ] {
            let c = coords(t).0;
            core::array::from_fn(|i| if i < 2 { 0.0 } else { c[i - 2] })
        };
        let theta0 = forward_kinematics(&m, &relative(0.0)).angle[m.feet[0].link];
        let base = |t: f64| -> [f64; 2] {
            let kin = forward_kinematics(&m, &relative(t));
            let theta = kin.angle[m.feet[0].link];
            [rho * (theta - theta0) - kin.feet[0][0], -kin.feet[0][1]]
        };
        let h = 1e-6;
        let base_vel = |t: f64| -> [f64; 2] {
            let (a, b) = (base(t - h), base(t + h));
            [(b[0] - a[0]) / (2.0 * h), (b[1] - a[1]) / (2.0 * h)]
        };
        let mut e = Estimator::<HERON_NQ, HERON_NJ, HERON_NX>::with_sizes(&m, cfg, base(0.0)[0]).unwrap();
        let (mut worst_p, mut worst_v) = (0.0f64, 0.0f64);
        for k in 0..=1000 {
            let t = k as f64 * 1e-3;
            let kin = forward_kinematics(&m, &relative(t));
            assert!(kin.feet[1][1] - kin.feet[0][1] > 0.02, "foot 1 is lifted at {t}");
            let (c, r) = coords(t);
            let s = SensorSample {
                stamp: t,
                joint_pos: core::array::from_fn(|j| c[1 + j]),
                joint_vel: core::array::from_fn(|j| r[1 + j]),
                torso_pitch: c[0],
                torso_pitch_rate: r[0],
            };
            let est = e.update(&s, [true, false]).unwrap();
            assert_eq!(est.stance, [true, false]);
            let x = est.x();
            assert_eq!(x[2..HERON_NQ], c, "measured coordinates at {t}");
            assert_eq!(x[HERON_NQ + 2..], r, "measured rates at {t}");
            let (p, v) = (base(t), base_vel(t));
            worst_p = worst_p.max((x[0] - p[0]).abs()).max((x[1] - p[1]).abs());
            worst_v = worst_v.max((x[HERON_NQ] - v[0]).abs()).max((x[HERON_NQ + 1] - v[1]).abs());
            // The raw kinematic measurement is the truth itself.
            assert!((est.kinematic[0] - p[0]).abs() < 1e-12 && (est.kinematic[1] - p[1]).abs() < 1e-12, "{t}");
            assert!((est.kinematic[2] - v[0]).abs() < 1e-7 && (est.kinematic[3] - v[1]).abs() < 1e-7, "{t}");
        }
        println!("heron swaying: worst base position error {worst_p:.2e} m, velocity {worst_v:.2e} m/s");
        assert!(worst_p < 1e-4, "{worst_p}");
        assert!(worst_v < 2e-3, "{worst_v}");
        assert!(e.stance_changes() == 0);
    }
}
