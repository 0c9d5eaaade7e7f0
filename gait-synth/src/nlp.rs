//! The HZD gait NLP: one step of a symmetric period-one gait by direct collocation, as an
//! [`NlpProblem`] with exact sparse first derivatives.
//!
//! Decision variables (see [`Layout`]): at every collocation point `q, qd, qdd, tau` and the stance
//! force `lambda`; then, shared by all points, the step duration T, the phase bounds `theta_minus,
//! theta_plus` and the Bezier coefficients of the four outputs. The constraints come in blocks,
//! each a generic residual of [`crate::constraints`] on a few variables:
//!
//! With `d = 3 + 2 n` coordinates (n joints per leg; the counts in brackets are AMBER-3M's, d = 7):
//!
//! | block | rows | where |
//! |---|---|---|
//! | point | eq. 2 (d), stance-foot acceleration (2), swing height (1), friction (2) | every point |
//! | virtual | `y = q_j - B_j(s(q)) = 0` (2 n: 4) | every knot |
//! | output rate | `dy/dt = 0` (2 n: 4) | every knot (Hermite-Simpson); the first point (trapezoidal) |
//! | collocation | Hermite-Simpson (4 d: 28) or trapezoidal (2 d: 14) | every interval |
//! | boundary | periodicity through impact + relabelling, impulse cone, phase bounds, speed, touchdown, lift-off (2 d + 9: 23) | once |
//!
//! The blocks' local AD vectors have compile-time capacities that follow from d (`kv`, `kr`, ...):
//! every evaluation turns the layout's run-time `nq` into the generic size once, by
//! [`models::with_nq!`].
//!
//! The virtual constraints: with Hermite-Simpson, `y = 0` and `dy/dt = 0` at every knot. This
//! fixes the joint trajectories completely (per interval and joint the four collocation rows
//! determine the midpoint position and rate, and y, dy/dt the knot's), so the gait lies on the
//! zero dynamics to the collocation accuracy, and `dy/dt = 0` just after impact is hybrid
//! invariance. Imposing `y = 0` at the knots and the midpoints instead (the same count) makes the
//! equality Jacobian numerically rank-deficient (measured at the default guess, N = 20: smallest
//! singular value 2.7e-8, largest 424) and Ipopt does not converge with the exact Hessian; `y = 0`
//! at the knots alone leaves one joint rate per interval free, and the optimised rates then leave
//! the zero dynamics (measured: 0.3 rad/s off at touchdown). With the trapezoidal scheme (knots
//! only), `y = 0` at every knot and `dy/dt = 0` at the first.
//!
//! The stance-foot position and velocity constraints at the first point are implied by the
//! periodicity rows (the relabelled pre-impact swing foot touches the ground at x = step length,
//! and the impact map stops it), so they are not repeated (that would break LICQ). Each block's
//! Jacobian is computed by forward-mode AD ([`Dual`]) over its local variables; the sparsity is
//! found once, at construction, from two evaluations at random points (an entry that is zero at
//! both is structurally zero: the AD derivative of an unused variable is exactly 0).
//!
//! The exact Hessian of the Lagrangian is provided too (used with `HessianMode::Exact`, by default
//! for the continuation steps of a sweep, [`crate::library::warm_start_settings`]): the output
//! blocks in closed form by the chain rule through the phase (`hess_virtual`, `hess_rate`), the
//! point blocks in two passes that use their affine dependence on `qdd` and `lambda`
//! (`hess_point`), the boundary block by a second-order forward pass ([`HyperDual`]) seeded only
//! in the variables that enter nonlinearly, the bilinear collocation terms (T times rates) and
//! the cost in closed form: 3.2 ms an evaluation at N = 20, against 20 ms with a second-order pass
//! per block (which the unit tests check the others against). Its structure is found on first
//! use, like the Jacobian's, from two evaluations at random points. From the default guess Ipopt
//! uses its limited-memory approximation instead, which measures faster there (see
//! [`crate::library::default_settings`]).

use std::sync::{Arc, OnceLock};

use models::dynamics::crba;
use models::hyperdual::HyperDual;
use models::kinematics::{foot_jacobian, foot_velocity, forward_kinematics, forward_velocities};
use models::sampling::Rng;
#[cfg(test)]
use models::NJ;
use models::{bezier, with_nq, Dual, Model, NB};

use crate::collocation::{Cost, GaitOptions, Layout, Scheme, MAX_NLP_DEGREE};
use crate::constraints::{self, boundary_rows, boundary_width, nz, olam, oqd, oqdd, otau, point_rows, OQ};
use crate::ipopt::{EvalError, EvalResult, Multipliers, NlpProblem};

/// AD capacity of a virtual-constraint block of `nq` coordinates: `[q, theta_minus, theta_plus,
/// alpha]` at the largest degree (49 for nq = 7).
const fn kv(nq: usize) -> usize {
    nq + 2 + (nq - NB) * (MAX_NLP_DEGREE + 1)
}
/// Of an output-rate block `[q, qd, theta_minus, theta_plus, alpha]` (56 for nq = 7).
const fn kr(nq: usize) -> usize {
    2 * nq + 2 + (nq - NB) * (MAX_NLP_DEGREE + 1)
}
/// Of a collocation block (three points `(q, qd, qdd)` and T: 64 for nq = 7).
const fn kc(nq: usize) -> usize {
    9 * nq + 1
}
/// Second-order directions of a point pass: pitch, joints, their rates, qdd, lambda (19).
const fn khp(nq: usize) -> usize {
    3 * nq - 2
}
/// Of a virtual-constraint pass: pitch, the stance leg's joints, the phase bounds, one output's
/// coefficients (15).
const fn khv(nq: usize) -> usize {
    (nq - NB) / 2 + 3 + MAX_NLP_DEGREE + 1
}
/// Of an output-rate pass: as [`khv`] plus the rates of x, pitch and the stance joints (19).
const fn khr(nq: usize) -> usize {
    (nq - NB) + 5 + MAX_NLP_DEGREE + 1
}
/// Of a boundary pass: one point's q from the pitch on and its qd (12).
const fn khb(nq: usize) -> usize {
    2 * nq - 2
}
/// Widest block of any leg length (the rate block of 11 coordinates: 104).
const MAX_BLOCK: usize = 128;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Point(usize),
    Virtual(usize),
    Rate(usize),
    Colloc(usize),
    Boundary,
}

#[derive(Clone, Debug)]
struct Block {
    kind: Kind,
    vars: Vec<usize>,
    row0: usize,
    nrows: usize,
    /// (local row, local column) of every structural nonzero, in Jacobian order.
    entries: Vec<(usize, usize)>,
}

/// Bounds of the state variables that are not model limits.
const BASE_Z: (f64, f64) = (0.3, 1.0);
const BASE_RATE: f64 = 5.0;
const ACC_LIMIT: f64 = 500.0;
const T_BOUNDS: (f64, f64) = (0.1, 4.0);
/// Smoothing of |power| in the cost of transport, W.
const POWER_EPS: f64 = 0.5;

