//! The pipeline's numbers that depend on the robot, scaled from the ones measured for AMBER-3M
//! ([`RobotSettings::for_model`]), and overridable from a JSON settings file
//! ([`RobotSettings::load`]; `amber settings --urdf R.urdf -o settings.json` writes one to start
//! from).
//!
//! Scaling, by the robot's ratio to AMBER-3M (every ratio is exactly 1 for AMBER-3M, so its
//! settings are the measured numbers, unchanged):
//! - lengths (stand height, foot split, swing height) by the leg length (hip to foot);
//! - the heuristic gait's step duration and the HZD reference's foothold speed feedback gain (the
//!   foothold's shift per m/s of speed error, a time like the capture point's sqrt(l / g)) by the
//!   square root of the leg length (a pendulum's time);
//! - contact-force scales (the MPC's force barrier relaxation; the force input weight by its
//!   inverse square) by the total mass;
//! - the torque barrier relaxation by the torque limit;
//! - every joint PD gain (the plan-tracking PD, the watchdog's hold law, HZD + PD in MuJoCo and
//!   in the Poincare analysis) by the joint-space inertia: the mean diagonal of the joint block of
//!   D(q) standing straight, reflected rotor inertia included. A PD of stiffness k on inertia I
//!   has the natural frequency sqrt(k / I) and damping ratio d / (2 sqrt(k I)): scaling k and d by
//!   I keeps both, which is what made HZD + PD work on AMBER-3M.
//!
//! Torque and speed limits are not here: they are the URDF's (`<limit effort velocity>`), used by
//! the MPC, the safety layer and the MJCF.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::kinematics::forward_kinematics;
use crate::model::{Model, NB};

/// AMBER-3M's measured numbers the scaling starts from.
pub mod amber3m {
    /// Standing hip height (m).
    pub const STAND_HEIGHT: f64 = 0.82;
    /// Standing feet at +- this from the hip (m).
    pub const FOOT_SPLIT: f64 = 0.1;
    /// `amber robotd`'s start pose: feet at +- this (m).
    pub const SERVER_FOOT_SPLIT: f64 = 0.12;
    /// The heuristic reference's knee angle (rad).
    pub const HEURISTIC_KNEE: f64 = 0.5;
    /// The heuristic reference's swing height (m).
    pub const SWING_HEIGHT: f64 = 0.08;
    /// The heuristic gait's step duration (s).
    pub const HEURISTIC_STEP: f64 = 0.35;
    /// The HZD reference's foothold speed feedback gain (s).
    pub const FOOTHOLD_GAIN: f64 = 0.3;
    /// Plan-tracking joint PD (N m/rad, N m s/rad).
    pub const TRACKING_PD: [f64; 2] = [30.0, 3.0];
    /// The watchdog's hold law.
    pub const HOLD_PD: [f64; 2] = [60.0, 8.0];
    /// HZD + PD in MuJoCo (`amber eval push`: 1000 with kd 40 survives 21 N).
    pub const HZD_PD: [f64; 2] = [1000.0, 40.0];
    /// HZD + PD of the Poincare analysis (gait-synth).
    pub const POINCARE_PD: [f64; 2] = [300.0, 20.0];
    /// MPC relaxed-barrier delta of the force constraints (N).
    pub const BARRIER_DELTA_FORCE: f64 = 5.0;
    /// MPC relaxed-barrier delta of the torque limits (N m).
    pub const BARRIER_DELTA_TORQUE: f64 = 5.0;
    /// MPC input weight of each contact-force component.
    pub const FORCE_WEIGHT: f64 = 1e-4;
}

/// The robot-dependent settings. Every field is in SI units; see the module doc for how each is
/// scaled.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSettings {
    /// The robot these were made for (its name and model hash; informative, not checked).
    pub robot: String,
    /// Standing hip height (m).
    pub stand_height: f64,
    /// Standing feet at +- this from the hip (m).
    pub foot_split: f64,
    /// `amber robotd`'s start pose: feet at +- this from the hip (m).
    pub server_foot_split: f64,
    /// The heuristic reference's knee angle (rad).
    pub heuristic_knee: f64,
    /// The heuristic reference's swing-foot height (m).
    pub swing_height: f64,
    /// The heuristic gait's step duration (s).
    pub heuristic_step: f64,
    /// The HZD reference's foothold speed feedback gain (s; the next foothold moves by this times
    /// the measured minus the gait's base speed).
    pub foothold_gain: f64,
    /// Plan-tracking joint PD [kp N m/rad, kd N m s/rad].
    pub tracking_pd: [f64; 2],
    /// The watchdog's hold law [kp, kd].
    pub hold_pd: [f64; 2],
    /// HZD + PD on the robot [kp, kd].
    pub hzd_pd: [f64; 2],
    /// HZD + PD of the Poincare analysis [kp, kd].
    pub poincare_pd: [f64; 2],
    /// MPC relaxed-barrier delta of the force constraints (N).
    pub barrier_delta_force: f64,
    /// MPC relaxed-barrier delta of the torque limits (N m).
    pub barrier_delta_torque: f64,
    /// MPC input weight of each contact-force component.
    pub force_weight: f64,
}

