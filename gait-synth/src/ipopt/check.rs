//! Finite-difference derivative checker for [`NlpProblem`] implementations.
//!
//! Meant for unit tests of NLPs (e.g. the gait collocation NLP): it compares
//! the analytic gradient, constraint Jacobian and (optionally) Hessian of the
//! Lagrangian against central differences at a given point, column by column,
//! over the *full* dense matrices, so an entry missing from the declared
//! sparsity structure is caught as well as a wrong value.

use std::fmt;

use super::{Callback, EvalError, NlpProblem};

/// Options of [`check_derivatives`].
#[derive(Debug, Clone, PartialEq)]
pub struct DerivativeCheckOptions {
    /// Relative perturbation: variable `j` is perturbed by
    /// `±step * max(1, |x_j|)` (default `1e-6`, suited to central
    /// differences in double precision).
    pub step: f64,
    /// Floor of the relative-error denominator:
    /// `|analytic - fd| / max(|analytic|, |fd|, floor)` (default `1.0`, so
    /// entries of magnitude below 1 are compared absolutely).
    pub floor: f64,
    /// Also check the Hessian of the Lagrangian if the problem provides a
    /// Hessian structure (default `true`).
    pub hessian: bool,
    /// `obj_factor` used for the Hessian check (default `1.0`).
    pub obj_factor: f64,
    /// Constraint multipliers for the Hessian check (`len == m`); `None`
    /// (default) uses fixed, distinct weights in `[0.5, 1.5)`.
    pub lambda: Option<Vec<f64>>,
}

impl Default for DerivativeCheckOptions {
    fn default() -> Self {
        DerivativeCheckOptions { step: 1e-6, floor: 1.0, hessian: true, obj_factor: 1.0, lambda: None }
    }
}

/// Result of checking one derivative (gradient, Jacobian or Hessian).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EntryCheck {
    /// Largest relative error over all compared entries.
    pub max_rel_error: f64,
    /// `(row, col)` of the worst entry (row is 0 for the gradient), or `None`
    /// if nothing was compared.
    pub worst: Option<(usize, usize)>,
    /// Analytic value at the worst entry (0 if it is outside the structure).
    pub analytic: f64,
    /// Finite-difference value at the worst entry.
    pub finite_difference: f64,
    /// Whether the worst entry is part of the declared sparsity structure
    /// (always `true` for the gradient).
    pub in_structure: bool,
    /// Number of (dense) entries compared.
    pub compared: usize,
}

impl EntryCheck {
    fn new() -> Self {
        EntryCheck {
            max_rel_error: 0.0,
            worst: None,
            analytic: 0.0,
            finite_difference: 0.0,
            in_structure: true,
            compared: 0,
        }
    }

    fn record(&mut self, row: usize, col: usize, a: f64, fd: f64, in_structure: bool, floor: f64) {
        self.compared += 1;
        let err = (a - fd).abs() / a.abs().max(fd.abs()).max(floor);
        // A NaN error (non-finite derivative) always counts as worst.
        if self.worst.is_none() || err.is_nan() || err > self.max_rel_error {
            self.max_rel_error = err;
            self.worst = Some((row, col));
            self.analytic = a;
            self.finite_difference = fd;
            self.in_structure = in_structure;
        }
    }
}

/// Errors of [`check_derivatives`].
#[derive(Debug, Clone, PartialEq)]
pub enum DerivativeCheckError {
    /// Sizes or structures are inconsistent.
    Invalid(String),
    /// A callback returned [`EvalError`] at the base point or at a perturbed
    /// point (`column` = perturbed variable, `None` for the base point).
    EvalFailed {
        /// The failing callback.
        callback: Callback,
        /// The perturbed variable, if any.
        column: Option<usize>,
    },
}

impl fmt::Display for DerivativeCheckError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DerivativeCheckError::Invalid(s) => write!(f, "derivative check: {s}"),
            DerivativeCheckError::EvalFailed { callback, column } => match column {
                None => write!(f, "derivative check: {callback} failed at the base point"),
                Some(j) => write!(f, "derivative check: {callback} failed with variable {j} perturbed"),
            },
        }
    }
}

impl std::error::Error for DerivativeCheckError {}

/// Report of [`check_derivatives`].
#[derive(Debug, Clone, PartialEq)]
pub struct DerivativeReport {
    /// Objective gradient vs. differences of the objective.
    pub gradient: EntryCheck,
    /// Constraint Jacobian vs. differences of the constraints (all `m x n`
    /// entries).
    pub jacobian: EntryCheck,
    /// Hessian of the Lagrangian vs. differences of its gradient (all
    /// `n x n` entries), if checked.
    pub hessian: Option<EntryCheck>,
}

impl DerivativeReport {
    /// The largest relative error over everything that was checked.
    pub fn max_rel_error(&self) -> f64 {
        let h = self.hessian.map_or(0.0, |h| h.max_rel_error);
        self.gradient.max_rel_error.max(self.jacobian.max_rel_error).max(h)
    }
}