/// The gait NLP.
pub struct GaitNlp {
    model: Model,
    opts: GaitOptions,
    layout: Layout,
    blocks: Arc<Vec<Block>>,
    m: usize,
    nnz: usize,
    weights: Vec<f64>,
    tau_limit: Vec<f64>,
    x0: Vec<f64>,
    mult0: Option<Multipliers>,
    cache_x: Vec<f64>,
    cache_ok: bool,
    cache_g: Vec<f64>,
    cache_j: Vec<f64>,
    scratch_v: Vec<f64>,
    scratch_j: Vec<f64>,
    /// The exact Hessian's structure and passes, built on first use (never with the
    /// limited-memory Hessian) and shared by the NLPs made with [`GaitNlp::with_speed`].
    hess: Arc<OnceLock<Hessian>>,
}

/// One second-order AD pass over a block: the block-local indices seeded (`active`), the row
/// whose multiplier is used (`None`: all rows), and where each lower-triangle entry goes.
#[derive(Clone, Debug)]
struct HessPass {
    block: usize,
    active: Vec<usize>,
    rows: Option<Vec<usize>>,
    /// (position a, position b in `active`, a >= b by global index, global Hessian entry).
    entries: Vec<(usize, usize, usize)>,
}

/// The exact Hessian of the Lagrangian: structure (deduplicated lower triangle) and passes.
#[derive(Clone, Debug)]
struct Hessian {
    structure: Vec<(usize, usize)>,
    passes: Vec<HessPass>,
    /// Collocation blocks: (T entry index pairs) per interval: (global entry, row, coefficient).
    colloc: Vec<Vec<(usize, usize, f64)>>,
    /// Objective entries: for point k, joint j: (tau-tau, T-tau) or (tau-tau, qd-qd, tau-qd).
    objective: Vec<[usize; 3]>,
}

impl GaitNlp {
    /// The NLP for `opts` on `model`, starting from `x0` (length [`Layout::n`]).
    ///
    /// # Panics
    /// If `x0` has the wrong length or the degree exceeds [`MAX_NLP_DEGREE`].
    pub fn new(model: &Model, opts: &GaitOptions, x0: Vec<f64>) -> Self {
        assert!(opts.degree >= 2 && opts.degree <= MAX_NLP_DEGREE, "Bezier degree must be 2..={MAX_NLP_DEGREE}");
        assert!(opts.intervals >= 2, "at least two collocation intervals");
        let layout = Layout::new(model.nq(), opts.scheme, opts.intervals, opts.degree);
        assert_eq!(x0.len(), layout.n(), "initial point has the wrong length");
        let tau_limit = match opts.torque_limit {
            Some(l) => vec![l; model.nj()],
            None => model.joints.iter().map(|j| j.torque_limit).collect(),
        };
        let mut nlp = GaitNlp {
            model: model.clone(),
            opts: opts.clone(),
            layout,
            blocks: Arc::new(Vec::new()),
            m: 0,
            nnz: 0,
            weights: layout.weights(),
            tau_limit,
            x0,
            mult0: None,
            cache_x: Vec::new(),
            cache_ok: false,
            cache_g: Vec::new(),
            cache_j: Vec::new(),
            scratch_v: vec![0.0; MAX_BLOCK],
            scratch_j: Vec::new(),
            hess: Arc::new(OnceLock::new()),
        };
        nlp.build_blocks();
        nlp
    }

    /// The same NLP at another speed, starting from `x0`: the structure (found by the sparsity
    /// detection, which does not depend on the speed when it is positive) is reused, so this is
    /// much cheaper than [`GaitNlp::new`].
    ///
    /// # Panics
    /// If `x0` has the wrong length.
    pub fn with_speed(&self, speed: f64, x0: Vec<f64>) -> Self {
        let opts = GaitOptions { speed, ..self.opts.clone() };
        if !(speed > 0.0 && self.opts.speed > 0.0) {
            return GaitNlp::new(&self.model, &opts, x0);
        }
        assert_eq!(x0.len(), self.layout.n(), "initial point has the wrong length");
        GaitNlp {
            model: self.model.clone(),
            opts,
            layout: self.layout,
            blocks: self.blocks.clone(),
            m: self.m,
            nnz: self.nnz,
            weights: self.weights.clone(),
            tau_limit: self.tau_limit.clone(),
            x0,
            mult0: None,
            cache_x: Vec::new(),
            cache_ok: false,
            cache_g: vec![0.0; self.m],
            cache_j: vec![0.0; self.nnz],
            scratch_v: vec![0.0; MAX_BLOCK],
            scratch_j: vec![0.0; self.scratch_j.len()],
            hess: self.hess.clone(),
        }
    }

    /// Warm-start multipliers (of a solution of the same layout), passed to Ipopt, which uses
    /// them with the option `warm_start_init_point yes`.
    ///
    /// # Panics
    /// If their lengths do not match the NLP.
    pub fn set_initial_multipliers(&mut self, m: Multipliers) {
        let n = self.layout.n();
        assert!(m.lambda.len() == self.m && m.z_l.len() == n && m.z_u.len() == n, "multipliers of another NLP");
        self.mult0 = Some(m);
    }

    /// The layout of the variables.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The options.
    pub fn options(&self) -> &GaitOptions {
        &self.opts
    }

    /// The torque limits in force.
    pub fn torque_limits(&self) -> &[f64] {
        &self.tau_limit
    }

    fn build_blocks(&mut self) {
        let l = self.layout;
        let (nq, nj) = (l.nq, l.nj());
        let mut row = 0;
        let mut blocks = Vec::new();
        let alpha_vars: Vec<usize> = (0..nj).flat_map(|j| (0..=l.degree).map(move |i| l.alpha(j, i))).collect();
        let pqd = |k: usize| -> Vec<usize> { (0..3 * nq).map(|i| l.z(k) + i).collect() };
        for k in 0..l.points {
            let vars: Vec<usize> = (0..l.nz()).map(|i| l.z(k) + i).collect();
            let nrows = point_rows(nq);
            blocks.push(Block { kind: Kind::Point(k), vars, row0: row, nrows, entries: Vec::new() });
            row += nrows;
            // Virtual constraints at the knots only (see the module docs).
            let knot = l.scheme == Scheme::Trapezoidal || k % 2 == 0;
            if !knot {
                continue;
            }
            let mut vars: Vec<usize> = (0..nq).map(|i| l.z(k) + OQ + i).collect();
            vars.extend([l.theta(), l.theta() + 1]);
            vars.extend(&alpha_vars);
            blocks.push(Block { kind: Kind::Virtual(k), vars, row0: row, nrows: nj, entries: Vec::new() });
            row += nj;
            // Output rates: at every knot for Hermite-Simpson, at the first point (post-impact)
            // for the trapezoidal scheme, whose joint rates the knot positions already fix.
            if l.scheme == Scheme::HermiteSimpson || k == 0 {
                let mut vars: Vec<usize> = (0..2 * nq).map(|i| l.z(k) + i).collect();
                vars.extend([l.theta(), l.theta() + 1]);
                vars.extend(&alpha_vars);
                blocks.push(Block { kind: Kind::Rate(k), vars, row0: row, nrows: nj, entries: Vec::new() });
                row += nj;
            }
        }
        for i in 0..l.intervals {
            let (vars, nrows) = match l.scheme {
                Scheme::HermiteSimpson => {
                    let mut v = pqd(2 * i);
                    v.extend(pqd(2 * i + 1));
                    v.extend(pqd(2 * i + 2));
                    v.push(l.t());
                    (v, 4 * nq)
                }
                Scheme::Trapezoidal => {
                    let mut v = pqd(i);
                    v.extend(pqd(i + 1));
                    v.push(l.t());
                    (v, 2 * nq)
                }
            };
            blocks.push(Block { kind: Kind::Colloc(i), vars, row0: row, nrows, entries: Vec::new() });
            row += nrows;
        }
        {
            let last = l.points - 1;
            let mut vars: Vec<usize> = (0..2 * nq).map(|i| l.z(0) + i).collect();
            vars.extend((0..2 * nq).map(|i| l.z(last) + i));
            vars.extend([l.theta(), l.theta() + 1, l.t()]);
            let nrows = boundary_rows(nq);
            blocks.push(Block { kind: Kind::Boundary, vars, row0: row, nrows, entries: Vec::new() });
            row += nrows;
        }
        self.m = row;
        // Sparsity from two random points.
        let mut rng = Rng::new(0x5eed_6a17);
        let mut nnz = 0;
        for b in &mut blocks {
            let w = b.vars.len();
            let mut nz = vec![false; b.nrows * w];
            for _ in 0..2 {
                let xs: Vec<f64> = b.vars.iter().map(|&v| plausible(&l, v, &mut rng)).collect();
                let mut val = vec![0.0; b.nrows];
                let mut jac = vec![0.0; b.nrows * w];
                eval_block(&self.model, &self.opts, &l, b.kind, &xs, &mut val, &mut jac)
                    .expect("the NLP blocks evaluate at plausible points");
                for (f, j) in nz.iter_mut().zip(&jac) {
                    *f |= *j != 0.0;
                }
            }
            b.entries =
                (0..b.nrows).flat_map(|r| (0..w).map(move |c| (r, c))).filter(|&(r, c)| nz[r * w + c]).collect();
            nnz += b.entries.len();
        }
        self.nnz = nnz;
        debug_assert!(blocks.iter().all(|b| b.vars.len() <= MAX_BLOCK));
        self.scratch_j = vec![0.0; blocks.iter().map(|b| b.vars.len() * b.nrows).max().unwrap_or(0)];
        self.blocks = Arc::new(blocks);
        self.cache_g = vec![0.0; self.m];
        self.cache_j = vec![0.0; nnz];
    }

