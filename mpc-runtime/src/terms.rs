//! The cost and constraint terms of the biped's problem (Sec. III-B, III-D), each one job.
//!
//! Costs (eq. 17): [`StateInputCost`] (Q, R) and [`FootTrackingCost`] (W). Soft inequality
//! constraints as relaxed barriers: [`FrictionCone`] (eq. 22), [`JointLimits`], [`TorqueLimits`]
//! (through eq. 14). Hard equalities: [`StanceFoot`] (eq. 20), [`SwingFootHeight`] (eq. 19),
//! [`SwingFootForce`] (eq. 21).

use nalgebra::SVector;

use models::derivatives::{NodeLinearization, Row};

use models::{Model, NB};

use crate::barrier::{BarrierSum, RelaxedBarrier};
use crate::problem::{EqualityConstraint, Node, StageCost, StageQuadratic, StateRow};
use crate::qp::StageEqualities;
use crate::settings::{ConstraintSettings, Weights};

/// A Jacobian row as a vector.
#[inline(always)]
fn row<const N: usize>(r: [f64; N]) -> SVector<f64, N> {
    SVector::from(r)
}

/// A state row of [`NodeLinearization`] along its seeded columns, as a vector.
#[inline(always)]
fn seeded<const NX: usize, const NS: usize>(r: &Row<NS>) -> SVector<f64, NX> {
    StateRow::seeded(*r).dense()
}

/// Row `r` (x0, z0, x1, z1) of d foot_pos / d x in its structure.
#[inline(always)]
fn foot_position_row<
    const NQ: usize,
    const NJ: usize,
    const NX: usize,
    const NU: usize,
    const NA: usize,
    const NS: usize,
>(
    j: &NodeLinearization<NQ, NJ, NX, NU, NA, NS>,
    r: usize,
) -> StateRow<NS> {
    StateRow { seeded: j.dpos_dx_seeded(r), unit: Some(r % 2) }
}

/// Row `r` (x0, z0, x1, z1) of d foot_vel / d x in its structure.
#[inline(always)]
fn foot_velocity_row<
    const NQ: usize,
    const NJ: usize,
    const NX: usize,
    const NU: usize,
    const NA: usize,
    const NS: usize,
>(
    j: &NodeLinearization<NQ, NJ, NX, NU, NA, NS>,
    r: usize,
) -> StateRow<NS> {
    StateRow { seeded: j.dvel_dx_seeded(r), unit: Some(NQ + r % 2) }
}

/// Unit vector.
#[inline]
fn unit<const N: usize>(i: usize) -> SVector<f64, N> {
    let mut v = SVector::zeros();
    v[i] = 1.0;
    v
}

/// State and input tracking of eq. 17: `1/2 e_x' Q e_x + 1/2 e_u' R e_u` (diagonal Q, R).
pub struct StateInputCost<const NX: usize = { models::NX }, const NU: usize = { models::NU }> {
    /// diag Q.
    pub q: [f64; NX],
    /// diag R.
    pub r: [f64; NU],
}

