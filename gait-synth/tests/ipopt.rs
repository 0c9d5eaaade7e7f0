//! Integration tests of the Ipopt layer (`gait_synth::ipopt`) against the
//! system Ipopt 3.11.9.

use std::ops::ControlFlow;

use gait_synth::ipopt::{
    check_derivatives, solve, solve_with_callback, ApplicationReturnStatus, Callback, DerivativeCheckOptions,
    EvalResult, HessianMode, IpoptError, IpoptSettings, IterStats, MuStrategy, NlpProblem, NonFinitePolicy,
    OptionValue, Solution,
};

// ---------------------------------------------------------------------------
// Test problems
// ---------------------------------------------------------------------------

/// Hock–Schittkowski problem 71 (the classic Ipopt example).
#[derive(Clone, Default)]
struct Hs071;

const HS071_F: f64 = 17.014_017_145_179_164;
const HS071_X: [f64; 4] = [1.0, 4.742_999_64, 3.821_149_98, 1.379_408_29];

impl NlpProblem for Hs071 {
    fn num_variables(&self) -> usize {
        4
    }
    fn num_constraints(&self) -> usize {
        2
    }
    fn variable_bounds(&self, x_l: &mut [f64], x_u: &mut [f64]) {
        x_l.fill(1.0);
        x_u.fill(5.0);
    }
    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]) {
        g_l[0] = 25.0; // g_u[0] stays +inf
        g_l[1] = 40.0;
        g_u[1] = 40.0;
    }
    fn initial_point(&self, x0: &mut [f64]) {
        x0.copy_from_slice(&[1.0, 5.0, 5.0, 1.0]);
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        (0..2).flat_map(|i| (0..4).map(move |j| (i, j))).collect()
    }
    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        Some((0..4).flat_map(|i| (0..=i).map(move |j| (i, j))).collect())
    }
    fn objective(&mut self, x: &[f64], _new_x: bool) -> EvalResult<f64> {
        Ok(x[0] * x[3] * (x[0] + x[1] + x[2]) + x[2])
    }
    fn gradient(&mut self, x: &[f64], _new_x: bool, grad: &mut [f64]) -> EvalResult {
        grad[0] = x[3] * (2.0 * x[0] + x[1] + x[2]);
        grad[1] = x[0] * x[3];
        grad[2] = x[0] * x[3] + 1.0;
        grad[3] = x[0] * (x[0] + x[1] + x[2]);
        Ok(())
    }
    fn constraints(&mut self, x: &[f64], _new_x: bool, g: &mut [f64]) -> EvalResult {
        g[0] = x[0] * x[1] * x[2] * x[3];
        g[1] = x.iter().map(|v| v * v).sum();
        Ok(())
    }
    fn jacobian_values(&mut self, x: &[f64], _new_x: bool, v: &mut [f64]) -> EvalResult {
        v[0] = x[1] * x[2] * x[3];
        v[1] = x[0] * x[2] * x[3];
        v[2] = x[0] * x[1] * x[3];
        v[3] = x[0] * x[1] * x[2];
        for j in 0..4 {
            v[4 + j] = 2.0 * x[j];
        }
        Ok(())
    }
    fn hessian_values(
        &mut self,
        x: &[f64],
        _new_x: bool,
        s: f64,
        l: &[f64],
        _new_lambda: bool,
        v: &mut [f64],
    ) -> EvalResult {
        // Lower triangle, row-major: (0,0) (1,0) (1,1) (2,0) (2,1) (2,2)
        // (3,0) (3,1) (3,2) (3,3).
        v[0] = s * 2.0 * x[3] + l[1] * 2.0;
        v[1] = s * x[3] + l[0] * x[2] * x[3];
        v[2] = l[1] * 2.0;
        v[3] = s * x[3] + l[0] * x[1] * x[3];
        v[4] = l[0] * x[0] * x[3];
        v[5] = l[1] * 2.0;
        v[6] = s * (2.0 * x[0] + x[1] + x[2]) + l[0] * x[1] * x[2];
        v[7] = s * x[0] + l[0] * x[0] * x[2];
        v[8] = s * x[0] + l[0] * x[0] * x[1];
        v[9] = l[1] * 2.0;
        Ok(())
    }
}

/// Lukšan–Vlček 1: chained Rosenbrock objective with `n - 2` chained
/// trigonometric-exponential equality constraints. `x = 1` is feasible and
/// the global minimiser (`f = 0`); from `x0 = 0.5` Ipopt finds it. From the
/// standard start (-1.2, 1, -1.2, ...) Ipopt converges to the local
/// minimiser with `f = 6.2324586324...` instead. Jacobian: 3 nonzeros per
/// row; Hessian of the Lagrangian: tridiagonal.
struct ChainedRosenbrock {
    n: usize,
    with_hessian: bool,
    standard_start: bool,
}

impl ChainedRosenbrock {
    fn new(n: usize) -> Self {
        ChainedRosenbrock { n, with_hessian: true, standard_start: false }
    }
}

