//! What the robot's sensors make of the true state: encoder quantization, Gaussian noise and
//! latency. Used by the simulated robot; deterministic for a given seed (own small PRNG, no
//! dependency whose stream could change between versions).
//!
//! Order of operations for one measurement of the true `(q, qdot)` at time `t`:
//! 1. joint angles: `q_j + N(0, joint_pos_std^2)`, then, with an encoder model, rounded to the
//!    nearest count (resolution `2 pi / (counts_per_rev * gear_ratio)`);
//! 2. joint velocities: `qdot_j + N(0, joint_vel_std^2)`, or, with
//!    [`EncoderVelocity::Difference`], the backward difference of consecutive quantized angles
//!    divided by their time step (what a hardware driver without a velocity estimator reports);
//! 3. IMU: `pitch + bias + N(0, pitch_std^2)`, `pitch_rate + rate bias + N(0, pitch_rate_std^2)`
//!    (constant biases: a mis-calibrated IMU);
//! 4. the sample enters a delay line of `latency_cycles + 1` entries; reading returns the oldest,
//!    i.e. the sample measured `latency_cycles` measurements ago (the first sample of a run until
//!    the line has filled). Its stamp is the time it was measured.
//!
//! The other direction of the same I/O path, actuation latency: [`ActuationDelay`] holds each
//! torque command `actuation_latency_cycles` cycles before the motors apply it.
//!
//! Both are generic over the joint count `NJ` (AMBER-3M's four by default); the true state is
//! `q = (x, z, pitch, joints)` of `NQ = 3 + NJ` entries.

use std::collections::VecDeque;
use std::f64::consts::PI;

use crate::robot::{SensorSample, NUM_JOINTS};

/// Small deterministic PRNG: xoshiro256++ seeded through SplitMix64, Gaussian draws by the
/// Box-Muller transform. Same seed, same stream, on every platform and version of this crate.
#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
    spare: Option<f64>,
}

