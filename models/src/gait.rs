//! Gait libraries: the file the offline HZD synthesis writes and the MPC and the driver load, and
//! the reconstruction of the time-varying references from it.
//!
//! # File format (`format = "amber-gait-library"`, `version = 1`), JSON
//!
//! ```text
//! {
//!   "format": "amber-gait-library", "version": 1,
//!   "model": { "name": "amber3m", "hash": "<16 hex digits of Model::identity()>" },
//!   "generator": "<free text: program and options>",
//!   "gaits": [ Gait, ... ]            // sorted by speed
//!   "failures": [ { "speed", "status", "message" }, ... ]   // speeds that did not converge
//! }
//! ```
//!
//! One `Gait` is one step of a symmetric period-one walking gait in single support, stored for
//! the step in which leg `stance_leg` (always 0 in files written by `gait-synth`) is in stance
//! with its foot at the origin, from just after impact (t = 0) to just before the next touchdown
//! (t = `step_duration`):
//! - `speed` (m/s), `step_length` (m: swing-foot x at touchdown), `step_duration` (s);
//! - `phase`: the phase variable `theta(q) = x_hip - x_stance_foot` (m; the base point is the hip),
//!   normalised `s = (theta - theta_minus) / (theta_plus - theta_minus)`;
//! - `bezier_degree` and `alpha[j][i]`: the desired outputs `y_d,j(s) = sum_i alpha[j][i]
//!   C(M, i) s^i (1 - s)^(M - i)` of the `2 n` actuated joints in model order (`outputs` names
//!   them; four for AMBER-3M and RABBIT, n = 2 joints per leg), the HZD virtual constraints
//!   `q_j = y_d,j(s)`;
//! - `samples`: the solution at the collocation times `t` (strictly increasing from 0 to
//!   `step_duration`): states `x = (q, qd)` (`2 d`, d = 3 + 2 n coordinates: 14 for n = 2),
//!   generalized accelerations `qdd` (d), torques `tau` (2 n), contact forces `lambda = (f_x0,
//!   f_z0, f_x1, f_z1)` (4, world, N);
//! - `impact_impulse`: the impulse (x, z), N s, at the touchdown foot;
//! - `peak_torque` against `torque_limit` (N m), `cost_of_transport`, `objective`;
//! - `solver`: Ipopt's statistics; `stability`: the Poincare analysis (optional; its fixed point
//!   is a state, `2 d`).
//!
//! A file is self-describing for any leg length: the number of `outputs` is the joint count `2 n`,
//! which fixes the length of every row (a row of another length is refused when the file is
//! read), and the model hash ties the file to one robot. Rows are [`Row`]s, written as plain
//! JSON arrays of their numbers, so the files of the two-joint class read and write as before.
//!
//! # References
//! (For the two-joint class, n = 2, that the MPC is built for.)
//! [`Gait::reference`] rebuilds, for any time t over many consecutive steps, the state reference
//! `x_ref(t)`, the input `u_ref(t) = (qdd_j, lambda_0, lambda_1)` of eq. 15 and the foot
//! positions, velocities and accelerations (Sec. III-C a): the base (x, z, pitch) from the sampled
//! trajectory (quintic Hermite on position, rate and acceleration), the joints from the
//! Bezier outputs by the chain rule `qd_j = B'(s) s_dot`, `qdd_j = B''(s) s_dot^2 + B'(s) s_ddot`,
//! the feet from `x_ref` by the kinematics of this crate. Every step the legs are relabelled and
//! the world x advances by one step length.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::bezier;
use crate::kinematics::{
    foot_acceleration, foot_position, foot_velocity, forward_accelerations, forward_kinematics, forward_velocities,
};
use crate::model::{Model, ModelIdentity, MAX_JOINTS_PER_LEG, MAX_NQ, NB, NFEET, NJ, NLAMBDA};

/// The format name of gait library files.
pub const FORMAT: &str = "amber-gait-library";
/// The format version this crate reads and writes.
pub const VERSION: u32 = 1;
/// The phase-variable definition used by this version.
pub const PHASE_DEFINITION: &str = "hip_x_minus_stance_foot_x";
/// Fastest gait speed a library may hold (m/s; AMBER-3M walks below 1.5 m/s).
pub const MAX_SPEED: f64 = 5.0;
/// Longest step (m, either direction; the legs are 0.8 m long).
pub const MAX_STEP_LENGTH: f64 = 2.0;
/// Longest step duration (s).
pub const MAX_STEP_DURATION: f64 = 5.0;
/// Largest magnitude of any trajectory sample (state, acceleration, torque, force), SI units.
pub const MAX_SAMPLE: f64 = 1e6;
/// Most gaits in one library.
pub const MAX_GAITS: usize = 1000;
/// Two gaits' speeds must differ by at least this (m/s).
pub const SPEED_RESOLUTION: f64 = 1e-6;

/// A row of at most `CAP` numbers with its length: a state, coordinate or joint vector of a robot
/// of any leg length. It is `Copy`, indexes, derefs and iterates like a slice of its numbers, and
/// reads and writes as a JSON array of them (exactly as `[f64; N]` does).
#[derive(Clone, Copy)]
pub struct Row<const CAP: usize> {
    len: usize,
    v: [f64; CAP],
}

/// A state `(q, qd)` of any leg length.
pub type StateRow = Row<{ 2 * MAX_NQ }>;
/// A vector of the generalized coordinates (`q`, `qd` or `qdd`) of any leg length.
pub type CoordRow = Row<MAX_NQ>;
/// A vector of joint quantities (torques) of any leg length.
pub type JointRow = Row<{ 2 * MAX_JOINTS_PER_LEG }>;