impl NlpProblem for ChainedRosenbrock {
    fn num_variables(&self) -> usize {
        self.n
    }
    fn num_constraints(&self) -> usize {
        self.n - 2
    }
    fn variable_bounds(&self, _x_l: &mut [f64], _x_u: &mut [f64]) {}
    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]) {
        g_l.fill(0.0);
        g_u.fill(0.0);
    }
    fn initial_point(&self, x0: &mut [f64]) {
        for (i, v) in x0.iter_mut().enumerate() {
            *v = match (self.standard_start, i % 2) {
                (false, _) => 0.5,
                (true, 0) => -1.2,
                (true, _) => 1.0,
            };
        }
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        (0..self.n - 2).flat_map(|k| [(k, k), (k, k + 1), (k, k + 2)]).collect()
    }
    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        if !self.with_hessian {
            return None;
        }
        let mut s = Vec::with_capacity(2 * self.n);
        for i in 0..self.n {
            s.push((i, i));
            if i + 1 < self.n {
                s.push((i + 1, i));
            }
        }
        Some(s)
    }
    fn objective(&mut self, x: &[f64], _new_x: bool) -> EvalResult<f64> {
        Ok(x.windows(2).map(|w| 100.0 * (w[0] * w[0] - w[1]).powi(2) + (w[0] - 1.0).powi(2)).sum())
    }
    fn gradient(&mut self, x: &[f64], _new_x: bool, grad: &mut [f64]) -> EvalResult {
        grad.fill(0.0);
        for i in 0..self.n - 1 {
            let u = x[i] * x[i] - x[i + 1];
            grad[i] += 400.0 * x[i] * u + 2.0 * (x[i] - 1.0);
            grad[i + 1] -= 200.0 * u;
        }
        Ok(())
    }
    fn constraints(&mut self, x: &[f64], _new_x: bool, g: &mut [f64]) -> EvalResult {
        for (k, gk) in g.iter_mut().enumerate() {
            let (a, b, c) = (x[k], x[k + 1], x[k + 2]);
            *gk = 3.0 * b.powi(3) + 2.0 * c - 5.0 + (b - c).sin() * (b + c).sin() + 4.0 * b - a * (a - b).exp() - 3.0;
        }
        Ok(())
    }
    fn jacobian_values(&mut self, x: &[f64], _new_x: bool, v: &mut [f64]) -> EvalResult {
        for k in 0..self.n - 2 {
            let (a, b, c) = (x[k], x[k + 1], x[k + 2]);
            let e = (a - b).exp();
            v[3 * k] = -(1.0 + a) * e;
            v[3 * k + 1] = 9.0 * b * b + (2.0 * b).sin() + 4.0 + a * e;
            v[3 * k + 2] = 2.0 - (2.0 * c).sin();
        }
        Ok(())
    }
    fn hessian_values(
        &mut self,
        x: &[f64],
        _new_x: bool,
        s: f64,
        l: &[f64],
        _new_lambda: bool,
        v: &mut [f64],
    ) -> EvalResult {
        // Index of (i, i) is 2i, of (i + 1, i) is 2i + 1.
        v.fill(0.0);
        for i in 0..self.n - 1 {
            v[2 * i] += s * (1200.0 * x[i] * x[i] - 400.0 * x[i + 1] + 2.0);
            v[2 * i + 1] += s * (-400.0 * x[i]);
            v[2 * (i + 1)] += s * 200.0;
        }
        for (k, &lk) in l.iter().enumerate() {
            let (a, b, c) = (x[k], x[k + 1], x[k + 2]);
            let e = (a - b).exp();
            v[2 * k] += lk * (-(2.0 + a) * e);
            v[2 * k + 1] += lk * ((1.0 + a) * e);
            v[2 * (k + 1)] += lk * (18.0 * b + 2.0 * (2.0 * b).cos() - a * e);
            v[2 * (k + 2)] += lk * (-2.0 * (2.0 * c).cos());
        }
        Ok(())
    }
}

/// `min (x0-2)^2 + (x1-2)^2` s.t. `x0^2 + x1^2 <= 1` and `x0 + x1 >= 3`:
/// locally (and globally) infeasible.
struct Infeasible;

impl NlpProblem for Infeasible {
    fn num_variables(&self) -> usize {
        2
    }
    fn num_constraints(&self) -> usize {
        2
    }
    fn variable_bounds(&self, _x_l: &mut [f64], _x_u: &mut [f64]) {}
    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]) {
        g_u[0] = 1.0;
        g_l[1] = 3.0;
    }
    fn initial_point(&self, x0: &mut [f64]) {
        x0.copy_from_slice(&[0.5, 0.5]);
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        vec![(0, 0), (0, 1), (1, 0), (1, 1)]
    }
    fn objective(&mut self, x: &[f64], _new_x: bool) -> EvalResult<f64> {
        Ok((x[0] - 2.0).powi(2) + (x[1] - 2.0).powi(2))
    }
    fn gradient(&mut self, x: &[f64], _new_x: bool, grad: &mut [f64]) -> EvalResult {
        grad[0] = 2.0 * (x[0] - 2.0);
        grad[1] = 2.0 * (x[1] - 2.0);
        Ok(())
    }
    fn constraints(&mut self, x: &[f64], _new_x: bool, g: &mut [f64]) -> EvalResult {
        g[0] = x[0] * x[0] + x[1] * x[1];
        g[1] = x[0] + x[1];
        Ok(())
    }
    fn jacobian_values(&mut self, x: &[f64], _new_x: bool, v: &mut [f64]) -> EvalResult {
        v.copy_from_slice(&[2.0 * x[0], 2.0 * x[1], 1.0, 1.0]);
        Ok(())
    }
}

