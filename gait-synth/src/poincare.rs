//! Poincare stability of HZD gaits: closed-loop hybrid simulation of the full-order model.
//!
//! - Continuous phase: single support, the stance foot pinned by the holonomic constraint
//!   (eqs. 2-3 solved together for `qdd` and the contact force), under one of two controllers:
//!   [`Controller::IoLinearization`] (the HZD controller: input-output linearization of the outputs
//!   `y = q_j - B_j(s(q))` with PD on `y`, `ydd = -kp y - kd yd`) or [`Controller::JointPd`] (the
//!   paper's "HZD + PD": the gait's feed-forward torque at the current phase plus joint PD on the
//!   Bezier references).
//! - Integration by classical RK4 at a fixed step; the touchdown (swing-foot height crossing zero
//!   in the second half of the step) is located by regula falsi (Illinois) on the length of the
//!   last RK4 step, to |height| < 1e-12 m, not by step-size luck.
//! - Discrete phase: the impact map of eqs. 6-8 at the swing foot, relabelling of the legs, and a
//!   shift of x putting the new stance foot at the origin.
//! - Poincare map on the touchdown section in the coordinates `r = (pitch, q_j, pitch rate, qd_j)`
//!   (`2 (d - 2)`: 10 for d = 7 coordinates) of a pre-impact state with the stance foot at the
//!   origin and at rest; the fixed point by Newton's method with a finite-difference Jacobian;
//!   eigenvalues of the Jacobian at the fixed point (nalgebra). As the map takes every state to the
//!   section, one eigenvalue is structurally ~0; the others are those of the map restricted to the
//!   section. Stable iff all have modulus < 1.
//! - Any leg length: [`HybridSystem`] is generic over the coordinate count (and the joint, state
//!   and KKT sizes that follow from it), [`analyse_gait`] turns a model's size into them
//!   ([`models::with_nq!`]); its defaults, and the array forms of the section coordinates
//!   ([`HybridSystem::coords_of`], [`HybridSystem::state_of`], [`HybridSystem::map`]), are the
//!   two-joint class's.
//! - The restricted Poincare map of the zero dynamics: on the zero-dynamics surface the
//!   pre-impact configuration is fixed and only the rate `theta_dot` varies; its eigenvalue is
//!   `d theta_dot_next / d theta_dot` at the fixed point.

use models::dynamics::{crba, rnea_with};
use models::gait::StateRow;
use models::gait::{Gait, Poincare, Stability};
use models::impact::impact_map;
use models::kinematics::{
    foot_acceleration, foot_jacobian, forward_accelerations, forward_kinematics, forward_velocities, Kinematics,
    Velocities,
};
use models::{bezier, linalg, with_nq, Model, NB};
use nalgebra::DMatrix;

use crate::constraints::{STANCE, SWING};

/// The feedback law of the continuous phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Controller {
    /// Input-output linearization with PD on the output errors (the HZD controller).
    IoLinearization {
        /// Proportional gain, 1/s^2.
        kp: f64,
        /// Derivative gain, 1/s.
        kd: f64,
    },
    /// Feed-forward torque of the gait at the current phase plus joint PD on the Bezier references.
    JointPd {
        /// Proportional gain, N m / rad.
        kp: f64,
        /// Derivative gain, N m s / rad.
        kd: f64,
    },
}

impl Controller {
    /// The default HZD controller: kp = 400, kd = 40 (critically damped, 20 rad/s).
    pub const HZD: Controller = Controller::IoLinearization { kp: 400.0, kd: 40.0 };
    /// The default joint PD: kp = 300 N m/rad, kd = 20 N m s/rad.
    pub const PD: Controller = Controller::JointPd { kp: 300.0, kd: 20.0 };

    /// The joint PD of `model`: [`Controller::PD`]'s gains scaled by its joint-space inertia
    /// ([`models::robot_settings`]; exactly [`Controller::PD`] for AMBER-3M).
    pub fn pd_for(model: &Model) -> Controller {
        let [kp, kd] = models::robot_settings::RobotSettings::for_model(model).poincare_pd;
        Controller::JointPd { kp, kd }
    }

    /// Description for files and tables.
    pub fn describe(&self) -> String {
        match self {
            Controller::IoLinearization { kp, kd } => format!("io-linearization kp={kp} kd={kd}"),
            Controller::JointPd { kp, kd } => format!("joint-pd+feedforward kp={kp} kd={kd}"),
        }
    }
}

