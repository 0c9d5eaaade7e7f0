//! The campaign's spec (what is randomized, and how far) and the draw of one trial from it.
//!
//! Every range is `[lo, hi]`, drawn uniformly; `lo == hi` fixes the value. Relative ranges
//! (`link_mass`, `link_inertia`, `armature`) are fractions of the nominal value (-0.15 = 15 %
//! less). Defaults, as issue 11 lists them: link masses +-15 %, COM +-2 cm along each link,
//! inertias +-25 %, reflected rotor inertia (armature) +-25 %, joint viscous and Coulomb friction
//! up to 0.5 N m (s/rad), ground friction 0.4-1.0, contact solref time constant 0.002-0.02 s,
//! foot radius 1 mm-2 cm (MuJoCo spheres must have a positive radius; the MJCF's is 5 mm),
//! 8192-count joint encoders, IMU noise and bias, 0-4 ms sensor and actuation latency; one push
//! of 0-40 N forward or backward for 0.1-1 s and one short kick, each at a random time (so a
//! random phase of the step) in the walking window; standing, then straight into walking at a
//! random library speed, a change to another library speed, a stop.
//!
//! JSON, every field optional (missing = default): `amber eval robust --write-spec FILE`
//! writes the defaults.

use models::{NJ, NLINKS};
use serde::{Deserialize, Serialize};

use crate::backends::plant::{PlantEdit, BODIES};
use crate::sensors::{EncoderConfig, ImuBias, NoiseConfig, Rng, SensorConfig};

/// A uniform range `[lo, hi]`.
pub type Range = [f64; 2];

/// The control period of every trial (the MJCF's timestep), s.
pub const CONTROL_PERIOD: f64 = 0.001;

/// The plant's ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantSpec {
    /// Link mass, relative change (each of the 5 links drawn separately).
    pub link_mass: Range,
    /// COM shift along each link's axis, m.
    pub link_com: Range,
    /// Link rotational inertia, relative change.
    pub link_inertia: Range,
    /// Reflected rotor inertia (MuJoCo armature), relative change, per joint.
    pub armature: Range,
    /// Joint viscous friction, N m s/rad, per joint.
    pub joint_viscous: Range,
    /// Joint Coulomb friction, N m, per joint.
    pub joint_coulomb: Range,
    /// Ground (and foot) sliding friction coefficient.
    pub ground_friction: Range,
    /// Contact solref time constant, s (the ground's stiffness).
    pub solref_time: Range,
    /// Contact solref damping ratio.
    pub solref_damping: Range,
    /// Contact solimp dmin.
    pub solimp_dmin: Range,
    /// Contact solimp dmax (drawn, then raised to dmin if below).
    pub solimp_dmax: Range,
    /// Contact solimp width, m.
    pub solimp_width: Range,
    /// Foot sphere radius, m.
    pub foot_radius: Range,
}

impl Default for PlantSpec {
    fn default() -> Self {
        PlantSpec {
            link_mass: [-0.15, 0.15],
            link_com: [-0.02, 0.02],
            link_inertia: [-0.25, 0.25],
            armature: [-0.25, 0.25],
            joint_viscous: [0.0, 0.5],
            joint_coulomb: [0.0, 0.5],
            ground_friction: [0.4, 1.0],
            solref_time: [0.002, 0.02],
            solref_damping: [0.8, 1.2],
            solimp_dmin: [0.85, 0.95],
            solimp_dmax: [0.95, 0.99],
            solimp_width: [0.001, 0.005],
            foot_radius: [0.001, 0.02],
        }
    }
}

