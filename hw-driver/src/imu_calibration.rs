//! The IMU's pitch offset and rate bias, calibrated while the robot stands still on flat ground.
//!
//! AMBER-3M measures its torso pitch with an IMU; the pitch enters every foot position of the
//! leg kinematics, so an offset of the IMU (its mounting, a bias) tilts the whole estimated robot:
//! the MPC then holds a torso lean the gait does not have, and the robot walks off its speed.
//! Measured on `amber eval robust`'s plants: an offset of +8 mrad made an 0.8 m/s walk limp at
//! 0.4 m/s (steps of +0.70 and -0.34 m), -8 mrad made it walk 1.0 m/s; with the offset removed it
//! walked 0.80 m/s with steps of 0.35-0.39 m. Feet heights relative to each other (the contact
//! detector's and the estimator's "on the ground" tests) are off by the offset times the feet's
//! distance as well: 4 mm at 0.5 m and 8 mrad, against thresholds of 4-6 mm.
//!
//! Standing on flat ground with both feet down, the two feet are level: the pitch correction that
//! makes the kinematic feet level is the offset, and the mean measured pitch rate is the rate
//! bias. Both are averaged over every sample in which the plan stands, the joints are still and
//! the feet are far enough apart to give the angle, and are applied to every sample from then on
//! (the first [`ImuCalibrationConfig::min_samples`] only gather). A robot that walks at once, with
//! no standing, runs uncorrected.

use models::Model;

use crate::estimator::leg_kinematics_of;
use crate::robot::SensorSample;

/// Set-up of the [`ImuCalibration`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuCalibrationConfig {
    /// The joints count as still below this speed (rad/s).
    pub still_joint_speed: f64,
    /// Feet at least this far apart (m) give the angle (an encoder step is 0.6 mm of foot height).
    pub min_feet_distance: f64,
    /// Feet more than this out of level (m) are not both on flat ground: not used.
    pub max_level_error: f64,
    /// Samples gathered before the correction applies.
    pub min_samples: u32,
    /// Largest offset the calibration may find (rad); a larger one is refused (not flat ground,
    /// or a fault to report rather than correct).
    pub max_offset: f64,
}

impl Default for ImuCalibrationConfig {
    fn default() -> Self {
        ImuCalibrationConfig {
            still_joint_speed: 0.05,
            min_feet_distance: 0.1,
            max_level_error: 0.03,
            min_samples: 200,
            max_offset: 0.05,
        }
    }
}

impl ImuCalibrationConfig {
    /// Check the numbers.
    pub fn validate(&self) -> Result<(), String> {
        for (n, v) in [
            ("still_joint_speed", self.still_joint_speed),
            ("min_feet_distance", self.min_feet_distance),
            ("max_level_error", self.max_level_error),
            ("max_offset", self.max_offset),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("IMU calibration {n} = {v} (must be finite, > 0)"));
            }
        }
        Ok(())
    }
}

/// The calibration: running means of the pitch correction and the rate while standing still.
#[derive(Clone, Debug)]
pub struct ImuCalibration<const NQ: usize = { models::NQ }, const NJ: usize = { models::NJ }> {
    model: Model,
    cfg: ImuCalibrationConfig,
    sum_offset: f64,
    sum_rate: f64,
    n: u32,
}

impl ImuCalibration {
    /// A calibration with nothing gathered (no correction), for AMBER-3M's sizes.
    pub fn new(model: &Model, cfg: ImuCalibrationConfig) -> Result<Self, String> {
        Self::with_sizes(model, cfg)
    }
}

impl<const NQ: usize, const NJ: usize> ImuCalibration<NQ, NJ> {
    /// A calibration with nothing gathered (no correction), for a robot of `NQ` coordinates and
    /// `NJ` joints; errors when the model has other sizes.
    pub fn with_sizes(model: &Model, cfg: ImuCalibrationConfig) -> Result<Self, String> {
        const { assert!(NQ == models::NB + NJ, "q = (x, z, pitch, joints)") };
        if model.nq() != NQ {
            return Err(format!("IMU calibration for {NQ} coordinates, model {} has {}", model.name, model.nq()));
        }
        cfg.validate()?;
        Ok(ImuCalibration { model: model.clone(), cfg, sum_offset: 0.0, sum_rate: 0.0, n: 0 })
    }

