//! The transcription: collocation scheme, variable layout and the options of the gait NLP.

use models::NB;

use crate::constraints::nz;

/// Direct-collocation scheme.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scheme {
    /// Hermite-Simpson (separated form): knot and midpoint of every interval are collocation
    /// points, `2 N + 1` points in all (default).
    HermiteSimpson,
    /// Trapezoidal: the `N + 1` knots.
    Trapezoidal,
}

impl Scheme {
    /// Name used in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Scheme::HermiteSimpson => "hermite-simpson",
            Scheme::Trapezoidal => "trapezoidal",
        }
    }
}

/// The cost of the gait NLP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cost {
    /// Integral of the squared joint torques over the step, N^2 m^2 s (default).
    SquaredTorque,
    /// Cost of transport: integral of the absolute mechanical joint power over the step divided by
    /// `m g` times the step length (smoothed absolute value).
    CostOfTransport,
}

impl Cost {
    /// Name used in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Cost::SquaredTorque => "integral-squared-torque",
            Cost::CostOfTransport => "cost-of-transport",
        }
    }
}

/// Options of one gait synthesis (every field has a documented default, [`GaitOptions::new`]).
#[derive(Clone, Debug, PartialEq)]
pub struct GaitOptions {
    /// Average forward speed, m/s (step length / step duration).
    pub speed: f64,
    /// Number of collocation intervals N (default 20).
    pub intervals: usize,
    /// Degree of the Bezier virtual constraints (default 5, at most [`MAX_NLP_DEGREE`]).
    pub degree: usize,
    /// Collocation scheme (default Hermite-Simpson).
    pub scheme: Scheme,
    /// Minimum swing-foot height at mid-step, m (default 0.05).
    pub clearance: f64,
    /// Friction coefficient (default 0.6).
    pub mu: f64,
    /// Minimum stance normal force during the step, N (default 20 N, about 10 % of the weight).
    pub normal_force_margin: f64,
    /// Minimum normal impulse of the impact, N s (default 0.01).
    pub impulse_margin: f64,
    /// Minimum upward velocity of the trailing foot just after impact, m/s (default 0.01).
    pub liftoff_velocity: f64,
    /// Minimum downward velocity of the swing foot at touchdown, m/s (default 0.01).
    pub touchdown_velocity: f64,
    /// Torso pitch bounds, rad (default -0.3..0.3).
    pub pitch_bounds: (f64, f64),
    /// Torque limit override, N m (default: the model's limits).
    pub torque_limit: Option<f64>,
    /// Cost (default squared torque).
    pub cost: Cost,
    /// Longest step duration, s (default none; the squared-torque cost prefers long slow steps,
    /// 0.67 s at 0.5 m/s, and a shorter step makes a gait that the MPC recovers from pushes with
    /// more easily, see `amber eval push`).
    pub max_step_duration: Option<f64>,
}

/// Largest Bezier degree the NLP supports (the local AD blocks are sized for it).
pub const MAX_NLP_DEGREE: usize = 9;

/// Most collocation intervals of one gait NLP (its size, and memory, grow with them; 20 is the
/// default and 100 takes minutes).
pub const MAX_INTERVALS: usize = 200;

impl GaitOptions {
    /// Defaults at speed `speed`.
    pub fn new(speed: f64) -> Self {
        GaitOptions {
            speed,
            intervals: 20,
            degree: 5,
            scheme: Scheme::HermiteSimpson,
            clearance: 0.05,
            mu: 0.6,
            normal_force_margin: 20.0,
            impulse_margin: 0.01,
            liftoff_velocity: 0.01,
            touchdown_velocity: 0.01,
            pitch_bounds: (-0.3, 0.3),
            torque_limit: None,
            cost: Cost::SquaredTorque,
            max_step_duration: None,
        }
    }

    /// Check the options: a message naming the first one that cannot work (or is beyond its
    /// limit: at most [`MAX_INTERVALS`] intervals, speeds up to `models::gait::MAX_SPEED`).
    pub fn validate(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64, ok: bool, want: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be {want}"))
            }
        };
        let max_speed = models::gait::MAX_SPEED;
        finite("speed", self.speed, self.speed > 0.0 && self.speed <= max_speed, &format!("in (0, {max_speed}] m/s"))?;
        if self.intervals > MAX_INTERVALS {
            return Err(format!("{} collocation intervals: the limit is {MAX_INTERVALS}", self.intervals));
        }
        if !(2..=MAX_NLP_DEGREE).contains(&self.degree) {
            return Err(format!("Bezier degree {}: must be 2..={MAX_NLP_DEGREE}", self.degree));
        }
        let points = Layout::points_of(self.scheme, self.intervals);
        if self.intervals < 2 || points < self.degree + 1 {
            return Err(format!(
                "{} collocation intervals: need at least 2, and at least {} collocation points for a degree-{} Bezier fit ({} has {points})",
                self.intervals,
                self.degree + 1,
                self.degree,
                self.scheme.name()
            ));
        }
        finite("clearance", self.clearance, (0.0..=0.5).contains(&self.clearance), "in [0, 0.5] m")?;
        finite("mu", self.mu, self.mu > 0.0, "> 0")?;
        finite("normal force margin", self.normal_force_margin, self.normal_force_margin >= 0.0, ">= 0 N")?;
        let (lo, hi) = self.pitch_bounds;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(format!("pitch bounds ({lo}, {hi}): need finite lo < hi"));
        }
        if let Some(t) = self.torque_limit {
            finite("torque limit", t, t > 0.0 && t <= 1e4, "in (0, 10^4] N m")?;
        }
        if let Some(t) = self.max_step_duration {
            let most = models::gait::MAX_STEP_DURATION;
            finite("max step duration", t, t > 0.0 && t <= most, &format!("in (0, {most}] s"))?;
        }
        Ok(())
    }
}

