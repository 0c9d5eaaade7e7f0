//! The optimal control problem of eq. 9 for the biped, as one plain struct of collections (the
//! OCS2 layout): dynamics (eq. 16, discretized), stage costs (eq. 17), equality constraints
//! (eqs. 19-21), soft inequality constraints (eq. 22, joint and torque limits) as relaxed
//! barriers, and the terminal cost (eq. 18). A per-node pre-computation ([`Node`]) evaluates the
//! kinematics, torques and their Jacobians once for every term.
//!
//! The SQP sees only the [`ShootingProblem`] trait: it knows nothing of robots.

use nalgebra::{SMatrix, SVector};

use models::contact::impact;
use models::derivatives::{impact_jacobian, linearize_node, DynamicsLinearization, NodeKinematics};
use models::kinematics::{self, forward_accelerations, forward_kinematics, forward_velocities};
use models::{dynamics, Model, NJ, NQ, NU, NX};

use crate::qp::{Stage, StageEqualities};
use crate::reference::NodeReference;
use crate::schedule::Contact;

/// Cost and constraint violation of one node (for the line search).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct NodeValue {
    /// Stage cost (including barrier penalties).
    pub cost: f64,
    /// L1 norm of the equality-constraint residual.
    pub eq_violation: f64,
    /// L1 norm of the dynamics defect (filled by the solver).
    pub defect_l1: f64,
    /// Largest dynamics defect (filled by the solver).
    pub defect_max: f64,
}

/// What the SQP needs from a problem: nothing here knows of robots.
pub trait ShootingProblem<const NX_: usize, const NU_: usize>: Sync {
    /// Number of shooting intervals N.
    fn horizon(&self) -> usize;
    /// Linearize stage `k` at `(x, u)`: fill the dynamics (A, B, and `b = F(x, u)`, the discrete
    /// successor, from which the solver subtracts the next node), the quadratic cost model and
    /// the equalities of `stage`.
    fn linearize_stage(
        &self,
        k: usize,
        x: &SVector<f64, NX_>,
        u: &SVector<f64, NU_>,
        stage: &mut Stage<NX_, NU_>,
    ) -> NodeValue;
    /// Evaluate stage `k` (no derivatives): the discrete successor F(x, u) and the node's value.
    fn evaluate_stage(&self, k: usize, x: &SVector<f64, NX_>, u: &SVector<f64, NU_>) -> (SVector<f64, NX_>, NodeValue);
    /// Terminal cost with its Hessian and gradient (written into `hess`, `grad`).
    fn linearize_terminal(
        &self,
        x: &SVector<f64, NX_>,
        hess: &mut SMatrix<f64, NX_, NX_>,
        grad: &mut SVector<f64, NX_>,
    ) -> f64;
    /// Terminal cost.
    fn terminal_cost(&self, x: &SVector<f64, NX_>) -> f64;
}

/// The Jacobians of a node's quantities.
pub struct NodeJacobians {
    /// Eq. 16 and its linearization.
    pub lin: DynamicsLinearization,
    /// Torques (eq. 14) and feet, with Jacobians.
    pub kin: NodeKinematics,
}

impl NodeJacobians {
    /// Linearize eq. 16 and the node's kinematics and torques at `(x, u)` (one dual forward
    /// kinematics and one mass matrix for both, see [`linearize_node`]).
    pub fn compute(model: &Model, x: &[f64; NX], u: &[f64; NU]) -> Self {
        let (lin, kin) = linearize_node(model, x, u);
        NodeJacobians { lin, kin }
    }
}

/// The per-node pre-computation shared by all terms.
pub struct Node<'a> {
    /// Node index.
    pub k: usize,
    /// Time, s.
    pub t: f64,
    /// State.
    pub x: &'a [f64; NX],
    /// Input.
    pub u: &'a [f64; NU],
    /// Feet in contact.
    pub contact: Contact,
    /// References at this node.
    pub reference: &'a NodeReference,
    /// xdot of eq. 16.
    pub xdot: [f64; NX],
    /// Joint torques of eq. 14.
    pub tau: [f64; NJ],
    /// Foot positions.
    pub foot_pos: [[f64; 2]; 2],
    /// Foot velocities.
    pub foot_vel: [[f64; 2]; 2],
    /// Foot accelerations.
    pub foot_acc: [[f64; 2]; 2],
    /// Jacobians (present when linearizing).
    pub jac: Option<&'a NodeJacobians>,
}