    fn hessian(&self) -> &Hessian {
        self.hess.get_or_init(|| with_stack(self.layout.nq, || self.build_hessian()))
    }

    fn build_hessian(&self) -> Hessian {
        let l = self.layout;
        let (nq, nj) = (l.nq, l.nj());
        let m1 = l.degree + 1;
        // The stance leg's joints (leg 0: coordinates 3..3 + n) with the pitch before them: the
        // coordinates the phase variable depends on.
        let n = nj / 2;
        let stance_q = 2..NB + n;
        let mut map: std::collections::HashMap<(usize, usize), usize> = std::collections::HashMap::new();
        let mut structure = Vec::new();
        let mut entry = |r: usize, c: usize| -> usize {
            let key = (r.max(c), r.min(c));
            *map.entry(key).or_insert_with(|| {
                structure.push(key);
                structure.len() - 1
            })
        };
        let mut passes = Vec::new();
        let mut colloc = Vec::new();
        let mut rng = Rng::new(0x4e55_1a2d);
        for (bi, b) in self.blocks.iter().enumerate() {
            let specs: Vec<(Vec<usize>, Option<Vec<usize>>)> = match b.kind {
                Kind::Point(_) => {
                    let mut a: Vec<usize> = (2..nq).collect();
                    a.extend(oqd(nq) + 2..oqd(nq) + nq);
                    a.extend(oqdd(nq)..oqdd(nq) + nq);
                    a.extend([olam(nq), olam(nq) + 1]);
                    vec![(a, None)]
                }
                Kind::Virtual(_) => (0..nj)
                    .map(|j| {
                        let mut a: Vec<usize> = stance_q.clone().collect();
                        a.extend([nq, nq + 1]);
                        a.extend(nq + 2 + j * m1..nq + 2 + (j + 1) * m1);
                        (a, Some(vec![j]))
                    })
                    .collect(),
                Kind::Rate(_) => (0..nj)
                    .map(|j| {
                        let mut a: Vec<usize> = stance_q.clone().collect();
                        a.push(nq);
                        a.extend(stance_q.clone().map(|i| nq + i));
                        a.extend([2 * nq, 2 * nq + 1]);
                        a.extend(2 * nq + 2 + j * m1..2 * nq + 2 + (j + 1) * m1);
                        (a, Some(vec![j]))
                    })
                    .collect(),
                Kind::Colloc(_) => {
                    // Bilinear in T and the rates: analytic.
                    let n = l.intervals as f64;
                    let tl = b.vars.len() - 1;
                    let mut list = Vec::new();
                    let mut push = |row: usize, local: usize, coef: f64| {
                        list.push((entry(b.vars[tl], b.vars[local]), row, coef));
                    };
                    // A point's (q, qd, qdd) in the block: 3 nq numbers.
                    let p = 3 * nq;
                    for k in 0..nq {
                        match l.scheme {
                            Scheme::HermiteSimpson => {
                                for (rows, off) in [((k, nq + k), nq), ((2 * nq + k, 3 * nq + k), 2 * nq)] {
                                    push(rows.0, off + k, -1.0 / (6.0 * n));
                                    push(rows.0, p + off + k, -4.0 / (6.0 * n));
                                    push(rows.0, 2 * p + off + k, -1.0 / (6.0 * n));
                                    push(rows.1, off + k, -1.0 / (8.0 * n));
                                    push(rows.1, 2 * p + off + k, 1.0 / (8.0 * n));
                                }
                            }
                            Scheme::Trapezoidal => {
                                for (row, off) in [(k, nq), (nq + k, 2 * nq)] {
                                    push(row, off + k, -0.5 / n);
                                    push(row, p + off + k, -0.5 / n);
                                }
                            }
                        }
                    }
                    colloc.push(list);
                    continue;
                }
                Kind::Boundary => {
                    // Rows 2 nq + 3 (theta(q0)) and 2 nq + 8 (lift-off) depend on the first point
                    // only, the others on the last point only (nonlinearly): two small passes (also
                    // keeps the stack small).
                    let first: Vec<usize> = (2..2 * nq).collect();
                    let last: Vec<usize> = (2 * nq + 2..4 * nq).collect();
                    let (r0, r1) = (2 * nq + 3, 2 * nq + 8);
                    let rows_last: Vec<usize> = (0..boundary_rows(nq)).filter(|r| *r != r0 && *r != r1).collect();
                    vec![(last, Some(rows_last)), (first, Some(vec![r0, r1]))]
                }
            };
            for (active, rows) in specs {
                let na = active.len();
                let mut nz = vec![false; na * na];
                for _ in 0..2 {
                    let xs: Vec<f64> = b.vars.iter().map(|&v| plausible(&l, v, &mut rng)).collect();
                    let w: Vec<f64> = (0..b.nrows)
                        .map(|r| if rows.as_ref().is_none_or(|v| v.contains(&r)) { rng.range(0.5, 1.5) } else { 0.0 })
                        .collect();
                    let mut h = vec![0.0; na * na];
                    pass_hessian(&self.model, &self.opts, &l, b.kind, rows.as_deref(), &xs, &active, &w, &mut h)
                        .expect("the NLP blocks evaluate at plausible points");
                    for (f, v) in nz.iter_mut().zip(&h) {
                        *f |= *v != 0.0;
                    }
                }
                let mut entries = Vec::new();
                for a in 0..na {
                    for c in 0..na {
                        let (ga, gc) = (b.vars[active[a]], b.vars[active[c]]);
                        if ga >= gc && nz[a * na + c] {
                            entries.push((a, c, entry(ga, gc)));
                        }
                    }
                }
                passes.push(HessPass { block: bi, active, rows, entries });
            }
        }
        let mut objective = Vec::new();
        for k in 0..l.points {
            let z = l.z(k);
            for j in 0..nj {
                let tj = z + otau(nq) + j;
                objective.push(match self.opts.cost {
                    Cost::SquaredTorque => [entry(tj, tj), entry(l.t(), tj), usize::MAX],
                    Cost::CostOfTransport => {
                        let qj = z + oqd(nq) + NB + j;
                        [entry(tj, tj), entry(qj, qj), entry(tj, qj)]
                    }
                });
            }
        }
        Hessian { structure, passes, colloc, objective }
    }

