//! Contact detection: which feet are on the ground, from the measured state, so that the contact
//! schedule and the estimator follow the robot instead of a fixed clock (neither the paper nor
//! OCS2's default does this).
//!
//! Each cycle, from the sensor sample, the previous estimate's base velocity and the torques
//! applied in the previous cycle:
//! - **Kinematics**: each foot's height and vertical velocity relative to the lower foot, from the
//!   measured pitch and joints alone ([`leg_kinematics`]; the unmeasured base cancels).
//! - **Implied contact forces**: eq. 12, `D(q) qdd + h(q, qdot) = S tau + J_c(q)^T lambda`, solved
//!   for `lambda` (both feet, least squares) with the torques applied and `qdd` from the
//!   low-passed difference of the estimated velocities.
//! - **Touchdown** of a foot in the air: at most [`ContactDetectorConfig::touchdown_height`]
//!   above the lower foot, at least [`ContactDetectorConfig::min_swing`] after its lift-off, and
//!   either carrying [`ContactDetectorConfig::touchdown_force`] of the weight or no longer
//!   descending, and not sliding ([`ContactDetectorConfig::touchdown_slide`]). **Lift-off** of a foot on the ground: higher than
//!   [`ContactDetectorConfig::liftoff_height`], or unloaded while the plan swings it.
//! - **Events** for the MPC's schedule ([`mpc_runtime::ContactEvent`]): a touchdown of a foot the
//!   plan still swings (early), and a swinging foot the plan puts down within
//!   [`ContactDetectorConfig::late_lookahead`] that has not landed (late: the MPC extends the
//!   swing).
//! - **Slip**: in double support, feet moving apart faster than
//!   [`ContactDetectorConfig::slip_speed`]: the less loaded one slips and does not carry the
//!   estimate. (In single support a slip is not observable from joint encoders and the IMU's
//!   pitch alone.)
//!
//! Generic over the robot's sizes (`NQ = 3 + NJ` coordinates, `NJ` joints), AMBER-3M's by
//! default.

use models::dynamics::{bias_forces, mass_matrix};
use models::kinematics::{contact_jacobian, forward_kinematics};
use models::linalg::solve;
use models::{Model, NB, NFEET};
use mpc_runtime::ContactEvent;

use crate::estimator::leg_kinematics_of;
use crate::robot::SensorSample;

/// Set-up of the [`ContactDetector`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactDetectorConfig {
    /// A foot in the air lands when it is at most this high above the lower foot (m).
    pub touchdown_height: f64,
    /// ... and carries at least this share of the robot's weight (eq. 12) ...
    pub touchdown_force: f64,
    /// ... or descends slower than this (m/s) ...
    pub landing_speed: f64,
    /// ... and slides forward or back slower than this relative to the lower foot (m/s): a swing
    /// foot skimming the ground near the end of a fast step is low and hardly descends, and taken
    /// for a stance foot it would carry the estimate and the plan's forces while it is in the air.
    pub touchdown_slide: f64,
    /// A foot on the ground lifts off when it is higher than this above the lower foot (m).
    pub liftoff_height: f64,
    /// A foot the plan swings lifts off when it carries less than this share of the weight.
    pub liftoff_force: f64,
    /// No touchdown within this time after a lift-off (s): the foot scuffs as it leaves.
    pub min_swing: f64,
    /// Time constant of the low-pass on the differenced velocities (s).
    pub accel_filter: f64,
    /// A swinging foot the plan puts down within this time and that has not landed is late (s).
    pub late_lookahead: f64,
    /// Feet in double support that move apart faster than this slip (m/s).
    pub slip_speed: f64,
}

impl Default for ContactDetectorConfig {
    fn default() -> Self {
        ContactDetectorConfig {
            touchdown_height: 0.006,
            touchdown_force: 0.2,
            landing_speed: 0.05,
            touchdown_slide: 0.3,
            liftoff_height: 0.008,
            liftoff_force: 0.05,
            min_swing: 0.1,
            accel_filter: 0.005,
            late_lookahead: 0.003,
            slip_speed: 0.15,
        }
    }
}