impl Rng {
    /// A generator seeded with `seed` (any value, 0 included).
    pub fn new(seed: u64) -> Self {
        let mut sm = models::sampling::Rng::new(seed);
        Rng { s: [sm.next_u64(), sm.next_u64(), sm.next_u64(), sm.next_u64()], spare: None }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let s = &mut self.s;
        let result = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1), 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn uniform_in(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Standard normal draw.
    pub fn gaussian(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        // u1 in (0, 1] so that ln(u1) is finite.
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// Standard deviations of additive white Gaussian sensor noise; all zero = no noise.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct NoiseConfig {
    /// Joint angle noise (rad).
    pub joint_pos_std: f64,
    /// Joint velocity noise (rad/s); not used with [`EncoderVelocity::Difference`].
    pub joint_vel_std: f64,
    /// IMU pitch noise (rad).
    pub pitch_std: f64,
    /// IMU pitch-rate noise (rad/s).
    pub pitch_rate_std: f64,
}

impl NoiseConfig {
    /// No noise.
    pub fn none() -> Self {
        Self::default()
    }

    fn validate(&self) -> Result<(), String> {
        let all = [
            ("joint_pos_std", self.joint_pos_std),
            ("joint_vel_std", self.joint_vel_std),
            ("pitch_std", self.pitch_std),
            ("pitch_rate_std", self.pitch_rate_std),
        ];
        for (name, v) in all {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("noise {name} must be finite and >= 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// Where an encoder model takes the joint velocity from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum EncoderVelocity {
    /// The true joint velocity (plus `joint_vel_std` noise): a driver with a good velocity
    /// estimator, or the motor controller's own velocity.
    #[default]
    True,
    /// Backward difference of consecutive quantized angles over their time step. At 1 kHz and
    /// 8192 counts per joint revolution one count is 0.77 rad/s: only useful through a filter.
    Difference,
}

/// An incremental encoder: `counts_per_rev` counts per revolution of the shaft it sits on,
/// `gear_ratio` revolutions of that shaft per joint revolution (1 = on the joint side, the
/// harmonic drive's 91.4286 = on the motor side). Joint-side resolution:
/// `2 pi / (counts_per_rev * gear_ratio)`. Angles are rounded to the nearest count (an encoder
/// whose zero is calibrated to the middle of a count).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EncoderConfig {
    /// Counts per revolution of the encoder shaft (AMBER-3M: 8192).
    pub counts_per_rev: u32,
    /// Encoder-shaft revolutions per joint revolution.
    pub gear_ratio: f64,
    /// Velocity source.
    pub velocity: EncoderVelocity,
}

impl EncoderConfig {
    /// AMBER-3M's encoders: 8192 counts per revolution (shared/amber3m.md).
    pub const AMBER_COUNTS_PER_REV: u32 = 8192;

    /// 8192 counts per joint revolution (encoder on the joint side), true velocity.
    pub fn amber_joint_side() -> Self {
        EncoderConfig { counts_per_rev: Self::AMBER_COUNTS_PER_REV, gear_ratio: 1.0, velocity: EncoderVelocity::True }
    }

    /// 8192 counts per motor revolution behind a gear of `gear_ratio` (e.g. 91.4286).
    pub fn amber_motor_side(gear_ratio: f64) -> Self {
        EncoderConfig { gear_ratio, ..Self::amber_joint_side() }
    }

    /// Joint-side angle of one count (rad).
    pub fn resolution(&self) -> f64 {
        2.0 * PI / (self.counts_per_rev as f64 * self.gear_ratio)
    }

    /// Count for a joint angle (nearest; saturates far outside any physical range).
    pub fn counts(&self, angle: f64) -> i64 {
        (angle / self.resolution()).round() as i64
    }

    /// The angle the encoder reports for `angle`.
    pub fn quantize(&self, angle: f64) -> f64 {
        self.counts(angle) as f64 * self.resolution()
    }

    fn validate(&self) -> Result<(), String> {
        if self.counts_per_rev == 0 {
            return Err("encoder counts_per_rev must be > 0".into());
        }
        if !(self.gear_ratio.is_finite() && self.gear_ratio > 0.0) {
            return Err(format!("encoder gear_ratio must be finite and > 0, got {}", self.gear_ratio));
        }
        Ok(())
    }
}

/// Everything the sensors do to the truth.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SensorConfig {
    /// Additive Gaussian noise.
    pub noise: NoiseConfig,
    /// Encoder quantization of the joint angles; `None` = exact angles.
    pub encoder: Option<EncoderConfig>,
    /// Delay, in measurements (= control cycles), between measuring and delivering a sample.
    pub latency_cycles: usize,
    /// Seed of the noise stream.
    pub seed: u64,
    /// Constant IMU offsets.
    pub imu_bias: ImuBias,
    /// Delay, in control cycles, between writing a torque command and the motors applying it
    /// ([`ActuationDelay`]).
    pub actuation_latency_cycles: usize,
}

/// Constant offsets of the IMU's readings (a mis-calibrated or drifting IMU); zero = none.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ImuBias {
    /// Added to the torso pitch (rad).
    pub pitch: f64,
    /// Added to the torso pitch rate (rad/s).
    pub pitch_rate: f64,
}

impl SensorConfig {
    /// Perfect, immediate sensors.
    pub fn ideal() -> Self {
        Self::default()
    }

    /// Check every number; the message says what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        self.noise.validate()?;
        if let Some(e) = &self.encoder {
            e.validate()?;
        }
        if self.latency_cycles > 1_000_000 {
            return Err(format!("latency_cycles {} is unreasonably large", self.latency_cycles));
        }
        if self.actuation_latency_cycles > 1_000_000 {
            return Err(format!("actuation_latency_cycles {} is unreasonably large", self.actuation_latency_cycles));
        }
        for (name, v) in [("imu_bias.pitch", self.imu_bias.pitch), ("imu_bias.pitch_rate", self.imu_bias.pitch_rate)] {
            if !v.is_finite() {
                return Err(format!("{name} must be finite, got {v}"));
            }
        }
        Ok(())
    }
}

/// The sensor model of a robot of `NJ` joints: turns true states into delivered samples (see
/// the module doc).
#[derive(Clone, Debug)]
pub struct SensorModel<const NJ: usize = NUM_JOINTS> {
    cfg: SensorConfig,
    rng: Rng,
    prev_counts: Option<(f64, [i64; NJ])>,
    line: VecDeque<SensorSample<NJ>>,
}

impl SensorModel {
    /// AMBER-3M's sensor model ([`SensorModel::with_sizes`] at its four joints); errors on an
    /// invalid configuration.
    pub fn new(cfg: SensorConfig) -> Result<Self, String> {
        Self::with_sizes(cfg)
    }
}

impl<const NJ: usize> SensorModel<NJ> {
    /// A sensor model for a robot of `NJ` joints (`SensorModel::<NJ>::with_sizes`); errors on an
    /// invalid configuration.
    pub fn with_sizes(cfg: SensorConfig) -> Result<Self, String> {
        cfg.validate()?;
        let rng = Rng::new(cfg.seed);
        Ok(SensorModel { line: VecDeque::with_capacity(cfg.latency_cycles + 1), cfg, rng, prev_counts: None })
    }