impl<const CAP: usize> Row<CAP> {
    /// The row of the numbers of `s`.
    ///
    /// # Panics
    /// If `s` has more than `CAP` numbers.
    pub fn from_slice(s: &[f64]) -> Self {
        assert!(s.len() <= CAP, "a row of {} numbers in a row of at most {CAP}", s.len());
        let mut v = [0.0; CAP];
        v[..s.len()].copy_from_slice(s);
        Row { len: s.len(), v }
    }

    /// The numbers.
    pub fn as_slice(&self) -> &[f64] {
        &self.v[..self.len]
    }

    /// The numbers as an array (for code built for one leg length, e.g. the two-joint class).
    ///
    /// # Panics
    /// If the row does not have `N` numbers.
    pub fn to_array<const N: usize>(&self) -> [f64; N] {
        assert_eq!(self.len, N, "a row of {} numbers read as {N}", self.len);
        core::array::from_fn(|i| self.v[i])
    }
}

impl<const CAP: usize, const N: usize> From<[f64; N]> for Row<CAP> {
    fn from(a: [f64; N]) -> Self {
        Row::from_slice(&a)
    }
}

impl<const CAP: usize> core::ops::Deref for Row<CAP> {
    type Target = [f64];
    fn deref(&self) -> &[f64] {
        &self.v[..self.len]
    }
}

impl<const CAP: usize> core::ops::DerefMut for Row<CAP> {
    fn deref_mut(&mut self) -> &mut [f64] {
        &mut self.v[..self.len]
    }
}

impl<const CAP: usize, I: core::slice::SliceIndex<[f64]>> core::ops::Index<I> for Row<CAP> {
    type Output = I::Output;
    fn index(&self, i: I) -> &I::Output {
        &self.as_slice()[i]
    }
}

impl<const CAP: usize, I: core::slice::SliceIndex<[f64]>> core::ops::IndexMut<I> for Row<CAP> {
    fn index_mut(&mut self, i: I) -> &mut I::Output {
        &mut self.v[..self.len][i]
    }
}

impl<'a, const CAP: usize> IntoIterator for &'a Row<CAP> {
    type Item = &'a f64;
    type IntoIter = core::slice::Iter<'a, f64>;
    fn into_iter(self) -> Self::IntoIter {
        self.as_slice().iter()
    }
}

impl<const CAP: usize> PartialEq for Row<CAP> {
    fn eq(&self, other: &Self) -> bool {
        self.as_slice() == other.as_slice()
    }
}

impl<const CAP: usize> fmt::Debug for Row<CAP> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.as_slice().fmt(f)
    }
}

impl<const CAP: usize> Serialize for Row<CAP> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(self.as_slice())
    }
}

impl<'de, const CAP: usize> Deserialize<'de> for Row<CAP> {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visit<const CAP: usize>;
        impl<'de, const CAP: usize> serde::de::Visitor<'de> for Visit<CAP> {
            type Value = Row<CAP>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "an array of at most {CAP} numbers")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Row<CAP>, A::Error> {
                let mut r = Row { len: 0, v: [0.0; CAP] };
                while let Some(x) = seq.next_element::<f64>()? {
                    if r.len == CAP {
                        return Err(serde::de::Error::invalid_length(CAP + 1, &self));
                    }
                    r.v[r.len] = x;
                    r.len += 1;
                }
                Ok(r)
            }
        }
        d.deserialize_seq(Visit::<CAP>)
    }
}

/// A gait library file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GaitLibrary {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`VERSION`].
    pub version: u32,
    /// The robot the gaits are for.
    pub model: ModelIdentity,
    /// Program and options that produced the file.
    pub generator: String,
    /// The gaits, sorted by speed.
    pub gaits: Vec<Gait>,
    /// Speeds that were requested but not synthesized, with the reason.
    #[serde(default)]
    pub failures: Vec<Failure>,
}

/// A requested gait that could not be synthesized.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Failure {
    /// Requested speed, m/s.
    pub speed: f64,
    /// Solver status (e.g. Ipopt's return status name).
    pub status: String,
    /// Explanation.
    pub message: String,
}

/// The phase variable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseVariable {
    /// Always [`PHASE_DEFINITION`]: `theta(q) = x_hip - x_stance_foot`.
    pub definition: String,
    /// theta at the start of the step (just after impact), m.
    pub theta_minus: f64,
    /// theta at the end of the step (touchdown), m.
    pub theta_plus: f64,
}

impl PhaseVariable {
    /// `s(theta)`.
    pub fn normalise(&self, theta: f64) -> f64 {
        (theta - self.theta_minus) / (self.theta_plus - self.theta_minus)
    }
}

/// The sampled solution at the collocation times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Samples {
    /// Times from 0 to the step duration, s.
    pub t: Vec<f64>,
    /// States (q, qd).
    pub x: Vec<StateRow>,
    /// Generalized accelerations.
    pub qdd: Vec<CoordRow>,
    /// Joint torques, N m.
    pub tau: Vec<JointRow>,
    /// Contact forces (f_x0, f_z0, f_x1, f_z1), world, N.
    pub lambda: Vec<[f64; NLAMBDA]>,
}

/// Ipopt's statistics of one synthesis.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SolverStats {
    /// Return status name.
    pub status: String,
    /// Iterations.
    pub iterations: usize,
    /// Wall time of the solve, s.
    pub time_s: f64,
    /// "exact" or "limited-memory".
    pub hessian: String,
    /// Collocation scheme.
    pub scheme: String,
    /// Collocation intervals.
    pub intervals: usize,
    /// Largest constraint or bound violation of the solution.
    pub max_violation: f64,
}

/// The Poincare analysis of a gait under one controller.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Poincare {
    /// Controller description (e.g. "io-linearization kp=.. kd=..").
    pub controller: String,
    /// The fixed point: the state just before touchdown (stance foot at x = 0).
    pub fixed_point: StateRow,
    /// Eigenvalues (re, im) of the Jacobian of the Poincare map at the fixed point, by modulus,
    /// largest first.
    pub eigenvalues: Vec<[f64; 2]>,
    /// Largest modulus.
    pub max_abs_eigenvalue: f64,
    /// Whether every eigenvalue has modulus < 1.
    pub stable: bool,
    /// Residual |P(x*) - x*| of the fixed point.
    pub residual: f64,
}

