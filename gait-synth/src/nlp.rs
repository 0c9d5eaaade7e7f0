//! The HZD gait NLP: one step of a symmetric period-one gait by direct collocation, as an
//! [`NlpProblem`] with exact sparse first derivatives.
//!
//! Decision variables (see [`Layout`]): at every collocation point `q, qd, qdd, tau` and the stance
//! force `lambda`; the step duration T; the phase bounds `theta_minus, theta_plus`; the Bezier
//! coefficients of the four outputs. The constraints come in blocks, each a generic residual of
//! [`crate::constraints`] on a few variables:
//!
//! | block | rows | where |
//! |---|---|---|
//! | point | eq. 2 (7), stance-foot acceleration (2), swing height (1), friction (2) | every point |
//! | virtual | `y = q_j - B_j(s(q)) = 0` (4) | every knot |
//! | output rate | `dy/dt = 0` (4) | every knot (Hermite-Simpson); the first point (trapezoidal) |
//! | collocation | Hermite-Simpson (28) or trapezoidal (14) | every interval |
//! | boundary | periodicity through impact + relabelling, impulse cone, phase bounds, speed, touchdown, lift-off (23) | once |
//! | chain | knot copies of `T, theta_minus, theta_plus, alpha` equal (`3 + 4 (M + 1)`) | every interval |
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
//! The exact Hessian of the Lagrangian is provided too (used with `HessianMode::Exact`): per block
//! a second-order forward pass ([`HyperDual`]) seeded only in the variables that enter
//! nonlinearly, the bilinear collocation terms (T times rates) and the cost in closed form. With
//! the default settings Ipopt uses its limited-memory approximation instead, which measures faster
//! on this NLP (see [`crate::library::default_settings`]).

use models::hyperdual::HyperDual;
use models::sampling::Rng;
use models::{Dual, Model, NB, NJ, NQ};

use crate::collocation::{Cost, GaitOptions, Layout, Scheme, MAX_NLP_DEGREE};
use crate::constraints::{self, BOUNDARY_ROWS, NZ, OLAM, OQ, OQD, OQDD, OTAU, POINT_ROWS};
use crate::ipopt::{EvalError, EvalResult, NlpProblem};

const KV: usize = 9 + 4 * (MAX_NLP_DEGREE + 1);
const KR: usize = 16 + 4 * (MAX_NLP_DEGREE + 1);
const KC: usize = 64;
const KB: usize = 31;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Point(usize),
    Virtual(usize),
    Rate(usize),
    Colloc(usize),
    Boundary,
    Chain(usize),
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
    blocks: Vec<Block>,
    m: usize,
    nnz: usize,
    weights: Vec<f64>,
    tau_limit: [f64; NJ],
    x0: Vec<f64>,
    cache_x: Vec<f64>,
    cache_ok: bool,
    cache_g: Vec<f64>,
    cache_j: Vec<f64>,
    scratch_v: Vec<f64>,
    scratch_j: Vec<f64>,
    hess: Option<Hessian>,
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

const KHP: usize = 19;
const KHV: usize = 15;
const KHR: usize = 19;
const KHB: usize = 12;