/// What [`Faulty`] does wrong.
#[derive(Clone, Copy)]
enum Fault {
    /// Panic in the objective on call number `.0` (1-based).
    PanicInObjective(usize),
    /// NaN in the objective on call number `.0`.
    NanObjective(usize),
    /// Infinity in Jacobian value `.1` on call number `.0`.
    InfJacobian(usize, usize),
    /// Add `.1` to Jacobian value `.0` (always).
    WrongJacobian(usize, f64),
    /// Drop Jacobian structure entry `.0` (value and structure).
    MissingJacobianEntry(usize),
    /// Add `.1` to Hessian value `.0` (always).
    WrongHessian(usize, f64),
}

/// Wraps a problem and injects a [`Fault`].
struct Faulty<P> {
    inner: P,
    fault: Fault,
    /// Objective calls so far.
    calls: usize,
    /// Jacobian value calls so far.
    jac_calls: usize,
    scratch: Vec<f64>,
}

impl<P> Faulty<P> {
    fn new(inner: P, fault: Fault) -> Self {
        Faulty { inner, fault, calls: 0, jac_calls: 0, scratch: Vec::new() }
    }
}

impl<P: NlpProblem> NlpProblem for Faulty<P> {
    fn num_variables(&self) -> usize {
        self.inner.num_variables()
    }
    fn num_constraints(&self) -> usize {
        self.inner.num_constraints()
    }
    fn variable_bounds(&self, x_l: &mut [f64], x_u: &mut [f64]) {
        self.inner.variable_bounds(x_l, x_u)
    }
    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]) {
        self.inner.constraint_bounds(g_l, g_u)
    }
    fn initial_point(&self, x0: &mut [f64]) {
        self.inner.initial_point(x0)
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let mut s = self.inner.jacobian_structure();
        if let Fault::MissingJacobianEntry(k) = self.fault {
            s.remove(k);
        }
        s
    }
    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        self.inner.hessian_structure()
    }
    fn objective(&mut self, x: &[f64], new_x: bool) -> EvalResult<f64> {
        self.calls += 1;
        match self.fault {
            Fault::PanicInObjective(k) if self.calls == k => panic!("boom in objective"),
            Fault::NanObjective(k) if self.calls == k => Ok(f64::NAN),
            _ => self.inner.objective(x, new_x),
        }
    }
    fn gradient(&mut self, x: &[f64], new_x: bool, grad: &mut [f64]) -> EvalResult {
        self.inner.gradient(x, new_x, grad)
    }
    fn constraints(&mut self, x: &[f64], new_x: bool, g: &mut [f64]) -> EvalResult {
        self.inner.constraints(x, new_x, g)
    }
    fn jacobian_values(&mut self, x: &[f64], new_x: bool, values: &mut [f64]) -> EvalResult {
        match self.fault {
            Fault::MissingJacobianEntry(k) => {
                self.scratch.resize(values.len() + 1, 0.0);
                self.inner.jacobian_values(x, new_x, &mut self.scratch)?;
                self.scratch.remove(k);
                values.copy_from_slice(&self.scratch);
                Ok(())
            }
            _ => {
                self.inner.jacobian_values(x, new_x, values)?;
                self.jac_calls += 1;
                match self.fault {
                    Fault::InfJacobian(call, k) if self.jac_calls == call => values[k] = f64::INFINITY,
                    Fault::WrongJacobian(k, d) => values[k] += d,
                    _ => {}
                }
                Ok(())
            }
        }
    }
    fn hessian_values(
        &mut self,
        x: &[f64],
        new_x: bool,
        obj_factor: f64,
        lambda: &[f64],
        new_lambda: bool,
        values: &mut [f64],
    ) -> EvalResult {
        self.inner.hessian_values(x, new_x, obj_factor, lambda, new_lambda, values)?;
        if let Fault::WrongHessian(k, d) = self.fault {
            values[k] += d;
        }
        Ok(())
    }
}