/// Stability results of a gait.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stability {
    /// Under the HZD controller (input-output linearization with PD on the outputs).
    pub hzd: Poincare,
    /// Under joint-level PD tracking of the Bezier references ("HZD + PD").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_pd: Option<Poincare>,
    /// Eigenvalue of the restricted Poincare map of the zero dynamics.
    pub zero_dynamics_eigenvalue: f64,
}

/// One gait (see the module docs for the meaning of every field).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gait {
    /// Average forward speed, m/s.
    pub speed: f64,
    /// Step length, m.
    pub step_length: f64,
    /// Step duration, s.
    pub step_duration: f64,
    /// The leg in stance during the stored step.
    pub stance_leg: usize,
    /// The phase variable.
    pub phase: PhaseVariable,
    /// Bezier degree M.
    pub bezier_degree: usize,
    /// Names of the outputs (the actuated joints, model order).
    pub outputs: Vec<String>,
    /// Bezier coefficients, `alpha[output][i]`, `M + 1` each.
    pub alpha: Vec<Vec<f64>>,
    /// The sampled trajectory.
    pub samples: Samples,
    /// Impact impulse at touchdown (x, z), N s.
    pub impact_impulse: [f64; 2],
    /// Largest |torque| over the step, N m.
    pub peak_torque: f64,
    /// The torque limit the gait was synthesized with, N m.
    pub torque_limit: f64,
    /// Integral of |mechanical joint power| over the step / (m g step length).
    pub cost_of_transport: f64,
    /// Name of the cost that was minimised.
    pub objective: String,
    /// Its value.
    pub objective_value: f64,
    /// Solver statistics.
    pub solver: SolverStats,
    /// Poincare stability, if analysed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stability: Option<Stability>,
}

/// Why a gait library could not be loaded, saved or used.
#[derive(Clone, Debug, PartialEq)]
pub enum GaitError {
    /// Reading or writing the file failed.
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        message: String,
    },
    /// Not JSON, or not of this schema.
    Parse {
        /// The parser's message.
        message: String,
    },
    /// Another file format.
    Format {
        /// The `format` found.
        found: String,
    },
    /// Another version of this format.
    Version {
        /// The version found.
        found: u32,
    },
    /// The file was made for another robot (or other parameters of it).
    ModelMismatch {
        /// Identity in the file.
        file: ModelIdentity,
        /// Identity of the model given.
        model: ModelIdentity,
    },
    /// An array has the wrong length.
    Dimension {
        /// Where.
        path: String,
        /// What was expected.
        expected: String,
        /// What was found.
        found: usize,
    },
    /// A NaN, infinity or JSON null where a number belongs.
    NonFinite {
        /// Where.
        path: String,
    },
    /// Some other inconsistency.
    Invalid {
        /// What.
        message: String,
    },
    /// No gait for the requested speed.
    NoGait {
        /// The speed asked for.
        speed: f64,
        /// The speeds available.
        available: Vec<f64>,
    },
}

impl fmt::Display for GaitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GaitError::Io { path, message } => write!(f, "{}: {message}", path.display()),
            GaitError::Parse { message } => write!(f, "not a gait library: {message}"),
            GaitError::Format { found } => write!(f, "file format is '{found}', expected '{FORMAT}'"),
            GaitError::Version { found } => {
                write!(f, "gait library version {found} is not supported (this build reads version {VERSION})")
            }
            GaitError::ModelMismatch { file, model } => write!(
                f,
                "gait library is for model '{}' (hash {}), but the model in use is '{}' (hash {}); re-synthesize the gaits for this model",
                file.name, file.hash, model.name, model.hash
            ),
            GaitError::Dimension { path, expected, found } => {
                write!(f, "{path}: expected {expected} entries, found {found}")
            }
            GaitError::NonFinite { path } => write!(f, "{path}: not a finite number"),
            GaitError::Invalid { message } => write!(f, "invalid gait library: {message}"),
            GaitError::NoGait { speed, available } => {
                write!(f, "no gait for speed {speed} m/s (library covers {available:?})")
            }
        }
    }
}

impl std::error::Error for GaitError {}

/// The references of one instant (see [`Gait::reference`]), for a robot of `NQ` coordinates
/// (AMBER-3M's by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GaitReference<
    const NQ: usize = { crate::model::NQ },
    const NJ: usize = { crate::model::NJ },
    const NX: usize = { crate::model::NX },
    const NU: usize = { crate::model::NU },
> {
    /// State reference x_ref = (q, qd).
    pub x: [f64; NX],
    /// Input reference u_ref = (qdd_j, lambda_0, lambda_1) (eq. 15).
    pub u: [f64; NU],
    /// Full generalized acceleration (base from the samples, joints from the Bezier outputs).
    pub qdd: [f64; NQ],
    /// Joint torques (interpolated from the samples, legs relabelled).
    pub tau: [f64; NJ],
    /// World foot positions (x, z), per leg.
    pub feet_pos: [[f64; 2]; NFEET],
    /// World foot velocities.
    pub feet_vel: [[f64; 2]; NFEET],
    /// World foot accelerations.
    pub feet_acc: [[f64; 2]; NFEET],
    /// The leg in stance.
    pub stance_leg: usize,
    /// Phase s in [0, 1] within the current step.
    pub phase: f64,
    /// Index of the current step (0 for 0 <= t < step duration; negative before).
    pub step: i64,
    /// Time within the current step, s.
    pub time_in_step: f64,
}