impl ContactDetectorConfig {
    /// Check the numbers.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            ("touchdown_height", self.touchdown_height, 0.0, 0.1),
            ("touchdown_force", self.touchdown_force, 0.0, 2.0),
            ("landing_speed", self.landing_speed, 0.0, 10.0),
            ("touchdown_slide", self.touchdown_slide, 0.0, 10.0),
            ("liftoff_height", self.liftoff_height, 0.0, 0.1),
            ("liftoff_force", self.liftoff_force, 0.0, 2.0),
            ("min_swing", self.min_swing, 0.0, 1.0),
            ("accel_filter", self.accel_filter, 0.0, 1.0),
            ("late_lookahead", self.late_lookahead, 0.0, 0.1),
            ("slip_speed", self.slip_speed, 0.0, 10.0),
        ];
        for (name, v, lo, hi) in checks {
            if !(v.is_finite() && v > lo && v <= hi) {
                return Err(format!("contact detector {name} = {v} (must be in ({lo}, {hi}])"));
            }
        }
        Ok(())
    }
}

/// What the detector found in one cycle.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ContactReading {
    /// Feet on the ground.
    pub contact: [bool; NFEET],
    /// The foot that slips, if any (on the ground, but not to be trusted as at rest).
    pub slipping: Option<usize>,
    /// Contact forces implied by eq. 12 (world x, z per foot, N).
    pub force: [[f64; 2]; NFEET],
    /// Feet heights above the lower foot (m).
    pub height: [f64; NFEET],
    /// The events of this cycle for the MPC (at most one per foot).
    pub events: [Option<ContactEvent>; NFEET],
}

impl ContactReading {
    /// The feet the estimator may take as at rest on the ground.
    pub fn stance(&self) -> [bool; NFEET] {
        core::array::from_fn(|f| self.contact[f] && self.slipping != Some(f))
    }
}

/// Counts of what the detector saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ContactStats {
    /// Touchdowns detected.
    pub touchdowns: u64,
    /// Touchdowns before the plan's time.
    pub early: u64,
    /// Cycles in which a touchdown was late.
    pub late_cycles: u64,
    /// Lift-offs detected.
    pub liftoffs: u64,
    /// Cycles with a slipping foot.
    pub slip_cycles: u64,
}

/// The contact detector of a robot of `NQ` coordinates, `NJ` joints. See the module doc.
#[derive(Clone, Debug)]
pub struct ContactDetector<const NQ: usize = { models::NQ }, const NJ: usize = { models::NJ }> {
    model: Model,
    cfg: ContactDetectorConfig,
    weight: f64,
    contact: [bool; NFEET],
    liftoff_at: [f64; NFEET],
    prev: Option<(f64, [f64; NQ])>,
    qdd: [f64; NQ],
    stats: ContactStats,
}

impl ContactDetector {
    /// A detector for AMBER-3M's `model` (the controller's nominal model; [`ContactDetector::with_sizes`]
    /// at AMBER-3M's sizes), both feet on the ground.
    pub fn new(model: &Model, cfg: ContactDetectorConfig) -> Result<Self, String> {
        Self::with_sizes(model, cfg)
    }
}

impl<const NQ: usize, const NJ: usize> ContactDetector<NQ, NJ> {
    /// A detector for `model` of these sizes (`ContactDetector::<NQ, NJ>::with_sizes`), both feet
    /// on the ground. Errors on an invalid configuration or a model of other sizes.
    pub fn with_sizes(model: &Model, cfg: ContactDetectorConfig) -> Result<Self, String> {
        const { assert!(NQ == NB + NJ, "q = (x, z, pitch, joints)") };
        cfg.validate()?;
        if model.nq() != NQ {
            return Err(format!("contact detector for {NQ} coordinates, model {} has {}", model.name, model.nq()));
        }
        Ok(ContactDetector {
            model: model.clone(),
            cfg,
            weight: model.total_mass() * model.gravity,
            contact: [true; NFEET],
            liftoff_at: [f64::NEG_INFINITY; NFEET],
            prev: None,
            qdd: [0.0; NQ],
            stats: ContactStats::default(),
        })
    }

    /// What the detector has seen so far.
    pub fn stats(&self) -> ContactStats {
        self.stats
    }