impl GaitNlp {
    /// The NLP for `opts` on `model`, starting from `x0` (length [`Layout::n`]).
    ///
    /// # Panics
    /// If `x0` has the wrong length or the degree exceeds [`MAX_NLP_DEGREE`].
    pub fn new(model: &Model, opts: &GaitOptions, x0: Vec<f64>) -> Self {
        assert!(opts.degree >= 2 && opts.degree <= MAX_NLP_DEGREE, "Bezier degree must be 2..={MAX_NLP_DEGREE}");
        assert!(opts.intervals >= 2, "at least two collocation intervals");
        let layout = Layout::new(opts.scheme, opts.intervals, opts.degree);
        assert_eq!(x0.len(), layout.n(), "initial point has the wrong length");
        let tau_limit = match opts.torque_limit {
            Some(l) => [l; NJ],
            None => model.torque_limits(),
        };
        let mut nlp = GaitNlp {
            model: model.clone(),
            opts: opts.clone(),
            layout,
            blocks: Vec::new(),
            m: 0,
            nnz: 0,
            weights: layout.weights(),
            tau_limit,
            x0,
            cache_x: Vec::new(),
            cache_ok: false,
            cache_g: Vec::new(),
            cache_j: Vec::new(),
            scratch_v: vec![0.0; 64],
            scratch_j: vec![0.0; 64 * KC],
            hess: None,
        };
        nlp.build_blocks();
        nlp.build_hessian();
        nlp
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
    pub fn torque_limits(&self) -> [f64; NJ] {
        self.tau_limit
    }

    fn build_blocks(&mut self) {
        let l = self.layout;
        let mut row = 0;
        let mut blocks = Vec::new();
        let alpha_vars = |kn: usize| -> Vec<usize> {
            (0..NJ).flat_map(|j| (0..=l.degree).map(move |i| l.alpha_at(kn, j, i))).collect()
        };
        let pqd = |k: usize| -> Vec<usize> { (0..21).map(|i| l.z(k) + i).collect() };
        for k in 0..l.points {
            let vars: Vec<usize> = (0..NZ).map(|i| l.z(k) + i).collect();
            blocks.push(Block { kind: Kind::Point(k), vars, row0: row, nrows: POINT_ROWS, entries: Vec::new() });
            row += POINT_ROWS;
            // Virtual constraints at the knots only (see the module docs).
            let knot = l.scheme == Scheme::Trapezoidal || k % 2 == 0;
            if !knot {
                continue;
            }
            let kn = l.knot_of_point(k);
            let mut vars: Vec<usize> = (0..NQ).map(|i| l.z(k) + OQ + i).collect();
            vars.extend([l.theta_at(kn), l.theta_at(kn) + 1]);
            vars.extend(alpha_vars(kn));
            blocks.push(Block { kind: Kind::Virtual(k), vars, row0: row, nrows: NJ, entries: Vec::new() });
            row += NJ;
            // Output rates: at every knot for Hermite-Simpson, at the first point (post-impact)
            // for the trapezoidal scheme, whose joint rates the knot positions already fix.
            if l.scheme == Scheme::HermiteSimpson || k == 0 {
                let mut vars: Vec<usize> = (0..14).map(|i| l.z(k) + i).collect();
                vars.extend([l.theta_at(kn), l.theta_at(kn) + 1]);
                vars.extend(alpha_vars(kn));
                blocks.push(Block { kind: Kind::Rate(k), vars, row0: row, nrows: NJ, entries: Vec::new() });
                row += NJ;
            }
        }
        for i in 0..l.intervals {
            let (vars, nrows) = match l.scheme {
                Scheme::HermiteSimpson => {
                    let mut v = pqd(2 * i);
                    v.extend(pqd(2 * i + 1));
                    v.extend(pqd(2 * i + 2));
                    v.push(l.t_at(i));
                    (v, 28)
                }
                Scheme::Trapezoidal => {
                    let mut v = pqd(i);
                    v.extend(pqd(i + 1));
                    v.push(l.t_at(i));
                    (v, 14)
                }
            };
            blocks.push(Block { kind: Kind::Colloc(i), vars, row0: row, nrows, entries: Vec::new() });
            row += nrows;
        }
        {
            let last = l.points - 1;
            let mut vars: Vec<usize> = (0..14).map(|i| l.z(0) + i).collect();
            vars.extend((0..14).map(|i| l.z(last) + i));
            vars.extend([l.theta_at(0), l.theta_at(l.knots() - 1) + 1, l.t_at(0)]);
            blocks.push(Block { kind: Kind::Boundary, vars, row0: row, nrows: BOUNDARY_ROWS, entries: Vec::new() });
            row += BOUNDARY_ROWS;
        }
        let pl = l.param_len();
        for i in 0..l.knots() - 1 {
            let vars: Vec<usize> =
                (0..2 * pl).map(|c| if c < pl { l.param(i) + c } else { l.param(i + 1) + c - pl }).collect();
            blocks.push(Block { kind: Kind::Chain(i), vars, row0: row, nrows: pl, entries: Vec::new() });
            row += pl;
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
        self.blocks = blocks;
        self.cache_g = vec![0.0; self.m];
        self.cache_j = vec![0.0; nnz];
    }

    fn build_hessian(&mut self) {
        let l = self.layout;
        let m1 = l.degree + 1;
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
                    let mut a: Vec<usize> = (2..7).collect();
                    a.extend(9..14);
                    a.extend(14..21);
                    a.extend([OLAM, OLAM + 1]);
                    vec![(a, None)]
                }
                Kind::Virtual(_) => (0..NJ)
                    .map(|j| {
                        let mut a = vec![2, 3, 4, 7, 8];
                        a.extend(9 + j * m1..9 + (j + 1) * m1);
                        (a, Some(vec![j]))
                    })
                    .collect(),
                Kind::Rate(_) => (0..NJ)
                    .map(|j| {
                        let mut a = vec![2, 3, 4, 7, 9, 10, 11, 14, 15];
                        a.extend(16 + j * m1..16 + (j + 1) * m1);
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
                    for k in 0..NQ {
                        match l.scheme {
                            Scheme::HermiteSimpson => {
                                for (rows, off) in [((k, 7 + k), 7), ((14 + k, 21 + k), 14)] {
                                    push(rows.0, off + k, -1.0 / (6.0 * n));
                                    push(rows.0, 21 + off + k, -4.0 / (6.0 * n));
                                    push(rows.0, 42 + off + k, -1.0 / (6.0 * n));
                                    push(rows.1, off + k, -1.0 / (8.0 * n));
                                    push(rows.1, 42 + off + k, 1.0 / (8.0 * n));
                                }
                            }
                            Scheme::Trapezoidal => {
                                for (row, off) in [(k, 7), (7 + k, 14)] {
                                    push(row, off + k, -0.5 / n);
                                    push(row, 21 + off + k, -0.5 / n);
                                }
                            }
                        }
                    }
                    colloc.push(list);
                    continue;
                }
                Kind::Chain(_) => continue,
                Kind::Boundary => {
                    // Rows 17 and 22 depend on the first point only, the others on the last point
                    // only (nonlinearly): two small passes (also keeps the stack small).
                    let first: Vec<usize> = (2..14).collect();
                    let last: Vec<usize> = (16..28).collect();
                    let rows_last: Vec<usize> = (0..BOUNDARY_ROWS).filter(|r| *r != 17 && *r != 22).collect();
                    vec![(last, Some(rows_last)), (first, Some(vec![17, 22]))]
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
                    hess_block(&self.model, &self.opts, &l, b.kind, &xs, &active, &w, &mut h)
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
            for j in 0..NJ {
                let tj = z + OTAU + j;
                objective.push(match self.opts.cost {
                    Cost::SquaredTorque => [entry(tj, tj), entry(l.t_at(l.knot_of_point(k)), tj), usize::MAX],
                    Cost::CostOfTransport => {
                        let qj = z + OQD + NB + j;
                        [entry(tj, tj), entry(qj, qj), entry(tj, qj)]
                    }
                });
            }
        }
        self.hess = Some(Hessian { structure, passes, colloc, objective });
    }

    fn hessian_into(&self, x: &[f64], obj_factor: f64, lambda: &[f64], values: &mut [f64]) -> EvalResult {
        let hs = self.hess.as_ref().ok_or(EvalError)?;
        values.fill(0.0);
        let l = &self.layout;
        let mut xs = [0.0; 64];
        let mut w = [0.0; 64];
        let kh = KHP.max(KHV).max(KHR).max(KHB);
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
            hess_block(
                &self.model,
                &self.opts,
                l,
                b.kind,
                &xs[..b.vars.len()],
                &p.active,
                &w[..b.nrows],
                &mut h[..na * na],
            )
            .ok_or(EvalError)?;
            for &(a, c, gi) in &p.entries {
                values[gi] += h[a * na + c];
            }
        }
        let mut ci = 0;
        for b in &self.blocks {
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
            let t = x[l.t_at(l.knot_of_point(k))];
            for j in 0..NJ {
                let e = hs.objective[k * NJ + j];
                let tau = x[z + OTAU + j];
                match self.opts.cost {
                    Cost::SquaredTorque => {
                        values[e[0]] += obj_factor * 2.0 * self.weights[k] * t;
                        values[e[1]] += obj_factor * 2.0 * self.weights[k] * tau;
                    }
                    Cost::CostOfTransport => {
                        let qd = x[z + OQD + NB + j];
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

    fn update(&mut self, x: &[f64]) -> EvalResult {
        if self.cache_ok && self.cache_x == x {
            return Ok(());
        }
        self.cache_ok = false;
        let mut off = 0;
        for b in &self.blocks {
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
        match self.opts.cost {
            Cost::SquaredTorque => {
                let mut f = 0.0;
                for k in 0..l.points {
                    let z = &x[l.z(k)..];
                    let t = x[l.t_at(l.knot_of_point(k))];
                    f += t * self.weights[k] * (0..NJ).map(|j| z[OTAU + j] * z[OTAU + j]).sum::<f64>();
                }
                f
            }
            Cost::CostOfTransport => {
                let mut f = 0.0;
                for k in 0..l.points {
                    let z = &x[l.z(k)..];
                    for j in 0..NJ {
                        let p = z[OTAU + j] * z[OQD + NB + j];
                        f += self.weights[k] * ((p * p + POWER_EPS * POWER_EPS).sqrt() - POWER_EPS);
                    }
                }
                f / (self.model.total_mass() * self.model.gravity * self.opts.speed)
            }
        }
    }
}

/// A plausible random value of variable `v` (for the sparsity detection).
fn plausible(l: &Layout, v: usize, rng: &mut Rng) -> f64 {
    if v < l.t() {
        let o = v % NZ;
        return match o {
            0 => rng.range(-0.3, 0.3),
            1 => rng.range(0.7, 0.85),
            2 => rng.range(-0.2, 0.2),
            3 | 5 => rng.range(-0.5, 0.5),
            4 | 6 => rng.range(0.1, 1.0),
            7..=13 => rng.range(-1.0, 1.0),
            14..=20 => rng.range(-5.0, 5.0),
            21..=24 => rng.range(-20.0, 20.0),
            25 => rng.range(-20.0, 20.0),
            _ => rng.range(150.0, 250.0),
        };
    }
    match (v - l.param(0)) % l.param_len() {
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
    match kind {
        Kind::Point(_) => ad::<NZ, POINT_ROWS>(xs, val, jac, |z| Some(constraints::point_residual(model, opts.mu, z))),
        Kind::Virtual(_) => ad::<KV, NJ>(xs, val, jac, |v| Some(constraints::virtual_residual(model, l.degree, v))),
        Kind::Rate(_) => ad::<KR, NJ>(xs, val, jac, |v| Some(constraints::output_rate_residual(model, l.degree, v))),
        Kind::Colloc(_) => match l.scheme {
            Scheme::HermiteSimpson => {
                ad::<KC, 28>(xs, val, jac, |c| Some(constraints::hermite_simpson(l.intervals, c)))
            }
            Scheme::Trapezoidal => ad::<KC, 14>(xs, val, jac, |c| Some(constraints::trapezoidal(l.intervals, c))),
        },
        Kind::Boundary => {
            ad::<KB, BOUNDARY_ROWS>(xs, val, jac, |b| constraints::boundary_residual(model, opts.mu, opts.speed, b))
        }
        Kind::Chain(_) => {
            // Linear: copy i - copy i+1 = 0.
            let (w, pl) = (xs.len(), xs.len() / 2);
            jac[..pl * w].fill(0.0);
            for r in 0..pl {
                val[r] = xs[r] - xs[pl + r];
                jac[r * w + r] = 1.0;
                jac[r * w + pl + r] = -1.0;
            }
            Some(())
        }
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
    match kind {
        Kind::Point(_) => {
            had::<KHP, NZ, POINT_ROWS>(xs, active, w, h, |z| Some(constraints::point_residual(model, opts.mu, z)))
        }
        Kind::Virtual(_) => {
            had::<KHV, KV, NJ>(xs, active, w, h, |v| Some(constraints::virtual_residual(model, l.degree, v)))
        }
        Kind::Rate(_) => {
            had::<KHR, KR, NJ>(xs, active, w, h, |v| Some(constraints::output_rate_residual(model, l.degree, v)))
        }
        Kind::Boundary => had::<KHB, KB, BOUNDARY_ROWS>(xs, active, w, h, |b| {
            constraints::boundary_residual(model, opts.mu, opts.speed, b)
        }),
        Kind::Colloc(_) | Kind::Chain(_) => None,
    }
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
        let (qlo, qhi) = self.model.position_limits();
        for k in 0..l.points {
            let z = l.z(k);
            for i in 0..NQ {
                let (lo, hi) = match i {
                    0 => (-2.0, 2.0),
                    1 => BASE_Z,
                    2 => self.opts.pitch_bounds,
                    _ => (qlo[i], qhi[i]),
                };
                x_l[z + OQ + i] = lo;
                x_u[z + OQ + i] = hi;
                let vl = if i < NB { BASE_RATE } else { self.model.joints[i - NB].velocity_limit };
                x_l[z + OQD + i] = -vl;
                x_u[z + OQD + i] = vl;
                x_l[z + OQDD + i] = -ACC_LIMIT;
                x_u[z + OQDD + i] = ACC_LIMIT;
            }
            for j in 0..NJ {
                x_l[z + OTAU + j] = -self.tau_limit[j];
                x_u[z + OTAU + j] = self.tau_limit[j];
            }
            x_l[z + OLAM + 1] = self.opts.normal_force_margin;
        }
        for kn in 0..l.knots() {
            x_l[l.t_at(kn)] = T_BOUNDS.0;
            x_u[l.t_at(kn)] = self.opts.max_step_duration.map_or(T_BOUNDS.1, |t| t.clamp(T_BOUNDS.0, T_BOUNDS.1));
            x_l[l.theta_at(kn)] = -0.6;
            x_u[l.theta_at(kn)] = -0.01;
            x_l[l.theta_at(kn) + 1] = 0.01;
            x_u[l.theta_at(kn) + 1] = 0.6;
            for j in 0..NJ {
                for i in 0..=l.degree {
                    x_l[l.alpha_at(kn, j, i)] = -3.0;
                    x_u[l.alpha_at(kn, j, i)] = 3.0;
                }
            }
        }
    }

    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]) {
        let l = &self.layout;
        for b in &self.blocks {
            let r = b.row0;
            match b.kind {
                Kind::Point(k) => {
                    for i in 0..9 {
                        g_l[r + i] = 0.0;
                        g_u[r + i] = 0.0;
                    }
                    g_l[r + 9] = if k == 0 || k == l.points - 1 {
                        -1.0
                    } else if k == l.mid() {
                        self.opts.clearance
                    } else {
                        0.0
                    };
                    g_l[r + 10] = 0.0;
                    g_l[r + 11] = 0.0;
                }
                Kind::Virtual(_) | Kind::Rate(_) | Kind::Colloc(_) | Kind::Chain(_) => {
                    for i in 0..b.nrows {
                        g_l[r + i] = 0.0;
                        g_u[r + i] = 0.0;
                    }
                }
                Kind::Boundary => {
                    for i in 0..BOUNDARY_ROWS {
                        g_l[r + i] = 0.0;
                        g_u[r + i] = 0.0;
                    }
                    g_u[r + 14] = f64::INFINITY;
                    g_l[r + 14] = self.opts.impulse_margin;
                    g_u[r + 15] = f64::INFINITY;
                    g_u[r + 16] = f64::INFINITY;
                    g_l[r + 21] = f64::NEG_INFINITY;
                    g_u[r + 21] = -self.opts.touchdown_velocity;
                    g_l[r + 22] = self.opts.liftoff_velocity;
                    g_u[r + 22] = f64::INFINITY;
                }
            }
        }
    }

    fn initial_point(&self, x0: &mut [f64]) {
        x0.copy_from_slice(&self.x0);
    }

    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let mut s = Vec::with_capacity(self.nnz);
        for b in &self.blocks {
            for &(r, c) in &b.entries {
                s.push((b.row0 + r, b.vars[c]));
            }
        }
        s
    }

    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        self.hess.as_ref().map(|h| h.structure.clone())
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
        match self.opts.cost {
            Cost::SquaredTorque => {
                for k in 0..l.points {
                    let z = l.z(k);
                    let ti = l.t_at(l.knot_of_point(k));
                    let t = x[ti];
                    for j in 0..NJ {
                        let tau = x[z + OTAU + j];
                        grad[z + OTAU + j] = 2.0 * self.weights[k] * t * tau;
                        grad[ti] += self.weights[k] * tau * tau;
                    }
                }
            }
            Cost::CostOfTransport => {
                let scale = 1.0 / (self.model.total_mass() * self.model.gravity * self.opts.speed);
                for k in 0..l.points {
                    let z = l.z(k);
                    for j in 0..NJ {
                        let (tau, qd) = (x[z + OTAU + j], x[z + OQD + NB + j]);
                        let p = tau * qd;
                        let d = self.weights[k] * scale * p / (p * p + POWER_EPS * POWER_EPS).sqrt();
                        grad[z + OTAU + j] = d * qd;
                        grad[z + OQD + NB + j] = d * tau;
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