impl<const NX: usize, const NU: usize> StateInputCost<NX, NU> {
    /// From the weights (of the robot's sizes: [`Weights::check_sizes`]).
    pub fn new(w: &Weights) -> Self {
        assert!(w.state.len() == NX && w.input.len() == NU, "weights of another robot's size");
        StateInputCost { q: core::array::from_fn(|i| w.state[i]), r: core::array::from_fn(|i| w.input[i]) }
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    StageCost<NQ, NJ, NX, NU, NA, NS> for StateInputCost<NX, NU>
{
    fn name(&self) -> &'static str {
        "state-input"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, quad: Option<&mut StageQuadratic<NX, NU, NS>>) -> f64 {
        let mut c = 0.0;
        let ex: [f64; NX] = core::array::from_fn(|i| node.x[i] - node.reference.x[i]);
        let eu: [f64; NU] = core::array::from_fn(|i| node.u[i] - node.reference.u[i]);
        for i in 0..NX {
            c += 0.5 * self.q[i] * ex[i] * ex[i];
        }
        for i in 0..NU {
            c += 0.5 * self.r[i] * eu[i] * eu[i];
        }
        if let Some(quad) = quad {
            for i in 0..NX {
                quad.add_state_diagonal(i, self.q[i], self.q[i] * ex[i]);
            }
            for i in 0..NU {
                quad.add_input_diagonal(i, self.r[i], self.r[i] * eu[i]);
            }
        }
        c
    }
}

/// Feet tracking of eq. 17, `1/2 e_i' W e_i` per foot: position (swing feet only — a stance
/// foot is held by eq. 20), velocity and acceleration (both feet).
pub struct FootTrackingCost {
    /// W, position (x, z).
    pub position: [f64; 2],
    /// W, velocity.
    pub velocity: [f64; 2],
    /// W, acceleration.
    pub acceleration: [f64; 2],
}

impl FootTrackingCost {
    /// From the weights.
    pub fn new(w: &Weights) -> Self {
        FootTrackingCost { position: w.foot_position, velocity: w.foot_velocity, acceleration: w.foot_acceleration }
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    StageCost<NQ, NJ, NX, NU, NA, NS> for FootTrackingCost
{
    fn name(&self) -> &'static str {
        "feet"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, mut quad: Option<&mut StageQuadratic<NX, NU, NS>>) -> f64 {
        let mut c = 0.0;
        let r = node.reference;
        for leg in 0..2 {
            for ax in 0..2 {
                let row_i = 2 * leg + ax;
                let ep = node.foot_pos[leg][ax] - r.foot_pos[leg][ax];
                let ev = node.foot_vel[leg][ax] - r.foot_vel[leg][ax];
                let ea = node.foot_acc[leg][ax] - r.foot_acc[leg][ax];
                let wp = if node.contact[leg] { 0.0 } else { self.position[ax] };
                let (wv, wa) = (self.velocity[ax], self.acceleration[ax]);
                c += 0.5 * (wp * ep * ep + wv * ev * ev + wa * ea * ea);
                if let (Some(q), Some(j)) = (quad.as_deref_mut(), node.jac.as_ref()) {
                    if wp > 0.0 {
                        q.add_residual(wp, ep, Some(&foot_position_row(j, row_i)), None);
                    }
                    if wv > 0.0 {
                        q.add_residual(wv, ev, Some(&foot_velocity_row(j, row_i)), None);
                    }
                    if wa > 0.0 {
                        let (jx, ju) = (StateRow::seeded(j.dacc_dx[row_i]), row(j.dacc_du[row_i]));
                        q.add_residual(wa, ea, Some(&jx), Some(&ju));
                    }
                }
            }
        }
        c
    }
}

/// The friction cone of eq. 22 on every stance foot: in the plane it is the pair of half-planes
/// `mu f_z - f_x >= 0`, `mu f_z + f_x >= 0` (exact), which also keeps `f_z >= 0`.
pub struct FrictionCone {
    /// mu_c.
    pub mu: f64,
    /// The barrier.
    pub barrier: RelaxedBarrier,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    StageCost<NQ, NJ, NX, NU, NA, NS> for FrictionCone
{
    fn name(&self) -> &'static str {
        "friction cone"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, mut quad: Option<&mut StageQuadratic<NX, NU, NS>>) -> f64 {
        let mut sum = BarrierSum::new(self.barrier);
        for leg in 0..2 {
            if !node.contact[leg] {
                continue;
            }
            let (ix, iz) = (NJ + 2 * leg, NJ + 2 * leg + 1);
            let (fx, fz) = (node.u[ix], node.u[iz]);
            for s in [-1.0, 1.0] {
                let h = self.mu * fz + s * fx;
                let (d1, d2) = sum.add(h);
                if let Some(q) = quad.as_deref_mut() {
                    q.add_input_pair(d2, d1, (iz, self.mu), (ix, s));
                }
            }
        }
        sum.value()
    }
}

/// Joint position and velocity limits, `x in [x_min, x_max]` (Sec. III-D c).
pub struct JointLimits<const NJ: usize = { models::NJ }> {
    /// Lower and upper position limits of the joints.
    pub position: [(f64, f64); NJ],
    /// Speed limits.
    pub velocity: [f64; NJ],
    /// The barrier.
    pub barrier: RelaxedBarrier,
}

impl<const NJ: usize> JointLimits<NJ> {
    /// From the model.
    pub fn new(model: &Model, barrier: RelaxedBarrier) -> Self {
        JointLimits {
            position: core::array::from_fn(|j| (model.joints[j].lower, model.joints[j].upper)),
            velocity: core::array::from_fn(|j| model.joints[j].velocity_limit),
            barrier,
        }
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    StageCost<NQ, NJ, NX, NU, NA, NS> for JointLimits<NJ>
{
    fn name(&self) -> &'static str {
        "joint limits"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, mut quad: Option<&mut StageQuadratic<NX, NU, NS>>) -> f64 {
        let mut sum = BarrierSum::new(self.barrier);
        for j in 0..NJ {
            let (iq, iv) = (NB + j, NQ + NB + j);
            let (lo, hi) = self.position[j];
            for (h, idx, sign) in [
                (node.x[iq] - lo, iq, 1.0),
                (hi - node.x[iq], iq, -1.0),
                (self.velocity[j] - node.x[iv], iv, -1.0),
                (node.x[iv] + self.velocity[j], iv, 1.0),
            ] {
                let (d1, d2) = sum.add(h);
                if let Some(q) = quad.as_deref_mut() {
                    q.add_state_diagonal(idx, d2, d1 * sign);
                }
            }
        }
        sum.value()
    }
}

/// Torque limits through eq. 14: `-tau_max <= tau(x, u) <= tau_max`.
pub struct TorqueLimits<const NJ: usize = { models::NJ }> {
    /// tau_max per joint.
    pub limit: [f64; NJ],
    /// The barrier.
    pub barrier: RelaxedBarrier,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    StageCost<NQ, NJ, NX, NU, NA, NS> for TorqueLimits<NJ>
{
    fn name(&self) -> &'static str {
        "torque limits"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, mut quad: Option<&mut StageQuadratic<NX, NU, NS>>) -> f64 {
        let mut sum = BarrierSum::new(self.barrier);
        for j in 0..NJ {
            let t = node.tau[j];
            let (a1, b1) = sum.add(self.limit[j] - t);
            let (a2, b2) = sum.add(t + self.limit[j]);
            if let (Some(q), Some(jac)) = (quad.as_deref_mut(), node.jac.as_ref()) {
                let jx = StateRow::seeded(jac.dtau_dx[j]);
                let ju = row(jac.dtau_du[j]);
                q.add_row(b1 + b2, a2 - a1, Some(&jx), Some(&ju));
            }
        }
        sum.value()
    }
}

/// Eq. 20 on every stance foot: `a_i + k_d v_i = 0` (both axes).
pub struct StanceFoot {
    /// k_d.
    pub kd: f64,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    EqualityConstraint<NQ, NJ, NX, NU, NA, NS> for StanceFoot
{
    fn name(&self) -> &'static str {
        "stance foot (eq. 20)"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, mut eq: Option<&mut StageEqualities<NX, NU>>) -> f64 {
        let mut viol = 0.0;
        for leg in 0..2 {
            if !node.contact[leg] {
                continue;
            }
            for ax in 0..2 {
                let e = node.foot_acc[leg][ax] + self.kd * node.foot_vel[leg][ax];
                viol += e.abs();
                if let (Some(eq), Some(j)) = (eq.as_deref_mut(), node.jac.as_ref()) {
                    let r = 2 * leg + ax;
                    let c = seeded(&j.dacc_dx[r]) + foot_velocity_row(j, r).dense() * self.kd;
                    eq.push_row(&c, &row(j.dacc_du[r]), e);
                }
            }
        }
        viol
    }
}

/// Eq. 19 on every swing foot, along the ground normal (z):
/// `a_z - a_ref + k_d (v_z - v_ref) + k_p (p_z - p_ref) = 0`.
pub struct SwingFootHeight {
    /// k_p.
    pub kp: f64,
    /// k_d.
    pub kd: f64,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    EqualityConstraint<NQ, NJ, NX, NU, NA, NS> for SwingFootHeight
{
    fn name(&self) -> &'static str {
        "swing foot (eq. 19)"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, eq: Option<&mut StageEqualities<NX, NU>>) -> f64 {
        let mut viol = 0.0;
        let mut eq = eq;
        for leg in 0..2 {
            if node.contact[leg] {
                continue;
            }
            let r = node.reference;
            let e = (node.foot_acc[leg][1] - r.foot_acc[leg][1])
                + self.kd * (node.foot_vel[leg][1] - r.foot_vel[leg][1])
                + self.kp * (node.foot_pos[leg][1] - r.foot_pos[leg][1]);
            viol += e.abs();
            if let (Some(eq), Some(j)) = (eq.as_deref_mut(), node.jac.as_ref()) {
                let ri = 2 * leg + 1;
                let c = seeded(&j.dacc_dx[ri])
                    + foot_velocity_row(j, ri).dense() * self.kd
                    + foot_position_row(j, ri).dense() * self.kp;
                eq.push_row(&c, &row(j.dacc_du[ri]), e);
            }
        }
        viol
    }
}

/// Eq. 21: no force on a swing foot.
pub struct SwingFootForce;

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    EqualityConstraint<NQ, NJ, NX, NU, NA, NS> for SwingFootForce
{
    fn name(&self) -> &'static str {
        "swing force (eq. 21)"
    }