    fn hessian_into(&self, x: &[f64], obj_factor: f64, lambda: &[f64], values: &mut [f64]) -> EvalResult {
        let hs = self.hessian();
        values.fill(0.0);
        let l = &self.layout;
        let (nq, nj) = (l.nq, l.nj());
        with_stack(nq, || self.hessian_passes(hs, x, lambda, values))?;
        let mut ci = 0;
        for b in self.blocks.iter() {
            if let Kind::Colloc(_) = b.kind {
                for &(gi, row, coef) in &hs.colloc[ci] {
                    values[gi] += lambda[b.row0 + row] * coef;
                }
                ci += 1;
            }
        }
        let scale = 1.0 / (self.model.total_mass() * self.model.gravity * self.opts.speed);
        for k in 0..l.points {
            let z = l.z(k);
            let t = x[l.t()];
            for j in 0..nj {
                let e = hs.objective[k * nj + j];
                let tau = x[z + otau(nq) + j];
                match self.opts.cost {
                    Cost::SquaredTorque => {
                        values[e[0]] += obj_factor * 2.0 * self.weights[k] * t;
                        values[e[1]] += obj_factor * 2.0 * self.weights[k] * tau;
                    }
                    Cost::CostOfTransport => {
                        let qd = x[z + oqd(nq) + NB + j];
                        let p = tau * qd;
                        let r2 = p * p + POWER_EPS * POWER_EPS;
                        let (d1, d2) = (p / r2.sqrt(), POWER_EPS * POWER_EPS / (r2 * r2.sqrt()));
                        let c = obj_factor * self.weights[k] * scale;
                        values[e[0]] += c * d2 * qd * qd;
                        values[e[1]] += c * d2 * tau * tau;
                        values[e[2]] += c * (d2 * p + d1);
                    }
                }
            }
        }
        Ok(())
    }

    /// The second-order passes of [`GaitNlp::hessian_into`], added into `values`.
    fn hessian_passes(&self, hs: &Hessian, x: &[f64], lambda: &[f64], values: &mut [f64]) -> EvalResult {
        let l = &self.layout;
        let nq = l.nq;
        let mut xs = [0.0; MAX_BLOCK];
        let mut w = [0.0; MAX_BLOCK];
        let kh = khp(nq).max(khv(nq)).max(khr(nq)).max(khb(nq));
        let mut h = vec![0.0; kh * kh];
        for p in &hs.passes {
            let b = &self.blocks[p.block];
            for (i, &v) in b.vars.iter().enumerate() {
                xs[i] = x[v];
            }
            for r in 0..b.nrows {
                w[r] = if p.rows.as_ref().is_none_or(|v| v.contains(&r)) { lambda[b.row0 + r] } else { 0.0 };
            }
            let na = p.active.len();
            let xb = &xs[..b.vars.len()];
            pass_hessian(
                &self.model,
                &self.opts,
                l,
                b.kind,
                p.rows.as_deref(),
                xb,
                &p.active,
                &w[..b.nrows],
                &mut h[..na * na],
            )
            .ok_or(EvalError)?;
            for &(a, c, gi) in &p.entries {
                values[gi] += h[a * na + c];
            }
        }
        Ok(())
    }

    fn update(&mut self, x: &[f64]) -> EvalResult {
        if self.cache_ok && self.cache_x == x {
            return Ok(());
        }
        self.cache_ok = false;
        let mut off = 0;
        for b in self.blocks.iter() {
            let w = b.vars.len();
            for (i, &v) in b.vars.iter().enumerate() {
                self.scratch_v[i] = x[v];
            }
            let (val, jac) = (&mut self.cache_g[b.row0..b.row0 + b.nrows], &mut self.scratch_j[..b.nrows * w]);
            eval_block(&self.model, &self.opts, &self.layout, b.kind, &self.scratch_v[..w], val, jac)
                .ok_or(EvalError)?;
            for &(r, c) in &b.entries {
                self.cache_j[off] = jac[r * w + c];
                off += 1;
            }
        }
        self.cache_x.clear();
        self.cache_x.extend_from_slice(x);
        self.cache_ok = true;
        Ok(())
    }

    /// Constraint values at `x` (for checks and reports).
    pub fn constraint_values(&mut self, x: &[f64]) -> Option<Vec<f64>> {
        self.update(x).ok()?;
        Some(self.cache_g.clone())
    }

    /// Largest violation of the constraint and variable bounds at `x`.
    pub fn max_violation(&mut self, x: &[f64]) -> f64 {
        let Some(g) = self.constraint_values(x) else { return f64::INFINITY };
        let (mut gl, mut gu) = (vec![f64::NEG_INFINITY; self.m], vec![f64::INFINITY; self.m]);
        self.constraint_bounds(&mut gl, &mut gu);
        let n = self.layout.n();
        let (mut xl, mut xu) = (vec![f64::NEG_INFINITY; n], vec![f64::INFINITY; n]);
        self.variable_bounds(&mut xl, &mut xu);
        let viol = |v: f64, lo: f64, hi: f64| (lo - v).max(v - hi).max(0.0);
        let a = g.iter().zip(gl.iter().zip(&gu)).map(|(&v, (&lo, &hi))| viol(v, lo, hi)).fold(0.0, f64::max);
        let b = x.iter().zip(xl.iter().zip(&xu)).map(|(&v, (&lo, &hi))| viol(v, lo, hi)).fold(0.0, f64::max);
        a.max(b)
    }

    /// The objective at `x` (without Ipopt).
    pub fn cost(&self, x: &[f64]) -> f64 {
        let l = &self.layout;
        let (nj, otau, oqd) = (l.nj(), otau(l.nq), oqd(l.nq));
        match self.opts.cost {
            Cost::SquaredTorque => {
                let mut f = 0.0;
                for k in 0..l.points {
                    let z = &x[l.z(k)..];
                    let t = x[l.t()];
                    f += t * self.weights[k] * (0..nj).map(|j| z[otau + j] * z[otau + j]).sum::<f64>();
                }
                f
            }
            Cost::CostOfTransport => {
                let mut f = 0.0;
                for k in 0..l.points {
                    let z = &x[l.z(k)..];
                    for j in 0..nj {
                        let p = z[otau + j] * z[oqd + NB + j];
                        f += self.weights[k] * ((p * p + POWER_EPS * POWER_EPS).sqrt() - POWER_EPS);
                    }
                }
                f / (self.model.total_mass() * self.model.gravity * self.opts.speed)
            }
        }
    }
}