/// The sensors' ranges.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorSpec {
    /// Encoder counts per joint revolution (0 = exact angles). AMBER-3M: 8192; the encoder is
    /// taken on the joint side (the coarser case: 0.77 mrad per count).
    pub encoder_counts_per_rev: u32,
    /// Joint velocity noise standard deviation, rad/s.
    pub joint_vel_std: Range,
    /// IMU pitch noise standard deviation, rad.
    pub imu_pitch_std: Range,
    /// IMU pitch-rate noise standard deviation, rad/s.
    pub imu_rate_std: Range,
    /// IMU pitch bias, rad.
    pub imu_pitch_bias: Range,
    /// IMU pitch-rate bias, rad/s.
    pub imu_rate_bias: Range,
    /// Sensor latency, s (rounded to whole control cycles of 1 ms).
    pub sensor_latency: Range,
    /// Actuation latency, s (rounded to whole control cycles of 1 ms).
    pub actuation_latency: Range,
}

impl Default for SensorSpec {
    fn default() -> Self {
        SensorSpec {
            encoder_counts_per_rev: EncoderConfig::AMBER_COUNTS_PER_REV,
            joint_vel_std: [0.0, 0.02],
            imu_pitch_std: [0.0, 0.002],
            imu_rate_std: [0.0, 0.02],
            imu_pitch_bias: [-0.01, 0.01],
            imu_rate_bias: [-0.01, 0.01],
            sensor_latency: [0.0, 0.004],
            actuation_latency: [0.0, 0.004],
        }
    }
}

/// The disturbances: one push and one kick per trial (a force range of `[0, 0]` switches one
/// off). Forces are on the torso COM, world x; negative = backward.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisturbanceSpec {
    /// Push force magnitude, N (the direction is drawn: forward or backward, even odds).
    pub push_force: Range,
    /// Push duration, s.
    pub push_duration: Range,
    /// Kick force magnitude, N (direction drawn as for the push).
    pub kick_force: Range,
    /// Kick duration, s.
    pub kick_duration: Range,
    /// When the disturbances start, as fractions of the trial's duration.
    pub window: Range,
}

impl Default for DisturbanceSpec {
    fn default() -> Self {
        DisturbanceSpec {
            push_force: [0.0, 40.0],
            push_duration: [0.1, 1.0],
            kick_force: [0.0, 150.0],
            kick_duration: [0.02, 0.05],
            window: [0.25, 0.7],
        }
    }
}

/// The commands of a trial (the MPC controllers; HZD + PD walks its one gait from the start,
/// without changes or stop).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CommandSpec {
    /// Standing before the walk, s.
    pub stand: f64,
    /// Stepping in place between standing and walking, s (0 = straight into walking).
    pub step_in_place: f64,
    /// Speeds drawn from, m/s (empty = every speed of the gait library).
    pub speeds: Vec<f64>,
    /// When the speed changes to a second drawn speed, fraction of the duration (`null`: no
    /// change).
    pub speed_change: Option<Range>,
    /// When the robot is told to stop and stand, fraction of the duration (`null`: no stop).
    pub stop: Option<f64>,
    /// Settling time after a command or a disturbance before speed and steps count, s.
    pub settle: f64,
}

impl Default for CommandSpec {
    fn default() -> Self {
        CommandSpec {
            stand: 1.0,
            step_in_place: 0.0,
            speeds: Vec::new(),
            speed_change: Some([0.4, 0.5]),
            stop: Some(0.8),
            settle: 3.0,
        }
    }
}

/// When a trial has failed (besides a safety fault).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FailureSpec {
    /// A fall: hip below this height, m.
    pub fall_height: f64,
    /// A fall: |torso pitch| beyond this angle, rad.
    pub fall_tilt: f64,
}

impl Default for FailureSpec {
    fn default() -> Self {
        FailureSpec { fall_height: 0.55, fall_tilt: 0.7 }
    }
}

/// The whole campaign spec.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CampaignSpec {
    /// Trial duration, s.
    pub duration: f64,
    /// The plant.
    pub plant: PlantSpec,
    /// The sensors.
    pub sensors: SensorSpec,
    /// The disturbances.
    pub disturbances: DisturbanceSpec,
    /// The commands.
    pub commands: CommandSpec,
    /// The failure criteria.
    pub failure: FailureSpec,
}