    /// Feet on the ground after the last update.
    pub fn contact(&self) -> [bool; NFEET] {
        self.contact
    }

    /// One cycle: the sample, the base velocity `(xdot, zdot)` of the previous estimate, the
    /// torques applied in the previous cycle, and the plan's contact now and
    /// [`ContactDetectorConfig::late_lookahead`] ahead (`None` without a plan).
    pub fn update(
        &mut self,
        s: &SensorSample<NJ>,
        base_velocity: [f64; 2],
        tau: &[f64; NJ],
        planned: Option<([bool; NFEET], [bool; NFEET])>,
    ) -> ContactReading {
        let t = s.stamp;
        let legs = leg_kinematics_of::<NQ, NJ>(&self.model, s);
        let lowest = legs.feet[0][1].min(legs.feet[1][1]);
        let height: [f64; NFEET] = core::array::from_fn(|f| legs.feet[f][1] - lowest);
        let lower = if legs.feet[0][1] <= legs.feet[1][1] { 0 } else { 1 };
        // The lower foot's vertical velocity relative to the base, to refer the others to it.
        let vz: [f64; NFEET] = core::array::from_fn(|f| legs.vel[f][1] - legs.vel[lower][1]);
        let vx: [f64; NFEET] = core::array::from_fn(|f| legs.vel[f][0] - legs.vel[lower][0]);
        let force = self.implied_forces(s, base_velocity, tau);
        let (now, soon) = planned.unwrap_or((self.contact, self.contact));
        let mut reading = ContactReading { force, height, ..Default::default() };
        for f in 0..NFEET {
            let load = force[f][1] / self.weight;
            if self.contact[f] {
                let unloaded = !now[f] && load < self.cfg.liftoff_force;
                if f != lower && (height[f] > self.cfg.liftoff_height || unloaded) {
                    self.contact[f] = false;
                    self.liftoff_at[f] = t;
                    self.stats.liftoffs += 1;
                }
            } else {
                let low = height[f] <= self.cfg.touchdown_height;
                let settled = (load >= self.cfg.touchdown_force || vz[f] >= -self.cfg.landing_speed)
                    && vx[f].abs() <= self.cfg.touchdown_slide;
                if t - self.liftoff_at[f] >= self.cfg.min_swing && (low && settled || f == lower) {
                    self.contact[f] = true;
                    self.stats.touchdowns += 1;
                    if !now[f] {
                        self.stats.early += 1;
                        reading.events[f] = Some(ContactEvent::Touchdown { leg: f, t });
                    }
                } else if soon[f] && t - self.liftoff_at[f] >= self.cfg.min_swing {
                    self.stats.late_cycles += 1;
                    reading.events[f] = Some(ContactEvent::Late { leg: f, t });
                }
            }
        }
        if !self.contact.iter().any(|&c| c) {
            // Both feet cannot be in the air on a walking robot for long: the lower one is down.
            self.contact[lower] = true;
        }
        if self.contact == [true; NFEET] {
            let apart = (legs.vel[0][0] - legs.vel[1][0]).abs();
            if apart > self.cfg.slip_speed {
                let f = if force[0][1] < force[1][1] { 0 } else { 1 };
                reading.slipping = Some(f);
                self.stats.slip_cycles += 1;
            }
        }
        reading.contact = self.contact;
        reading
    }