/// Stack of the thread that runs the second-order passes of a robot with longer legs than the
/// two-joint class: the boundary pass carries hyper-dual numbers of `2 nq - 2` directions through
/// the impact map's KKT system (arrays sized for the largest robot); for nq = 9 that overflowed a
/// test thread's 2 MB (the heron's derivative check).
const PASS_STACK: usize = 64 << 20;

/// `f()`, on a thread of [`PASS_STACK`] when `nq` is beyond the two-joint class (whose passes run
/// on the caller's thread as they always did).
fn with_stack<R: Send>(nq: usize, f: impl FnOnce() -> R + Send) -> R {
    if nq <= models::NQ {
        return f();
    }
    std::thread::scope(|s| {
        let t = std::thread::Builder::new().stack_size(PASS_STACK).spawn_scoped(s, f).expect("a thread for the passes");
        t.join().unwrap_or_else(|e| std::panic::resume_unwind(e))
    })
}

/// A plausible random value of variable `v` (for the sparsity detection).
fn plausible(l: &Layout, v: usize, rng: &mut Rng) -> f64 {
    if v < l.t() {
        let nq = l.nq;
        let n = l.nj() / 2;
        let o = v % l.nz();
        return match o {
            0 => rng.range(-0.3, 0.3),
            1 => rng.range(0.7, 0.85),
            2 => rng.range(-0.2, 0.2),
            // Hips (the first joint of a leg), then the joints below them.
            o if o < nq && (o - NB).is_multiple_of(n) => rng.range(-0.5, 0.5),
            o if o < nq => rng.range(0.1, 1.0),
            o if o < 2 * nq => rng.range(-1.0, 1.0),
            o if o < 3 * nq => rng.range(-5.0, 5.0),
            o if o < olam(nq) + 1 => rng.range(-20.0, 20.0),
            _ => rng.range(150.0, 250.0),
        };
    }
    match v - l.params() {
        0 => rng.range(0.4, 0.8),
        1 => rng.range(-0.25, -0.1),
        2 => rng.range(0.1, 0.25),
        _ => rng.range(-0.5, 0.5),
    }
}

/// Evaluate one block: values into `val`, the dense local Jacobian (row-major, width
/// `xs.len()`) into `jac`.
fn eval_block(
    model: &Model,
    opts: &GaitOptions,
    l: &Layout,
    kind: Kind,
    xs: &[f64],
    val: &mut [f64],
    jac: &mut [f64],
) -> Option<()> {
    let (mu, degree) = (opts.mu, l.degree);
    match kind {
        Kind::Point(_) => with_nq!(l.nq, N => ad::<{ nz(N) }, { point_rows(N) }>(xs, val, jac, |z| {
            Some(constraints::point_residual::<_, N, { point_rows(N) }>(model, mu, z))
        })),
        Kind::Virtual(_) => with_nq!(l.nq, N => ad::<{ kv(N) }, { N - NB }>(xs, val, jac, |v| {
            Some(constraints::virtual_residual::<_, N, { N - NB }>(model, degree, v))
        })),
        Kind::Rate(_) => with_nq!(l.nq, N => ad::<{ kr(N) }, { N - NB }>(xs, val, jac, |v| {
            Some(constraints::output_rate_residual::<_, N, { N - NB }>(model, degree, v))
        })),
        Kind::Colloc(_) => match l.scheme {
            Scheme::HermiteSimpson => with_nq!(l.nq, N => ad::<{ kc(N) }, { 4 * N }>(xs, val, jac, |c| {
                Some(constraints::hermite_simpson::<_, N, { 4 * N }>(l.intervals, c))
            })),
            Scheme::Trapezoidal => with_nq!(l.nq, N => ad::<{ kc(N) }, { 2 * N }>(xs, val, jac, |c| {
                Some(constraints::trapezoidal::<_, N, { 2 * N }>(l.intervals, c))
            })),
        },
        Kind::Boundary => with_nq!(l.nq, N => ad::<{ boundary_width(N) }, { boundary_rows(N) }>(xs, val, jac, |b| {
            constraints::boundary_residual::<_, N, { boundary_rows(N) }>(model, mu, opts.speed, b)
        })),
    }
}

/// Forward-mode AD of `f` on the local vector `xs` (at most `K` entries).
#[inline]
fn ad<const K: usize, const M: usize>(
    xs: &[f64],
    val: &mut [f64],
    jac: &mut [f64],
    f: impl FnOnce(&[Dual<K>]) -> Option<[Dual<K>; M]>,
) -> Option<()> {
    let w = xs.len();
    debug_assert!(w <= K);
    let mut v = [Dual::<K>::constant(0.0); K];
    for (i, &x) in xs.iter().enumerate() {
        v[i] = Dual::variable(x, i);
    }
    let r = f(&v[..w])?;
    for m in 0..M {
        if !r[m].re.is_finite() {
            return None;
        }
        val[m] = r[m].re;
        jac[m * w..(m + 1) * w].copy_from_slice(&r[m].eps[..w]);
    }
    Some(())
}

/// Weighted Hessian `sum_r w_r d2 r_r / d(active)^2` of one block into `h` (`na x na`, full).
#[allow(clippy::too_many_arguments)]
fn hess_block(
    model: &Model,
    opts: &GaitOptions,
    l: &Layout,
    kind: Kind,
    xs: &[f64],
    active: &[usize],
    w: &[f64],
    h: &mut [f64],
) -> Option<()> {
    let (mu, degree) = (opts.mu, l.degree);
    match kind {
        Kind::Point(_) => with_nq!(l.nq, N => had::<{ khp(N) }, { nz(N) }, { point_rows(N) }>(xs, active, w, h, |z| {
            Some(constraints::point_residual::<_, N, { point_rows(N) }>(model, mu, z))
        })),
        Kind::Virtual(_) => with_nq!(l.nq, N => had::<{ khv(N) }, { kv(N) }, { N - NB }>(xs, active, w, h, |v| {
            Some(constraints::virtual_residual::<_, N, { N - NB }>(model, degree, v))
        })),
        Kind::Rate(_) => with_nq!(l.nq, N => had::<{ khr(N) }, { kr(N) }, { N - NB }>(xs, active, w, h, |v| {
            Some(constraints::output_rate_residual::<_, N, { N - NB }>(model, degree, v))
        })),
        Kind::Boundary => with_nq!(l.nq, N => had::<{ khb(N) }, { boundary_width(N) }, { boundary_rows(N) }>(
            xs,
            active,
            w,
            h,
            |b| constraints::boundary_residual::<_, N, { boundary_rows(N) }>(model, mu, opts.speed, b)
        )),
        Kind::Colloc(_) => None,
    }
}

/// The Hessian of one pass (see [`hess_block`]): the point blocks by [`hess_point`], the output
/// blocks, whose passes take one row each, in closed form ([`hess_virtual`], [`hess_rate`]); all
/// far cheaper than the generic second-order pass, against which the unit tests check them. The
/// boundary block by [`hess_block`].
#[allow(clippy::too_many_arguments)]
fn pass_hessian(
    model: &Model,
    opts: &GaitOptions,
    l: &Layout,
    kind: Kind,
    rows: Option<&[usize]>,
    xs: &[f64],
    active: &[usize],
    w: &[f64],
    h: &mut [f64],
) -> Option<()> {
    match (kind, rows) {
        (Kind::Virtual(_), Some(&[j])) => {
            with_nq!(l.nq, N => hess_virtual::<N, { (N - NB) / 2 + 3 }>(model, l.degree, xs, w[j], j, h))
        }
        (Kind::Rate(_), Some(&[j])) => {
            with_nq!(l.nq, N => hess_rate::<N, { N - NB + 5 }>(model, l.degree, xs, w[j], j, h))
        }
        (Kind::Point(_), None) => with_nq!(l.nq, N => {
            hess_point::<N, { nz(N) }, { point_rows(N) }, { 2 * (N - 2) }, { N - 2 }>(model, opts.mu, xs, w, h)
        }),
        _ => hess_block(model, opts, l, kind, xs, active, w, h),
    }
}