impl Default for CampaignSpec {
    fn default() -> Self {
        CampaignSpec {
            duration: 30.0,
            plant: PlantSpec::default(),
            sensors: SensorSpec::default(),
            disturbances: DisturbanceSpec::default(),
            commands: CommandSpec::default(),
            failure: FailureSpec::default(),
        }
    }
}

impl CampaignSpec {
    /// Parse JSON (missing fields take their defaults; unknown fields are an error) and validate.
    pub fn from_json(text: &str) -> Result<Self, String> {
        let s: CampaignSpec = serde_json::from_str(text).map_err(|e| format!("campaign spec: {e}"))?;
        s.validate()?;
        Ok(s)
    }

    /// Read and parse a JSON file.
    pub fn from_file(path: &std::path::Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Self::from_json(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// Pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Check every range; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let p = &self.plant;
        let s = &self.sensors;
        let d = &self.disturbances;
        let c = &self.commands;
        // (name, range, smallest allowed lo, largest allowed hi)
        let ranges: [(&str, Range, f64, f64); 25] = [
            ("plant.link_mass", p.link_mass, -0.9, 10.0),
            ("plant.link_com", p.link_com, -0.2, 0.2),
            ("plant.link_inertia", p.link_inertia, -0.9, 10.0),
            ("plant.armature", p.armature, -1.0, 10.0),
            ("plant.joint_viscous", p.joint_viscous, 0.0, 1e3),
            ("plant.joint_coulomb", p.joint_coulomb, 0.0, 1e3),
            ("plant.ground_friction", p.ground_friction, 0.0, 10.0),
            ("plant.solref_time", p.solref_time, 2.0 * CONTROL_PERIOD, 1.0),
            ("plant.solref_damping", p.solref_damping, 0.01, 10.0),
            ("plant.solimp_dmin", p.solimp_dmin, 1e-4, 0.9999),
            ("plant.solimp_dmax", p.solimp_dmax, 1e-4, 0.9999),
            ("plant.solimp_width", p.solimp_width, 1e-6, 1.0),
            ("plant.foot_radius", p.foot_radius, 1e-4, 0.1),
            ("sensors.joint_vel_std", s.joint_vel_std, 0.0, 10.0),
            ("sensors.imu_pitch_std", s.imu_pitch_std, 0.0, 1.0),
            ("sensors.imu_rate_std", s.imu_rate_std, 0.0, 10.0),
            ("sensors.imu_pitch_bias", s.imu_pitch_bias, -1.0, 1.0),
            ("sensors.imu_rate_bias", s.imu_rate_bias, -10.0, 10.0),
            ("sensors.sensor_latency", s.sensor_latency, 0.0, 1.0),
            ("sensors.actuation_latency", s.actuation_latency, 0.0, 1.0),
            ("disturbances.push_force", d.push_force, 0.0, 1e4),
            ("disturbances.push_duration", d.push_duration, CONTROL_PERIOD, 60.0),
            ("disturbances.kick_force", d.kick_force, 0.0, 1e4),
            ("disturbances.kick_duration", d.kick_duration, CONTROL_PERIOD, 60.0),
            ("disturbances.window", d.window, 0.0, 1.0),
        ];
        for (name, [lo, hi], min, max) in ranges {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(format!("{name} = [{lo}, {hi}]: need finite lo <= hi"));
            }
            if lo < min || hi > max {
                return Err(format!("{name} = [{lo}, {hi}] is outside [{min}, {max}]"));
            }
        }
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 3600.0) {
            return Err(format!("duration = {} s: need 0 < duration <= 3600", self.duration));
        }
        if !(c.stand.is_finite() && c.stand >= 0.0 && c.step_in_place.is_finite() && c.step_in_place >= 0.0) {
            return Err("commands.stand and commands.step_in_place must be >= 0".into());
        }
        if !(c.settle.is_finite() && c.settle >= 0.0) {
            return Err(format!("commands.settle = {} must be >= 0", c.settle));
        }
        if let Some(v) = c.speeds.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(format!("commands.speeds: {v} is not a positive speed"));
        }
        if let Some([lo, hi]) = c.speed_change {
            if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 1.0) {
                return Err(format!("commands.speed_change = [{lo}, {hi}]: need 0 <= lo <= hi <= 1"));
            }
        }
        if let Some(f) = c.stop {
            if !(f.is_finite() && (0.0..=1.0).contains(&f)) {
                return Err(format!("commands.stop = {f}: need a fraction in [0, 1]"));
            }
        }
        let f = &self.failure;
        if !(f.fall_height.is_finite() && f.fall_tilt.is_finite() && f.fall_tilt > 0.0) {
            return Err("failure.fall_height and failure.fall_tilt must be finite (tilt > 0)".into());
        }
        Ok(())
    }

    /// Draw trial `seed`'s plant, sensors, disturbances and commands. The library speeds are
    /// the candidates when `commands.speeds` is empty. Independent of the controller: every
    /// controller meets the same draw for the same seed.
    pub fn draw(&self, seed: u64, library_speeds: &[f64]) -> Result<Draw, String> {
        let speeds = if self.commands.speeds.is_empty() { library_speeds } else { &self.commands.speeds };
        if speeds.is_empty() {
            return Err("no speeds to draw from (empty gait library and commands.speeds)".into());
        }
        let mut rng = Rng::new(seed);
        let mut u = |r: Range| if r[0] == r[1] { r[0] } else { rng.uniform_in(r[0], r[1]) };
        let p = &self.plant;
        let link_mass: [f64; NLINKS] = core::array::from_fn(|_| u(p.link_mass));
        let link_com: [f64; NLINKS] = core::array::from_fn(|_| u(p.link_com));
        let link_inertia: [f64; NLINKS] = core::array::from_fn(|_| u(p.link_inertia));
        let armature: [f64; NJ] = core::array::from_fn(|_| u(p.armature));
        let joint_viscous: [f64; NJ] = core::array::from_fn(|_| u(p.joint_viscous));
        let joint_coulomb: [f64; NJ] = core::array::from_fn(|_| u(p.joint_coulomb));
        let ground_friction = u(p.ground_friction);
        let solref = [u(p.solref_time), u(p.solref_damping)];
        let dmin = u(p.solimp_dmin);
        let solimp = [dmin, u(p.solimp_dmax).max(dmin), u(p.solimp_width)];
        let foot_radius = u(p.foot_radius);
        let s = &self.sensors;
        let joint_vel_std = u(s.joint_vel_std);
        let imu_pitch_std = u(s.imu_pitch_std);
        let imu_rate_std = u(s.imu_rate_std);
        let imu_pitch_bias = u(s.imu_pitch_bias);
        let imu_rate_bias = u(s.imu_rate_bias);
        // Whole cycles: uniform over the cycle counts the range covers.
        let mut cycles = |r: Range| {
            let (lo, hi) = ((r[0] / CONTROL_PERIOD).round(), (r[1] / CONTROL_PERIOD).round());
            (lo + (u([0.0, hi - lo + 1.0]).floor()).min(hi - lo)) * CONTROL_PERIOD
        };
        let sensor_latency = cycles(s.sensor_latency);
        let actuation_latency = cycles(s.actuation_latency);
        let d = &self.disturbances;
        let dur = self.duration;
        let mut signed = |r: Range| {
            let m = u(r);
            if u([0.0, 1.0]) < 0.5 {
                -m
            } else {
                m
            }
        };
        let push_force = signed(d.push_force);
        let kick_force = signed(d.kick_force);
        let push_duration = u(d.push_duration);
        let kick_duration = u(d.kick_duration);
        let window = [d.window[0] * dur, d.window[1] * dur];
        let push_start = u(window);
        let kick_start = u(window);
        let mut pick = || speeds[((u([0.0, 1.0]) * speeds.len() as f64) as usize).min(speeds.len() - 1)];
        let speed = pick();
        let speed2 = pick();
        let c = &self.commands;
        let change_at = c.speed_change.map(|r| u([r[0] * dur, r[1] * dur]));
        let stop_at = c.stop.map(|f| f * dur);
        let noise_seed = rng.next_u64();
        Ok(Draw {
            seed,
            link_mass,
            link_com,
            link_inertia,
            armature,
            joint_viscous,
            joint_coulomb,
            ground_friction,
            solref,
            solimp,
            foot_radius,
            encoder_counts_per_rev: s.encoder_counts_per_rev,
            joint_vel_std,
            imu_pitch_std,
            imu_rate_std,
            imu_pitch_bias,
            imu_rate_bias,
            sensor_latency,
            actuation_latency,
            noise_seed,
            push: Disturbance { force: push_force, start: push_start, duration: push_duration },
            kick: Disturbance { force: kick_force, start: kick_start, duration: kick_duration },
            speed,
            speed2: change_at.map(|_| speed2),
            change_at,
            stop_at,
        })
    }
}