/// Why a simulated step failed.
#[derive(Clone, Debug, PartialEq)]
pub enum SimError {
    /// The constrained dynamics or the impact map were singular, or a number was not finite.
    Singular,
    /// No touchdown within the time limit.
    NoTouchdown,
    /// The hip went below 0.3 m (a fall).
    Fell,
    /// Newton's method for the fixed point did not converge.
    NoFixedPoint {
        /// Final residual.
        residual: f64,
    },
    /// The gait was made for a robot of another joint count.
    WrongJoints {
        /// The gait's joints.
        gait: usize,
        /// The model's.
        model: usize,
    },
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::Singular => f.write_str("singular dynamics or non-finite state"),
            SimError::NoTouchdown => f.write_str("no touchdown within three step durations"),
            SimError::Fell => f.write_str("the robot fell (hip below 0.3 m)"),
            SimError::NoFixedPoint { residual } => write!(f, "no fixed point (Newton residual {residual:.2e})"),
            SimError::WrongJoints { gait, model } => {
                write!(f, "the gait has {gait} joints, the model {model}: a gait of another robot")
            }
        }
    }
}

impl std::error::Error for SimError {}

/// The constrained single-support dynamics at one state: `D qdd + h = B tau + J^T lambda`,
/// `J qdd + Jdot qd = 0`, factored (`NK = NQ + 2` rows: `qdd` and the stance force).
struct Dynamics<const NQ: usize, const NJ: usize, const NK: usize> {
    lu: linalg::Lu<f64, NK>,
    h: [f64; NQ],
    jdqd: [f64; 2],
    /// The kinematics and velocities at the state (for the outputs).
    kin: Kinematics<f64, NQ>,
    vel: Velocities<f64, NQ>,
}

impl<const NQ: usize, const NJ: usize, const NK: usize> Dynamics<NQ, NJ, NK> {
    /// `qdd` and the stance force for torques `tau`.
    fn solve(&self, tau: &[f64; NJ]) -> ([f64; NQ], [f64; 2]) {
        let mut b = [0.0; NK];
        for r in 0..NQ {
            b[r] = -self.h[r] + if r >= NB { tau[r - NB] } else { 0.0 };
        }
        b[NQ] = -self.jdqd[0];
        b[NQ + 1] = -self.jdqd[1];
        let s = self.lu.solve(b);
        (core::array::from_fn(|i| s[i]), [s[NQ], s[NQ + 1]])
    }
}

/// The hybrid closed-loop system of one gait, for a robot of `NQ` coordinates (`NJ = NQ - 3`
/// joints, states of `NX = 2 NQ`, the constrained dynamics of `NK = NQ + 2` rows; checked at
/// compile time). The defaults are the two-joint class's.
pub struct HybridSystem<'a, const NQ: usize = 7, const NJ: usize = 4, const NX: usize = 14, const NK: usize = 9> {
    model: &'a Model,
    alpha: Vec<Vec<f64>>,
    theta_minus: f64,
    theta_plus: f64,
    /// Feed-forward torque samples against the phase.
    ff: Vec<(f64, [f64; NJ])>,
    step_duration: f64,
    /// Controller.
    pub controller: Controller,
    /// RK4 step, s (default 1 ms).
    pub dt: f64,
}

/// One simulated step (states of `NX` numbers).
#[derive(Clone, Debug)]
pub struct StepResult<const NX: usize = 14> {
    /// State just before touchdown.
    pub x_minus: [f64; NX],
    /// State just after impact, relabelled, stance foot at the origin.
    pub x_plus_next: [f64; NX],
    /// Duration of the step, s.
    pub duration: f64,
    /// Step length (swing-foot x at touchdown), m.
    pub step_length: f64,
    /// Largest |torque| during the step, N m.
    pub peak_torque: f64,
}

fn theta_of<const NQ: usize>(model: &Model, q: &[f64; NQ]) -> f64 {
    -forward_kinematics(model, q).feet[STANCE][0]
}

/// The section coordinates `r = (pitch, q_j, pitch rate, qd_j)` of a state `x = (q, qd)` of any
/// leg length.
pub fn section_coords(x: &[f64]) -> Vec<f64> {
    let nq = x.len() / 2;
    x[2..nq].iter().chain(&x[nq + 2..]).copied().collect()
}

