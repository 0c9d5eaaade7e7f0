//! Initial guesses of the gait NLP: a default guess built from the requested speed alone (no
//! hand-tuned trajectory file), and the warm start of a continuation step from a neighbouring
//! gait's solution.
//!
//! The default guess: a symmetric double-support-like start posture (stance foot half a step ahead
//! of the hip, trailing foot half a step behind, both knees slightly bent, torso upright) and its
//! mirror image as the end posture; every coordinate moves on the straight line between them at
//! constant rate, plus a swing-knee fold and swing-hip lift `sin(pi t / T)` for clearance. Legs
//! of any length: the joints below the knee of a longer leg are held at the posture that lines
//! each link up with its parent (within the joint's limits), so that the leg is a two-link leg of
//! thigh and a rigid lower leg (knee to foot); a one-joint leg (a compass biped) is a rigid leg
//! whose hip angle points it at the foot (it cannot fold: no clearance term). Torques
//! and the stance force come from inverse dynamics (the base rows give the force, the joint rows
//! the torques); the Bezier coefficients are a least-squares fit of the joint paths against the
//! phase.

use models::dynamics::rnea;
use models::kinematics::forward_kinematics;
use models::{bezier, spatial, with_nq, Model, NB};

use crate::collocation::{GaitOptions, Layout};
use crate::constraints::{oqd, oqdd, otau, theta, OQ, STANCE};

/// The step length the default guess assumes for a speed, m: `0.4 tanh(2.6 v)`, a smooth
/// saturating fit (short steps when slow, about half a leg length when fast) of the optimal step
/// lengths this NLP finds for AMBER-3M at 0.1..1.0 m/s (0.114..0.389 m); at least 0.05 m.
pub fn default_step_length(speed: f64) -> f64 {
    (0.4 * (2.6 * speed).tanh()).max(0.05)
}

/// The guess's view of a leg (leg 0; the legs are equal): the knee's position in the thigh frame
/// `o` and the foot's in the shin frame `d` (with the joints below the knee held at `extra`), or
/// for a one-joint leg the foot in the thigh frame `d` (`o` zero).
struct Leg {
    o: [f64; 2],
    d: [f64; 2],
    /// The fixed angles of the joints below the knee (joints 3.. of a leg).
    extra: Vec<f64>,
}

fn leg(model: &Model) -> Leg {
    let links = model.leg_links(0);
    let n = links.len();
    let foot = model.feet[0].offset;
    if n == 1 {
        return Leg { o: [0.0; 2], d: foot, extra: Vec::new() };
    }
    let o = model.links[links.start + 1].joint_origin;
    // Each joint below the knee at the angle that cancels its frame's fixed pitch (clamped into
    // its range): the foot in the shin frame, chained from the foot up.
    let extra: Vec<f64> = (2..n)
        .map(|i| {
            let (l, j) = (&model.links[links.start + i], &model.joints[i]);
            (-l.joint_pitch * l.axis_sign).clamp(j.lower, j.upper)
        })
        .collect();
    let mut d = foot;
    for i in (2..n).rev() {
        let l = &model.links[links.start + i];
        let r = spatial::rotate((extra[i - 2] * l.axis_sign + l.joint_pitch).sin_cos(), d);
        d = [l.joint_origin[0] + r[0], l.joint_origin[1] + r[1]];
    }
    Leg { o, d, extra }
}

/// The joint angles (hip down) of a leg that put its foot at `(dx, dz)` from the hip (dz < 0),
/// torso pitch `pitch`: for two or more joints the knee folded backward (positive), the joints
/// below it at their fixed posture (see the module docs).
pub fn leg_ik(model: &Model, dx: f64, dz: f64, pitch: f64) -> Vec<f64> {
    let g = leg(model);
    let links = model.leg_links(0);
    let (hip, knee) = if links.len() == 2 {
        two_link_ik(g.o, g.d, dx, dz, pitch)
    } else if links.len() == 1 {
        // A rigid leg: the foot vector -|d| (sin a, cos a) in the thigh frame, the thigh's world
        // angle pitch + s hip + p.
        let l = &model.links[links.start];
        let a = (-g.d[0]).atan2(-g.d[1]);
        let beta = (-dx).atan2(-dz);
        return vec![(beta - a - pitch - l.joint_pitch) / l.axis_sign];
    } else {
        // Knee and lower leg as the two links, with their frames' offsets: the effective angles
        // of the straight two-link solution less the directions of `o` and `d` in their frames.
        let (th, tk) = (&model.links[links.start], &model.links[links.start + 1]);
        let (a1, a2) = ((-g.o[0]).atan2(-g.o[1]), (-g.d[0]).atan2(-g.d[1]));
        let (h, k) = two_link_ik(g.o, g.d, dx, dz, pitch);
        ((h - a1 - th.joint_pitch) / th.axis_sign, (k + a1 - a2 - tk.joint_pitch) / tk.axis_sign)
    };
    let mut q = vec![hip, knee];
    q.extend(&g.extra);
    q
}