impl Gait {
    /// The Bezier coefficients of output `j`.
    pub fn alpha(&self, j: usize) -> &[f64] {
        &self.alpha[j]
    }

    /// The number of actuated joints (outputs) `2 n` of the gait's robot.
    pub fn joints(&self) -> usize {
        self.outputs.len()
    }

    /// The number of generalized coordinates `d = 3 + 2 n` of the gait's robot.
    pub fn coordinates(&self) -> usize {
        NB + self.outputs.len()
    }

    /// Desired joint angles, and their derivatives with respect to s, at phase `s` (the two-joint
    /// class; see [`Gait::outputs_at_n`]).
    pub fn outputs_at(&self, s: f64) -> ([f64; NJ], [f64; NJ], [f64; NJ]) {
        self.outputs_at_n(s)
    }

    /// [`Gait::outputs_at`] for `NJ` joints (any leg length).
    ///
    /// # Panics
    /// If the gait does not have `NJ` outputs.
    pub fn outputs_at_n<const NJ: usize>(&self, s: f64) -> ([f64; NJ], [f64; NJ], [f64; NJ]) {
        assert_eq!(self.alpha.len(), NJ, "a gait of {} outputs read as {NJ}", self.alpha.len());
        let mut y = [0.0; NJ];
        let mut dy = [0.0; NJ];
        let mut ddy = [0.0; NJ];
        for j in 0..NJ {
            (y[j], dy[j], ddy[j]) = bezier::eval(&self.alpha[j], s);
        }
        (y, dy, ddy)
    }

    /// Index `k` of the sample interval `[t_k, t_k+1]` containing `tau` (clamped), and the local
    /// fraction.
    fn interval(&self, tau: f64) -> (usize, f64, f64) {
        let t = &self.samples.t;
        let n = t.len();
        let k = match t.binary_search_by(|v| v.total_cmp(&tau)) {
            Ok(i) => i.min(n - 2),
            Err(i) => i.saturating_sub(1).min(n - 2),
        };
        let h = t[k + 1] - t[k];
        (k, ((tau - t[k]) / h).clamp(0.0, 1.0), h)
    }

    /// The references at time `t` (s) with leg `stance_leg` in stance during the stored step at
    /// t = 0 (its stance foot at the origin); see [`Gait::reference_with`].
    pub fn reference(&self, model: &Model, t: f64) -> GaitReference {
        self.reference_with(model, t, self.stance_leg, 0.0)
    }

    /// The references at time `t` (s) over consecutive steps: step `k = floor(t / T)` has leg
    /// `first_stance_leg` in stance when k is even and the other leg when odd, and its stance foot
    /// at world x = `x_offset + k L`.
    ///
    /// # Panics
    /// If the gait is not of the two-joint class (see [`Gait::reference_with_n`]).
    pub fn reference_with(&self, model: &Model, t: f64, first_stance_leg: usize, x_offset: f64) -> GaitReference {
        self.reference_with_n(model, t, first_stance_leg, x_offset)
    }