fn lbfgs() -> IpoptSettings {
    IpoptSettings { hessian: HessianMode::LimitedMemory, ..IpoptSettings::default() }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

// ---------------------------------------------------------------------------
// Convergence
// ---------------------------------------------------------------------------

fn check_hs071(settings: &IpoptSettings, expect: HessianMode) {
    let sol = solve(&mut Hs071, settings).expect("HS071 solves");
    eprintln!(
        "HS071 {:?}: {} iterations, {:?}, evals {:?}",
        sol.stats.hessian, sol.stats.iterations, sol.stats.wall_time, sol.stats.evals
    );
    assert_eq!(sol.status, ApplicationReturnStatus::SolveSucceeded);
    assert_eq!(sol.stats.hessian, expect);
    assert!((sol.obj - HS071_F).abs() < 1e-6, "f = {}", sol.obj);
    assert!((sol.obj - 17.014_017_3).abs() < 1e-6);
    assert!(max_abs_diff(&sol.x, &HS071_X) < 1e-6, "x = {:?}", sol.x);
    // Constraint values and multipliers are reported.
    assert!((sol.g[0] - 25.0).abs() < 1e-6 && (sol.g[1] - 40.0).abs() < 1e-6);
    assert_eq!(sol.lambda.len(), 2);
    assert!(sol.lambda.iter().all(|l| l.is_finite() && l.abs() > 1e-3));
    // x0 sits on its lower bound 1: positive lower-bound multiplier.
    assert!(sol.z_l[0] > 0.1 && sol.z_u.iter().all(|z| z.abs() < 1e-6));
    assert!(sol.stats.iterations > 0);
    assert_eq!(sol.stats.last_iter.map(|s| s.iter), Some(sol.stats.iterations));
    if expect == HessianMode::Exact {
        assert!(sol.stats.evals.hessian > 0);
    } else {
        assert_eq!(sol.stats.evals.hessian, 0);
    }
}

#[test]
fn hs071_exact_hessian() {
    check_hs071(&IpoptSettings::default(), HessianMode::Exact);
}

#[test]
fn hs071_limited_memory() {
    check_hs071(&lbfgs(), HessianMode::LimitedMemory);
}

/// A problem without Hessian structure falls back to limited-memory.
#[test]
fn missing_hessian_falls_back_to_limited_memory() {
    let mut p = ChainedRosenbrock { with_hessian: false, ..ChainedRosenbrock::new(20) };
    let settings = IpoptSettings { nonfinite: NonFinitePolicy::Reject, ..IpoptSettings::default() };
    let sol = solve(&mut p, &settings).expect("solves");
    assert_eq!(sol.stats.hessian, HessianMode::LimitedMemory);
    assert_eq!(sol.stats.evals.hessian, 0);
    assert!(max_abs_diff(&sol.x, &[1.0; 20]) < 1e-6);
}

fn check_chain(settings: &IpoptSettings, label: &str) -> Solution {
    let n = 500;
    let mut p = ChainedRosenbrock::new(n);
    let sol = solve(&mut p, settings).expect("chain solves");
    eprintln!(
        "chain n={n} {label}: {:?}, {} iterations, {:?}, evals {:?}",
        sol.status, sol.stats.iterations, sol.stats.wall_time, sol.stats.evals
    );
    assert!(sol.status.is_success());
    assert!(sol.obj.abs() < 1e-8, "f = {}", sol.obj);
    assert!(max_abs_diff(&sol.x, &vec![1.0; n]) < 1e-5, "x far from 1");
    assert!(sol.g.iter().all(|g| g.abs() < 1e-8));

    // Independent KKT check: ∇f + Jᵀλ = 0 (no bounds).
    let mut grad = vec![0.0; n];
    p.gradient(&sol.x, true, &mut grad).unwrap();
    let structure = p.jacobian_structure();
    let mut jv = vec![0.0; structure.len()];
    p.jacobian_values(&sol.x, true, &mut jv).unwrap();
    for (&(i, j), v) in structure.iter().zip(&jv) {
        grad[j] += sol.lambda[i] * v;
    }
    let dual_inf = grad.iter().fold(0.0f64, |a, g| a.max(g.abs()));
    assert!(dual_inf < 1e-6, "dual infeasibility {dual_inf}");
    sol
}

#[test]
fn chain_n500_exact_hessian() {
    let sol = check_chain(&IpoptSettings::default(), "exact");
    assert_eq!(sol.stats.hessian, HessianMode::Exact);
    assert_eq!(sol.stats.first_nonfinite, None);
}

/// The first quasi-Newton trial step overflows `exp` in the constraints;
/// with `NonFinitePolicy::Reject` Ipopt backtracks and converges.
#[test]
fn chain_n500_limited_memory() {
    let settings = IpoptSettings { nonfinite: NonFinitePolicy::Reject, ..lbfgs() };
    let sol = check_chain(&settings, "limited-memory");
    assert_eq!(sol.stats.hessian, HessianMode::LimitedMemory);
    let first = sol.stats.first_nonfinite.expect("overflow was seen");
    assert_eq!(first.callback, Callback::Constraints);
    assert!(sol.stats.evals.failed >= 1);
}

/// Same problem under the default policy: the overflow is reported.
#[test]
fn chain_n500_limited_memory_aborts_on_overflow() {
    let err = solve(&mut ChainedRosenbrock::new(500), &lbfgs()).unwrap_err();
    match &err {
        IpoptError::NonFinite { callback, value, .. } => {
            assert_eq!(*callback, Callback::Constraints);
            assert!(value.is_infinite());
        }
        other => panic!("expected NonFinite, got {other:?}"),
    }
}

/// From the standard start Ipopt reaches the well-known local optimum of
/// this test problem (the value Ipopt's own scalable example `LukVlE1`
/// reports).
#[test]
fn chain_n500_standard_start_local_optimum() {
    let mut p = ChainedRosenbrock { standard_start: true, ..ChainedRosenbrock::new(500) };
    let sol = solve(&mut p, &IpoptSettings::default()).expect("solves");
    assert!((sol.obj - 6.232_458_632_437_99).abs() < 1e-6, "f = {}", sol.obj);
    assert!(sol.g.iter().all(|g| g.abs() < 1e-8));
}

#[test]
fn chain_n500_adaptive_mu() {
    let settings = IpoptSettings { mu_strategy: MuStrategy::Adaptive, ..IpoptSettings::default() };
    check_chain(&settings, "exact+adaptive");
}

/// Unconstrained problem (m = 0): no Jacobian at all.
#[test]
fn unconstrained_rosenbrock() {
    struct Rosen;
    impl NlpProblem for Rosen {
        fn num_variables(&self) -> usize {
            2
        }
        fn num_constraints(&self) -> usize {
            0
        }
        fn variable_bounds(&self, _: &mut [f64], _: &mut [f64]) {}
        fn constraint_bounds(&self, _: &mut [f64], _: &mut [f64]) {}
        fn initial_point(&self, x0: &mut [f64]) {
            x0.copy_from_slice(&[-1.2, 1.0]);
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            Vec::new()
        }
        fn objective(&mut self, x: &[f64], _: bool) -> EvalResult<f64> {
            Ok(100.0 * (x[1] - x[0] * x[0]).powi(2) + (1.0 - x[0]).powi(2))
        }
        fn gradient(&mut self, x: &[f64], _: bool, g: &mut [f64]) -> EvalResult {
            g[0] = -400.0 * x[0] * (x[1] - x[0] * x[0]) - 2.0 * (1.0 - x[0]);
            g[1] = 200.0 * (x[1] - x[0] * x[0]);
            Ok(())
        }
        fn constraints(&mut self, _: &[f64], _: bool, _: &mut [f64]) -> EvalResult {
            Ok(())
        }
        fn jacobian_values(&mut self, _: &[f64], _: bool, _: &mut [f64]) -> EvalResult {
            Ok(())
        }
    }
    let sol = solve(&mut Rosen, &IpoptSettings::default()).expect("solves");
    assert!(max_abs_diff(&sol.x, &[1.0, 1.0]) < 1e-6);
    assert!(sol.g.is_empty() && sol.lambda.is_empty());
}

/// m > 0 with an empty Jacobian (a constant constraint): Ipopt 3.11 rejects
/// `nele_jac == 0` for `m > 0`; the wrapper pads one structural zero.
#[test]
fn constant_constraint_with_empty_jacobian() {
    struct ConstCon;
    impl NlpProblem for ConstCon {
        fn num_variables(&self) -> usize {
            1
        }
        fn num_constraints(&self) -> usize {
            1
        }
        fn variable_bounds(&self, _: &mut [f64], _: &mut [f64]) {}
        fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]) {
            g_l[0] = 0.0;
            g_u[0] = 2.0;
        }
        fn initial_point(&self, x0: &mut [f64]) {
            x0[0] = 0.0;
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            Vec::new()
        }
        fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
            Some(vec![(0, 0)])
        }
        fn objective(&mut self, x: &[f64], _: bool) -> EvalResult<f64> {
            Ok((x[0] - 3.0).powi(2))
        }
        fn gradient(&mut self, x: &[f64], _: bool, g: &mut [f64]) -> EvalResult {
            g[0] = 2.0 * (x[0] - 3.0);
            Ok(())
        }
        fn constraints(&mut self, _: &[f64], _: bool, g: &mut [f64]) -> EvalResult {
            g[0] = 1.0;
            Ok(())
        }
        fn jacobian_values(&mut self, _: &[f64], _: bool, v: &mut [f64]) -> EvalResult {
            assert!(v.is_empty());
            Ok(())
        }
        fn hessian_values(&mut self, _: &[f64], _: bool, s: f64, _: &[f64], _: bool, v: &mut [f64]) -> EvalResult {
            v[0] = 2.0 * s;
            Ok(())
        }
    }
    let sol = solve(&mut ConstCon, &IpoptSettings::default()).expect("solves");
    assert!((sol.x[0] - 3.0).abs() < 1e-7);
    assert_eq!(sol.g, vec![1.0]);
}