/// Compares `problem`'s analytic derivatives at `x` with central finite
/// differences.
///
/// Costs `2n` evaluations of objective, constraints (and, for the Hessian
/// check, gradient and Jacobian) plus `O(n (n + m))` work. Perturbed points
/// may leave the variable bounds. All calls use `new_x = true`.
pub fn check_derivatives<P: NlpProblem + ?Sized>(
    problem: &mut P,
    x: &[f64],
    options: &DerivativeCheckOptions,
) -> Result<DerivativeReport, DerivativeCheckError> {
    let invalid = |s: String| Err(DerivativeCheckError::Invalid(s));
    let n = problem.num_variables();
    let m = problem.num_constraints();
    if x.len() != n {
        return invalid(format!("x has length {} but n = {n}", x.len()));
    }
    if !(options.step > 0.0 && options.floor > 0.0) {
        return invalid("step and floor must be positive".into());
    }
    let jac = problem.jacobian_structure();
    if let Some(&(i, j)) = jac.iter().find(|&&(i, j)| i >= m || j >= n) {
        return invalid(format!("Jacobian entry ({i}, {j}) outside {m}x{n}"));
    }
    let hess = if options.hessian { problem.hessian_structure() } else { None };
    if let Some(h) = &hess {
        if let Some(&(i, j)) = h.iter().find(|&&(i, j)| i >= n || j > i) {
            return invalid(format!("Hessian entry ({i}, {j}) outside the lower triangle of {n}x{n}"));
        }
    }
    let lambda: Vec<f64> = match &options.lambda {
        Some(l) if l.len() != m => return invalid(format!("lambda has length {}", l.len())),
        Some(l) => l.clone(),
        None => (0..m).map(|i| 0.5 + ((i * 7 + 3) % 11) as f64 / 11.0).collect(),
    };
    let sigma = options.obj_factor;
    let fail = |callback, column| DerivativeCheckError::EvalFailed { callback, column };

    // Analytic values at the base point.
    let mut grad = vec![0.0; n];
    problem.gradient(x, true, &mut grad).map_err(|EvalError| fail(Callback::Gradient, None))?;
    let mut jv = vec![0.0; jac.len()];
    problem.jacobian_values(x, true, &mut jv).map_err(|EvalError| fail(Callback::Jacobian, None))?;
    let hv = match &hess {
        None => Vec::new(),
        Some(h) => {
            let mut hv = vec![0.0; h.len()];
            problem
                .hessian_values(x, true, sigma, &lambda, true, &mut hv)
                .map_err(|EvalError| fail(Callback::Hessian, None))?;
            hv
        }
    };

    // Column-wise views of the structures: for column j, the entries
    // (row, k) with value index k contributing to matrix(row, j).
    let mut jac_cols: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    for (k, &(i, j)) in jac.iter().enumerate() {
        jac_cols[j].push((i, k));
    }
    let mut hess_cols: Vec<Vec<(usize, usize)>> = vec![Vec::new(); n];
    if let Some(h) = &hess {
        for (k, &(i, j)) in h.iter().enumerate() {
            hess_cols[j].push((i, k));
            if i != j {
                hess_cols[i].push((j, k));
            }
        }
    }

    let mut report = DerivativeReport {
        gradient: EntryCheck::new(),
        jacobian: EntryCheck::new(),
        hessian: hess.as_ref().map(|_| EntryCheck::new()),
    };

    let mut xp = x.to_vec();
    let mut gp = vec![0.0; m];
    let mut gm = vec![0.0; m];
    let mut lp = vec![0.0; n];
    let mut lm = vec![0.0; n];
    let mut jbuf = vec![0.0; jac.len()];
    let mut col = vec![0.0; m.max(n)];
    let mut mark = vec![false; m.max(n)];

    for j in 0..n {
        let h = options.step * x[j].abs().max(1.0);
        let (plus, minus) = (x[j] + h, x[j] - h);
        let width = plus - minus;

        let mut eval_at = |xj: f64, g: &mut [f64], lg: &mut [f64]| {
            xp[j] = xj;
            let f = problem.objective(&xp, true).map_err(|EvalError| fail(Callback::Objective, Some(j)))?;
            problem.constraints(&xp, true, g).map_err(|EvalError| fail(Callback::Constraints, Some(j)))?;
            if hess.is_some() {
                lagrangian_gradient(&mut *problem, &xp, sigma, &lambda, &jac, &mut jbuf, lg)
                    .map_err(|cb| fail(cb, Some(j)))?;
            }
            Ok::<f64, DerivativeCheckError>(f)
        };
        let fp = eval_at(plus, &mut gp, &mut lp)?;
        let fm = eval_at(minus, &mut gm, &mut lm)?;
        xp[j] = x[j];

        let (fd, floor) = ((fp - fm) / width, options.floor);
        report.gradient.record(0, j, grad[j], fd, true, floor);

        // Jacobian column j.
        for &(i, k) in &jac_cols[j] {
            col[i] += jv[k];
            mark[i] = true;
        }
        for i in 0..m {
            let fd = (gp[i] - gm[i]) / width;
            report.jacobian.record(i, j, col[i], fd, mark[i], floor);
            col[i] = 0.0;
            mark[i] = false;
        }

        // Hessian column j.
        if let Some(hc) = report.hessian.as_mut() {
            for &(i, k) in &hess_cols[j] {
                col[i] += hv[k];
                mark[i] = true;
            }
            for i in 0..n {
                let fd = (lp[i] - lm[i]) / width;
                hc.record(i, j, col[i], fd, mark[i], floor);
                col[i] = 0.0;
                mark[i] = false;
            }
        }
    }
    Ok(report)
}

/// `sigma ∇f(x) + J(x)ᵀ lambda` into `out`.
fn lagrangian_gradient<P: NlpProblem + ?Sized>(
    problem: &mut P,
    x: &[f64],
    sigma: f64,
    lambda: &[f64],
    jac: &[(usize, usize)],
    jbuf: &mut [f64],
    out: &mut [f64],
) -> Result<(), Callback> {
    problem.gradient(x, true, out).map_err(|EvalError| Callback::Gradient)?;
    problem.jacobian_values(x, true, jbuf).map_err(|EvalError| Callback::Jacobian)?;
    for v in out.iter_mut() {
        *v *= sigma;
    }
    for (&(i, j), &v) in jac.iter().zip(jbuf.iter()) {
        out[j] += lambda[i] * v;
    }
    Ok(())
}