    /// The configuration.
    pub fn config(&self) -> &SensorConfig {
        &self.cfg
    }

    /// Forget the history (delay line, previous encoder counts) and measure `(q, qdot)` at
    /// `stamp` as the first sample. The noise stream goes on (it is not re-seeded).
    pub fn reset<const NQ: usize>(&mut self, stamp: f64, q: &[f64; NQ], qdot: &[f64; NQ]) {
        self.line.clear();
        self.prev_counts = None;
        self.measure(stamp, q, qdot);
    }

    /// Measure the true `(q, qdot)` at `stamp` and put the sample into the delay line.
    pub fn measure<const NQ: usize>(&mut self, stamp: f64, q: &[f64; NQ], qdot: &[f64; NQ]) {
        const { assert!(NQ == 3 + NJ, "q is (x, z, pitch, joints)") };
        let n = self.cfg.noise;
        let mut joint_pos = [0.0; NJ];
        let mut joint_vel = [0.0; NJ];
        let mut counts = [0i64; NJ];
        for j in 0..NJ {
            let mut p = q[3 + j];
            if n.joint_pos_std > 0.0 {
                p += n.joint_pos_std * self.rng.gaussian();
            }
            if let Some(e) = &self.cfg.encoder {
                counts[j] = e.counts(p);
                p = counts[j] as f64 * e.resolution();
            }
            joint_pos[j] = p;
        }
        let difference = matches!(self.cfg.encoder, Some(EncoderConfig { velocity: EncoderVelocity::Difference, .. }));
        for j in 0..NJ {
            let mut v = qdot[3 + j];
            if n.joint_vel_std > 0.0 {
                v += n.joint_vel_std * self.rng.gaussian();
            }
            joint_vel[j] = v;
        }
        if let (true, Some(e)) = (difference, &self.cfg.encoder) {
            if let Some((t_prev, c_prev)) = self.prev_counts {
                let dt = stamp - t_prev;
                if dt > 0.0 {
                    for j in 0..NJ {
                        joint_vel[j] = (counts[j] - c_prev[j]) as f64 * e.resolution() / dt;
                    }
                }
            }
            self.prev_counts = Some((stamp, counts));
        }
        let bias = self.cfg.imu_bias;
        let mut torso_pitch = q[2] + bias.pitch;
        if n.pitch_std > 0.0 {
            torso_pitch += n.pitch_std * self.rng.gaussian();
        }
        let mut torso_pitch_rate = qdot[2] + bias.pitch_rate;
        if n.pitch_rate_std > 0.0 {
            torso_pitch_rate += n.pitch_rate_std * self.rng.gaussian();
        }
        self.line.push_back(SensorSample { stamp, joint_pos, joint_vel, torso_pitch, torso_pitch_rate });
        while self.line.len() > self.cfg.latency_cycles + 1 {
            self.line.pop_front();
        }
    }