    /// [`Gait::reference_with`] for a robot of `NQ` coordinates (any leg length).
    ///
    /// # Panics
    /// If the gait's robot has another number of coordinates, or the sizes disagree.
    pub fn reference_with_n<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize>(
        &self,
        model: &Model,
        t: f64,
        first_stance_leg: usize,
        x_offset: f64,
    ) -> GaitReference<NQ, NJ, NX, NU> {
        const { assert!(NJ + NB == NQ && NX == 2 * NQ && NU == NJ + NLAMBDA, "the sizes of one robot") };
        assert_eq!(self.coordinates(), NQ, "a gait of {} coordinates read as {NQ}", self.coordinates());
        let dur = self.step_duration;
        let step = (t / dur).floor() as i64;
        let tau = (t - step as f64 * dur).clamp(0.0, dur);
        let flip = (step.rem_euclid(2) == 1) ^ (first_stance_leg != self.stance_leg);
        let (k, r, h) = self.interval(tau);
        let sm = &self.samples;
        // Base: quintic Hermite on (q, qd, qdd), so that position, rate and acceleration are
        // consistent with each other and reproduce the samples.
        let (r2, r3, r4, r5) = (r * r, r * r * r, r * r * r * r, r * r * r * r * r);
        let hb = [
            1.0 - 10.0 * r3 + 15.0 * r4 - 6.0 * r5,
            r - 6.0 * r3 + 8.0 * r4 - 3.0 * r5,
            0.5 * r2 - 1.5 * r3 + 1.5 * r4 - 0.5 * r5,
            10.0 * r3 - 15.0 * r4 + 6.0 * r5,
            -4.0 * r3 + 7.0 * r4 - 3.0 * r5,
            0.5 * r3 - r4 + 0.5 * r5,
        ];
        let d1 = [
            -30.0 * r2 + 60.0 * r3 - 30.0 * r4,
            1.0 - 18.0 * r2 + 32.0 * r3 - 15.0 * r4,
            r - 4.5 * r2 + 6.0 * r3 - 2.5 * r4,
            30.0 * r2 - 60.0 * r3 + 30.0 * r4,
            -12.0 * r2 + 28.0 * r3 - 15.0 * r4,
            1.5 * r2 - 4.0 * r3 + 2.5 * r4,
        ];
        let d2 = [
            -60.0 * r + 180.0 * r2 - 120.0 * r3,
            -36.0 * r + 96.0 * r2 - 60.0 * r3,
            1.0 - 9.0 * r + 18.0 * r2 - 10.0 * r3,
            60.0 * r - 180.0 * r2 + 120.0 * r3,
            -24.0 * r + 84.0 * r2 - 60.0 * r3,
            3.0 * r - 12.0 * r2 + 10.0 * r3,
        ];
        let mut x = [0.0; NX];
        let mut qdd = [0.0; NQ];
        let (xa, xb) = (&sm.x[k], &sm.x[k + 1]);
        let (aa, ab) = (&sm.qdd[k], &sm.qdd[k + 1]);
        for i in 0..NB {
            // Coefficients on the basis: p0, h v0, h^2 a0, p1, h v1, h^2 a1.
            let c = [xa[i], h * xa[NQ + i], h * h * aa[i], xb[i], h * xb[NQ + i], h * h * ab[i]];
            let dot = |b: &[f64; 6]| b.iter().zip(&c).map(|(b, c)| b * c).sum::<f64>();
            x[i] = dot(&hb);
            x[NQ + i] = dot(&d1) / h;
            qdd[i] = dot(&d2) / (h * h);
        }
        // Joints from the virtual constraints; theta = base x (stance foot at the origin).
        let dth = self.phase.theta_plus - self.phase.theta_minus;
        let s = self.phase.normalise(x[0]);
        let (sd, sdd) = (x[NQ] / dth, qdd[0] / dth);
        let (y, dy, ddy) = self.outputs_at_n::<NJ>(s);
        for j in 0..NJ {
            x[NB + j] = y[j];
            x[NQ + NB + j] = dy[j] * sd;
            qdd[NB + j] = ddy[j] * sd * sd + dy[j] * sdd;
        }
        let mut lam = [0.0; NLAMBDA];
        for c in 0..NLAMBDA {
            lam[c] = (1.0 - r) * sm.lambda[k][c] + r * sm.lambda[k + 1][c];
        }
        let mut tau_j = [0.0; NJ];
        for j in 0..NJ {
            tau_j[j] = (1.0 - r) * sm.tau[k][j] + r * sm.tau[k + 1][j];
        }
        let mut stance = self.stance_leg;
        if flip {
            // The legs swapped: each leg's block of joints (n per leg) and the feet's forces.
            let n = NJ / 2;
            x = crate::impact::relabel(&x);
            for j in 0..n {
                qdd.swap(NB + j, NB + n + j);
                tau_j.swap(j, n + j);
            }
            lam.swap(0, 2);
            lam.swap(1, 3);
            stance = 1 - stance;
        }
        x[0] += x_offset + step as f64 * self.step_length;
        let mut u = [0.0; NU];
        u[..NJ].copy_from_slice(&qdd[NB..]);
        u[NJ..].copy_from_slice(&lam);
        // Feet from x_ref.
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        let kin = forward_kinematics(model, &q);
        let vel = forward_velocities(model, &kin, &qd);
        let acc = forward_accelerations(model, &kin, &vel, &qd, &qdd, [0.0; 3]);
        let feet_pos = core::array::from_fn(|f| foot_position(&kin, f));
        let feet_vel = core::array::from_fn(|f| foot_velocity(model, &kin, &vel, f));
        let feet_acc = core::array::from_fn(|f| foot_acceleration(model, &kin, &vel, &acc, f));
        GaitReference {
            x,
            u,
            qdd,
            tau: tau_j,
            feet_pos,
            feet_vel,
            feet_acc,
            stance_leg: stance,
            phase: s,
            step,
            time_in_step: tau,
        }
    }

    /// A gait between `a` (w = 0) and `b` (w = 1): every number blended linearly, the samples at
    /// equal normalised times (for speed changes between neighbouring gaits of a library; the
    /// blend is a reference, not a solution of the dynamics, and carries no stability result).
    pub fn blend(a: &Gait, b: &Gait, w: f64) -> Result<Gait, GaitError> {
        if a.bezier_degree != b.bezier_degree
            || a.samples.t.len() != b.samples.t.len()
            || a.stance_leg != b.stance_leg
            || a.joints() != b.joints()
        {
            return Err(GaitError::Invalid {
                message: "gaits to blend need the same Bezier degree, sample count, stance leg and joints".into(),
            });
        }
        let mix = |p: f64, q: f64| (1.0 - w) * p + w * q;
        let mix_arr = |p: &[f64], q: &[f64]| -> Vec<f64> { p.iter().zip(q).map(|(&p, &q)| mix(p, q)).collect() };
        fn fixed<const N: usize>(v: Vec<f64>) -> [f64; N] {
            core::array::from_fn(|i| v[i])
        }
        fn row<const CAP: usize>(v: Vec<f64>) -> Row<CAP> {
            Row::from_slice(&v)
        }
        let n = a.samples.t.len();
        let (ta, tb) = (a.step_duration, b.step_duration);
        let dur = mix(ta, tb);
        let samples = Samples {
            t: (0..n).map(|k| mix(a.samples.t[k] / ta, b.samples.t[k] / tb) * dur).collect(),
            x: (0..n).map(|k| row(mix_arr(&a.samples.x[k], &b.samples.x[k]))).collect(),
            qdd: (0..n).map(|k| row(mix_arr(&a.samples.qdd[k], &b.samples.qdd[k]))).collect(),
            tau: (0..n).map(|k| row(mix_arr(&a.samples.tau[k], &b.samples.tau[k]))).collect(),
            lambda: (0..n).map(|k| fixed(mix_arr(&a.samples.lambda[k], &b.samples.lambda[k]))).collect(),
        };
        Ok(Gait {
            speed: mix(a.speed, b.speed),
            step_length: mix(a.step_length, b.step_length),
            step_duration: dur,
            stance_leg: a.stance_leg,
            phase: PhaseVariable {
                definition: a.phase.definition.clone(),
                theta_minus: mix(a.phase.theta_minus, b.phase.theta_minus),
                theta_plus: mix(a.phase.theta_plus, b.phase.theta_plus),
            },
            bezier_degree: a.bezier_degree,
            outputs: a.outputs.clone(),
            alpha: a.alpha.iter().zip(&b.alpha).map(|(p, q)| mix_arr(p, q)).collect(),
            samples,
            impact_impulse: [
                mix(a.impact_impulse[0], b.impact_impulse[0]),
                mix(a.impact_impulse[1], b.impact_impulse[1]),
            ],
            peak_torque: mix(a.peak_torque, b.peak_torque),
            torque_limit: a.torque_limit.min(b.torque_limit),
            cost_of_transport: mix(a.cost_of_transport, b.cost_of_transport),
            objective: a.objective.clone(),
            objective_value: mix(a.objective_value, b.objective_value),
            solver: SolverStats { status: format!("blend of {} and {} m/s", a.speed, b.speed), ..a.solver.clone() },
            stability: None,
        })
    }