/// A force on the torso (world x, N; negative = backward) from `start` for `duration`, s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Disturbance {
    /// Force, N.
    pub force: f64,
    /// Start, s.
    pub start: f64,
    /// Duration, s.
    pub duration: f64,
}

/// One trial's draw: the plant, sensors, disturbances and commands.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Draw {
    /// The trial's seed.
    pub seed: u64,
    /// Relative mass change per link ([`BODIES`] order).
    pub link_mass: [f64; NLINKS],
    /// COM shift along each link, m.
    pub link_com: [f64; NLINKS],
    /// Relative inertia change per link.
    pub link_inertia: [f64; NLINKS],
    /// Relative armature change per joint.
    pub armature: [f64; NJ],
    /// Viscous friction per joint, N m s/rad.
    pub joint_viscous: [f64; NJ],
    /// Coulomb friction per joint, N m.
    pub joint_coulomb: [f64; NJ],
    /// Ground friction coefficient.
    pub ground_friction: f64,
    /// Contact solref (time constant s, damping ratio).
    pub solref: [f64; 2],
    /// Contact solimp (dmin, dmax, width); midpoint 0.5 and power 2 as MuJoCo's default.
    pub solimp: [f64; 3],
    /// Foot radius, m.
    pub foot_radius: f64,
    /// Encoder counts per joint revolution (0 = exact).
    pub encoder_counts_per_rev: u32,
    /// Joint velocity noise, rad/s.
    pub joint_vel_std: f64,
    /// IMU pitch noise, rad.
    pub imu_pitch_std: f64,
    /// IMU rate noise, rad/s.
    pub imu_rate_std: f64,
    /// IMU pitch bias, rad.
    pub imu_pitch_bias: f64,
    /// IMU rate bias, rad/s.
    pub imu_rate_bias: f64,
    /// Sensor latency, s (whole cycles).
    pub sensor_latency: f64,
    /// Actuation latency, s (whole cycles).
    pub actuation_latency: f64,
    /// Seed of the sensor noise.
    pub noise_seed: u64,
    /// The push.
    pub push: Disturbance,
    /// The kick.
    pub kick: Disturbance,
    /// First walking speed, m/s.
    pub speed: f64,
    /// Second speed, m/s (with a speed change).
    pub speed2: Option<f64>,
    /// When the speed changes, s.
    pub change_at: Option<f64>,
    /// When the robot stops, s.
    pub stop_at: Option<f64>,
}