impl<'a> Node<'a> {
    /// Values and Jacobians.
    pub fn linearized(
        jac: &'a NodeJacobians,
        k: usize,
        t: f64,
        x: &'a [f64; NX],
        u: &'a [f64; NU],
        contact: Contact,
        reference: &'a NodeReference,
    ) -> Self {
        let (lin, kin) = (&jac.lin, &jac.kin);
        Node {
            k,
            t,
            x,
            u,
            contact,
            reference,
            xdot: core::array::from_fn(|i| lin.f[i]),
            tau: kin.tau,
            foot_pos: kin.foot_pos,
            foot_vel: kin.foot_vel,
            foot_acc: kin.foot_acc,
            jac: Some(jac),
        }
    }

    /// Values only (the line search).
    pub fn evaluated(
        model: &Model,
        k: usize,
        t: f64,
        x: &'a [f64; NX],
        u: &'a [f64; NU],
        contact: Contact,
        reference: &'a NodeReference,
    ) -> Self {
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let qd: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        // One forward kinematics and one velocity pass for eq. 14 and the feet.
        let kin = forward_kinematics(model, &q);
        let vel = forward_velocities(model, &kin, &qd);
        let (tau, qdd) = dynamics::joint_torques_with(model, &kin, &vel, &qd, u);
        let acc = forward_accelerations(model, &kin, &vel, &qd, &qdd, [0.0; 3]);
        let mut xdot = [0.0; NX];
        xdot[..NQ].copy_from_slice(&qd);
        xdot[NQ..].copy_from_slice(&qdd);
        Node {
            k,
            t,
            x,
            u,
            contact,
            reference,
            xdot,
            tau,
            foot_pos: [kinematics::foot_position(&kin, 0), kinematics::foot_position(&kin, 1)],
            foot_vel: [0, 1].map(|f| kinematics::foot_velocity(model, &kin, &vel, f)),
            foot_acc: [0, 1].map(|f| kinematics::foot_acceleration(model, &kin, &vel, &acc, f)),
            jac: None,
        }
    }
}

/// The quadratic model of a stage's cost, accumulated by the terms.
pub struct StageQuadratic<'s> {
    /// Q (state Hessian).
    pub q_xx: &'s mut SMatrix<f64, NX, NX>,
    /// S (input-state cross Hessian).
    pub q_ux: &'s mut SMatrix<f64, NU, NX>,
    /// R (input Hessian).
    pub q_uu: &'s mut SMatrix<f64, NU, NU>,
    /// State gradient.
    pub g_x: &'s mut SVector<f64, NX>,
    /// Input gradient.
    pub g_u: &'s mut SVector<f64, NU>,
}

impl StageQuadratic<'_> {
    /// Add `w/2 (r + jx dx + ju du)^2`'s Gauss-Newton model: Hessian `w j j^T`, gradient `w r j`.
    #[inline]
    pub fn add_residual(&mut self, w: f64, r: f64, jx: &SVector<f64, NX>, ju: Option<&SVector<f64, NU>>) {
        self.add_curvature(w, jx, ju);
        self.add_gradient(w * r, jx, ju);
    }

    /// Add `c j j^T` to the Hessian.
    #[inline]
    pub fn add_curvature(&mut self, c: f64, jx: &SVector<f64, NX>, ju: Option<&SVector<f64, NU>>) {
        let cx = jx * c;
        self.q_xx.ger(1.0, &cx, jx, 1.0);
        if let Some(ju) = ju {
            let cu = ju * c;
            self.q_ux.ger(1.0, &cu, jx, 1.0);
            self.q_uu.ger(1.0, &cu, ju, 1.0);
        }
    }

    /// Add `g j` to the gradient.
    #[inline]
    pub fn add_gradient(&mut self, g: f64, jx: &SVector<f64, NX>, ju: Option<&SVector<f64, NU>>) {
        self.g_x.axpy(g, jx, 1.0);
        if let Some(ju) = ju {
            self.g_u.axpy(g, ju, 1.0);
        }
    }
}

/// A stage cost term. `apply` returns the term's value and, when `quad` is given (the node is
/// linearized), adds its Gauss-Newton model.
pub trait StageCost: Send + Sync {
    /// Short name for statistics.
    fn name(&self) -> &'static str;
    /// Value, and its quadratic model when `quad` is `Some`.
    fn apply(&self, node: &Node, quad: Option<&mut StageQuadratic>) -> f64;
}

/// A stage equality constraint `g(x, u) = 0`, met exactly by the QP (projected out).
pub trait EqualityConstraint: Send + Sync {
    /// Short name.
    fn name(&self) -> &'static str;
    /// Append the linearized rows to `eq` (when linearizing) and return the L1 norm of the
    /// residual.
    fn apply(&self, node: &Node, eq: Option<&mut StageEqualities<NX, NU>>) -> f64;
}