    /// Eq. 12 solved for the contact forces of both feet (least squares over the `NQ` rows), with
    /// the low-passed accelerations.
    fn implied_forces(&mut self, s: &SensorSample<NJ>, base_velocity: [f64; 2], tau: &[f64; NJ]) -> [[f64; 2]; 2] {
        let (q, mut qd) = s.measured_state::<NQ>();
        qd[..2].copy_from_slice(&base_velocity);
        if let Some((t0, qd0)) = self.prev {
            let dt = s.stamp - t0;
            if dt > 0.0 && dt < 0.1 {
                let a = dt / (dt + self.cfg.accel_filter);
                for i in 0..NQ {
                    self.qdd[i] += a * ((qd[i] - qd0[i]) / dt - self.qdd[i]);
                }
            }
        }
        self.prev = Some((s.stamp, qd));
        let d = mass_matrix(&self.model, &q);
        let h = bias_forces(&self.model, &q, &qd);
        // r = D qdd + h - S tau: the generalized force the contacts must supply.
        let mut r = [0.0; NQ];
        for i in 0..NQ {
            r[i] = h[i] + (0..NQ).map(|k| d[i][k] * self.qdd[k]).sum::<f64>();
            if i >= NB {
                r[i] -= tau[i - NB];
            }
        }
        let jc = contact_jacobian(&self.model, &forward_kinematics(&self.model, &q));
        // Normal equations (J J^T) lambda = J r.
        let mut a = [[0.0; 4]; 4];
        let mut b = [0.0; 4];
        for i in 0..4 {
            for k in 0..4 {
                a[i][k] = (0..NQ).map(|c| jc[i][c] * jc[k][c]).sum();
            }
            b[i] = (0..NQ).map(|c| jc[i][c] * r[c]).sum();
        }
        let lambda = solve(a, b).unwrap_or([0.0; 4]);
        [[lambda[0], lambda[1]], [lambda[2], lambda[3]]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::dynamics::gravity_forces;
    use models::NQ;
    use mpc_runtime::reference::leg_ik;

    const HIP: f64 = 0.8;

    /// A sample at rest with the feet at `(dx, height above ground)` from the hip's foot point.
    fn sample(m: &Model, t: f64, feet: [[f64; 2]; 2], joint_vel: [f64; 4]) -> SensorSample {
        let (h0, k0) = leg_ik(m, feet[0][0], HIP - feet[0][1]).unwrap();
        let (h1, k1) = leg_ik(m, feet[1][0], HIP - feet[1][1]).unwrap();
        SensorSample { stamp: t, joint_pos: [h0, k0, h1, k1], joint_vel, torso_pitch: 0.0, torso_pitch_rate: 0.0 }
    }

    #[test]
    fn eq_12_gives_back_the_forces_of_a_static_double_support() {
        let m = Model::amber3m();
        let s = sample(&m, 0.0, [[0.1, 0.0], [-0.12, 0.0]], [0.0; 4]);
        let (q, _) = s.measured_state::<NQ>();
        let g = gravity_forces(&m, &q);
        let j = contact_jacobian(&m, &forward_kinematics(&m, &q));
        // Normal forces that balance the base rows (z and pitch), no friction; the joint torques
        // that hold the posture with them.
        let (a, b, c, d) = (j[1][1], j[3][1], j[1][2], j[3][2]);
        let det = a * d - b * c;
        let fz0 = (g[1] * d - b * g[2]) / det;
        let fz1 = (a * g[2] - c * g[1]) / det;
        let tau: [f64; 4] = core::array::from_fn(|k| g[3 + k] - j[1][3 + k] * fz0 - j[3][3 + k] * fz1);
        let mut det_ = ContactDetector::new(&m, ContactDetectorConfig::default()).unwrap();
        let r = det_.update(&s, [0.0; 2], &tau, Some(([true; 2], [true; 2])));
        assert!(
            (r.force[0][1] - fz0).abs() < 1e-6 && (r.force[1][1] - fz1).abs() < 1e-6,
            "{:?} vs {fz0} {fz1}",
            r.force
        );
        assert!(r.force[0][0].abs() < 1e-6 && r.force[1][0].abs() < 1e-6);
        assert!((fz0 + fz1 - m.total_mass() * m.gravity).abs() < 1e-6);
        assert_eq!(r.contact, [true, true]);
        assert_eq!(r.events, [None, None]);
    }

    /// One step of leg 1: lifted at 0, swinging, back down at `land` (s).
    fn swing(det: &mut ContactDetector, m: &Model, land: f64, planned_land: f64) -> Vec<(f64, ContactReading)> {
        let mut out = Vec::new();
        for k in 0..=600 {
            let t = k as f64 * 1e-3;
            let z = if t < land {
                0.05 * (std::f64::consts::PI * t / land).sin().max(0.0) + 0.01 * (t > 0.0) as u8 as f64
            } else {
                0.0
            };
            let s = sample(m, t, [[0.0, 0.0], [-0.1 + 0.3 * (t / land).min(1.0), z]], [0.0; 4]);
            let now = [true, t >= planned_land];
            let soon = [true, t + 0.003 >= planned_land];
            out.push((t, det.update(&s, [0.0; 2], &[0.0; 4], Some((now, soon)))));
        }
        out
    }

    #[test]
    fn touchdowns_before_and_after_the_plan_are_events() {
        let m = Model::amber3m();
        let cfg = ContactDetectorConfig::default();
        // Early: lands at 0.3 s, planned at 0.4 s.
        let mut d = ContactDetector::new(&m, cfg).unwrap();
        let log = swing(&mut d, &m, 0.3, 0.4);
        assert!(!log[5].1.contact[1], "lifted right away (10 mm up)");
        let events: Vec<_> = log.iter().flat_map(|(_, r)| r.events.iter().flatten().copied()).collect();
        assert_eq!(events.len(), 1, "{events:?}");
        match events[0] {
            ContactEvent::Touchdown { leg: 1, t } => assert!((t - 0.3).abs() < 1.5e-3, "at {t}"),
            e => panic!("{e:?}"),
        }
        assert!(log.iter().all(|(t, r)| r.contact[1] == (*t == 0.0 || *t >= 0.3 - 1e-9)));
        assert_eq!((d.stats().early, d.stats().touchdowns, d.stats().liftoffs), (1, 1, 1));
        // Late: planned at 0.3 s, lands at 0.35 s: 'late' from 0.297 s until the touchdown, which
        // the plan had (it is on the ground by then): no touchdown event.
        let mut d = ContactDetector::new(&m, cfg).unwrap();
        let log = swing(&mut d, &m, 0.35, 0.3);
        let late: Vec<f64> = log
            .iter()
            .filter(|(_, r)| matches!(r.events[1], Some(ContactEvent::Late { leg: 1, .. })))
            .map(|(t, _)| *t)
            .collect();
        assert!((late[0] - 0.297).abs() < 1.5e-3 && (late.last().unwrap() - 0.349).abs() < 1.5e-3, "{late:?}");
        assert!((52..=54).contains(&late.len()), "{}", late.len());
        assert!(log.iter().all(|(_, r)| !matches!(r.events[1], Some(ContactEvent::Touchdown { .. }))));
        assert!(log.last().unwrap().1.contact[1]);
    }

    #[test]
    fn feet_moving_apart_in_double_support_slip() {
        let m = Model::amber3m();
        let mut d = ContactDetector::new(&m, ContactDetectorConfig::default()).unwrap();
        // Leg 1's knee folding at 1 rad/s with both feet down: its foot slides.
        let s = sample(&m, 0.0, [[0.1, 0.0], [-0.1, 0.0]], [0.0, 0.0, 0.0, 1.0]);
        let r = d.update(&s, [0.0; 2], &[0.0; 4], None);
        assert!(r.slipping.is_some(), "{r:?}");
        assert_eq!(r.stance().iter().filter(|c| **c).count(), 1);
        let still = sample(&m, 0.001, [[0.1, 0.0], [-0.1, 0.0]], [0.0; 4]);
        assert_eq!(d.update(&still, [0.0; 2], &[0.0; 4], None).slipping, None);
    }
    #[test]
    fn a_foot_skimming_forward_over_the_ground_has_not_landed() {
        let m = Model::amber3m();
        let mut d = ContactDetector::new(&m, ContactDetectorConfig::default()).unwrap();
        let plan = Some(([true, false], [true, false]));
        let up = sample(&m, 0.0, [[0.0, 0.0], [-0.1, 0.03]], [0.0; 4]);
        assert_eq!(d.update(&up, [0.0; 2], &[0.0; 4], plan).contact, [true, false]);
        // 2 mm above the ground, level, 1 m/s forward (joint rates by differencing the IK).
        let a = sample(&m, 0.2, [[0.0, 0.0], [0.1, 0.002]], [0.0; 4]);
        let b = sample(&m, 0.2, [[0.0, 0.0], [0.101, 0.002]], [0.0; 4]);
        let rates: [f64; 4] = core::array::from_fn(|k| (b.joint_pos[k] - a.joint_pos[k]) / 1e-3);
        let skim = SensorSample { joint_vel: rates, ..a };
        let r = d.update(&skim, [0.0; 2], &[0.0; 4], plan);
        assert_eq!(r.contact, [true, false], "a skimming foot taken for a landed one");
        assert_eq!(r.events, [None, None]);
        // The same foot at rest there has landed (early: the plan still swings it).
        let r = d.update(&sample(&m, 0.201, [[0.0, 0.0], [0.1, 0.002]], [0.0; 4]), [0.0; 2], &[0.0; 4], plan);
        assert_eq!(r.contact, [true, true]);
        assert!(matches!(r.events[1], Some(ContactEvent::Touchdown { leg: 1, .. })), "{:?}", r.events);
    }

    use crate::test_robots::{heron, heron_double_support, static_support, HERON_NJ, HERON_NQ};

    fn heron_sample(q: &[f64; HERON_NQ], t: f64, joint_vel: [f64; HERON_NJ]) -> SensorSample<HERON_NJ> {
        SensorSample {
            stamp: t,
            joint_pos: core::array::from_fn(|j| q[3 + j]),
            joint_vel,
            torso_pitch: q[2],
            torso_pitch_rate: 0.0,
        }
    }

    #[test]
    fn the_heron_standing_still_carries_its_weight_on_both_feet_by_eq_12_and_lifts_a_foot() {
        let m = heron();
        let cfg = ContactDetectorConfig::default();
        let q = heron_double_support(&m);
        let (fz, tau) = static_support::<HERON_NQ, HERON_NJ>(&m, &q);
        let weight = m.total_mass() * m.gravity;
        assert!(fz[0] > 0.1 * weight && fz[1] > 0.1 * weight, "both feet carry: {fz:?}");
        let mut d = ContactDetector::<HERON_NQ, HERON_NJ>::with_sizes(&m, cfg).unwrap();
        let r = d.update(&heron_sample(&q, 0.0, [0.0; HERON_NJ]), [0.0; 2], &tau, Some(([true; 2], [true; 2])));
        assert!(
            (r.force[0][1] - fz[0]).abs() < 1e-6 && (r.force[1][1] - fz[1]).abs() < 1e-6,
            "{:?} vs {fz:?}",
            r.force
        );
        assert!(r.force[0][0].abs() < 1e-6 && r.force[1][0].abs() < 1e-6, "{:?}", r.force);
        assert!((fz[0] + fz[1] - weight).abs() < 1e-6);
        assert!(r.height[0].abs() < 1e-12 && r.height[1].abs() < 1e-12, "{:?}", r.height);
        assert_eq!((r.contact, r.events, r.slipping), ([true, true], [None, None], None));
        // Leg 1's knee bent further: its foot rises; the plan swings it: a lift-off.
        let mut lifted = q;
        lifted[7] += 0.2;
        let r = d.update(
            &heron_sample(&lifted, 0.001, [0.0; HERON_NJ]),
            [0.0; 2],
            &[0.0; HERON_NJ],
            Some(([true, false], [true, false])),
        );
        assert!(r.height[1] > cfg.liftoff_height && r.height[0] == 0.0, "{:?}", r.height);
        assert_eq!(r.contact, [true, false]);
        assert_eq!(d.stats().liftoffs, 1);
        // A model of other sizes is refused.
        assert!(ContactDetector::<HERON_NQ, HERON_NJ>::with_sizes(&Model::amber3m(), cfg).is_err());
    }

    #[test]
    fn a_heron_foot_turned_by_its_ankle_in_double_support_slips() {
        let m = heron();
        let q = heron_double_support(&m);
        let mut d = ContactDetector::<HERON_NQ, HERON_NJ>::with_sizes(&m, ContactDetectorConfig::default()).unwrap();
        // Leg 1's knee and ankle at 1 rad/s each with both feet down: the foot slides.
        let r = d.update(&heron_sample(&q, 0.0, [0.0, 0.0, 0.0, 0.0, 1.0, 1.0]), [0.0; 2], &[0.0; HERON_NJ], None);
        assert!(r.slipping.is_some(), "{r:?}");
        let r = d.update(&heron_sample(&q, 0.001, [0.0; HERON_NJ]), [0.0; 2], &[0.0; HERON_NJ], None);
        assert_eq!(r.slipping, None);
    }
}