impl Draw {
    /// Every drawn number as (column name, value), the CSV's parameter columns. Missing
    /// optional values are NaN.
    pub fn columns(&self) -> Vec<(String, f64)> {
        let mut v = Vec::new();
        for (b, name) in BODIES.iter().enumerate() {
            v.push((format!("mass_{name}"), self.link_mass[b]));
        }
        for (b, name) in BODIES.iter().enumerate() {
            v.push((format!("com_{name}_m"), self.link_com[b]));
        }
        for (b, name) in BODIES.iter().enumerate() {
            v.push((format!("inertia_{name}"), self.link_inertia[b]));
        }
        for (j, name) in crate::JOINT_NAMES.iter().enumerate() {
            v.push((format!("armature_{name}"), self.armature[j]));
        }
        for (j, name) in crate::JOINT_NAMES.iter().enumerate() {
            v.push((format!("viscous_{name}_nms"), self.joint_viscous[j]));
        }
        for (j, name) in crate::JOINT_NAMES.iter().enumerate() {
            v.push((format!("coulomb_{name}_nm"), self.joint_coulomb[j]));
        }
        let opt = |x: Option<f64>| x.unwrap_or(f64::NAN);
        v.extend([
            ("ground_friction".to_string(), self.ground_friction),
            ("solref_time_s".into(), self.solref[0]),
            ("solref_damping".into(), self.solref[1]),
            ("solimp_dmin".into(), self.solimp[0]),
            ("solimp_dmax".into(), self.solimp[1]),
            ("solimp_width_m".into(), self.solimp[2]),
            ("foot_radius_m".into(), self.foot_radius),
            ("encoder_counts".into(), self.encoder_counts_per_rev as f64),
            ("joint_vel_std".into(), self.joint_vel_std),
            ("imu_pitch_std".into(), self.imu_pitch_std),
            ("imu_rate_std".into(), self.imu_rate_std),
            ("imu_pitch_bias".into(), self.imu_pitch_bias),
            ("imu_rate_bias".into(), self.imu_rate_bias),
            ("sensor_latency_s".into(), self.sensor_latency),
            ("actuation_latency_s".into(), self.actuation_latency),
            ("push_force_n".into(), self.push.force),
            ("push_start_s".into(), self.push.start),
            ("push_duration_s".into(), self.push.duration),
            ("kick_force_n".into(), self.kick.force),
            ("kick_start_s".into(), self.kick.start),
            ("kick_duration_s".into(), self.kick.duration),
            ("speed_m_s".into(), self.speed),
            ("speed2_m_s".into(), opt(self.speed2)),
            ("change_at_s".into(), opt(self.change_at)),
            ("stop_at_s".into(), opt(self.stop_at)),
        ]);
        v
    }

