//! Initial guesses of the gait NLP: a default guess built from the requested speed alone (no
//! hand-tuned trajectory file), and the warm start of a continuation step from a neighbouring
//! gait's solution.
//!
//! The default guess: a symmetric double-support-like start posture (stance foot half a step ahead
//! of the hip, trailing foot half a step behind, both knees slightly bent, torso upright) and its
//! mirror image as the end posture; every coordinate moves on the straight line between them at
//! constant rate, plus a swing-knee fold and swing-hip lift `sin(pi t / T)` for clearance. Torques
//! and the stance force come from inverse dynamics (the base rows give the force, the joint rows
//! the torques); the Bezier coefficients are a least-squares fit of the joint paths against the
//! phase.

use models::dynamics::rnea;
use models::kinematics::forward_kinematics;
use models::{bezier, Model, NB, NJ, NQ};

use crate::collocation::{GaitOptions, Layout};
use crate::constraints::{theta, OLAM, OQ, OQD, OQDD, OTAU, STANCE};

/// The step length the default guess assumes for a speed, m: `0.4 tanh(2.6 v)`, a smooth
/// saturating fit (short steps when slow, about half a leg length when fast) of the optimal step
/// lengths this NLP finds for AMBER-3M at 0.1..1.0 m/s (0.114..0.389 m); at least 0.05 m.
pub fn default_step_length(speed: f64) -> f64 {
    (0.4 * (2.6 * speed).tanh()).max(0.05)
}

/// Hip and knee angles that put the foot of a leg at `(dx, dz)` from the hip (dz < 0), torso pitch
/// `pitch`, knee folded backward (positive).
pub fn leg_ik(model: &Model, dx: f64, dz: f64, pitch: f64) -> (f64, f64) {
    let o = model.links[2].joint_origin;
    let f = model.feet[0].offset;
    let l1 = (o[0] * o[0] + o[1] * o[1]).sqrt();
    let l2 = (f[0] * f[0] + f[1] * f[1]).sqrt();
    let d = (dx * dx + dz * dz).sqrt().min(l1 + l2 - 1e-9);
    let ck = ((d * d - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)).clamp(-1.0, 1.0);
    let knee = ck.acos();
    // Leg direction: foot = -d (sin beta, cos beta).
    let beta = (-dx).atan2(-dz);
    let gamma = (l2 * knee.sin()).atan2(l1 + l2 * knee.cos());
    (beta - gamma - pitch, knee)
}