// ---------------------------------------------------------------------------
// Failure statuses
// ---------------------------------------------------------------------------

#[test]
fn infeasible_problem_is_detected() {
    let err = solve(&mut Infeasible, &IpoptSettings::default()).unwrap_err();
    eprintln!("infeasible: {err}");
    match &err {
        IpoptError::Status { status, iterate } => {
            assert_eq!(*status, ApplicationReturnStatus::InfeasibleProblemDetected);
            assert_eq!(status.code(), 2);
            assert_eq!(iterate.status, *status);
            assert_eq!(iterate.x.len(), 2);
            assert!(iterate.stats.iterations > 0);
            // The last iterate minimises infeasibility: near x0 = x1 = 1/√2.
            assert!(iterate.x.iter().all(|v| (v - 0.5f64.sqrt()).abs() < 1e-2));
        }
        other => panic!("expected Infeasible_Problem_Detected, got {other:?}"),
    }
    assert!(err.to_string().contains("Infeasible_Problem_Detected"));
}

#[test]
fn maximum_iterations_exceeded_carries_iterate() {
    let settings = IpoptSettings { max_iter: 2, ..IpoptSettings::default() };
    let err = solve(&mut ChainedRosenbrock::new(50), &settings).unwrap_err();
    assert_eq!(err.status(), Some(ApplicationReturnStatus::MaximumIterationsExceeded));
    let it = err.iterate().expect("iterate");
    assert_eq!(it.stats.iterations, 2);
    assert_eq!(it.x.len(), 50);
    assert!(it.obj.is_finite());
}

#[test]
fn intermediate_callback_cancels_at_iteration_3() {
    let mut seen: Vec<IterStats> = Vec::new();
    let err = solve_with_callback(&mut Hs071, &IpoptSettings::default(), |s| {
        seen.push(*s);
        if s.iter >= 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })
    .unwrap_err();
    match &err {
        IpoptError::Status { status, iterate } => {
            assert_eq!(*status, ApplicationReturnStatus::UserRequestedStop);
            assert_eq!(iterate.stats.iterations, 3);
            assert_eq!(iterate.x.len(), 4);
            assert!(iterate.obj.is_finite());
        }
        other => panic!("expected User_Requested_Stop, got {other:?}"),
    }
    let iters: Vec<usize> = seen.iter().map(|s| s.iter).collect();
    assert_eq!(iters, vec![0, 1, 2, 3]);
    assert!(seen.iter().all(|s| s.obj.is_finite() && s.mu > 0.0));
    assert!(seen[1].alpha_pr > 0.0 && seen[1].inf_pr >= 0.0);
    assert!(seen.windows(2).all(|w| w[0].elapsed <= w[1].elapsed));
}