impl<'a> HybridSystem<'a> {
    /// The closed loop of `gait` under `controller` (the two-joint class; [`HybridSystem::of`]
    /// for any leg length).
    pub fn new(model: &'a Model, gait: &Gait, controller: Controller) -> Self {
        Self::of(model, gait, controller)
    }

    /// Section coordinates of a state (see [`section_coords`]).
    ///
    /// # Panics
    /// If `x` is not a state of the two-joint class.
    pub fn coords_of(x: &[f64]) -> [f64; 10] {
        assert_eq!(x.len(), models::NX, "a state of {} numbers as one of the two-joint class", x.len());
        let r = section_coords(x);
        core::array::from_fn(|i| r[i])
    }

    /// The full pre-impact state of section coordinates `r` (see [`HybridSystem::section_state`]).
    pub fn state_of(&self, r: &[f64; 10]) -> [f64; models::NX] {
        self.section_state(r)
    }

    /// The Poincare map in section coordinates.
    pub fn map(&self, r: &[f64; 10]) -> Result<[f64; 10], SimError> {
        let p = self.section_map(r)?;
        Ok(core::array::from_fn(|i| p[i]))
    }
}

impl<'a, const NQ: usize, const NJ: usize, const NX: usize, const NK: usize> HybridSystem<'a, NQ, NJ, NX, NK> {
    /// The closed loop of `gait` under `controller`.
    ///
    /// # Panics
    /// If the model or the gait do not have `NQ` coordinates.
    pub fn of(model: &'a Model, gait: &Gait, controller: Controller) -> Self {
        const { assert!(NQ == NB + NJ && NX == 2 * NQ && NK == NQ + 2) };
        assert!(model.nq() == NQ && gait.coordinates() == NQ, "a system of {NQ} coordinates");
        let ff = gait
            .samples
            .x
            .iter()
            .zip(&gait.samples.tau)
            .map(|(x, t)| {
                let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
                (gait.phase.normalise(theta_of(model, &q)), t.to_array())
            })
            .collect();
        HybridSystem {
            model,
            alpha: gait.alpha.clone(),
            theta_minus: gait.phase.theta_minus,
            theta_plus: gait.phase.theta_plus,
            ff,
            step_duration: gait.step_duration,
            controller,
            dt: 1e-3,
        }
    }

    fn feedforward(&self, s: f64) -> [f64; NJ] {
        let ff = &self.ff;
        let k = ff.partition_point(|p| p.0 < s).clamp(1, ff.len() - 1);
        let (a, b) = (&ff[k - 1], &ff[k]);
        let w = ((s - a.0) / (b.0 - a.0)).clamp(0.0, 1.0);
        core::array::from_fn(|j| (1.0 - w) * a.1[j] + w * b.1[j])
    }

    /// The constrained single-support dynamics at `(q, qd)`, factored once for any torque.
    fn dynamics(&self, q: &[f64; NQ], qd: &[f64; NQ]) -> Option<Dynamics<NQ, NJ, NK>> {
        let m = self.model;
        let kin = forward_kinematics(m, q);
        let d = crba(m, &kin);
        let h = rnea_with(m, &kin, qd, &[0.0; NQ], true);
        let j = foot_jacobian(m, &kin, STANCE);
        let vel = forward_velocities(m, &kin, qd);
        let acc = forward_accelerations(m, &kin, &vel, qd, &[0.0; NQ], [0.0; 3]);
        let jdqd = foot_acceleration(m, &kin, &vel, &acc, STANCE);
        let mut a = [[0.0; NK]; NK];
        for r in 0..NQ {
            a[r][..NQ].copy_from_slice(&d[r]);
            a[r][NQ] = -j[0][r];
            a[r][NQ + 1] = -j[1][r];
            a[NQ][r] = j[0][r];
            a[NQ + 1][r] = j[1][r];
        }
        Some(Dynamics { lu: linalg::Lu::factor(a)?, h, jdqd, kin, vel })
    }