/// Hessian of `sum_r w_r r_r` for the point residual on its pass's active variables `[pitch,
/// joints (NQ - 3), their rates, qdd (NQ), lambda (2)]` (see `GaitNlp::build_hessian`; 19 for NQ =
/// 7), in two cheaper passes instead of one second-order pass over all of them: the residual is
/// affine in `qdd` and `lambda` with coefficients that depend on `q` only (`D(q)`, `J(q)`,
/// `-J(q)^T` and the constant friction rows), so (1) a second-order pass over `(q, qd)` with
/// `qdd`, `lambda` fixed gives the `(q, q)`, `(q, qd)`, `(qd, qd)` blocks, and (2) a first-order
/// pass over `q` of the coefficients `w^T D(q) + w_acc^T J(q)` (of `qdd`) and `-J(q) w_dyn` (of
/// `lambda`) gives the mixed blocks; the rest is zero. `H1 = NQ - 2` (pitch and joints), `H2 = 2
/// H1`.
fn hess_point<const NQ: usize, const NZP: usize, const PR: usize, const H2: usize, const H1: usize>(
    model: &Model,
    mu: f64,
    xs: &[f64],
    w: &[f64],
    h: &mut [f64],
) -> Option<()> {
    const { assert!(NZP == nz(NQ) && PR == point_rows(NQ) && H1 == NQ - 2 && H2 == 2 * H1) };
    let na = khp(NQ);
    let mut z: [HyperDual<H2>; NZP] = core::array::from_fn(|i| HyperDual::constant(xs[i]));
    for d in 0..H1 {
        z[OQ + 2 + d] = HyperDual::variable(xs[OQ + 2 + d], d);
        z[oqd(NQ) + 2 + d] = HyperDual::variable(xs[oqd(NQ) + 2 + d], H1 + d);
    }
    let r = constraints::point_residual::<_, NQ, PR>(model, mu, &z);
    h[..na * na].fill(0.0);
    for (m, rm) in r.iter().enumerate() {
        if w[m] == 0.0 {
            continue;
        }
        for a in 0..H2 {
            for c in 0..=a {
                let v = w[m] * rm.h[a][c];
                h[a * na + c] += v;
                if c != a {
                    h[c * na + a] += v;
                }
            }
        }
    }
    let q: [Dual<H1>; NQ] = core::array::from_fn(|i| {
        if (2..NQ).contains(&i) {
            Dual::variable(xs[OQ + i], i - 2)
        } else {
            Dual::constant(xs[OQ + i])
        }
    });
    let kin = forward_kinematics(model, &q);
    let d = crba(model, &kin);
    let j = foot_jacobian(model, &kin, constraints::STANCE);
    // Rows 0..NQ are D qdd + h - J^T lambda - B tau, rows NQ, NQ + 1 the stance-foot acceleration
    // J qdd + Jdot qd.
    for b in 0..NQ {
        let mut g = Dual::<H1>::constant(0.0);
        for k in 0..NQ {
            g += d[k][b] * w[k];
        }
        g += j[0][b] * w[NQ] + j[1][b] * w[NQ + 1];
        for a in 0..H1 {
            h[(H2 + b) * na + a] = g.eps[a];
            h[a * na + H2 + b] = g.eps[a];
        }
    }
    for c in 0..2 {
        let mut g = Dual::<H1>::constant(0.0);
        for k in 0..NQ {
            g -= j[c][k] * w[k];
        }
        for a in 0..H1 {
            h[(H2 + NQ + c) * na + a] = g.eps[a];
            h[a * na + H2 + NQ + c] = g.eps[a];
        }
    }
    h[..na * na].iter().all(|v| v.is_finite()).then_some(())
}

/// Hessian of `w y_j` for the virtual constraint `y_j = q_j - B_j(s)`, `s = (theta(q) -
/// theta_minus) / (theta_plus - theta_minus)`, on the pass's active variables `[pitch, the stance
/// leg's joints, theta_minus, theta_plus, alpha_j]` (see `GaitNlp::build_hessian`; `H` = n + 3 the
/// first of them, 5 for two joints per leg): with `u` the first `H`, `d2y/du2 = -(B'' ds ds^T +
/// B' d2s)`, `d2y / du dalpha_i = -b_i' ds`, and `y` is linear in `alpha`.
fn hess_virtual<const NQ: usize, const H: usize>(
    model: &Model,
    degree: usize,
    xs: &[f64],
    w: f64,
    j: usize,
    h: &mut [f64],
) -> Option<()> {
    let n = (NQ - NB) / 2;
    const { assert!(H == (NQ - NB) / 2 + 3) };
    let mut q: [HyperDual<H>; NQ] = core::array::from_fn(|i| HyperDual::constant(xs[i]));
    for d in 0..=n {
        q[2 + d] = HyperDual::variable(xs[2 + d], d);
    }
    let (tm, tp) = (HyperDual::variable(xs[NQ], n + 1), HyperDual::variable(xs[NQ + 1], n + 2));
    let s = (constraints::theta(model, &q) - tm) / (tp - tm);
    let m1 = degree + 1;
    let bd = bezier::bernstein_derivatives(degree, s.re);
    let a0 = NQ + 2;
    let alpha = &xs[a0 + j * m1..a0 + (j + 1) * m1];
    let b1: f64 = alpha.iter().zip(&bd).map(|(a, b)| a * b[1]).sum();
    let b2: f64 = alpha.iter().zip(&bd).map(|(a, b)| a * b[2]).sum();
    let na = H + m1;
    h.fill(0.0);
    for a in 0..H {
        for c in 0..=a {
            let v = -w * (b2 * s.g[a] * s.g[c] + b1 * s.h[a][c]);
            h[a * na + c] = v;
            h[c * na + a] = v;
        }
    }
    for (i, b) in bd.iter().enumerate().take(m1) {
        for a in 0..H {
            let v = -w * b[1] * s.g[a];
            h[(H + i) * na + a] = v;
            h[a * na + H + i] = v;
        }
    }
    h.iter().all(|v| v.is_finite()).then_some(())
}