/// The mean diagonal of the joint block of D(q) standing straight (kg m^2), reflected rotor
/// inertia included.
pub fn joint_inertia(model: &Model) -> f64 {
    let nj = model.nj();
    crate::with_nq!(model.nq(), N => {
        let d = crate::dynamics::crba(model, &forward_kinematics(model, &[0.0; N]));
        (0..nj).map(|j| d[NB + j][NB + j]).sum::<f64>() / nj as f64
    })
}

fn mean_torque_limit(model: &Model) -> f64 {
    model.joints.iter().map(|j| j.torque_limit).sum::<f64>() / model.nj() as f64
}

impl RobotSettings {
    /// The settings scaled from AMBER-3M's to `model` (AMBER-3M's own for AMBER-3M).
    pub fn for_model(model: &Model) -> Self {
        use amber3m::*;
        let reference = Model::amber3m().with_rotor_inertia(model.rotor_inertia_enabled);
        let length = model.leg_length(0) / reference.leg_length(0);
        let mass = model.total_mass() / reference.total_mass();
        let torque = mean_torque_limit(model) / mean_torque_limit(&reference);
        let inertia = joint_inertia(model) / joint_inertia(&reference);
        let pd = |g: [f64; 2]| g.map(|v| v * inertia);
        RobotSettings {
            robot: format!("{} {}", model.name, model.identity().hash),
            stand_height: STAND_HEIGHT * length,
            foot_split: FOOT_SPLIT * length,
            server_foot_split: SERVER_FOOT_SPLIT * length,
            heuristic_knee: HEURISTIC_KNEE,
            swing_height: SWING_HEIGHT * length,
            heuristic_step: HEURISTIC_STEP * length.sqrt(),
            foothold_gain: FOOTHOLD_GAIN * length.sqrt(),
            tracking_pd: pd(TRACKING_PD),
            hold_pd: pd(HOLD_PD),
            hzd_pd: pd(HZD_PD),
            poincare_pd: pd(POINCARE_PD),
            barrier_delta_force: BARRIER_DELTA_FORCE * mass,
            barrier_delta_torque: BARRIER_DELTA_TORQUE * torque,
            force_weight: FORCE_WEIGHT / (mass * mass),
        }
    }