    /// Outputs y, their rates and the phase quantities at a state.
    #[allow(clippy::type_complexity)]
    fn outputs(&self, q: &[f64; NQ], qd: &[f64; NQ]) -> ([f64; NJ], [f64; NJ], [f64; NJ], [f64; NJ], f64, f64) {
        let kin = forward_kinematics(self.model, q);
        let vel = forward_velocities(self.model, &kin, qd);
        self.outputs_with(q, qd, &kin, &vel)
    }

    /// [`HybridSystem::outputs`] with the kinematics and velocities at the state given.
    #[allow(clippy::type_complexity)]
    fn outputs_with(
        &self,
        q: &[f64; NQ],
        qd: &[f64; NQ],
        kin: &Kinematics<f64, NQ>,
        vel: &Velocities<f64, NQ>,
    ) -> ([f64; NJ], [f64; NJ], [f64; NJ], [f64; NJ], f64, f64) {
        let vf = models::kinematics::foot_velocity(self.model, kin, vel, STANCE);
        let dth = self.theta_plus - self.theta_minus;
        let s = (-kin.feet[STANCE][0] - self.theta_minus) / dth;
        let sd = (qd[0] - vf[0]) / dth;
        let mut y = [0.0; NJ];
        let mut yd = [0.0; NJ];
        let mut db = [0.0; NJ];
        let mut ddb = [0.0; NJ];
        for j in 0..NJ {
            let (b, b1, b2) = bezier::eval(&self.alpha[j], s);
            y[j] = q[NB + j] - b;
            yd[j] = qd[NB + j] - b1 * sd;
            db[j] = b1;
            ddb[j] = b2;
        }
        (y, yd, db, ddb, s, sd)
    }

    /// The control torque at a state.
    pub fn control(&self, x: &[f64; NX]) -> Option<[f64; NJ]> {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        match self.controller {
            Controller::JointPd { .. } => self.control_with(&q, &qd, None),
            Controller::IoLinearization { .. } => self.control_with(&q, &qd, Some(&self.dynamics(&q, &qd)?)),
        }
    }

    /// The control torque at `(q, qd)`; `dynamics` (required by the input-output linearization)
    /// are those at the same state.
    fn control_with(
        &self,
        q: &[f64; NQ],
        qd: &[f64; NQ],
        dynamics: Option<&Dynamics<NQ, NJ, NK>>,
    ) -> Option<[f64; NJ]> {
        let (y, yd, db, ddb, s, sd) = match dynamics {
            Some(dy) => self.outputs_with(q, qd, &dy.kin, &dy.vel),
            None => self.outputs(q, qd),
        };
        match self.controller {
            Controller::JointPd { kp, kd } => {
                let ff = self.feedforward(s);
                Some(core::array::from_fn(|j| ff[j] - kp * y[j] - kd * yd[j]))
            }
            Controller::IoLinearization { kp, kd } => {
                let dy = dynamics?;
                let dth = self.theta_plus - self.theta_minus;
                // qdd = a + B tau; ydd = qdd_j - B'' sd^2 - B' qdd_x / dth (theta_ddot = qdd_x
                // because the stance foot does not accelerate).
                let (a, _) = dy.solve(&[0.0; NJ]);
                let mut m = [[0.0; NJ]; NJ];
                for c in 0..NJ {
                    let mut e = [0.0; NJ];
                    e[c] = 1.0;
                    let (qa, _) = dy.solve(&e);
                    for r in 0..NJ {
                        let bcol_j = qa[NB + r] - a[NB + r];
                        let bcol_x = qa[0] - a[0];
                        m[r][c] = bcol_j - db[r] * bcol_x / dth;
                    }
                }
                let rhs: [f64; NJ] = core::array::from_fn(|r| {
                    let lf2 = a[NB + r] - db[r] * a[0] / dth - ddb[r] * sd * sd;
                    -kp * y[r] - kd * yd[r] - lf2
                });
                linalg::solve(m, rhs)
            }
        }
    }

    /// The closed-loop vector field and the torque.
    fn field(&self, x: &[f64; NX]) -> Option<([f64; NX], [f64; NJ])> {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        let dy = self.dynamics(&q, &qd)?;
        let tau = self.control_with(&q, &qd, Some(&dy))?;
        let (qdd, _) = dy.solve(&tau);
        let mut f = [0.0; NX];
        f[..NQ].copy_from_slice(&qd);
        f[NQ..].copy_from_slice(&qdd);
        if f.iter().all(|v| v.is_finite()) {
            Some((f, tau))
        } else {
            None
        }
    }