/// Hessian of `w dy_j/dt` for the output rate `dy_j/dt = qd_j - B_j'(s) sdot` on the pass's
/// active variables `[pitch, the stance leg's joints, qd_x, the pitch rate, the stance joints'
/// rates, theta_minus, theta_plus, alpha_j]` (`H` = 2 n + 5 the first of them, 9 for two joints per
/// leg): with `v` the first `H` and `g = B'(s) sdot`, `d2g/dv2 = B3 sdot ds ds^T + B2 (ds
/// dsdot^T + dsdot ds^T + sdot d2s) + B1 d2sdot` (`Bk` the k-th derivative of `B_j`),
/// `d2g / dv dalpha_i = b_i'' sdot ds + b_i' dsdot`.
fn hess_rate<const NQ: usize, const H: usize>(
    model: &Model,
    degree: usize,
    xs: &[f64],
    w: f64,
    j: usize,
    h: &mut [f64],
) -> Option<()> {
    let n = (NQ - NB) / 2;
    const { assert!(H == NQ - NB + 5) };
    let mut q: [HyperDual<H>; NQ] = core::array::from_fn(|i| HyperDual::constant(xs[i]));
    let mut qd: [HyperDual<H>; NQ] = core::array::from_fn(|i| HyperDual::constant(xs[NQ + i]));
    for d in 0..=n {
        q[2 + d] = HyperDual::variable(xs[2 + d], d);
    }
    qd[0] = HyperDual::variable(xs[NQ], n + 1);
    for d in 0..=n {
        qd[2 + d] = HyperDual::variable(xs[NQ + 2 + d], n + 2 + d);
    }
    let (tm, tp) = (HyperDual::variable(xs[2 * NQ], 2 * n + 3), HyperDual::variable(xs[2 * NQ + 1], 2 * n + 4));
    let kin = forward_kinematics(model, &q);
    let vel = forward_velocities(model, &kin, &qd);
    let vf = foot_velocity(model, &kin, &vel, constraints::STANCE);
    let dth = tp - tm;
    let s = (-kin.feet[constraints::STANCE][0] - tm) / dth;
    let sd = (qd[0] - vf[0]) / dth;
    let m1 = degree + 1;
    let bd = bezier::bernstein_derivatives(degree, s.re);
    let a0 = 2 * NQ + 2;
    let alpha = &xs[a0 + j * m1..a0 + (j + 1) * m1];
    let bk = |k: usize| -> f64 { alpha.iter().zip(&bd).map(|(a, b)| a * b[k]).sum() };
    let (b1, b2, b3) = (bk(1), bk(2), bk(3));
    let na = H + m1;
    h.fill(0.0);
    for a in 0..H {
        for c in 0..=a {
            let g = b3 * sd.re * s.g[a] * s.g[c]
                + b2 * (s.g[a] * sd.g[c] + sd.g[a] * s.g[c] + sd.re * s.h[a][c])
                + b1 * sd.h[a][c];
            h[a * na + c] = -w * g;
            h[c * na + a] = -w * g;
        }
    }
    for (i, b) in bd.iter().enumerate().take(m1) {
        for a in 0..H {
            let v = -w * (b[2] * sd.re * s.g[a] + b[1] * sd.g[a]);
            h[(H + i) * na + a] = v;
            h[a * na + H + i] = v;
        }
    }
    h.iter().all(|v| v.is_finite()).then_some(())
}

/// Second-order forward AD of `f` seeded in the `active` entries of `xs`.
#[inline]
fn had<const KH: usize, const KW: usize, const M: usize>(
    xs: &[f64],
    active: &[usize],
    w: &[f64],
    h: &mut [f64],
    f: impl FnOnce(&[HyperDual<KH>]) -> Option<[HyperDual<KH>; M]>,
) -> Option<()> {
    let n = xs.len();
    let na = active.len();
    debug_assert!(n <= KW && na <= KH);
    let mut v = [HyperDual::<KH>::constant(0.0); KW];
    for (i, &x) in xs.iter().enumerate() {
        v[i] = HyperDual::constant(x);
    }
    for (d, &i) in active.iter().enumerate() {
        v[i] = HyperDual::variable(xs[i], d);
    }
    let r = f(&v[..n])?;
    h.fill(0.0);
    for m in 0..M {
        if w[m] == 0.0 {
            continue;
        }
        for a in 0..na {
            for c in 0..=a {
                let v = w[m] * r[m].h[a][c];
                h[a * na + c] += v;
                if c != a {
                    h[c * na + a] += v;
                }
            }
        }
    }
    if h.iter().all(|v| v.is_finite()) {
        Some(())
    } else {
        None
    }
}

impl NlpProblem for GaitNlp {
    fn num_variables(&self) -> usize {
        self.layout.n()
    }

    fn num_constraints(&self) -> usize {
        self.m
    }