/// Hip and knee angles of a straight two-link leg of lengths `|o|`, `|d|` (the knee folded
/// backward) that put the foot at `(dx, dz)` from the hip.
fn two_link_ik(o: [f64; 2], f: [f64; 2], dx: f64, dz: f64, pitch: f64) -> (f64, f64) {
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
    with_nq!(model.nq(), N => default_guess_n::<N>(model, opts))
}

fn default_guess_n<const NQ: usize>(model: &Model, opts: &GaitOptions) -> Vec<f64> {
    let l = Layout::new(NQ, opts.scheme, opts.intervals, opts.degree);
    let (nj, n) = (l.nj(), l.nj() / 2);
    let mut step = default_step_length(opts.speed.max(0.0));
    let mut duration = if opts.speed > 1e-6 { step / opts.speed } else { 0.6 };
    if let Some(t) = opts.max_step_duration.filter(|t| *t > 0.0 && *t < duration) {
        duration = t;
        step = t * opts.speed;
    }
    let g = leg(model);
    let (o, f) = (g.o, g.d);
    let (l1, l2) = ((o[0] * o[0] + o[1] * o[1]).sqrt(), (f[0] * f[0] + f[1] * f[1]).sqrt());
    let knee0: f64 = 0.25;
    let reach = if n == 1 { l2 } else { (l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * knee0.cos()).sqrt() };
    let height = (reach * reach - 0.25 * step * step).sqrt();
    let front = leg_ik(model, 0.5 * step, -height, 0.0);
    let back = leg_ik(model, -0.5 * step, -height, 0.0);
    // Start: stance (leg 0) in front, swing (leg 1) behind; end: the mirror image.
    let mut start = [0.0; NQ];
    let mut end = [0.0; NQ];
    start[..NB].copy_from_slice(&[-0.5 * step, height, 0.0]);
    end[..NB].copy_from_slice(&[0.5 * step, height, 0.0]);
    start[NB..NB + n].copy_from_slice(&front);
    start[NB + n..].copy_from_slice(&back);
    end[NB..NB + n].copy_from_slice(&back);
    end[NB + n..].copy_from_slice(&front);
    // The swing leg's hip lift and knee fold (a rigid leg has no knee: no fold).
    let (lift_knee, lift_hip) = (0.7, -0.25);
    let mut lifts = vec![(NB + n, lift_hip)];
    if n >= 2 {
        lifts.push((NB + n + 1, lift_knee));
    }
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
        for &(i, a) in &lifts {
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
        x[z + oqd(NQ)..z + oqd(NQ) + NQ].copy_from_slice(&qd);
        x[z + oqdd(NQ)..z + oqdd(NQ) + NQ].copy_from_slice(&qdd);
        for j in 0..nj {
            let t = id[NB + j] - jst[0][NB + j] * lam[0] - jst[1][NB + j] * lam[1];
            x[z + otau(NQ) + j] = t.clamp(-0.9 * model.joints[j].torque_limit, 0.9 * model.joints[j].torque_limit);
        }
        let ol = l.z(k) + crate::constraints::olam(NQ);
        x[ol] = lam[0];
        x[ol + 1] = lam[1];
        qs.push(q);
    }
    x[l.t()] = duration;
    let th: Vec<f64> = qs.iter().map(|q| theta(model, q)).collect();
    let (tm, tp) = (th[0], th[l.points - 1]);
    x[l.theta()] = tm;
    x[l.theta() + 1] = tp;
    let s: Vec<f64> = th.iter().map(|t| (t - tm) / (tp - tm)).collect();
    for j in 0..nj {
        let y: Vec<f64> = qs.iter().map(|q| q[NB + j]).collect();
        let a = bezier::fit(opts.degree, &s, &y).expect("enough samples for the Bezier fit");
        for (i, v) in a.into_iter().enumerate() {
            x[l.alpha(j, i)] = v;
        }
    }
    x
}

/// A warm start for speed `opts.speed` from a solution `prev` of the same layout (on `model`) at
/// speed `prev_speed`: the same path in space, the step duration scaled so that the step length
/// is kept, but at most `opts.max_step_duration` (velocities scale by the inverse of the duration
/// ratio, accelerations by its square; torques and forces kept). When the previous step was
/// already as long as allowed this is the previous solution itself (its step length then changes
/// with the speed, which Ipopt does from there).
pub fn continuation_guess(model: &Model, prev: &[f64], prev_speed: f64, opts: &GaitOptions) -> Vec<f64> {
    let l = Layout::new(model.nq(), opts.scheme, opts.intervals, opts.degree);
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
            for i in 0..l.nq {
                x[z + oqd(l.nq) + i] *= r;
                x[z + oqdd(l.nq) + i] *= r * r;
            }
        }
    }
    x
}