/// The default initial point for `opts` (see the module docs).
pub fn default_guess(model: &Model, opts: &GaitOptions) -> Vec<f64> {
    let l = Layout::new(opts.scheme, opts.intervals, opts.degree);
    let mut step = default_step_length(opts.speed.max(0.0));
    let mut duration = if opts.speed > 1e-6 { step / opts.speed } else { 0.6 };
    if let Some(t) = opts.max_step_duration.filter(|t| *t > 0.0 && *t < duration) {
        duration = t;
        step = t * opts.speed;
    }
    let o = model.links[2].joint_origin;
    let f = model.feet[0].offset;
    let (l1, l2) = ((o[0] * o[0] + o[1] * o[1]).sqrt(), (f[0] * f[0] + f[1] * f[1]).sqrt());
    let knee0: f64 = 0.25;
    let reach = (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * knee0.cos()).sqrt();
    let height = (reach * reach - 0.25 * step * step).sqrt();
    let (h_front, k_front) = leg_ik(model, 0.5 * step, -height, 0.0);
    let (h_back, k_back) = leg_ik(model, -0.5 * step, -height, 0.0);
    // Start: stance (leg 0) in front, swing (leg 1) behind; end: the mirror image.
    let start = [-0.5 * step, height, 0.0, h_front, k_front, h_back, k_back];
    let end = [0.5 * step, height, 0.0, h_back, k_back, h_front, k_front];
    let (lift_knee, lift_hip) = (0.7, -0.25);
    let mut x = vec![0.0; l.n()];
    let w = std::f64::consts::PI;
    let mut qs = Vec::with_capacity(l.points);
    for k in 0..l.points {
        let s = l.tau(k);
        let bump = (w * s).sin();
        let dbump = w * (w * s).cos() / duration;
        let ddbump = -w * w * bump / (duration * duration);
        let mut q = [0.0; NQ];
        let mut qd = [0.0; NQ];
        let mut qdd = [0.0; NQ];
        for i in 0..NQ {
            q[i] = start[i] + s * (end[i] - start[i]);
            qd[i] = (end[i] - start[i]) / duration;
        }
        for (i, a) in [(5, lift_hip), (6, lift_knee)] {
            q[i] += a * bump;
            qd[i] += a * dbump;
            qdd[i] += a * ddbump;
        }
        // Inverse dynamics: the base rows give the stance force (x, z rows), the joint rows the
        // torques, J_st^T lambda subtracted.
        let id = rnea(model, &q, &qd, &qdd, true);
        let kin = forward_kinematics(model, &q);
        let jst = models::kinematics::foot_jacobian(model, &kin, STANCE);
        let lam = [id[0], id[1].max(opts.normal_force_margin + 1.0)];
        let z = l.z(k);
        x[z + OQ..z + OQ + NQ].copy_from_slice(&q);
        x[z + OQD..z + OQD + NQ].copy_from_slice(&qd);
        x[z + OQDD..z + OQDD + NQ].copy_from_slice(&qdd);
        for j in 0..NJ {
            let t = id[NB + j] - jst[0][NB + j] * lam[0] - jst[1][NB + j] * lam[1];
            x[z + OTAU + j] = t.clamp(-0.9 * model.joints[j].torque_limit, 0.9 * model.joints[j].torque_limit);
        }
        x[z + OLAM] = lam[0];
        x[z + OLAM + 1] = lam[1];
        qs.push(q);
    }
    x[l.t()] = duration;
    let th: Vec<f64> = qs.iter().map(|q| theta(model, q)).collect();
    let (tm, tp) = (th[0], th[l.points - 1]);
    x[l.theta()] = tm;
    x[l.theta() + 1] = tp;
    let s: Vec<f64> = th.iter().map(|t| (t - tm) / (tp - tm)).collect();
    for j in 0..NJ {
        let y: Vec<f64> = qs.iter().map(|q| q[NB + j]).collect();
        let a = bezier::fit(opts.degree, &s, &y).expect("enough samples for the Bezier fit");
        for (i, v) in a.into_iter().enumerate() {
            x[l.alpha(j, i)] = v;
        }
    }
    x
}

/// A warm start for speed `opts.speed` from a solution `prev` of the same layout at speed
/// `prev_speed`: the same path in space, the step duration scaled so that the step length is
/// kept, but at most `opts.max_step_duration` (velocities scale by the inverse of the duration
/// ratio, accelerations by its square; torques and forces kept). When the previous step was
/// already as long as allowed this is the previous solution itself (its step length then changes
/// with the speed, which Ipopt does from there).
pub fn continuation_guess(prev: &[f64], prev_speed: f64, opts: &GaitOptions) -> Vec<f64> {
    let l = Layout::new(opts.scheme, opts.intervals, opts.degree);
    assert_eq!(prev.len(), l.n(), "continuation needs the same layout");
    let mut x = prev.to_vec();
    if prev_speed > 1e-6 && opts.speed > 1e-6 {
        let t_prev = prev[l.t()];
        let mut t = t_prev * prev_speed / opts.speed;
        if let Some(t_max) = opts.max_step_duration.filter(|t| *t > 0.0) {
            t = t.min(t_max.max(t_prev));
        }
        let r = t_prev / t;
        x[l.t()] = t;
        for k in 0..l.points {
            let z = l.z(k);
            for i in 0..NQ {
                x[z + OQD + i] *= r;
                x[z + OQDD + i] *= r * r;
            }
        }
    }
    x
}