    /// The (pitch offset, rate bias) in force: measured minus true (rad, rad/s); zeros until
    /// [`ImuCalibrationConfig::min_samples`] samples were gathered.
    pub fn offsets(&self) -> (f64, f64) {
        if self.n < self.cfg.min_samples {
            return (0.0, 0.0);
        }
        let n = self.n as f64;
        (self.sum_offset / n, self.sum_rate / n)
    }

    /// Samples gathered so far.
    pub fn samples(&self) -> u32 {
        self.n
    }

    /// Gather from a raw sample (`standing`: the plan has both feet down now) and return the
    /// corrected sample.
    pub fn observe(&mut self, raw: &SensorSample<NJ>, standing: bool) -> SensorSample<NJ> {
        if standing && raw.joint_vel.iter().all(|v| v.abs() < self.cfg.still_joint_speed) {
            if let Some(offset) = self.level_offset(raw) {
                if offset.abs() <= self.cfg.max_offset {
                    self.sum_offset += offset;
                    self.sum_rate += raw.torso_pitch_rate;
                    self.n = self.n.saturating_add(1);
                }
            }
        }
        self.correct(raw)
    }

    /// A sample with the offsets removed.
    pub fn correct(&self, raw: &SensorSample<NJ>) -> SensorSample<NJ> {
        let (offset, rate) = self.offsets();
        SensorSample { torso_pitch: raw.torso_pitch - offset, torso_pitch_rate: raw.torso_pitch_rate - rate, ..*raw }
    }

    /// The pitch offset that makes this sample's feet level (one Newton step on the feet's
    /// height difference, which is linear in a small pitch change to first order), if the feet
    /// are far enough apart and nearly level.
    fn level_offset(&self, s: &SensorSample<NJ>) -> Option<f64> {
        let dz = |s: &SensorSample<NJ>| {
            let k = leg_kinematics_of::<NQ, NJ>(&self.model, s);
            (k.feet[1][0] - k.feet[0][0], k.feet[1][1] - k.feet[0][1])
        };
        let (dx, z) = dz(s);
        if dx.abs() < self.cfg.min_feet_distance || z.abs() > self.cfg.max_level_error {
            return None;
        }
        const H: f64 = 1e-4;
        let (_, z_h) = dz(&SensorSample { torso_pitch: s.torso_pitch + H, ..*s });
        let slope = (z_h - z) / H;
        // The height difference moves by about the feet's distance per radian of pitch.
        if slope.abs() < 0.5 * dx.abs() {
            return None;
        }
        // The measured pitch is the true one plus the offset: the true one levels the feet.
        Some(z / slope)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mpc_runtime::reference::split_stance;

    fn standing_sample(pitch_offset: f64, rate_bias: f64) -> SensorSample {
        let model = Model::amber3m();
        let j = split_stance(&model, 0.1, 0.82).expect("reachable");
        SensorSample {
            stamp: 0.0,
            joint_pos: j,
            joint_vel: [0.0; 4],
            torso_pitch: pitch_offset,
            torso_pitch_rate: rate_bias,
        }
    }

    #[test]
    fn a_pitch_offset_and_rate_bias_are_found_from_level_feet() {
        let model = Model::amber3m();
        let mut c = ImuCalibration::new(&model, ImuCalibrationConfig::default()).expect("valid");
        let raw = standing_sample(0.008, -0.004);
        for _ in 0..199 {
            let out = c.observe(&raw, true);
            assert_eq!(out.torso_pitch, raw.torso_pitch, "no correction before min_samples");
        }
        let out = c.observe(&raw, true);
        let (offset, rate) = c.offsets();
        assert!((offset - 0.008).abs() < 1e-5, "offset {offset}");
        assert!((rate + 0.004).abs() < 1e-12, "rate {rate}");
        assert!(out.torso_pitch.abs() < 1e-5 && out.torso_pitch_rate.abs() < 1e-12);
    }

    #[test]
    fn nothing_is_gathered_while_walking_moving_or_off_level() {
        let model = Model::amber3m();
        let mut c = ImuCalibration::new(&model, ImuCalibrationConfig::default()).expect("valid");
        let raw = standing_sample(0.008, 0.0);
        c.observe(&raw, false);
        c.observe(&SensorSample { joint_vel: [0.1, 0.0, 0.0, 0.0], ..raw }, true);
        c.observe(&SensorSample { torso_pitch: 0.2, ..raw }, true);
        assert_eq!(c.samples(), 0);
        assert!(ImuCalibration::new(&model, ImuCalibrationConfig { max_offset: 0.0, ..Default::default() }).is_err());
    }
}