    /// The perturbed links and contacts.
    pub fn plant_edit(&self) -> PlantEdit {
        PlantEdit {
            mass_scale: self.link_mass.map(|d| 1.0 + d),
            com_shift: self.link_com,
            inertia_scale: self.link_inertia.map(|d| 1.0 + d),
            foot_radius: Some(self.foot_radius),
            contact_solimp: Some([self.solimp[0], self.solimp[1], self.solimp[2], 0.5, 2.0]),
        }
    }

    /// The sensors (and actuation latency).
    pub fn sensor_config(&self) -> SensorConfig {
        let encoder = (self.encoder_counts_per_rev > 0).then(|| EncoderConfig {
            counts_per_rev: self.encoder_counts_per_rev,
            ..EncoderConfig::amber_joint_side()
        });
        SensorConfig {
            noise: NoiseConfig {
                joint_pos_std: 0.0,
                joint_vel_std: self.joint_vel_std,
                pitch_std: self.imu_pitch_std,
                pitch_rate_std: self.imu_rate_std,
            },
            encoder,
            latency_cycles: (self.sensor_latency / CONTROL_PERIOD).round() as usize,
            seed: self.noise_seed,
            imu_bias: ImuBias { pitch: self.imu_pitch_bias, pitch_rate: self.imu_rate_bias },
            actuation_latency_cycles: (self.actuation_latency / CONTROL_PERIOD).round() as usize,
        }
    }
}

/// Trial `i`'s seed in a campaign seeded `campaign_seed` (SplitMix64 of both: neighbouring
/// trials get unrelated streams).
pub fn trial_seed(campaign_seed: u64, i: u64) -> u64 {
    Rng::new(campaign_seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15)).next_u64()
}