    fn rk4(&self, x: &[f64; NX], h: f64) -> Option<([f64; NX], f64)> {
        let add = |a: &[f64; NX], b: &[f64; NX], s: f64| -> [f64; NX] { core::array::from_fn(|i| a[i] + s * b[i]) };
        let (k1, t1) = self.field(x)?;
        let (k2, t2) = self.field(&add(x, &k1, 0.5 * h))?;
        let (k3, t3) = self.field(&add(x, &k2, 0.5 * h))?;
        let (k4, t4) = self.field(&add(x, &k3, h))?;
        let peak = t1.iter().chain(&t2).chain(&t3).chain(&t4).fold(0.0f64, |m, v| m.max(v.abs()));
        Some((core::array::from_fn(|i| x[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])), peak))
    }

    fn swing_height(&self, x: &[f64; NX]) -> f64 {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        forward_kinematics(self.model, &q).feet[SWING][1] + q[1]
    }

    fn phase(&self, x: &[f64; NX]) -> f64 {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        (theta_of(self.model, &q) - self.theta_minus) / (self.theta_plus - self.theta_minus)
    }

    /// Integrate from a post-impact state `x0` (stance leg 0 at the origin) to touchdown, then
    /// apply the impact, relabel and shift.
    pub fn step(&self, x0: &[f64; NX]) -> Result<StepResult<NX>, SimError> {
        let mut x = *x0;
        let mut t = 0.0;
        let mut peak: f64 = 0.0;
        let t_max = 3.0 * self.step_duration;
        let mut z_prev = self.swing_height(&x);
        loop {
            if t > t_max {
                return Err(SimError::NoTouchdown);
            }
            let (xn, pk) = self.rk4(&x, self.dt).ok_or(SimError::Singular)?;
            if xn[1] < 0.3 {
                return Err(SimError::Fell);
            }
            let z = self.swing_height(&xn);
            if z <= 0.0 && z_prev > 0.0 && self.phase(&xn) > 0.5 {
                // Regula falsi (Illinois) on the step length h in (0, dt].
                let (mut a, mut b, mut fa, mut fb) = (0.0, self.dt, z_prev, z);
                let mut side = 0;
                let mut xm = xn;
                let mut hm = b;
                for _ in 0..60 {
                    let h = (a * fb - b * fa) / (fb - fa);
                    let (xh, pkh) = self.rk4(&x, h).ok_or(SimError::Singular)?;
                    let fh = self.swing_height(&xh);
                    xm = xh;
                    hm = h;
                    peak = peak.max(pkh);
                    if fh.abs() < 1e-12 {
                        break;
                    }
                    if fh > 0.0 {
                        a = h;
                        fa = fh;
                        if side == -1 {
                            fb *= 0.5;
                        }
                        side = -1;
                    } else {
                        b = h;
                        fb = fh;
                        if side == 1 {
                            fa *= 0.5;
                        }
                        side = 1;
                    }
                }
                let x_minus = xm;
                let q: [f64; NQ] = core::array::from_fn(|i| x_minus[i]);
                let sw_x = forward_kinematics(self.model, &q).feet[SWING][0] + q[0];
                let xp = self.reset(&x_minus)?;
                return Ok(StepResult {
                    x_minus,
                    x_plus_next: xp,
                    duration: t + hm,
                    step_length: sw_x,
                    peak_torque: peak,
                });
            }
            peak = peak.max(pk);
            x = xn;
            z_prev = z;
            t += self.dt;
        }
    }

    /// The full pre-impact state of section coordinates `r = (pitch, q_j, pitch rate, qd_j)`:
    /// stance foot at the origin and at rest.
    pub fn section_state(&self, r: &[f64]) -> [f64; NX] {
        let m = NQ - 2;
        let mut q = [0.0; NQ];
        q[2..].copy_from_slice(&r[..m]);
        let kin = forward_kinematics(self.model, &q);
        q[0] = -kin.feet[STANCE][0];
        q[1] = -kin.feet[STANCE][1];
        let kin = forward_kinematics(self.model, &q);
        let j = foot_jacobian(self.model, &kin, STANCE);
        let mut qd = [0.0; NQ];
        qd[2..].copy_from_slice(&r[m..]);
        // J_st qd = 0 with J_st[:, x..z] = I.
        for c in 0..2 {
            qd[c] = -(2..NQ).map(|k| j[c][k] * qd[k]).sum::<f64>();
        }
        let mut x = [0.0; NX];
        x[..NQ].copy_from_slice(&q);
        x[NQ..].copy_from_slice(&qd);
        x
    }

    /// Impact + relabel + shift (new stance foot to the origin) of a pre-impact state.
    pub fn reset(&self, x_minus: &[f64; NX]) -> Result<[f64; NX], SimError> {
        let q: [f64; NQ] = core::array::from_fn(|i| x_minus[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x_minus[NQ + i]);
        let imp = impact_map(self.model, &q, &qd, SWING).ok_or(SimError::Singular)?;
        let kin = forward_kinematics(self.model, &q);
        let (sw_x, sw_z) = (kin.feet[SWING][0] + q[0], kin.feet[SWING][1] + q[1]);
        let mut xp = [0.0; NX];
        xp[..NQ].copy_from_slice(&q);
        xp[NQ..].copy_from_slice(&imp.qd_plus);
        let mut xp = models::impact::relabel(&xp);
        // The new stance foot to the origin (also in height, so that a state off the section
        // maps back onto it).
        xp[0] -= sw_x;
        xp[1] -= sw_z;
        Ok(xp)
    }

    /// The Poincare map in section coordinates (of `2 (NQ - 2)` numbers).
    pub fn section_map(&self, r: &[f64]) -> Result<Vec<f64>, SimError> {
        let xm = self.section_state(r);
        let xp = self.reset(&xm)?;
        Ok(section_coords(&self.step(&xp)?.x_minus))
    }

    /// Finite-difference Jacobian of the map at `r`: forward differences from `p0 = map(r)`, or
    /// central differences (`p0` then unused).
    fn jacobian(&self, r: &[f64], p0: Option<&[f64]>) -> Result<DMatrix<f64>, SimError> {
        let nr = r.len();
        let mut jac = DMatrix::zeros(nr, nr);
        for c in 0..nr {
            let h = 1e-6 * r[c].abs().max(1.0);
            let mut rp = r.to_vec();
            rp[c] += h;
            let fp = self.section_map(&rp)?;
            if let Some(p0) = p0 {
                for i in 0..nr {
                    jac[(i, c)] = (fp[i] - p0[i]) / h;
                }
            } else {
                let mut rm = r.to_vec();
                rm[c] -= h;
                let fm = self.section_map(&rm)?;
                for i in 0..nr {
                    jac[(i, c)] = (fp[i] - fm[i]) / (2.0 * h);
                }
            }
        }
        Ok(jac)
    }

    /// The fixed point of the Poincare map from the guess `x_guess` (a pre-impact state), by
    /// Newton's method (chord iterations with a forward-difference Jacobian), and the eigenvalues
    /// of the Jacobian at the fixed point (see the comments for when the chord Jacobian is reused).
    pub fn analyse(&self, x_guess: &[f64; NX]) -> Result<Poincare, SimError> {
        let r0 = section_coords(x_guess);
        let nr = r0.len();
        let mut r = r0.clone();
        let mut residual = f64::INFINITY;
        // Forward-difference Jacobian at the guess, used for the chord-Newton iterations and, when
        // the fixed point is within 1e-4 of the guess (the synthesized gaits under the HZD
        // controller: ~1e-5), for the eigenvalues too (their error then ~1e-4 times the map's
        // curvature); otherwise a central-difference Jacobian at the fixed point.
        let p0 = self.section_map(&r)?;
        let j0 = self.jacobian(&r, Some(&p0))?;
        let lu = (j0.clone() - DMatrix::identity(nr, nr)).lu();
        let mut p0 = Some(p0);
        for _ in 0..20 {
            let p = match p0.take() {
                Some(p) => p,
                None => self.section_map(&r)?,
            };
            let f: Vec<f64> = (0..nr).map(|i| p[i] - r[i]).collect();
            residual = f.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if residual < 1e-10 {
                break;
            }
            let dx = lu.solve(&nalgebra::DVector::from_vec(f)).ok_or(SimError::NoFixedPoint { residual })?;
            for i in 0..nr {
                r[i] -= dx[i];
            }
        }
        if !(residual < 1e-7) {
            return Err(SimError::NoFixedPoint { residual });
        }
        let moved = r.iter().zip(&r0).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        let jac = if moved <= 1e-4 { j0 } else { self.jacobian(&r, None)? };
        let eig = jac.complex_eigenvalues();
        let mut ev: Vec<[f64; 2]> = eig.iter().map(|c| [c.re, c.im]).collect();
        ev.sort_by(|a, b| (b[0].hypot(b[1])).total_cmp(&a[0].hypot(a[1])));
        let max_abs = ev.first().map(|e| e[0].hypot(e[1])).unwrap_or(0.0);
        Ok(Poincare {
            controller: self.controller.describe(),
            fixed_point: StateRow::from_slice(&self.section_state(&r)),
            eigenvalues: ev,
            max_abs_eigenvalue: max_abs,
            stable: max_abs < 1.0,
            residual,
        })
    }

    /// Eigenvalue of the restricted Poincare map of the zero dynamics at the pre-impact state
    /// `x_star` (a fixed point under the HZD controller): `d theta_dot_next / d theta_dot` for
    /// pre-impact states with the same configuration and scaled velocity.
    pub fn zero_dynamics_eigenvalue(&self, x_star: &[f64; NX]) -> Result<f64, SimError> {
        let eps = 1e-4;
        let rate = |c: f64| -> Result<f64, SimError> {
            let mut x = *x_star;
            for v in &mut x[NQ..] {
                *v *= c;
            }
            let xm = self.step(&self.reset(&x)?)?.x_minus;
            Ok(xm[NQ]) // theta_dot = hip x rate with the stance foot at rest
        };
        let (up, down) = (rate(1.0 + eps)?, rate(1.0 - eps)?);
        Ok((up - down) / (2.0 * eps * x_star[NQ]))
    }

    /// Simulate `steps` steps from a pre-impact state; the pre-impact states of every step.
    pub fn walk(&self, x_minus: &[f64; NX], steps: usize) -> Result<Vec<StepResult<NX>>, SimError> {
        let mut out = Vec::with_capacity(steps);
        let mut xp = self.reset(x_minus)?;
        for _ in 0..steps {
            let s = self.step(&xp)?;
            xp = s.x_plus_next;
            out.push(s);
        }
        Ok(out)
    }
}