/// Where every decision variable lives, for a robot of `nq` coordinates: the point blocks `[q,
/// qd, qdd, tau, lambda]` ([`crate::constraints::nz`]) of every collocation point, then one
/// parameter block `[T, theta_minus, theta_plus, alpha]` shared by all points (`alpha`: `M + 1`
/// Bezier coefficients for each of the `nq - 3` joints).
///
/// (Earlier versions gave every knot its own copy of the parameters, chained by equality
/// constraints, to keep the KKT matrix banded. Measured with MUMPS and the settings of
/// [`crate::library::default_settings`]: the shared block is faster, the KKT system at N = 20
/// 1243 + 1134 rows and columns instead of 1783 + 1674, the 10 speeds 0.1..1.0 m/s from the
/// default guess in 2.5 s instead of 3.2 s CPU, 302 iterations in all against 290.)
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// Generalized coordinates of the robot, `3 + 2 n` (n joints per leg).
    pub nq: usize,
    /// Scheme.
    pub scheme: Scheme,
    /// Intervals N.
    pub intervals: usize,
    /// Collocation points (2 N + 1 or N + 1).
    pub points: usize,
    /// Bezier degree.
    pub degree: usize,
}

impl Layout {
    /// The layout for a robot of `nq` coordinates, a scheme, N and degree.
    pub fn new(nq: usize, scheme: Scheme, intervals: usize, degree: usize) -> Self {
        Layout { nq, scheme, intervals, points: Self::points_of(scheme, intervals), degree }
    }
    /// Collocation points of a scheme with N intervals.
    pub fn points_of(scheme: Scheme, intervals: usize) -> usize {
        match scheme {
            Scheme::HermiteSimpson => 2 * intervals + 1,
            Scheme::Trapezoidal => intervals + 1,
        }
    }
    /// Actuated joints (outputs), `nq - 3`.
    pub fn nj(&self) -> usize {
        self.nq - NB
    }
    /// Size of a point block.
    pub fn nz(&self) -> usize {
        nz(self.nq)
    }
    /// Offset of point `k`'s block `[q, qd, qdd, tau, lambda]`.
    pub fn z(&self, k: usize) -> usize {
        k * self.nz()
    }
    /// Number of knots (mesh points): N + 1.
    pub fn knots(&self) -> usize {
        self.intervals + 1
    }
    /// Size of the parameter block `[T, theta_minus, theta_plus, alpha]`.
    pub fn param_len(&self) -> usize {
        3 + self.nj() * (self.degree + 1)
    }
    /// Offset of the parameter block.
    pub fn params(&self) -> usize {
        self.points * self.nz()
    }
    /// Index of the step duration T.
    pub fn t(&self) -> usize {
        self.params()
    }
    /// Index of theta_minus (theta_plus follows).
    pub fn theta(&self) -> usize {
        self.params() + 1
    }
    /// Index of Bezier coefficient `i` of output `j`.
    pub fn alpha(&self, j: usize, i: usize) -> usize {
        self.params() + 3 + j * (self.degree + 1) + i
    }
    /// Number of variables.
    pub fn n(&self) -> usize {
        self.params() + self.param_len()
    }
    /// Normalised time of point `k` in [0, 1].
    pub fn tau(&self, k: usize) -> f64 {
        k as f64 / (self.points - 1) as f64
    }
    /// Quadrature weights (times T) of every point: Simpson for Hermite-Simpson, trapezoid otherwise.
    pub fn weights(&self) -> Vec<f64> {
        let n = self.intervals as f64;
        let mut w = vec![0.0; self.points];
        match self.scheme {
            Scheme::HermiteSimpson => {
                for i in 0..self.intervals {
                    w[2 * i] += 1.0 / (6.0 * n);
                    w[2 * i + 1] += 4.0 / (6.0 * n);
                    w[2 * i + 2] += 1.0 / (6.0 * n);
                }
            }
            Scheme::Trapezoidal => {
                for i in 0..self.intervals {
                    w[i] += 0.5 / n;
                    w[i + 1] += 0.5 / n;
                }
            }
        }
        w
    }
    /// The point at mid-step (where the clearance applies).
    pub fn mid(&self) -> usize {
        (self.points - 1) / 2
    }
}