    fn apply(&self, node: &Node<NQ, NJ, NX, NU, NA, NS>, mut eq: Option<&mut StageEqualities<NX, NU>>) -> f64 {
        let mut viol = 0.0;
        for leg in 0..2 {
            if node.contact[leg] {
                continue;
            }
            for ax in 0..2 {
                let i = NJ + 2 * leg + ax;
                viol += node.u[i].abs();
                if let Some(eq) = eq.as_deref_mut() {
                    eq.push_row(&SVector::zeros(), &unit(i), node.u[i]);
                }
            }
        }
        viol
    }
}

/// The term collections of a problem: stage costs and hard equalities.
pub type TermCollections<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
> = (Vec<Box<dyn StageCost<NQ, NJ, NX, NU, NA, NS>>>, Vec<Box<dyn EqualityConstraint<NQ, NJ, NX, NU, NA, NS>>>);

/// Build the standard term collections from the settings, for a robot of `NQ` coordinates (the
/// weights of its sizes: [`Weights::check_sizes`]).
pub fn standard_terms<
    const NQ: usize,
    const NJ: usize,
    const NX: usize,
    const NU: usize,
    const NA: usize,
    const NS: usize,
>(
    model: &Model,
    weights: &Weights,
    c: &ConstraintSettings,
) -> TermCollections<NQ, NJ, NX, NU, NA, NS> {
    let mut costs: Vec<Box<dyn StageCost<NQ, NJ, NX, NU, NA, NS>>> =
        vec![Box::new(StateInputCost::<NX, NU>::new(weights)), Box::new(FootTrackingCost::new(weights))];
    costs.push(Box::new(FrictionCone {
        mu: c.friction_coefficient,
        barrier: RelaxedBarrier { mu: c.barrier_mu, delta: c.barrier_delta_force },
    }));
    if c.joint_limits {
        costs.push(Box::new(JointLimits::<NJ>::new(
            model,
            RelaxedBarrier { mu: c.barrier_mu, delta: c.barrier_delta_joint },
        )));
    }
    if c.torque_limits {
        costs.push(Box::new(TorqueLimits::<NJ> {
            limit: model.torque_limits(),
            barrier: RelaxedBarrier { mu: c.barrier_mu, delta: c.barrier_delta_torque },
        }));
    }
    let equalities: Vec<Box<dyn EqualityConstraint<NQ, NJ, NX, NU, NA, NS>>> = vec![
        Box::new(StanceFoot { kd: c.stance_kd }),
        Box::new(SwingFootHeight { kp: c.swing_kp, kd: c.swing_kd }),
        Box::new(SwingFootForce),
    ];
    (costs, equalities)
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::derivatives::NodeKinematics;
    use models::sampling::{random_input, random_state, Rng};
    use models::{NJ, NX};

    /// The terms' structured rows are the rows of the dense Jacobians, bit for bit.
    #[test]
    fn structured_rows_are_the_dense_jacobians_rows() {
        let m = Model::amber3m();
        let mut rng = Rng::new(31);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for _ in 0..50 {
            let (x, u) = (random_state(&m, &mut rng), random_input(&mut rng));
            let lin = <NodeLinearization>::new(&m, &x, &u);
            let mut dense = NodeKinematics::zeros();
            lin.dense_kinematics_into(&mut dense);
            for r in 0..4 {
                let row_of = |mat: &nalgebra::SMatrix<f64, 4, NX>| mat.row(r).transpose();
                assert_eq!(
                    bits(foot_position_row(&lin, r).dense::<NX>().as_slice()),
                    bits(row_of(&dense.dpos_dx).as_slice())
                );
                assert_eq!(
                    bits(foot_velocity_row(&lin, r).dense::<NX>().as_slice()),
                    bits(row_of(&dense.dvel_dx).as_slice())
                );
                assert_eq!(
                    bits(StateRow::seeded(lin.dacc_dx[r]).dense::<NX>().as_slice()),
                    bits(row_of(&dense.dacc_dx).as_slice())
                );
            }
            for j in 0..NJ {
                let row = dense.dtau_dx.row(j).transpose();
                assert_eq!(bits(StateRow::seeded(lin.dtau_dx[j]).dense::<NX>().as_slice()), bits(row.as_slice()));
            }
        }
    }
}