#[test]
fn panic_in_objective_is_reported() {
    // Call 1 is at the starting point; call 6 is somewhere in the iterations.
    for call in [1, 6] {
        let mut p = Faulty::new(Hs071, Fault::PanicInObjective(call));
        let err = solve(&mut p, &IpoptSettings::default()).unwrap_err();
        eprintln!("panic at objective call {call}: {err}");
        match &err {
            IpoptError::CallbackPanic { callback, message, .. } => {
                assert_eq!(*callback, Callback::Objective);
                assert!(message.contains("boom in objective"));
            }
            other => panic!("expected CallbackPanic, got {other:?}"),
        }
        // The user problem is not called again after the panic.
        assert_eq!(p.calls, call);
    }
}

#[test]
fn panic_in_intermediate_callback_is_reported() {
    let err = solve_with_callback(&mut Hs071, &IpoptSettings::default(), |s| {
        if s.iter == 2 {
            panic!("callback exploded at {}", s.iter);
        }
        ControlFlow::Continue(())
    })
    .unwrap_err();
    match &err {
        IpoptError::CallbackPanic { callback, message, status, iterate } => {
            assert_eq!(*callback, Callback::Intermediate);
            assert_eq!(message, "callback exploded at 2");
            assert_eq!(*status, ApplicationReturnStatus::UserRequestedStop);
            assert_eq!(iterate.stats.iterations, 2);
        }
        other => panic!("expected CallbackPanic, got {other:?}"),
    }
}

#[test]
fn nan_objective_is_reported() {
    for call in [1, 6] {
        let mut p = Faulty::new(Hs071, Fault::NanObjective(call));
        let err = solve(&mut p, &IpoptSettings::default()).unwrap_err();
        eprintln!("NaN at objective call {call}: {err}");
        match &err {
            IpoptError::NonFinite { callback, index, value, .. } => {
                assert_eq!(*callback, Callback::Objective);
                assert_eq!(*index, 0);
                assert!(value.is_nan());
            }
            other => panic!("expected NonFinite, got {other:?}"),
        }
        assert_eq!(p.calls, call);
        assert!(err.to_string().contains("eval_f"));
    }
}

#[test]
fn infinite_jacobian_entry_is_reported() {
    let mut p = Faulty::new(Hs071, Fault::InfJacobian(3, 5));
    let err = solve(&mut p, &IpoptSettings::default()).unwrap_err();
    match &err {
        IpoptError::NonFinite { callback, index, value, .. } => {
            assert_eq!(*callback, Callback::Jacobian);
            assert_eq!(*index, 5);
            assert_eq!(*value, f64::INFINITY);
        }
        other => panic!("expected NonFinite, got {other:?}"),
    }
    assert!(err.to_string().contains("eval_jac_g"));
}

// ---------------------------------------------------------------------------
// Options and problem validation
// ---------------------------------------------------------------------------

#[test]
fn rejected_options_name_the_option() {
    let cases: [(&str, OptionValue); 4] = [
        ("no_such_option", 3.into()),
        ("mu_strategy", "bogus".into()),
        ("print_level", 42.into()),
        // Exists in later Ipopt versions only.
        ("max_wall_time", 10.0.into()),
    ];
    for (name, value) in cases {
        let settings = IpoptSettings::default().with_option(name, value.clone());
        match solve(&mut Hs071, &settings) {
            Err(IpoptError::OptionRejected { option, .. }) => assert_eq!(option, name),
            other => panic!("option {name} = {value}: expected OptionRejected, got {other:?}"),
        }
    }
}

#[test]
fn accepted_extra_options() {
    let settings = IpoptSettings::default()
        .with_option("acceptable_iter", 10)
        .with_option("nlp_scaling_method", "gradient-based")
        .with_option("bound_push", 1e-3)
        .with_option("sb", "yes");
    solve(&mut Hs071, &settings).expect("solves with extra options");
}

#[test]
fn unavailable_hsl_solver_fails_cleanly() {
    let settings = IpoptSettings { linear_solver: "ma27".into(), ..IpoptSettings::default() };
    let err = solve(&mut Hs071, &settings).unwrap_err();
    eprintln!("linear_solver ma27: {err:?}");
    assert!(matches!(err, IpoptError::Status { .. } | IpoptError::OptionRejected { .. }));
}

#[test]
fn options_file_is_read_when_given() {
    let path = std::env::temp_dir().join(format!("gait-synth-ipopt-{}.opt", std::process::id()));
    std::fs::write(&path, "max_iter 1\n").unwrap();
    let settings = IpoptSettings { options_file: Some(path.clone()), ..IpoptSettings::default() };
    let err = solve(&mut Hs071, &settings).unwrap_err();
    std::fs::remove_file(&path).ok();
    assert_eq!(err.status(), Some(ApplicationReturnStatus::MaximumIterationsExceeded));
}