/// The per-node data prepared before an SQP solve.
#[derive(Clone, Debug)]
pub struct NodeSetup {
    /// Time, s.
    pub t: f64,
    /// Feet in contact.
    pub contact: Contact,
    /// References.
    pub reference: NodeReference,
}

/// The terminal cost term of eq. 18: `rho/2 (x - x_ref)^T S (x - x_ref)`.
#[derive(Clone, Debug)]
pub struct TerminalQuadratic {
    /// rho S.
    pub weight: SMatrix<f64, NX, NX>,
}

/// The biped's optimal control problem.
pub struct BipedOcp {
    /// The planning model (whole-body, or lumped-mass).
    pub model: Model,
    /// Nominal shooting interval, s (intervals are cut at contact switches; see `nodes`).
    pub dt: f64,
    /// Stage costs (eq. 17 and the barrier penalties of the soft constraints).
    pub costs: Vec<Box<dyn StageCost>>,
    /// Hard equalities (eqs. 19-21).
    pub equalities: Vec<Box<dyn EqualityConstraint>>,
    /// Terminal cost (eq. 18), if any.
    pub terminal: Option<TerminalQuadratic>,
    /// Node set-up (times, contacts, references) of the current solve; N + 1 entries.
    pub nodes: Vec<NodeSetup>,
    /// Model touchdowns by the impact map of eqs. 6-8 (the paper used the identity and let eq. 20
    /// damp the foot velocity; its future work).
    pub impacts: bool,
}

/// The discrete dynamics: semi-implicit Euler of eq. 16 over `dt`,
/// `qd+ = qd + dt qdd`, `q+ = q + dt qd+`.
#[inline]
pub fn discrete_successor(x: &[f64; NX], xdot: &[f64; NX], dt: f64) -> [f64; NX] {
    let mut y = [0.0; NX];
    for i in 0..NQ {
        let v = x[NQ + i] + dt * xdot[NQ + i];
        y[NQ + i] = v;
        y[i] = x[i] + dt * v;
    }
    y
}

/// Semi-implicit Euler discretization of the linearized eq. 16 (the same map as
/// [`discrete_successor`]): `A_d = [[I + dt^2 A_q, dt I + dt^2 A_v], [dt A_q, I + dt A_v]]`.
pub fn discretize(
    a: &SMatrix<f64, NX, NX>,
    b: &SMatrix<f64, NX, NU>,
    dt: f64,
) -> (SMatrix<f64, NX, NX>, SMatrix<f64, NX, NU>) {
    let mut ad = SMatrix::<f64, NX, NX>::zeros();
    let mut bd = SMatrix::<f64, NX, NU>::zeros();
    discretize_into(a, b, dt, &mut ad, &mut bd);
    (ad, bd)
}

/// [`discretize`] into existing matrices (every entry is overwritten).
pub fn discretize_into(
    a: &SMatrix<f64, NX, NX>,
    b: &SMatrix<f64, NX, NU>,
    dt: f64,
    ad: &mut SMatrix<f64, NX, NX>,
    bd: &mut SMatrix<f64, NX, NU>,
) {
    const NQ: usize = NX / 2;
    ad.fill(0.0);
    for r in 0..NQ {
        for c in 0..NX {
            let acc = a[(NQ + r, c)];
            ad[(NQ + r, c)] = dt * acc;
            ad[(r, c)] = dt * dt * acc;
        }
        ad[(r, r)] += 1.0;
        ad[(r, NQ + r)] += dt;
        ad[(NQ + r, NQ + r)] += 1.0;
        for c in 0..NU {
            bd[(NQ + r, c)] = dt * b[(NQ + r, c)];
            bd[(r, c)] = dt * dt * b[(NQ + r, c)];
        }
    }
}

impl BipedOcp {
    /// Length of interval `k`.
    #[inline]
    pub fn interval(&self, k: usize) -> f64 {
        self.nodes[k + 1].t - self.nodes[k].t
    }

    /// The contact set after interval `k` when a foot touches down at its end (the impact map
    /// applies then), if the problem models impacts.
    fn touchdown_after(&self, k: usize) -> Option<Contact> {
        if !self.impacts {
            return None;
        }
        let (a, b) = (self.nodes[k].contact, self.nodes.get(k + 1)?.contact);
        ((!a[0] && b[0]) || (!a[1] && b[1])).then_some(b)
    }

    fn node_cost(&self, node: &Node, mut quad: Option<&mut StageQuadratic>) -> f64 {
        let mut c = 0.0;
        for term in &self.costs {
            c += term.apply(node, quad.as_deref_mut());
        }
        c
    }
}

impl ShootingProblem<NX, NU> for BipedOcp {
    fn horizon(&self) -> usize {
        self.nodes.len() - 1
    }