/// The pre-impact state of a gait's samples (its last sample), of `NX` numbers.
///
/// # Panics
/// If the gait's states do not have `NX` numbers.
pub fn nominal_pre_impact<const NX: usize>(gait: &Gait) -> [f64; NX] {
    gait.samples.x.last().expect("a gait has samples").to_array()
}

/// The full stability analysis of a gait: Poincare map under the HZD controller and under joint
/// PD (the robot's gains, [`Controller::pd_for`]), and the zero-dynamics eigenvalue, for a robot of
/// any leg length. The two closed loops are analysed in two threads (they are independent and take
/// about as long; the results do not depend on it).
pub fn analyse_gait(model: &Model, gait: &Gait) -> Result<Stability, SimError> {
    if gait.joints() != model.nj() {
        return Err(SimError::WrongJoints { gait: gait.joints(), model: model.nj() });
    }
    with_nq!(model.nq(), N => analyse_gait_n::<N, { N - NB }, { 2 * N }, { N + 2 }>(model, gait))
}

fn analyse_gait_n<const NQ: usize, const NJ: usize, const NX: usize, const NK: usize>(
    model: &Model,
    gait: &Gait,
) -> Result<Stability, SimError> {
    let x0 = nominal_pre_impact::<NX>(gait);
    let (hzd, pd) = std::thread::scope(|scope| {
        let pd = scope
            .spawn(|| HybridSystem::<NQ, NJ, NX, NK>::of(model, gait, Controller::pd_for(model)).analyse(&x0).ok());
        let hzd_sys = HybridSystem::<NQ, NJ, NX, NK>::of(model, gait, Controller::HZD);
        let hzd = hzd_sys
            .analyse(&x0)
            .and_then(|h| hzd_sys.zero_dynamics_eigenvalue(&h.fixed_point.to_array()).map(|zero| (h, zero)));
        (hzd, pd.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
    });
    let (hzd, zero) = hzd?;
    Ok(Stability { hzd, joint_pd: pd, zero_dynamics_eigenvalue: zero })
}