#[test]
fn log_file_is_written() {
    let path = std::env::temp_dir().join(format!("gait-synth-ipopt-{}.log", std::process::id()));
    let settings = IpoptSettings { log_file: Some((path.clone(), 5)), ..IpoptSettings::default() };
    solve(&mut Hs071, &settings).expect("solves");
    let log = std::fs::read_to_string(&path).expect("log written");
    std::fs::remove_file(&path).ok();
    assert!(log.contains("EXIT: Optimal Solution Found"), "{log}");
}

#[test]
fn invalid_problems_are_rejected_before_ipopt() {
    struct Bad(u8);
    impl NlpProblem for Bad {
        fn num_variables(&self) -> usize {
            2
        }
        fn num_constraints(&self) -> usize {
            1
        }
        fn variable_bounds(&self, x_l: &mut [f64], x_u: &mut [f64]) {
            if self.0 == 0 {
                x_l[1] = 2.0;
                x_u[1] = 1.0;
            }
        }
        fn constraint_bounds(&self, g_l: &mut [f64], _: &mut [f64]) {
            g_l[0] = 0.0;
        }
        fn initial_point(&self, x0: &mut [f64]) {
            if self.0 == 1 {
                x0[0] = f64::NAN;
            }
        }
        fn jacobian_structure(&self) -> Vec<(usize, usize)> {
            if self.0 == 2 {
                vec![(0, 2)]
            } else {
                vec![(0, 0)]
            }
        }
        fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
            (self.0 == 3).then(|| vec![(0, 1)])
        }
        fn objective(&mut self, _: &[f64], _: bool) -> EvalResult<f64> {
            Ok(0.0)
        }
        fn gradient(&mut self, _: &[f64], _: bool, _: &mut [f64]) -> EvalResult {
            Ok(())
        }
        fn constraints(&mut self, _: &[f64], _: bool, _: &mut [f64]) -> EvalResult {
            Ok(())
        }
        fn jacobian_values(&mut self, _: &[f64], _: bool, _: &mut [f64]) -> EvalResult {
            Ok(())
        }
    }
    for (k, needle) in ["inconsistent", "not finite", "outside", "above the diagonal"].into_iter().enumerate() {
        match solve(&mut Bad(k as u8), &IpoptSettings::default()) {
            Err(IpoptError::InvalidProblem(msg)) => assert!(msg.contains(needle), "{msg}"),
            other => panic!("case {k}: expected InvalidProblem, got {other:?}"),
        }
    }
}

#[test]
fn status_codes_match_header() {
    use ApplicationReturnStatus as S;
    let expected = [
        (S::SolveSucceeded, 0, "Solve_Succeeded"),
        (S::SolvedToAcceptableLevel, 1, "Solved_To_Acceptable_Level"),
        (S::InfeasibleProblemDetected, 2, "Infeasible_Problem_Detected"),
        (S::SearchDirectionBecomesTooSmall, 3, "Search_Direction_Becomes_Too_Small"),
        (S::DivergingIterates, 4, "Diverging_Iterates"),
        (S::UserRequestedStop, 5, "User_Requested_Stop"),
        (S::FeasiblePointFound, 6, "Feasible_Point_Found"),
        (S::MaximumIterationsExceeded, -1, "Maximum_Iterations_Exceeded"),
        (S::RestorationFailed, -2, "Restoration_Failed"),
        (S::ErrorInStepComputation, -3, "Error_In_Step_Computation"),
        (S::MaximumCpuTimeExceeded, -4, "Maximum_CpuTime_Exceeded"),
        (S::NotEnoughDegreesOfFreedom, -10, "Not_Enough_Degrees_Of_Freedom"),
        (S::InvalidProblemDefinition, -11, "Invalid_Problem_Definition"),
        (S::InvalidOption, -12, "Invalid_Option"),
        (S::InvalidNumberDetected, -13, "Invalid_Number_Detected"),
        (S::UnrecoverableException, -100, "Unrecoverable_Exception"),
        (S::NonIpoptExceptionThrown, -101, "NonIpopt_Exception_Thrown"),
        (S::InsufficientMemory, -102, "Insufficient_Memory"),
        (S::InternalError, -199, "Internal_Error"),
    ];
    assert_eq!(expected.len(), S::ALL.len());
    for (s, code, name) in expected {
        assert_eq!(s.code(), code);
        assert_eq!(s.ipopt_name(), name);
        assert_eq!(S::from_code(code), Some(s));
        assert_eq!(s.is_success(), code == 0 || code == 1);
    }
    assert_eq!(S::from_code(7), None);
}

/// Solves from several threads are serialised and all succeed.
#[test]
fn concurrent_solves() {
    let handles: Vec<_> = (0..4).map(|_| std::thread::spawn(|| solve(&mut Hs071, &IpoptSettings::default()))).collect();
    for h in handles {
        let sol = h.join().unwrap().expect("solves");
        assert!((sol.obj - HS071_F).abs() < 1e-6);
    }
}

#[test]
fn nested_solve_is_refused() {
    let mut inner: Option<IpoptError> = None;
    solve_with_callback(&mut Hs071, &IpoptSettings::default(), |_| {
        if inner.is_none() {
            inner = solve(&mut Hs071, &IpoptSettings::default()).err();
        }
        ControlFlow::Continue(())
    })
    .expect("outer solve");
    assert_eq!(inner, Some(IpoptError::NestedSolve));
}

// ---------------------------------------------------------------------------
// Derivative checker
// ---------------------------------------------------------------------------