    fn linearize_stage(
        &self,
        k: usize,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        stage: &mut Stage<NX, NU>,
    ) -> NodeValue {
        let setup = &self.nodes[k];
        let xa: [f64; NX] = core::array::from_fn(|i| x[i]);
        let ua: [f64; NU] = core::array::from_fn(|i| u[i]);
        let jac = NodeJacobians::compute(&self.model, &xa, &ua);
        let node = Node::linearized(&jac, k, setup.t, &xa, &ua, setup.contact, &setup.reference);
        let dt = self.interval(k);
        discretize_into(&jac.lin.a, &jac.lin.b, dt, &mut stage.A, &mut stage.B);
        let mut succ = discrete_successor(&xa, &node.xdot, dt);
        if let Some(contact) = self.touchdown_after(k) {
            // Eqs. 6-8 at the end of the interval: x_{k+1} = Delta(F(x_k, u_k)), A <- J A, B <- J B.
            let q: [f64; NQ] = core::array::from_fn(|i| succ[i]);
            let v: [f64; NQ] = core::array::from_fn(|i| succ[NQ + i]);
            if let Some((v_plus, _, jv)) = impact_jacobian(&self.model, &q, &v, contact) {
                let mut jd = SMatrix::<f64, NX, NX>::identity();
                for r in 0..NQ {
                    for c in 0..NX {
                        jd[(NQ + r, c)] = jv[(r, c)];
                    }
                }
                stage.A = jd * stage.A;
                stage.B = jd * stage.B;
                succ[NQ..].copy_from_slice(&v_plus);
            }
        }
        stage.b = SVector::from_column_slice(&succ);
        stage.Q.fill(0.0);
        stage.S.fill(0.0);
        stage.R.fill(0.0);
        stage.q.fill(0.0);
        stage.r.fill(0.0);
        let mut quad = StageQuadratic {
            q_xx: &mut stage.Q,
            q_ux: &mut stage.S,
            q_uu: &mut stage.R,
            g_x: &mut stage.q,
            g_u: &mut stage.r,
        };
        let cost = self.node_cost(&node, Some(&mut quad));
        stage.eq.clear();
        let mut viol = 0.0;
        for e in &self.equalities {
            viol += e.apply(&node, Some(&mut stage.eq));
        }
        // The running cost is integrated over the interval: scale its quadratic model by dt too.
        stage.Q *= dt;
        stage.S *= dt;
        stage.R *= dt;
        stage.q *= dt;
        stage.r *= dt;
        NodeValue { cost: cost * dt, eq_violation: viol, ..Default::default() }
    }

    fn evaluate_stage(&self, k: usize, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> (SVector<f64, NX>, NodeValue) {
        let setup = &self.nodes[k];
        let xa: [f64; NX] = core::array::from_fn(|i| x[i]);
        let ua: [f64; NU] = core::array::from_fn(|i| u[i]);
        let node = Node::evaluated(&self.model, k, setup.t, &xa, &ua, setup.contact, &setup.reference);
        let cost = self.node_cost(&node, None);
        let viol: f64 = self.equalities.iter().map(|e| e.apply(&node, None)).sum();
        let dt = self.interval(k);
        let mut succ = discrete_successor(&xa, &node.xdot, dt);
        if let Some(contact) = self.touchdown_after(k) {
            let q: [f64; NQ] = core::array::from_fn(|i| succ[i]);
            let v: [f64; NQ] = core::array::from_fn(|i| succ[NQ + i]);
            if let Some((v_plus, _)) = impact(&self.model, &q, &v, contact) {
                succ[NQ..].copy_from_slice(&v_plus);
            }
        }
        (SVector::from_column_slice(&succ), NodeValue { cost: cost * dt, eq_violation: viol, ..Default::default() })
    }

    fn linearize_terminal(
        &self,
        x: &SVector<f64, NX>,
        hess: &mut SMatrix<f64, NX, NX>,
        grad: &mut SVector<f64, NX>,
    ) -> f64 {
        match &self.terminal {
            None => {
                hess.fill(0.0);
                grad.fill(0.0);
                0.0
            }
            Some(t) => {
                let r = &self.nodes.last().expect("nodes").reference;
                let e = x - SVector::<f64, NX>::from_column_slice(&r.x);
                *hess = t.weight;
                *grad = t.weight * e;
                0.5 * e.dot(&(t.weight * e))
            }
        }
    }

    fn terminal_cost(&self, x: &SVector<f64, NX>) -> f64 {
        match &self.terminal {
            None => 0.0,
            Some(t) => {
                let r = &self.nodes.last().expect("nodes").reference;
                let e = x - SVector::<f64, NX>::from_column_slice(&r.x);
                0.5 * e.dot(&(t.weight * e))
            }
        }
    }
}