    fn variable_bounds(&self, x_l: &mut [f64], x_u: &mut [f64]) {
        let l = &self.layout;
        let nq = l.nq;
        for k in 0..l.points {
            let z = l.z(k);
            for i in 0..nq {
                let (lo, hi) = match i {
                    0 => (-2.0, 2.0),
                    1 => BASE_Z,
                    2 => self.opts.pitch_bounds,
                    _ => (self.model.joints[i - NB].lower, self.model.joints[i - NB].upper),
                };
                x_l[z + OQ + i] = lo;
                x_u[z + OQ + i] = hi;
                let vl = if i < NB { BASE_RATE } else { self.model.joints[i - NB].velocity_limit };
                x_l[z + oqd(nq) + i] = -vl;
                x_u[z + oqd(nq) + i] = vl;
                x_l[z + oqdd(nq) + i] = -ACC_LIMIT;
                x_u[z + oqdd(nq) + i] = ACC_LIMIT;
            }
            for j in 0..l.nj() {
                x_l[z + otau(nq) + j] = -self.tau_limit[j];
                x_u[z + otau(nq) + j] = self.tau_limit[j];
            }
            x_l[z + olam(nq) + 1] = self.opts.normal_force_margin;
        }
        x_l[l.t()] = T_BOUNDS.0;
        x_u[l.t()] = self.opts.max_step_duration.map_or(T_BOUNDS.1, |t| t.clamp(T_BOUNDS.0, T_BOUNDS.1));
        x_l[l.theta()] = -0.6;
        x_u[l.theta()] = -0.01;
        x_l[l.theta() + 1] = 0.01;
        x_u[l.theta() + 1] = 0.6;
        for j in 0..l.nj() {
            for i in 0..=l.degree {
                x_l[l.alpha(j, i)] = -3.0;
                x_u[l.alpha(j, i)] = 3.0;
            }
        }
    }

    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]) {
        let l = &self.layout;
        let nq = l.nq;
        for b in self.blocks.iter() {
            let r = b.row0;
            match b.kind {
                Kind::Point(k) => {
                    // Eq. 2 and the stance-foot acceleration; swing height; friction.
                    for i in 0..nq + 2 {
                        g_l[r + i] = 0.0;
                        g_u[r + i] = 0.0;
                    }
                    g_l[r + nq + 2] = if k == 0 || k == l.points - 1 {
                        -1.0
                    } else if k == l.mid() {
                        self.opts.clearance
                    } else {
                        0.0
                    };
                    g_l[r + nq + 3] = 0.0;
                    g_l[r + nq + 4] = 0.0;
                }
                Kind::Virtual(_) | Kind::Rate(_) | Kind::Colloc(_) => {
                    for i in 0..b.nrows {
                        g_l[r + i] = 0.0;
                        g_u[r + i] = 0.0;
                    }
                }
                Kind::Boundary => {
                    for i in 0..boundary_rows(nq) {
                        g_l[r + i] = 0.0;
                        g_u[r + i] = 0.0;
                    }
                    // Impulse, its friction cone, touchdown and lift-off velocities (see
                    // `constraints::boundary_residual`).
                    let o = r + 2 * nq;
                    g_u[o] = f64::INFINITY;
                    g_l[o] = self.opts.impulse_margin;
                    g_u[o + 1] = f64::INFINITY;
                    g_u[o + 2] = f64::INFINITY;
                    g_l[o + 7] = f64::NEG_INFINITY;
                    g_u[o + 7] = -self.opts.touchdown_velocity;
                    g_l[o + 8] = self.opts.liftoff_velocity;
                    g_u[o + 8] = f64::INFINITY;
                }
            }
        }
    }

    fn initial_point(&self, x0: &mut [f64]) {
        x0.copy_from_slice(&self.x0);
    }

    fn initial_multipliers(&self, lambda: &mut [f64], z_l: &mut [f64], z_u: &mut [f64]) -> bool {
        match &self.mult0 {
            Some(m) => {
                lambda.copy_from_slice(&m.lambda);
                z_l.copy_from_slice(&m.z_l);
                z_u.copy_from_slice(&m.z_u);
                true
            }
            None => false,
        }
    }

    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let mut s = Vec::with_capacity(self.nnz);
        for b in self.blocks.iter() {
            for &(r, c) in &b.entries {
                s.push((b.row0 + r, b.vars[c]));
            }
        }
        s
    }

    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        Some(self.hessian().structure.clone())
    }

    fn hessian_values(
        &mut self,
        x: &[f64],
        _new_x: bool,
        obj_factor: f64,
        lambda: &[f64],
        _new_lambda: bool,
        values: &mut [f64],
    ) -> EvalResult {
        self.hessian_into(x, obj_factor, lambda, values)
    }

    fn objective(&mut self, x: &[f64], _new_x: bool) -> EvalResult<f64> {
        Ok(self.cost(x))
    }

    fn gradient(&mut self, x: &[f64], _new_x: bool, grad: &mut [f64]) -> EvalResult {
        grad.fill(0.0);
        let l = self.layout;
        let (nj, otau, oqd) = (l.nj(), otau(l.nq), oqd(l.nq));
        match self.opts.cost {
            Cost::SquaredTorque => {
                for k in 0..l.points {
                    let z = l.z(k);
                    let ti = l.t();
                    let t = x[ti];
                    for j in 0..nj {
                        let tau = x[z + otau + j];
                        grad[z + otau + j] = 2.0 * self.weights[k] * t * tau;
                        grad[ti] += self.weights[k] * tau * tau;
                    }
                }
            }
            Cost::CostOfTransport => {
                let scale = 1.0 / (self.model.total_mass() * self.model.gravity * self.opts.speed);
                for k in 0..l.points {
                    let z = l.z(k);
                    for j in 0..nj {
                        let (tau, qd) = (x[z + otau + j], x[z + oqd + NB + j]);
                        let p = tau * qd;
                        let d = self.weights[k] * scale * p / (p * p + POWER_EPS * POWER_EPS).sqrt();
                        grad[z + otau + j] = d * qd;
                        grad[z + oqd + NB + j] = d * tau;
                    }
                }
            }
        }
        Ok(())
    }

    fn constraints(&mut self, x: &[f64], _new_x: bool, g: &mut [f64]) -> EvalResult {
        self.update(x)?;
        g.copy_from_slice(&self.cache_g);
        Ok(())
    }

    fn jacobian_values(&mut self, x: &[f64], _new_x: bool, values: &mut [f64]) -> EvalResult {
        self.update(x)?;
        values.copy_from_slice(&self.cache_j);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cheaper Hessians of the point and output blocks against the generic second-order AD
    /// pass.
    #[test]
    fn closed_form_output_hessians_match_the_generic_pass() {
        let model = Model::amber3m();
        for degree in [3, 5, 9] {
            let mut opts = GaitOptions::new(0.5);
            opts.intervals = 6;
            opts.degree = degree;
            let x0 = crate::initial_guess::default_guess(&model, &opts);
            let nlp = GaitNlp::new(&model, &opts, x0);
            let l = nlp.layout;
            let mut rng = Rng::new(7);
            let mut checked = 0;
            for p in &nlp.hessian().passes {
                let b = &nlp.blocks[p.block];
                if !matches!(b.kind, Kind::Point(_) | Kind::Virtual(_) | Kind::Rate(_)) {
                    continue;
                }
                let xs: Vec<f64> = b.vars.iter().map(|&v| plausible(&l, v, &mut rng)).collect();
                let w: Vec<f64> = (0..b.nrows)
                    .map(|r| if p.rows.as_ref().is_none_or(|v| v.contains(&r)) { rng.range(-2.0, 2.0) } else { 0.0 })
                    .collect();
                let na = p.active.len();
                let (mut h0, mut h1) = (vec![0.0; na * na], vec![0.0; na * na]);
                hess_block(&model, &opts, &l, b.kind, &xs, &p.active, &w, &mut h0).unwrap();
                pass_hessian(&model, &opts, &l, b.kind, p.rows.as_deref(), &xs, &p.active, &w, &mut h1).unwrap();
                let scale = h0.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                for (a, c) in h0.iter().zip(&h1) {
                    assert!((a - c).abs() <= 1e-12 * scale, "{:?} pass {:?}: {a} vs {c}", b.kind, p.rows);
                }
                checked += 1;
            }
            assert!(checked >= 13 + 8 * NJ, "every point and output pass checked");
        }
    }

    /// The same for one and three joints per leg (the compass and heron test robots).
    #[test]
    fn closed_form_output_hessians_match_the_generic_pass_for_other_leg_lengths() {
        for name in ["heron", "compass"] {
            let path =
                std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../models/tests/{name}.urdf"));
            let model = Model::from_urdf_file(path).unwrap();
            let nj = model.nj();
            for degree in [3, 9] {
                let mut opts = GaitOptions::new(0.5);
                opts.intervals = 5;
                opts.degree = degree;
                let x0 = crate::initial_guess::default_guess(&model, &opts);
                let nlp = GaitNlp::new(&model, &opts, x0);
                let l = nlp.layout;
                let mut rng = Rng::new(11);
                let mut checked = 0;
                for p in &nlp.hessian().passes {
                    let b = &nlp.blocks[p.block];
                    if !matches!(b.kind, Kind::Point(_) | Kind::Virtual(_) | Kind::Rate(_)) {
                        continue;
                    }
                    let xs: Vec<f64> = b.vars.iter().map(|&v| plausible(&l, v, &mut rng)).collect();
                    let w: Vec<f64> =
                        (0..b.nrows)
                            .map(|r| {
                                if p.rows.as_ref().is_none_or(|v| v.contains(&r)) {
                                    rng.range(-2.0, 2.0)
                                } else {
                                    0.0
                                }
                            })
                            .collect();
                    let na = p.active.len();
                    let (mut h0, mut h1) = (vec![0.0; na * na], vec![0.0; na * na]);
                    // The generic second-order pass over a longer leg needs the passes' stack.
                    with_stack(model.nq(), || hess_block(&model, &opts, &l, b.kind, &xs, &p.active, &w, &mut h0))
                        .unwrap();
                    pass_hessian(&model, &opts, &l, b.kind, p.rows.as_deref(), &xs, &p.active, &w, &mut h1).unwrap();
                    let scale = h0.iter().fold(1.0f64, |m, v| m.max(v.abs()));
                    for (a, c) in h0.iter().zip(&h1) {
                        assert!((a - c).abs() <= 1e-12 * scale, "{name} {:?} pass {:?}: {a} vs {c}", b.kind, p.rows);
                    }
                    checked += 1;
                }
                // 11 points, 6 knots with a virtual and a rate pass per joint.
                assert_eq!(checked, 11 + 12 * nj, "{name}: every point and output pass checked");
            }
        }
    }
}