#[test]
fn derivative_check_hs071_passes() {
    let opts = DerivativeCheckOptions::default();
    for x in [[1.0, 5.0, 5.0, 1.0], HS071_X, [1.3, 2.1, 4.2, 3.3]] {
        let r = check_derivatives(&mut Hs071, &x, &opts).expect("check runs");
        eprintln!("HS071 derivative check at {x:?}: {r:?}");
        assert!(r.max_rel_error() < 1e-6, "{r:?}");
        assert_eq!(r.gradient.compared, 4);
        assert_eq!(r.jacobian.compared, 8);
        assert_eq!(r.hessian.map(|h| h.compared), Some(16));
    }
}

#[test]
fn derivative_check_catches_wrong_jacobian_entry() {
    let x = [1.3, 2.1, 4.2, 3.3];
    let opts = DerivativeCheckOptions::default();
    // Entry 6 is (row 1, col 2) = 2 x2.
    let mut p = Faulty::new(Hs071, Fault::WrongJacobian(6, 1e-3 * 8.4));
    let r = check_derivatives(&mut p, &x, &opts).unwrap();
    assert!(r.jacobian.max_rel_error > 1e-4, "{r:?}");
    assert_eq!(r.jacobian.worst, Some((1, 2)));
    assert!(r.jacobian.in_structure);
    assert!(r.gradient.max_rel_error < 1e-6);
}

#[test]
fn derivative_check_catches_missing_structure_entry() {
    let x = [1.3, 2.1, 4.2, 3.3];
    // Entry 1 is (row 0, col 1).
    let mut p = Faulty::new(Hs071, Fault::MissingJacobianEntry(1));
    let r = check_derivatives(&mut p, &x, &DerivativeCheckOptions::default()).unwrap();
    assert_eq!(r.jacobian.worst, Some((0, 1)));
    assert!(!r.jacobian.in_structure);
    assert_eq!(r.jacobian.analytic, 0.0);
    assert!((r.jacobian.finite_difference - 4.2 * 1.3 * 3.3).abs() < 1e-6);
}

#[test]
fn derivative_check_catches_wrong_hessian_entry() {
    let x = [1.3, 2.1, 4.2, 3.3];
    // Entry 7 is (3, 1); its transpose (1, 3) is wrong as well.
    let mut p = Faulty::new(Hs071, Fault::WrongHessian(7, 0.01));
    let r = check_derivatives(&mut p, &x, &DerivativeCheckOptions::default()).unwrap();
    let h = r.hessian.unwrap();
    assert!(h.max_rel_error > 1e-4, "{h:?}");
    assert!(matches!(h.worst, Some((3, 1)) | Some((1, 3))));
    assert!(r.jacobian.max_rel_error < 1e-6);
}

#[test]
fn derivative_check_chain() {
    let n = 40;
    let mut p = ChainedRosenbrock::new(n);
    let x: Vec<f64> = (0..n).map(|i| 0.3 + 0.05 * i as f64).collect();
    let r = check_derivatives(&mut p, &x, &DerivativeCheckOptions::default()).unwrap();
    assert!(r.max_rel_error() < 1e-6, "{r:?}");
    assert_eq!(r.jacobian.compared, n * (n - 2));
}

// ---------------------------------------------------------------------------
// Timings (run with `--ignored --nocapture --test-threads=1`)
// ---------------------------------------------------------------------------

#[test]
#[ignore = "timing report, not a check"]
fn timings() {
    fn median_run<P: NlpProblem>(mk: impl Fn() -> P, s: &IpoptSettings, label: &str) {
        let mut times = Vec::new();
        let mut iters = 0;
        for _ in 0..21 {
            let sol = solve(&mut mk(), s).expect("solves");
            iters = sol.stats.iterations;
            times.push(sol.stats.wall_time);
        }
        times.sort();
        eprintln!(
            "{label:<32} {iters:>3} iterations, median {:>9.3?} (min {:>9.3?})",
            times[times.len() / 2],
            times[0]
        );
    }
    let reject = IpoptSettings { nonfinite: NonFinitePolicy::Reject, ..IpoptSettings::default() };
    let reject_lbfgs = IpoptSettings { nonfinite: NonFinitePolicy::Reject, ..lbfgs() };
    median_run(|| Hs071, &IpoptSettings::default(), "HS071 exact");
    median_run(|| Hs071, &lbfgs(), "HS071 limited-memory");
    median_run(|| ChainedRosenbrock::new(500), &reject, "chain n=500 exact");
    median_run(|| ChainedRosenbrock::new(500), &reject_lbfgs, "chain n=500 limited-memory");
    let mut adaptive = reject.clone();
    adaptive.mu_strategy = MuStrategy::Adaptive;
    median_run(|| ChainedRosenbrock::new(500), &adaptive, "chain n=500 exact adaptive");
    let std_start = || ChainedRosenbrock { standard_start: true, ..ChainedRosenbrock::new(500) };
    median_run(std_start, &reject, "chain n=500 std start exact");
    median_run(std_start, &reject_lbfgs, "chain n=500 std start l-m");
}

#[test]
fn dyn_problem_and_error_traits() {
    let mut boxed: Box<dyn NlpProblem> = Box::new(Hs071);
    let sol = solve(boxed.as_mut(), &IpoptSettings::default()).expect("solves");
    assert!((sol.obj - HS071_F).abs() < 1e-6);
    fn assert_error<E: std::error::Error + Send + Sync + 'static>() {}
    assert_error::<IpoptError>();
    assert_error::<gait_synth::ipopt::DerivativeCheckError>();
}