    /// Check dimensions, finiteness and consistency; `path` prefixes the error locations.
    pub fn validate(&self, path: &str) -> Result<(), GaitError> {
        let dim = |p: String, expected: String, found: usize| Err(GaitError::Dimension { path: p, expected, found });
        let finite = |p: String, v: f64| if v.is_finite() { Ok(()) } else { Err(GaitError::NonFinite { path: p }) };
        for (name, v) in [
            ("speed", self.speed),
            ("step_length", self.step_length),
            ("step_duration", self.step_duration),
            ("phase.theta_minus", self.phase.theta_minus),
            ("phase.theta_plus", self.phase.theta_plus),
            ("impact_impulse[0]", self.impact_impulse[0]),
            ("impact_impulse[1]", self.impact_impulse[1]),
            ("peak_torque", self.peak_torque),
            ("torque_limit", self.torque_limit),
            ("cost_of_transport", self.cost_of_transport),
            ("objective_value", self.objective_value),
            ("solver.time_s", self.solver.time_s),
        ] {
            finite(format!("{path}.{name}"), v)?;
        }
        // Physical ranges: a walking speed and step of this robot, angles within a turn.
        let range = |p: String, v: f64, lo: f64, hi: f64| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(GaitError::Invalid {
                    message: format!("{path}.{p} = {v:?} is outside the physical range [{lo:?}, {hi:?}]"),
                })
            }
        };
        range("speed".into(), self.speed, 0.0, MAX_SPEED)?;
        range("step_length".into(), self.step_length, -MAX_STEP_LENGTH, MAX_STEP_LENGTH)?;
        range("step_duration".into(), self.step_duration, 0.0, MAX_STEP_DURATION)?;
        if self.phase.definition != PHASE_DEFINITION {
            return Err(GaitError::Invalid {
                message: format!(
                    "{path}.phase.definition is '{}', expected '{PHASE_DEFINITION}'",
                    self.phase.definition
                ),
            });
        }
        if !(self.step_duration > 0.0) || !(self.phase.theta_plus > self.phase.theta_minus) || self.stance_leg > 1 {
            return Err(GaitError::Invalid {
                message: format!("{path}: needs step_duration > 0, theta_plus > theta_minus, stance_leg 0 or 1"),
            });
        }
        let nj = self.joints();
        if nj == 0 || !nj.is_multiple_of(NFEET) || nj > NFEET * MAX_JOINTS_PER_LEG {
            return Err(GaitError::Invalid {
                message: format!(
                    "{path}.outputs: {nj} joints; a biped has 1 to {MAX_JOINTS_PER_LEG} per leg, the same on both"
                ),
            });
        }
        if self.alpha.len() != nj {
            return dim(format!("{path}.alpha"), format!("{nj} (one per output)"), self.alpha.len());
        }
        if self.bezier_degree < 1 || self.bezier_degree > bezier::MAX_DEGREE {
            return Err(GaitError::Invalid {
                message: format!("{path}.bezier_degree {} unsupported", self.bezier_degree),
            });
        }
        for (j, a) in self.alpha.iter().enumerate() {
            if a.len() != self.bezier_degree + 1 {
                return dim(format!("{path}.alpha[{j}]"), format!("{} (degree + 1)", self.bezier_degree + 1), a.len());
            }
            for (i, &v) in a.iter().enumerate() {
                finite(format!("{path}.alpha[{j}][{i}]"), v)?;
                // The coefficients are joint angles (eq. 10's Bezier polynomial passes through
                // its first and last).
                range(format!("alpha[{j}][{i}]"), v, -std::f64::consts::TAU, std::f64::consts::TAU)?;
            }
        }
        let s = &self.samples;
        let n = s.t.len();
        if n < 2 {
            return dim(format!("{path}.samples.t"), "at least 2".into(), n);
        }
        for (name, len) in [("x", s.x.len()), ("qdd", s.qdd.len()), ("tau", s.tau.len()), ("lambda", s.lambda.len())] {
            if len != n {
                return dim(format!("{path}.samples.{name}"), format!("{n} (as samples.t)"), len);
            }
        }
        self.check_rows(path)?;
        for k in 0..n {
            finite(format!("{path}.samples.t[{k}]"), s.t[k])?;
            let rows: [(&str, &[f64]); 4] =
                [("x", &s.x[k]), ("qdd", &s.qdd[k]), ("tau", &s.tau[k]), ("lambda", &s.lambda[k])];
            for (name, row) in rows {
                for (i, &v) in row.iter().enumerate() {
                    finite(format!("{path}.samples.{name}[{k}][{i}]"), v)?;
                    range(format!("samples.{name}[{k}][{i}]"), v, -MAX_SAMPLE, MAX_SAMPLE)?;
                }
            }
        }
        if s.t[0].abs() > 1e-9 || (s.t[n - 1] - self.step_duration).abs() > 1e-6 * self.step_duration.max(1.0) {
            return Err(GaitError::Invalid { message: format!("{path}.samples.t must run from 0 to step_duration") });
        }
        if s.t.windows(2).any(|w| !(w[1] > w[0])) {
            return Err(GaitError::Invalid { message: format!("{path}.samples.t must be strictly increasing") });
        }
        if let Some(st) = &self.stability {
            let mut ps = vec![("hzd", &st.hzd)];
            if let Some(pd) = &st.joint_pd {
                ps.push(("joint_pd", pd));
            }
            for (name, p) in ps {
                for (i, &v) in p.fixed_point.iter().enumerate() {
                    finite(format!("{path}.stability.{name}.fixed_point[{i}]"), v)?;
                }
                for (i, e) in p.eigenvalues.iter().enumerate() {
                    finite(format!("{path}.stability.{name}.eigenvalues[{i}]"), e[0])?;
                    finite(format!("{path}.stability.{name}.eigenvalues[{i}]"), e[1])?;
                }
            }
        }
        Ok(())
    }
}