    /// The settings of `model`, with the fields a JSON file gives replacing the scaled ones
    /// (a file may give any subset; an unknown field or a value out of range is an error).
    pub fn load(model: &Model, path: Option<&Path>) -> Result<Self, String> {
        let scaled = Self::for_model(model);
        let Some(path) = path else {
            return Ok(scaled);
        };
        let p = path.display();
        let text = crate::files::read_text(path, 1 << 20, "settings")?;
        let given: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("settings {p}: {e}"))?;
        let serde_json::Value::Object(given) = given else {
            return Err(format!("settings {p}: not a JSON object"));
        };
        let mut merged = serde_json::to_value(&scaled).map_err(|e| e.to_string())?;
        for (k, v) in given {
            merged[k] = v;
        }
        let s: RobotSettings = serde_json::from_value(merged).map_err(|e| format!("settings {p}: {e}"))?;
        s.validate(model).map_err(|e| format!("settings {p}: {e}"))?;
        Ok(s)
    }

    /// Check every number: lengths within the leg, gains and scales positive.
    pub fn validate(&self, model: &Model) -> Result<(), String> {
        let leg = model.leg_length(0);
        let within = |name: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v > lo && v <= hi {
                Ok(())
            } else {
                Err(format!("{name} = {v} must be in ({lo}, {hi}]"))
            }
        };
        within("stand_height (m)", self.stand_height, 0.3 * leg, leg)?;
        within("foot_split (m)", self.foot_split, 0.0, 0.5 * leg)?;
        within("server_foot_split (m)", self.server_foot_split, 0.0, 0.5 * leg)?;
        within("heuristic_knee (rad)", self.heuristic_knee, 0.0, 2.0)?;
        within("swing_height (m)", self.swing_height, 0.0, 0.5 * leg)?;
        within("heuristic_step (s)", self.heuristic_step, 0.05, 2.0)?;
        if !(self.foothold_gain.is_finite() && (0.0..=2.0).contains(&self.foothold_gain)) {
            return Err(format!("foothold_gain (s) = {} must be in [0, 2]", self.foothold_gain));
        }
        for (name, g) in [
            ("tracking_pd", self.tracking_pd),
            ("hold_pd", self.hold_pd),
            ("hzd_pd", self.hzd_pd),
            ("poincare_pd", self.poincare_pd),
        ] {
            within(&format!("{name}[0] (N m/rad)"), g[0], 0.0, 1e6)?;
            if !(g[1].is_finite() && (0.0..=1e5).contains(&g[1])) {
                return Err(format!("{name}[1] = {} must be in [0, 1e5] N m s/rad", g[1]));
            }
        }
        within("barrier_delta_force (N)", self.barrier_delta_force, 0.0, 1e5)?;
        within("barrier_delta_torque (N m)", self.barrier_delta_torque, 0.0, 1e5)?;
        within("force_weight", self.force_weight, 0.0, 1e3)
    }

    /// The settings as the JSON a file holds.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default() + "\n"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn amber3m_gets_its_measured_numbers_exactly() {
        let s = RobotSettings::for_model(&Model::amber3m());
        assert_eq!((s.stand_height, s.foot_split, s.server_foot_split), (0.82, 0.1, 0.12));
        assert_eq!((s.heuristic_knee, s.swing_height, s.heuristic_step, s.foothold_gain), (0.5, 0.08, 0.35, 0.3));
        assert_eq!(
            (s.tracking_pd, s.hold_pd, s.hzd_pd, s.poincare_pd),
            ([30.0, 3.0], [60.0, 8.0], [1000.0, 40.0], [300.0, 20.0])
        );
        assert_eq!((s.barrier_delta_force, s.barrier_delta_torque, s.force_weight), (5.0, 5.0, 1e-4));
        let off = Model::amber3m().with_rotor_inertia(false);
        assert_eq!(RobotSettings::for_model(&off).hzd_pd, [1000.0, 40.0]);
    }

    #[test]
    fn rabbit_is_scaled_by_its_leg_mass_torque_and_joint_inertia() {
        let m = Model::shipped("rabbit").unwrap();
        let s = RobotSettings::for_model(&m);
        let a = Model::amber3m();
        let r = joint_inertia(&m) / joint_inertia(&a);
        assert!((s.stand_height - 0.82 * 0.8 / a.leg_length(0)).abs() < 1e-12);
        assert!(s.stand_height < m.leg_length(0));
        let pendulum = (0.8 / a.leg_length(0)).sqrt();
        assert!((s.heuristic_step - 0.35 * pendulum).abs() < 1e-12 && (s.foothold_gain - 0.3 * pendulum).abs() < 1e-12);
        assert!((s.hzd_pd[0] - 1000.0 * r).abs() < 1e-9 && r > 2.0, "ratio {r}");
        assert!((s.barrier_delta_force - 5.0 * 32.0 / a.total_mass()).abs() < 1e-12);
        assert!((s.barrier_delta_torque - 7.5).abs() < 1e-12);
        s.validate(&m).unwrap();
    }

    #[test]
    fn a_file_overrides_the_fields_it_gives_and_is_checked() {
        let m = Model::shipped("rabbit").unwrap();
        let dir = std::env::temp_dir().join(format!("amber-settings-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("s.json");
        std::fs::write(&f, r#"{"stand_height": 0.7, "hzd_pd": [2000, 80]}"#).unwrap();
        let s = RobotSettings::load(&m, Some(&f)).unwrap();
        let scaled = RobotSettings::for_model(&m);
        assert_eq!((s.stand_height, s.hzd_pd), (0.7, [2000.0, 80.0]));
        assert_eq!(s.foot_split, scaled.foot_split);
        // Written out, read back: the same.
        std::fs::write(&f, scaled.to_json()).unwrap();
        assert_eq!(RobotSettings::load(&m, Some(&f)).unwrap(), scaled);
        for (text, msg) in [
            (r#"{"stand_height": 5}"#, "stand_height"),
            (r#"{"nonsense": 1}"#, "unknown field"),
            (r#"[1]"#, "not a JSON object"),
            (r#"{"hzd_pd": [-1, 0]}"#, "hzd_pd[0]"),
            (r#"{"foothold_gain": -0.1}"#, "foothold_gain"),
        ] {
            std::fs::write(&f, text).unwrap();
            let e = RobotSettings::load(&m, Some(&f)).unwrap_err();
            assert!(e.contains(msg), "{text}: {e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