    /// The sample delivered now (the oldest in the delay line); `None` before any measurement.
    pub fn delivered(&self) -> Option<SensorSample<NJ>> {
        self.line.front().copied()
    }
}

/// Actuation latency: a delay line of torque commands. [`ActuationDelay::apply`] takes the
/// command written in this cycle and returns the one the motors apply now, written `cycles`
/// cycles ago (zero torque until the line has filled). Fixed storage: no allocation per cycle.
#[derive(Clone, Debug)]
pub struct ActuationDelay<const NJ: usize = NUM_JOINTS> {
    line: VecDeque<[f64; NJ]>,
    cycles: usize,
}

impl ActuationDelay {
    /// AMBER-3M's: a delay of `cycles` control cycles (0 = none).
    pub fn new(cycles: usize) -> Self {
        Self::with_sizes(cycles)
    }
}

impl<const NJ: usize> ActuationDelay<NJ> {
    /// A delay of `cycles` control cycles (0 = none) of the commands of `NJ` joints.
    pub fn with_sizes(cycles: usize) -> Self {
        ActuationDelay { line: VecDeque::with_capacity(cycles + 1), cycles }
    }

    /// Forget the queued commands.
    pub fn reset(&mut self) {
        self.line.clear();
    }

    /// Queue `command`; the command applied in this cycle.
    pub fn apply(&mut self, command: [f64; NJ]) -> [f64; NJ] {
        if self.cycles == 0 {
            return command;
        }
        self.line.push_back(command);
        if self.line.len() > self.cycles {
            self.line.pop_front().unwrap_or([0.0; NJ])
        } else {
            [0.0; NJ]
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::NQ;

    #[test]
    fn rng_is_deterministic_and_roughly_normal() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<f64> = (0..20000).map(|_| a.gaussian()).collect();
        let ys: Vec<f64> = (0..20000).map(|_| b.gaussian()).collect();
        assert_eq!(xs, ys);
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
        let mut c = Rng::new(8);
        assert_ne!(xs[0], c.gaussian());
    }

    #[test]
    fn encoder_quantization() {
        let e = EncoderConfig::amber_joint_side();
        let res = 2.0 * PI / 8192.0;
        assert!((e.resolution() - res).abs() < 1e-18);
        assert_eq!(e.counts(0.4 * res), 0);
        assert_eq!(e.counts(0.6 * res), 1);
        assert_eq!(e.counts(-1.6 * res), -2);
        for k in 0..1000 {
            let a = -1.6 + 3.2 * k as f64 / 999.0;
            assert!((e.quantize(a) - a).abs() <= 0.5 * res + 1e-15);
        }
        let m = EncoderConfig::amber_motor_side(91.4286);
        assert!((m.resolution() - res / 91.4286).abs() < 1e-15);
    }

    #[test]
    fn invalid_config_is_an_error() {
        let mut cfg = SensorConfig::ideal();
        cfg.noise.pitch_std = f64::NAN;
        assert!(SensorModel::new(cfg).is_err());
        let cfg = SensorConfig {
            encoder: Some(EncoderConfig { counts_per_rev: 0, ..EncoderConfig::amber_joint_side() }),
            ..SensorConfig::ideal()
        };
        assert!(SensorModel::new(cfg).is_err());
        let cfg = SensorConfig {
            encoder: Some(EncoderConfig { gear_ratio: -1.0, ..EncoderConfig::amber_joint_side() }),
            ..SensorConfig::ideal()
        };
        assert!(SensorModel::new(cfg).is_err());
    }

    #[test]
    fn latency_delays_by_k_measurements() {
        let cfg = SensorConfig { latency_cycles: 3, ..SensorConfig::ideal() };
        let mut s = SensorModel::new(cfg).unwrap();
        let state = |k: usize| {
            let mut q = [0.0; NQ];
            q[3] = k as f64;
            q
        };
        s.reset(0.0, &state(0), &[0.0; NQ]);
        assert_eq!(s.delivered().unwrap().joint_pos[0], 0.0);
        for k in 1..10 {
            s.measure(k as f64 * 1e-3, &state(k), &[0.0; NQ]);
            let d = s.delivered().unwrap();
            let expect = k.saturating_sub(3);
            assert_eq!(d.joint_pos[0], expect as f64);
            assert!((d.stamp - expect as f64 * 1e-3).abs() < 1e-15);
        }
    }

    #[test]
    fn imu_bias_offsets_the_readings() {
        let bias = ImuBias { pitch: 0.01, pitch_rate: -0.02 };
        let mut s = SensorModel::new(SensorConfig { imu_bias: bias, ..SensorConfig::ideal() }).unwrap();
        let mut q = [0.0; NQ];
        let mut v = [0.0; NQ];
        q[2] = 0.1;
        v[2] = 0.5;
        s.reset(0.0, &q, &v);
        let d = s.delivered().unwrap();
        assert_eq!(d.torso_pitch, 0.1 + 0.01);
        assert_eq!(d.torso_pitch_rate, 0.5 - 0.02);
        let bad = SensorConfig { imu_bias: ImuBias { pitch: f64::NAN, pitch_rate: 0.0 }, ..SensorConfig::ideal() };
        assert!(SensorModel::new(bad).is_err());
    }

    #[test]
    fn actuation_delay_holds_commands_k_cycles() {
        let mut d = ActuationDelay::new(3);
        for k in 0..10 {
            let out = d.apply([k as f64; NUM_JOINTS]);
            let expect = if k >= 3 { (k - 3) as f64 } else { 0.0 };
            assert_eq!(out, [expect; NUM_JOINTS], "cycle {k}");
        }
        let mut none = ActuationDelay::new(0);
        assert_eq!(none.apply([2.0; NUM_JOINTS]), [2.0; NUM_JOINTS]);
    }

    #[test]
    fn difference_velocity_from_counts() {
        let e = EncoderConfig { velocity: EncoderVelocity::Difference, ..EncoderConfig::amber_joint_side() };
        let cfg = SensorConfig { encoder: Some(e), ..SensorConfig::ideal() };
        let mut s = SensorModel::new(cfg).unwrap();
        let res = e.resolution();
        let mut q = [0.0; NQ];
        s.reset(0.0, &q, &[0.0; NQ]);
        q[4] = 10.0 * res;
        s.measure(0.001, &q, &[0.0; NQ]);
        let d = s.delivered().unwrap();
        assert!((d.joint_vel[1] - 10.0 * res / 0.001).abs() < 1e-9);
        assert_eq!(d.joint_vel[0], 0.0);
    }

    /// The heron's sizes: three joints per leg.
    const HERON_NJ: usize = 6;
    const HERON_NQ: usize = 9;

    #[test]
    fn heron_samples_quantize_difference_and_delay_all_six_joints() {
        let e = EncoderConfig { velocity: EncoderVelocity::Difference, ..EncoderConfig::amber_joint_side() };
        let res = e.resolution();
        let cfg = SensorConfig {
            encoder: Some(e),
            latency_cycles: 2,
            imu_bias: ImuBias { pitch: 0.01, pitch_rate: 0.0 },
            ..SensorConfig::ideal()
        };
        let mut s = SensorModel::<HERON_NJ>::with_sizes(cfg).unwrap();
        // Joint j moves by (j + 1) counts per millisecond, from (10 j + 0.3) counts.
        let state = |k: usize| -> [f64; HERON_NQ] {
            core::array::from_fn(|i| match i {
                2 => 0.1,
                3.. => ((10 * (i - 3)) as f64 + 0.3 + ((i - 2) * k) as f64) * res,
                _ => 0.0,
            })
        };
        s.reset(0.0, &state(0), &[0.0; HERON_NQ]);
        for k in 1..6 {
            s.measure(k as f64 * 1e-3, &state(k), &[0.0; HERON_NQ]);
            let d = s.delivered().unwrap();
            let m = k.saturating_sub(2);
            assert!((d.stamp - m as f64 * 1e-3).abs() < 1e-15, "delayed by 2: {}", d.stamp);
            assert_eq!(d.torso_pitch, 0.1 + 0.01);
            for j in 0..HERON_NJ {
                let counts = (10 * j + (j + 1) * m) as f64;
                assert!((d.joint_pos[j] - counts * res).abs() < 1e-12, "joint {j} at {k}: {}", d.joint_pos[j]);
                let vel = if m == 0 { 0.0 } else { (j + 1) as f64 * res / 1e-3 };
                assert!((d.joint_vel[j] - vel).abs() < 1e-9, "joint {j} rate at {k}: {}", d.joint_vel[j]);
            }
        }
        let mut delay = ActuationDelay::<HERON_NJ>::with_sizes(1);
        assert_eq!(delay.apply([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), [0.0; HERON_NJ]);
        assert_eq!(delay.apply([0.0; HERON_NJ]), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }
}