impl Gait {
    /// Every row has the length that the gait's joint count (`outputs`) gives: states `2 d`,
    /// accelerations `d`, torques `2 n` (d = 3 + 2 n), fixed points `2 d`.
    fn check_rows(&self, path: &str) -> Result<(), GaitError> {
        let (nq, nj) = (self.coordinates(), self.joints());
        let s = &self.samples;
        let rows: [(&str, usize, Vec<usize>); 3] = [
            ("x", 2 * nq, s.x.iter().map(|r| r.len()).collect()),
            ("qdd", nq, s.qdd.iter().map(|r| r.len()).collect()),
            ("tau", nj, s.tau.iter().map(|r| r.len()).collect()),
        ];
        for (name, want, lens) in rows {
            if let Some((k, &len)) = lens.iter().enumerate().find(|(_, &l)| l != want) {
                return Err(GaitError::Dimension {
                    path: format!("{path}.samples.{name}[{k}]"),
                    expected: format!("{want} (for {nj} joints)"),
                    found: len,
                });
            }
        }
        if let Some(st) = &self.stability {
            for (name, p) in [("hzd", Some(&st.hzd)), ("joint_pd", st.joint_pd.as_ref())] {
                if let Some(p) = p.filter(|p| p.fixed_point.len() != 2 * nq) {
                    return Err(GaitError::Dimension {
                        path: format!("{path}.stability.{name}.fixed_point"),
                        expected: format!("{} (for {nj} joints)", 2 * nq),
                        found: p.fixed_point.len(),
                    });
                }
            }
        }
        Ok(())
    }
}

/// Find the first JSON null (how serde_json writes NaN and infinities) under `v`.
fn find_null(v: &serde_json::Value, path: &mut String) -> bool {
    match v {
        serde_json::Value::Null => true,
        serde_json::Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                if find_null(e, path) {
                    return true;
                }
                path.truncate(len);
            }
            false
        }
        serde_json::Value::Object(o) => {
            for (k, e) in o {
                let len = path.len();
                path.push('.');
                path.push_str(k);
                if find_null(e, path) {
                    return true;
                }
                path.truncate(len);
            }
            false
        }
        _ => false,
    }
}

impl GaitLibrary {
    /// An empty library for `model`.
    pub fn new(model: &Model, generator: impl Into<String>) -> Self {
        GaitLibrary {
            format: FORMAT.into(),
            version: VERSION,
            model: model.identity(),
            generator: generator.into(),
            gaits: Vec::new(),
            failures: Vec::new(),
        }
    }

    /// Parse and validate library text for `model` (see [`GaitLibrary::load`]).
    pub fn from_json_str(text: &str, model: &Model) -> Result<Self, GaitError> {
        Self::parse(text, model, false)
    }

    fn parse(text: &str, model: &Model, allow_empty: bool) -> Result<Self, GaitError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| GaitError::Parse { message: e.to_string() })?;
        // Identify the format before anything else, so another file says so.
        match v.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT) => {}
            Some(other) => return Err(GaitError::Format { found: other.to_string() }),
            None => return Err(GaitError::Format { found: "(missing)".into() }),
        }
        match v.get("version").and_then(|f| f.as_u64()) {
            Some(ver) if ver == u64::from(VERSION) => {}
            Some(ver) => return Err(GaitError::Version { found: ver.min(u64::from(u32::MAX)) as u32 }),
            None => return Err(GaitError::Parse { message: "missing or non-integer 'version'".into() }),
        }
        let mut path = String::from("library");
        if find_null(&v, &mut path) {
            return Err(GaitError::NonFinite { path });
        }
        let lib: GaitLibrary = serde_json::from_value(v).map_err(|e| {
            let msg = e.to_string();
            // serde's array-length errors name the expected size.
            GaitError::Parse { message: msg }
        })?;
        // A row of the wrong length is not of this schema (the joint count fixes every row).
        for (i, g) in lib.gaits.iter().enumerate() {
            g.check_rows(&format!("gaits[{i}]")).map_err(|e| GaitError::Parse { message: e.to_string() })?;
        }
        lib.validate_with(model, allow_empty)?;
        Ok(lib)
    }

    /// Load a library file and check it against `model`: rejects another format or version, wrong
    /// dimensions, non-finite numbers and a model-hash mismatch, with a [`GaitError`] that names
    /// the problem.
    pub fn load(path: impl AsRef<Path>, model: &Model) -> Result<Self, GaitError> {
        Self::load_with(path, model, false)
    }

    /// [`GaitLibrary::load`]; `allow_empty`: accept a library without gaits (the output of a
    /// synthesis worker whose every speed failed: its failures).
    pub fn load_with(path: impl AsRef<Path>, model: &Model, allow_empty: bool) -> Result<Self, GaitError> {
        let p = path.as_ref();
        let text = crate::files::read_text(p, crate::files::MAX_LIBRARY_BYTES, "gait library")
            .map_err(|message| GaitError::Io { path: p.to_path_buf(), message })?;
        Self::parse(&text, model, allow_empty)
    }

    /// Validate against `model`: format, version, model identity, every gait, at least one
    /// gait, at most [`MAX_GAITS`], no speed twice.
    pub fn validate(&self, model: &Model) -> Result<(), GaitError> {
        self.validate_with(model, false)
    }

    fn validate_with(&self, model: &Model, allow_empty: bool) -> Result<(), GaitError> {
        if self.format != FORMAT {
            return Err(GaitError::Format { found: self.format.clone() });
        }
        if self.version != VERSION {
            return Err(GaitError::Version { found: self.version });
        }
        let id = model.identity();
        if self.model != id {
            return Err(GaitError::ModelMismatch { file: self.model.clone(), model: id });
        }
        if self.gaits.is_empty() && !allow_empty {
            return Err(GaitError::Invalid { message: "the library has no gaits (it needs at least one)".into() });
        }
        if self.gaits.len() > MAX_GAITS {
            return Err(GaitError::Invalid {
                message: format!("the library has {} gaits, more than the limit of {MAX_GAITS}", self.gaits.len()),
            });
        }
        for (i, g) in self.gaits.iter().enumerate() {
            g.validate(&format!("gaits[{i}]"))?;
            if g.joints() != model.nj() {
                return Err(GaitError::Dimension {
                    path: format!("gaits[{i}].outputs"),
                    expected: format!("{} (the joints of model '{}')", model.nj(), model.name),
                    found: g.joints(),
                });
            }
        }
        let mut speeds: Vec<(f64, usize)> = self.gaits.iter().enumerate().map(|(i, g)| (g.speed, i)).collect();
        speeds.sort_by(|a, b| a.0.total_cmp(&b.0));
        if let Some(w) = speeds.windows(2).find(|w| (w[1].0 - w[0].0).abs() < SPEED_RESOLUTION) {
            return Err(GaitError::Invalid {
                message: format!(
                    "gaits[{}] and gaits[{}] have the same speed {} m/s (speeds must differ by at least {SPEED_RESOLUTION} m/s)",
                    w[0].1, w[1].1, w[0].0
                ),
            });
        }
        Ok(())
    }

    /// The JSON text (validated first; never writes a non-finite number).
    pub fn to_json_string(&self, model: &Model) -> Result<String, GaitError> {
        self.validate(model)?;
        serde_json::to_string_pretty(self).map_err(|e| GaitError::Parse { message: e.to_string() })
    }

    /// Write the library atomically ([`crate::files::write_atomic`]: a temporary file in the
    /// same directory, flushed, renamed over `path`; only a regular file is ever replaced), so
    /// an interrupted run never leaves a half-written file.
    pub fn save(&self, path: impl AsRef<Path>, model: &Model) -> Result<(), GaitError> {
        self.save_with(path, model, false)
    }

    /// [`GaitLibrary::save`]; `allow_empty` as in [`GaitLibrary::load_with`].
    pub fn save_with(&self, path: impl AsRef<Path>, model: &Model, allow_empty: bool) -> Result<(), GaitError> {
        let p = path.as_ref();
        self.validate_with(model, allow_empty)?;
        let json = serde_json::to_string_pretty(self).map_err(|e| GaitError::Parse { message: e.to_string() })?;
        let text = json + "\n";
        crate::files::write_atomic(p, text.as_bytes())
            .map_err(|message| GaitError::Io { path: p.to_path_buf(), message })
    }

    /// The speeds available, ascending.
    pub fn speeds(&self) -> Vec<f64> {
        let mut v: Vec<f64> = self.gaits.iter().map(|g| g.speed).collect();
        v.sort_by(f64::total_cmp);
        v
    }

    /// The gait of the speed nearest to `v`.
    pub fn nearest(&self, v: f64) -> Option<&Gait> {
        self.gaits.iter().min_by(|a, b| (a.speed - v).abs().total_cmp(&(b.speed - v).abs()))
    }

    /// The gait for speed `v`: a stored gait if one is within 1e-6 m/s, otherwise the blend of the
    /// two neighbouring gaits ([`Gait::blend`]); an error outside the library's range.
    pub fn gait_for_speed(&self, v: f64) -> Result<Gait, GaitError> {
        let no = || GaitError::NoGait { speed: v, available: self.speeds() };
        if let Some(g) = self.nearest(v) {
            if (g.speed - v).abs() < 1e-6 {
                return Ok(g.clone());
            }
        }
        let below = self.gaits.iter().filter(|g| g.speed < v).max_by(|a, b| a.speed.total_cmp(&b.speed));
        let above = self.gaits.iter().filter(|g| g.speed > v).min_by(|a, b| a.speed.total_cmp(&b.speed));
        match (below, above) {
            (Some(a), Some(b)) => Gait::blend(a, b, (v - a.speed) / (b.speed - a.speed)),
            _ => Err(no()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::NX;

    /// A row writes as the array of its numbers would (so the files of the two-joint class are
    /// unchanged), reads back, and refuses more numbers than it holds.
    #[test]
    fn rows_read_and_write_as_arrays() {
        let a: [f64; NX] = core::array::from_fn(|i| (i as f64 - 6.5) * 0.37e-3);
        let r = StateRow::from(a);
        assert_eq!(serde_json::to_string_pretty(&r).unwrap(), serde_json::to_string_pretty(&a).unwrap());
        assert_eq!(serde_json::to_string(&r).unwrap(), serde_json::to_string(&a).unwrap());
        let back: StateRow = serde_json::from_str(&serde_json::to_string(&a).unwrap()).unwrap();
        assert_eq!(back, r);
        assert_eq!(back.to_array::<NX>(), a);
        assert_eq!((back.len(), back[3], back.iter().count()), (NX, a[3], NX));
        let long = vec![0.5; 2 * MAX_NQ + 1];
        assert!(serde_json::from_str::<StateRow>(&serde_json::to_string(&long).unwrap()).is_err());
        let short: CoordRow = serde_json::from_str("[1.0, 2.5]").unwrap();
        assert_eq!(short.as_slice(), &[1.0, 2.5]);
    }
}
