//! Safe Rust layer over the Ipopt 3.11 C interface, used by the offline HZD
//! gait synthesizer to solve its direct-collocation NLPs.
//!
//! The layer is deliberately small:
//!
//! * [`NlpProblem`] is what a problem implements: sizes, bounds, an initial
//!   point and the sparse structures of the constraint Jacobian and
//!   (optionally) of the lower triangle of the Hessian of the Lagrangian are
//!   stated once; the value callbacks then fill caller-owned slices and never
//!   need to allocate.
//! * [`IpoptSettings`] holds the options as plain data with sensible defaults
//!   (quiet output, MUMPS, exact Hessian when the problem provides one).
//! * [`solve`] / [`solve_with_callback`] run Ipopt and return either a
//!   [`Solution`] (for `Solve_Succeeded` and `Solved_To_Acceptable_Level`) or
//!   an [`IpoptError`] which names Ipopt's [`ApplicationReturnStatus`] and
//!   still carries the last iterate, so callers can report and continue.
//! * [`check_derivatives`] compares a problem's analytic gradient, Jacobian
//!   and Hessian against central finite differences.
//!
//! Robustness guarantees of the FFI boundary:
//!
//! * A panic in any user callback is caught in the trampoline (it never
//!   unwinds into C++); Ipopt is made to stop and the panic is reported as
//!   [`IpoptError::CallbackPanic`].
//! * A non-finite value produced by a callback makes that callback report
//!   failure to Ipopt. With the default [`NonFinitePolicy::Abort`] Ipopt is
//!   then made to stop and the solve returns [`IpoptError::NonFinite`] naming
//!   the callback and the entry; with [`NonFinitePolicy::Reject`] Ipopt's line
//!   search cuts the step back and the solve goes on (the first occurrence is
//!   kept in [`SolveStats::first_nonfinite`]).
//! * Solves are serialised process-wide (Ipopt 3.11 with the sequential
//!   MUMPS build is not documented to be thread safe), so concurrent calls
//!   from several threads are safe but run one after the other.
//!
//! Linking: this module links `libipopt` (Debian's 3.11.9, MUMPS only). It is
//! offline tooling and must not be pulled into the runtime crates.

#![warn(missing_docs)]

mod check;
mod ffi;

pub use check::{check_derivatives, DerivativeCheckError, DerivativeCheckOptions, DerivativeReport, EntryCheck};

use std::cell::Cell;
use std::ffi::CString;
use std::fmt;
use std::ops::ControlFlow;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use ffi::{Bool, Index, Number, UserDataPtr, FALSE, TRUE};

// ---------------------------------------------------------------------------
// Problem trait
// ---------------------------------------------------------------------------

/// Marker error a value callback returns when the function cannot be
/// evaluated at the given point (e.g. outside its domain).
///
/// Ipopt treats this as a recoverable evaluation failure: inside a line
/// search the trial step is cut back (at the starting point it gives up).
/// This is different from returning a non-finite number, which by default
/// aborts the solve (see [`NonFinitePolicy`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EvalError;

impl fmt::Display for EvalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("function cannot be evaluated at this point")
    }
}

impl std::error::Error for EvalError {}

/// Result type of the value callbacks of [`NlpProblem`].
pub type EvalResult<T = ()> = Result<T, EvalError>;

/// A smooth nonlinear program in Ipopt's form
///
/// ```text
/// minimise f(x)  subject to  g_L <= g(x) <= g_U,  x_L <= x <= x_U,
/// ```
///
/// with `n` variables and `m` constraints. Use `f64::INFINITY` /
/// `f64::NEG_INFINITY` for absent bounds and `g_L[i] == g_U[i]` for an
/// equality.
///
/// The "structure" methods are called once per solve, before Ipopt starts;
/// the value methods are called many times and receive preallocated slices.
/// `new_x` is `true` when `x` differs from the point of the previous value
/// call (of any kind), so implementations may cache per-point work.
pub trait NlpProblem {
    /// Number of variables `n` (at least 1).
    fn num_variables(&self) -> usize;

    /// Number of constraints `m` (may be 0).
    fn num_constraints(&self) -> usize;

    /// Fills the variable bounds (`len == n`). Both slices are prefilled with
    /// `-inf` / `+inf`.
    fn variable_bounds(&self, x_l: &mut [f64], x_u: &mut [f64]);

    /// Fills the constraint bounds (`len == m`). Both slices are prefilled
    /// with `-inf` / `+inf`.
    fn constraint_bounds(&self, g_l: &mut [f64], g_u: &mut [f64]);

    /// Fills the starting point (`len == n`, prefilled with zeros).
    fn initial_point(&self, x0: &mut [f64]);

    /// Sparse structure of the constraint Jacobian as `(row, col)` triplets
    /// (row = constraint index, col = variable index, both 0-based).
    /// [`NlpProblem::jacobian_values`] fills values in exactly this order.
    /// Duplicate entries are summed by Ipopt.
    fn jacobian_structure(&self) -> Vec<(usize, usize)>;

    /// Sparse structure of the **lower triangle** (`row >= col`) of the
    /// Hessian of the Lagrangian, or `None` (the default) if the problem does
    /// not provide second derivatives; Ipopt then runs with
    /// `hessian_approximation limited-memory`.
    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        None
    }

    /// Objective value `f(x)`.
    fn objective(&mut self, x: &[f64], new_x: bool) -> EvalResult<f64>;

    /// Objective gradient `∇f(x)` into `grad` (`len == n`).
    fn gradient(&mut self, x: &[f64], new_x: bool, grad: &mut [f64]) -> EvalResult;

    /// Constraint values `g(x)` into `g` (`len == m`).
    fn constraints(&mut self, x: &[f64], new_x: bool, g: &mut [f64]) -> EvalResult;

    /// Jacobian values in the order of [`NlpProblem::jacobian_structure`].
    fn jacobian_values(&mut self, x: &[f64], new_x: bool, values: &mut [f64]) -> EvalResult;

    /// Values of `obj_factor * ∇²f(x) + Σ_i lambda[i] ∇²g_i(x)` in the order
    /// of [`NlpProblem::hessian_structure`]. Only called when that returns
    /// `Some`. `new_lambda` is `true` when `lambda` changed since the last
    /// call. The default fails (it is never called without a structure).
    fn hessian_values(
        &mut self,
        x: &[f64],
        new_x: bool,
        obj_factor: f64,
        lambda: &[f64],
        new_lambda: bool,
        values: &mut [f64],
    ) -> EvalResult {
        let _ = (x, new_x, obj_factor, lambda, new_lambda, values);
        Err(EvalError)
    }

    /// Initial multipliers for a warm start: fills the constraint multipliers `lambda`
    /// (`len == m`) and the bound multipliers `z_l`, `z_u` (`len == n`, all prefilled with 0)
    /// and returns `true`, or returns `false` (the default) when there are none. Ipopt uses them
    /// only with the option `warm_start_init_point yes`.
    fn initial_multipliers(&self, lambda: &mut [f64], z_l: &mut [f64], z_u: &mut [f64]) -> bool {
        let _ = (lambda, z_l, z_u);
        false
    }
}

// ---------------------------------------------------------------------------
// Settings
// ---------------------------------------------------------------------------

/// How second derivatives are obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum HessianMode {
    /// Use the problem's exact Hessian; falls back to
    /// [`HessianMode::LimitedMemory`] if the problem provides none.
    #[default]
    Exact,
    /// Ipopt's quasi-Newton approximation (`hessian_approximation
    /// limited-memory`); [`NlpProblem::hessian_values`] is never called.
    LimitedMemory,
}

/// Barrier-parameter update strategy (Ipopt option `mu_strategy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MuStrategy {
    /// Fiacco–McCormick monotone decrease (Ipopt's default).
    #[default]
    Monotone,
    /// Adaptive update (often fewer iterations on collocation problems).
    Adaptive,
}

impl MuStrategy {
    fn as_ipopt(self) -> &'static str {
        match self {
            MuStrategy::Monotone => "monotone",
            MuStrategy::Adaptive => "adaptive",
        }
    }
}

/// What to do when a callback returns NaN or ±infinity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NonFinitePolicy {
    /// Treat it as a bug: stop Ipopt at once and return
    /// [`IpoptError::NonFinite`] (default).
    #[default]
    Abort,
    /// Treat it like [`EvalError`]: the callback reports failure, Ipopt's
    /// line search cuts the step back and the solve continues. Use this for
    /// models that can overflow at far-away trial points (e.g. `exp` terms
    /// under a quasi-Newton Hessian).
    Reject,
}

/// The value of a free-form Ipopt option.
#[derive(Debug, Clone, PartialEq)]
pub enum OptionValue {
    /// A string option (`AddIpoptStrOption`).
    Str(String),
    /// An integer option (`AddIpoptIntOption`).
    Int(i32),
    /// A numeric option (`AddIpoptNumOption`).
    Num(f64),
}

impl fmt::Display for OptionValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            OptionValue::Str(s) => write!(f, "{s:?}"),
            OptionValue::Int(i) => write!(f, "{i}"),
            OptionValue::Num(x) => write!(f, "{x:e}"),
        }
    }
}

impl From<&str> for OptionValue {
    fn from(s: &str) -> Self {
        OptionValue::Str(s.to_owned())
    }
}

impl From<String> for OptionValue {
    fn from(s: String) -> Self {
        OptionValue::Str(s)
    }
}

impl From<i32> for OptionValue {
    fn from(i: i32) -> Self {
        OptionValue::Int(i)
    }
}

impl From<f64> for OptionValue {
    fn from(x: f64) -> Self {
        OptionValue::Num(x)
    }
}

/// Ipopt options as plain data. [`Default`] gives a quiet, MUMPS-based,
/// exact-Hessian configuration with Ipopt's usual tolerances.
#[derive(Debug, Clone, PartialEq)]
pub struct IpoptSettings {
    /// Convergence tolerance (`tol`, default `1e-8`).
    pub tol: f64,
    /// "Acceptable" tolerance (`acceptable_tol`, default `1e-6`).
    pub acceptable_tol: f64,
    /// Iteration limit (`max_iter`, default 3000).
    pub max_iter: i32,
    /// CPU-time limit in seconds (`max_cpu_time`), `None` = Ipopt's default.
    /// (3.11 has no wall-time limit option.)
    pub max_cpu_time: Option<f64>,
    /// Console verbosity 0..=12 (`print_level`, default 0 = silent).
    pub print_level: i32,
    /// Barrier strategy (`mu_strategy`, default monotone).
    pub mu_strategy: MuStrategy,
    /// Exact or limited-memory Hessian (default exact, with automatic
    /// fallback when the problem has no Hessian).
    pub hessian: HessianMode,
    /// Linear solver (`linear_solver`, default `"mumps"`; the Debian build
    /// has no HSL solvers).
    pub linear_solver: String,
    /// Suppress Ipopt's copyright banner (option `sb yes`, default `true`).
    pub suppress_banner: bool,
    /// Handling of NaN / infinite callback output (default: abort).
    pub nonfinite: NonFinitePolicy,
    /// Ipopt options file to read. `None` (default) disables reading
    /// `ipopt.opt` from the current directory, so runs are reproducible.
    pub options_file: Option<PathBuf>,
    /// Additionally write Ipopt's log to this file at the given print level
    /// (`OpenIpoptOutputFile`), independent of the console `print_level`.
    pub log_file: Option<(PathBuf, i32)>,
    /// Further options, applied last in order (they override the fields
    /// above if they name the same option).
    pub extra: Vec<(String, OptionValue)>,
}

impl Default for IpoptSettings {
    fn default() -> Self {
        IpoptSettings {
            tol: 1e-8,
            acceptable_tol: 1e-6,
            max_iter: 3000,
            max_cpu_time: None,
            print_level: 0,
            mu_strategy: MuStrategy::Monotone,
            hessian: HessianMode::Exact,
            linear_solver: "mumps".to_owned(),
            suppress_banner: true,
            nonfinite: NonFinitePolicy::Abort,
            options_file: None,
            log_file: None,
            extra: Vec::new(),
        }
    }
}

impl IpoptSettings {
    /// Appends a free-form option to [`IpoptSettings::extra`] (builder style).
    pub fn with_option(mut self, name: impl Into<String>, value: impl Into<OptionValue>) -> Self {
        self.extra.push((name.into(), value.into()));
        self
    }

    /// The full ordered option list that [`solve`] passes to Ipopt, given the
    /// Hessian mode actually used.
    fn option_list(&self, hessian: HessianMode) -> Vec<(String, OptionValue)> {
        let mut opts: Vec<(String, OptionValue)> = Vec::new();
        let mut push = |k: &str, v: OptionValue| opts.push((k.to_owned(), v));
        // Must be set before IpoptSolve reads the options file.
        match &self.options_file {
            None => push("option_file_name", "".into()),
            Some(p) => push("option_file_name", OptionValue::Str(p.to_string_lossy().into_owned())),
        }
        push("print_level", self.print_level.into());
        if self.suppress_banner {
            push("sb", "yes".into());
        }
        push("tol", self.tol.into());
        push("acceptable_tol", self.acceptable_tol.into());
        push("max_iter", self.max_iter.into());
        if let Some(t) = self.max_cpu_time {
            push("max_cpu_time", t.into());
        }
        push("mu_strategy", self.mu_strategy.as_ipopt().into());
        push("linear_solver", self.linear_solver.as_str().into());
        push(
            "hessian_approximation",
            match hessian {
                HessianMode::Exact => "exact",
                HessianMode::LimitedMemory => "limited-memory",
            }
            .into(),
        );
        opts.extend(self.extra.iter().cloned());
        opts
    }
}

// ---------------------------------------------------------------------------
// Status codes
// ---------------------------------------------------------------------------

/// Ipopt's `enum ApplicationReturnStatus` (3.11 `IpReturnCodes_inc.h`), with
/// the header's numeric codes as discriminants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(i32)]
pub enum ApplicationReturnStatus {
    /// `Solve_Succeeded` (0).
    SolveSucceeded = 0,
    /// `Solved_To_Acceptable_Level` (1).
    SolvedToAcceptableLevel = 1,
    /// `Infeasible_Problem_Detected` (2).
    InfeasibleProblemDetected = 2,
    /// `Search_Direction_Becomes_Too_Small` (3).
    SearchDirectionBecomesTooSmall = 3,
    /// `Diverging_Iterates` (4).
    DivergingIterates = 4,
    /// `User_Requested_Stop` (5).
    UserRequestedStop = 5,
    /// `Feasible_Point_Found` (6).
    FeasiblePointFound = 6,
    /// `Maximum_Iterations_Exceeded` (-1).
    MaximumIterationsExceeded = -1,
    /// `Restoration_Failed` (-2).
    RestorationFailed = -2,
    /// `Error_In_Step_Computation` (-3).
    ErrorInStepComputation = -3,
    /// `Maximum_CpuTime_Exceeded` (-4).
    MaximumCpuTimeExceeded = -4,
    /// `Not_Enough_Degrees_Of_Freedom` (-10).
    NotEnoughDegreesOfFreedom = -10,
    /// `Invalid_Problem_Definition` (-11).
    InvalidProblemDefinition = -11,
    /// `Invalid_Option` (-12).
    InvalidOption = -12,
    /// `Invalid_Number_Detected` (-13).
    InvalidNumberDetected = -13,
    /// `Unrecoverable_Exception` (-100).
    UnrecoverableException = -100,
    /// `NonIpopt_Exception_Thrown` (-101).
    NonIpoptExceptionThrown = -101,
    /// `Insufficient_Memory` (-102).
    InsufficientMemory = -102,
    /// `Internal_Error` (-199).
    InternalError = -199,
}

impl ApplicationReturnStatus {
    /// All statuses, in header order.
    pub const ALL: [ApplicationReturnStatus; 19] = {
        use ApplicationReturnStatus::*;
        [
            SolveSucceeded,
            SolvedToAcceptableLevel,
            InfeasibleProblemDetected,
            SearchDirectionBecomesTooSmall,
            DivergingIterates,
            UserRequestedStop,
            FeasiblePointFound,
            MaximumIterationsExceeded,
            RestorationFailed,
            ErrorInStepComputation,
            MaximumCpuTimeExceeded,
            NotEnoughDegreesOfFreedom,
            InvalidProblemDefinition,
            InvalidOption,
            InvalidNumberDetected,
            UnrecoverableException,
            NonIpoptExceptionThrown,
            InsufficientMemory,
            InternalError,
        ]
    };

    /// The status for a numeric code from the header, if it is one.
    pub fn from_code(code: i32) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.code() == code)
    }

    /// The header's numeric code.
    pub fn code(self) -> i32 {
        self as i32
    }

    /// The header's identifier, e.g. `"Infeasible_Problem_Detected"`.
    pub fn ipopt_name(self) -> &'static str {
        use ApplicationReturnStatus::*;
        match self {
            SolveSucceeded => "Solve_Succeeded",
            SolvedToAcceptableLevel => "Solved_To_Acceptable_Level",
            InfeasibleProblemDetected => "Infeasible_Problem_Detected",
            SearchDirectionBecomesTooSmall => "Search_Direction_Becomes_Too_Small",
            DivergingIterates => "Diverging_Iterates",
            UserRequestedStop => "User_Requested_Stop",
            FeasiblePointFound => "Feasible_Point_Found",
            MaximumIterationsExceeded => "Maximum_Iterations_Exceeded",
            RestorationFailed => "Restoration_Failed",
            ErrorInStepComputation => "Error_In_Step_Computation",
            MaximumCpuTimeExceeded => "Maximum_CpuTime_Exceeded",
            NotEnoughDegreesOfFreedom => "Not_Enough_Degrees_Of_Freedom",
            InvalidProblemDefinition => "Invalid_Problem_Definition",
            InvalidOption => "Invalid_Option",
            InvalidNumberDetected => "Invalid_Number_Detected",
            UnrecoverableException => "Unrecoverable_Exception",
            NonIpoptExceptionThrown => "NonIpopt_Exception_Thrown",
            InsufficientMemory => "Insufficient_Memory",
            InternalError => "Internal_Error",
        }
    }

    /// `true` for the two statuses [`solve`] returns as `Ok`.
    pub fn is_success(self) -> bool {
        matches!(self, ApplicationReturnStatus::SolveSucceeded | ApplicationReturnStatus::SolvedToAcceptableLevel)
    }
}

impl fmt::Display for ApplicationReturnStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.ipopt_name(), self.code())
    }
}

// ---------------------------------------------------------------------------
// Results
// ---------------------------------------------------------------------------

/// Statistics Ipopt passes to the intermediate callback once per iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterStats {
    /// Iteration counter (0 = initial point).
    pub iter: usize,
    /// `true` while Ipopt is in its feasibility-restoration phase.
    pub restoration: bool,
    /// Objective value (of the original problem, unscaled).
    pub obj: f64,
    /// Primal infeasibility (max constraint violation).
    pub inf_pr: f64,
    /// Dual infeasibility.
    pub inf_du: f64,
    /// Barrier parameter.
    pub mu: f64,
    /// Infinity norm of the primal step.
    pub d_norm: f64,
    /// Hessian regularisation added in this iteration (0 if none).
    pub regularization: f64,
    /// Dual step size.
    pub alpha_du: f64,
    /// Primal step size.
    pub alpha_pr: f64,
    /// Number of line-search trials.
    pub ls_trials: usize,
    /// Wall time since the start of [`solve`].
    pub elapsed: Duration,
}

/// Which user callback a fault or count refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Callback {
    /// [`NlpProblem::objective`] (`eval_f`).
    Objective,
    /// [`NlpProblem::gradient`] (`eval_grad_f`).
    Gradient,
    /// [`NlpProblem::constraints`] (`eval_g`).
    Constraints,
    /// [`NlpProblem::jacobian_values`] (`eval_jac_g`).
    Jacobian,
    /// [`NlpProblem::hessian_values`] (`eval_h`).
    Hessian,
    /// The per-iteration callback passed to [`solve_with_callback`].
    Intermediate,
}

impl Callback {
    /// Name of the corresponding Ipopt C callback, e.g. `"eval_f"`.
    pub fn ipopt_name(self) -> &'static str {
        match self {
            Callback::Objective => "eval_f",
            Callback::Gradient => "eval_grad_f",
            Callback::Constraints => "eval_g",
            Callback::Jacobian => "eval_jac_g",
            Callback::Hessian => "eval_h",
            Callback::Intermediate => "intermediate_callback",
        }
    }
}

impl fmt::Display for Callback {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.ipopt_name())
    }
}

/// How often each value callback ran.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EvalCounts {
    /// Objective evaluations.
    pub objective: usize,
    /// Gradient evaluations.
    pub gradient: usize,
    /// Constraint evaluations.
    pub constraints: usize,
    /// Jacobian value evaluations (structure requests not counted).
    pub jacobian: usize,
    /// Hessian value evaluations (structure requests not counted).
    pub hessian: usize,
    /// Value calls that reported failure to Ipopt ([`EvalError`] or a
    /// non-finite value).
    pub failed: usize,
}

/// A NaN or infinity returned by a callback.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonFiniteValue {
    /// The callback that produced it.
    pub callback: Callback,
    /// Index of the entry in the callback's output (0 for the objective).
    pub index: usize,
    /// The value.
    pub value: f64,
    /// The iteration counter at the time (last one seen).
    pub iter: usize,
}

/// Solve statistics gathered by the wrapper.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveStats {
    /// Iterations performed (the last iteration counter seen by the
    /// intermediate callback; 0 if Ipopt never reached iteration 0).
    pub iterations: usize,
    /// Statistics of the last iteration seen, if any.
    pub last_iter: Option<IterStats>,
    /// Wall time of the whole solve (including Ipopt's setup).
    pub wall_time: Duration,
    /// Callback call counts.
    pub evals: EvalCounts,
    /// Hessian mode actually requested from Ipopt.
    pub hessian: HessianMode,
    /// First non-finite callback output, if any (only possible in a
    /// successful solve with [`NonFinitePolicy::Reject`]).
    pub first_nonfinite: Option<NonFiniteValue>,
}

/// The final (or last) iterate of a solve.
///
/// Multiplier signs follow Ipopt: the Lagrangian is
/// `f(x) + lambdaᵀ g(x) - z_lᵀ (x - x_L) + z_uᵀ (x - x_U)` with
/// `z_l, z_u >= 0`.
///
/// When Ipopt fails, it may not fill everything: 3.11 returns the last `x`
/// but leaves `obj`, `g` and the multipliers at 0 for e.g.
/// `Invalid_Number_Detected`; if it fails before iterating, `x` is the
/// starting point.
///
/// `Debug` output abbreviates the vectors to their first entries.
#[derive(Clone, PartialEq)]
pub struct Solution {
    /// Primal variables (`len == n`).
    pub x: Vec<f64>,
    /// Objective value at `x` (NaN if Ipopt stopped before reporting one).
    pub obj: f64,
    /// Constraint values at `x` (`len == m`).
    pub g: Vec<f64>,
    /// Constraint multipliers (`len == m`).
    pub lambda: Vec<f64>,
    /// Multipliers of the lower variable bounds (`len == n`).
    pub z_l: Vec<f64>,
    /// Multipliers of the upper variable bounds (`len == n`).
    pub z_u: Vec<f64>,
    /// Ipopt's return status.
    pub status: ApplicationReturnStatus,
    /// Iteration counts, timings, evaluation counts.
    pub stats: SolveStats,
}

impl fmt::Debug for Solution {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        struct Abbrev<'a>(&'a [f64]);
        impl fmt::Debug for Abbrev<'_> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                const SHOW: usize = 6;
                let mut l = f.debug_list();
                l.entries(self.0.iter().take(SHOW));
                if self.0.len() > SHOW {
                    l.entry(&format_args!("... ({} total)", self.0.len()));
                }
                l.finish()
            }
        }
        f.debug_struct("Solution")
            .field("status", &self.status)
            .field("obj", &self.obj)
            .field("x", &Abbrev(&self.x))
            .field("g", &Abbrev(&self.g))
            .field("lambda", &Abbrev(&self.lambda))
            .field("z_l", &Abbrev(&self.z_l))
            .field("z_u", &Abbrev(&self.z_u))
            .field("stats", &self.stats)
            .finish()
    }
}

/// The multipliers of an iterate (signs as in [`Solution`]), kept to warm-start a related
/// problem of the same size ([`NlpProblem::initial_multipliers`]).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Multipliers {
    /// Constraint multipliers (`len == m`).
    pub lambda: Vec<f64>,
    /// Lower-bound multipliers (`len == n`).
    pub z_l: Vec<f64>,
    /// Upper-bound multipliers (`len == n`).
    pub z_u: Vec<f64>,
}

impl Solution {
    /// A copy of the multipliers.
    pub fn multipliers(&self) -> Multipliers {
        Multipliers { lambda: self.lambda.clone(), z_l: self.z_l.clone(), z_u: self.z_u.clone() }
    }
}

/// Why a solve did not return a [`Solution`].
#[derive(Debug, Clone, PartialEq)]
pub enum IpoptError {
    /// The problem definition is inconsistent (sizes, bounds, structure
    /// indices out of range, upper-triangle Hessian entries, ...). Detected
    /// before Ipopt is called.
    InvalidProblem(String),
    /// Ipopt rejected an option (unknown name, wrong type or out-of-range /
    /// invalid value), or the log file could not be opened.
    OptionRejected {
        /// Option name.
        option: String,
        /// The value that was passed.
        value: String,
    },
    /// `CreateIpoptProblem` returned NULL.
    CreateFailed,
    /// [`solve`] was called from inside a callback of another solve on the
    /// same thread (would deadlock on the process-wide solver lock).
    NestedSolve,
    /// Ipopt finished with a status other than `Solve_Succeeded` /
    /// `Solved_To_Acceptable_Level`; carries the last iterate Ipopt reported.
    Status {
        /// Ipopt's status.
        status: ApplicationReturnStatus,
        /// Last iterate (the starting point if Ipopt stopped before
        /// reporting one).
        iterate: Box<Solution>,
    },
    /// Ipopt returned a code that is not in the 3.11 header.
    UnknownStatus(i32),
    /// A user callback panicked; Ipopt was stopped.
    CallbackPanic {
        /// The callback that panicked.
        callback: Callback,
        /// The panic message (if it was a string).
        message: String,
        /// Ipopt's status after being stopped.
        status: ApplicationReturnStatus,
        /// Last iterate Ipopt reported.
        iterate: Box<Solution>,
    },
    /// A user callback produced a NaN or infinity and the policy is
    /// [`NonFinitePolicy::Abort`]; Ipopt was stopped.
    NonFinite {
        /// The callback that produced it.
        callback: Callback,
        /// Index of the first offending entry in the callback's output (0
        /// for the objective).
        index: usize,
        /// The offending value.
        value: f64,
        /// Ipopt's status after being stopped.
        status: ApplicationReturnStatus,
        /// Last iterate Ipopt reported.
        iterate: Box<Solution>,
    },
}

impl IpoptError {
    /// Ipopt's return status, if Ipopt ran.
    pub fn status(&self) -> Option<ApplicationReturnStatus> {
        match self {
            IpoptError::Status { status, .. }
            | IpoptError::CallbackPanic { status, .. }
            | IpoptError::NonFinite { status, .. } => Some(*status),
            _ => None,
        }
    }

    /// The last iterate, if Ipopt ran.
    pub fn iterate(&self) -> Option<&Solution> {
        match self {
            IpoptError::Status { iterate, .. }
            | IpoptError::CallbackPanic { iterate, .. }
            | IpoptError::NonFinite { iterate, .. } => Some(iterate),
            _ => None,
        }
    }
}

impl fmt::Display for IpoptError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            IpoptError::InvalidProblem(msg) => write!(f, "invalid NLP definition: {msg}"),
            IpoptError::OptionRejected { option, value } => {
                write!(f, "Ipopt rejected option `{option}` = {value}")
            }
            IpoptError::CreateFailed => f.write_str("CreateIpoptProblem returned NULL"),
            IpoptError::NestedSolve => f.write_str("Ipopt solve called from inside a callback"),
            IpoptError::Status { status, iterate } => {
                write!(f, "Ipopt failed: {status} after {} iterations", iterate.stats.iterations)
            }
            IpoptError::UnknownStatus(code) => write!(f, "Ipopt returned unknown status {code}"),
            IpoptError::CallbackPanic { callback, message, status, .. } => {
                write!(f, "callback {callback} panicked: {message} (Ipopt: {status})")
            }
            IpoptError::NonFinite { callback, index, value, status, .. } => write!(
                f,
                "callback {callback} produced non-finite value {value} at index {index} \
                 (Ipopt: {status})"
            ),
        }
    }
}

impl std::error::Error for IpoptError {}

// ---------------------------------------------------------------------------
// Solve
// ---------------------------------------------------------------------------

/// Solves `problem` with Ipopt. See [`solve_with_callback`].
pub fn solve<P: NlpProblem + ?Sized>(problem: &mut P, settings: &IpoptSettings) -> Result<Solution, IpoptError> {
    solve_with_callback(problem, settings, |_| ControlFlow::Continue(()))
}

/// Solves `problem` with Ipopt, calling `on_iter` once per iteration
/// (including iteration 0). Returning [`ControlFlow::Break`] stops Ipopt,
/// which yields [`IpoptError::Status`] with
/// [`ApplicationReturnStatus::UserRequestedStop`].
///
/// Returns `Ok` only for `Solve_Succeeded` and `Solved_To_Acceptable_Level`.
pub fn solve_with_callback<P, F>(problem: &mut P, settings: &IpoptSettings, on_iter: F) -> Result<Solution, IpoptError>
where
    P: NlpProblem + ?Sized,
    F: FnMut(&IterStats) -> ControlFlow<()>,
{
    if IN_SOLVE.with(Cell::get) {
        return Err(IpoptError::NestedSolve);
    }
    let start = Instant::now();
    let setup = Setup::new(problem, settings)?;

    let _lock = SOLVER_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    single_threaded_scotch();
    IN_SOLVE.with(|c| c.set(true));
    let _reset = ResetInSolve;

    let mut handle = Handle::create::<P, F>(&setup)?;
    for (name, value) in settings.option_list(setup.hessian) {
        handle.add_option(&name, &value)?;
    }
    if let Some((path, level)) = &settings.log_file {
        handle.open_log(path, *level)?;
    }

    let n = setup.n;
    let m = setup.m;
    let mut ctx = Context {
        problem,
        on_iter,
        n,
        m,
        jac_rows: setup.jac_rows,
        jac_cols: setup.jac_cols,
        jac_user_nnz: setup.jac_user_nnz,
        hess_rows: setup.hess_rows,
        hess_cols: setup.hess_cols,
        exact_hessian: setup.hessian == HessianMode::Exact,
        nonfinite: settings.nonfinite,
        first_nonfinite: None,
        fault: None,
        iterations: 0,
        last_iter: None,
        evals: EvalCounts::default(),
        start,
    };

    let mut x = setup.x0;
    let mut g = vec![0.0; m];
    let mut obj = f64::NAN;
    let mut lambda = vec![0.0; m];
    let mut z_l = vec![0.0; n];
    let mut z_u = vec![0.0; n];
    if ctx.problem.initial_multipliers(&mut lambda, &mut z_l, &mut z_u)
        && lambda.iter().chain(&z_l).chain(&z_u).any(|v| !v.is_finite())
    {
        return Err(IpoptError::InvalidProblem("initial multipliers are not finite".into()));
    }

    // SAFETY: `handle` is a live problem; all arrays have the sizes given to
    // CreateIpoptProblem; `ctx` outlives the call and is only accessed through
    // `user_data` by the trampolines while IpoptSolve runs on this thread.
    let code = unsafe {
        ffi::SetIntermediateCallback(handle.0, Some(intermediate_cb::<P, F>));
        ffi::IpoptSolve(
            handle.0,
            x.as_mut_ptr(),
            ptr_or_null(&mut g),
            &mut obj,
            ptr_or_null(&mut lambda),
            z_l.as_mut_ptr(),
            z_u.as_mut_ptr(),
            &mut ctx as *mut Context<'_, P, F> as UserDataPtr,
        )
    };
    drop(handle);

    let Some(status) = ApplicationReturnStatus::from_code(code) else {
        return Err(IpoptError::UnknownStatus(code));
    };
    let solution = Solution {
        x,
        obj,
        g,
        lambda,
        z_l,
        z_u,
        status,
        stats: SolveStats {
            iterations: ctx.iterations,
            last_iter: ctx.last_iter,
            wall_time: start.elapsed(),
            evals: ctx.evals,
            hessian: setup.hessian,
            first_nonfinite: ctx.first_nonfinite,
        },
    };
    match ctx.fault {
        Some(Fault::Panic { callback, message }) => {
            Err(IpoptError::CallbackPanic { callback, message, status, iterate: Box::new(solution) })
        }
        Some(Fault::NonFinite { callback, index, value }) => {
            Err(IpoptError::NonFinite { callback, index, value, status, iterate: Box::new(solution) })
        }
        None if status.is_success() => Ok(solution),
        None => Err(IpoptError::Status { status, iterate: Box::new(solution) }),
    }
}

/// Make MUMPS's SCOTCH ordering (`mumps_pivot_order 3`) single-threaded unless the environment
/// says otherwise: Debian's SCOTCH 7 orders with one thread per core by default (its variable
/// `SCOTCH_PTHREAD_NUMBER`), which made the solutions differ in the last digits from run to run
/// (the threads' work split is not deterministic) and took the other core from the parallel
/// chains. Single-threaded, the ordering, and so the solve, is reproducible (and faster on these
/// small KKT systems: one gait 0.24 s against 0.25..0.29 s). Set once, before the first solve, with the solver lock held, so
/// that no other solve (whose SCOTCH reads the environment) runs meanwhile.
fn single_threaded_scotch() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("SCOTCH_PTHREAD_NUMBER").is_none() {
            std::env::set_var("SCOTCH_PTHREAD_NUMBER", "1");
        }
    });
}

/// Process-wide lock around Ipopt calls.
static SOLVER_LOCK: Mutex<()> = Mutex::new(());

thread_local! {
    static IN_SOLVE: Cell<bool> = const { Cell::new(false) };
}

struct ResetInSolve;

impl Drop for ResetInSolve {
    fn drop(&mut self) {
        IN_SOLVE.with(|c| c.set(false));
    }
}

fn ptr_or_null(v: &mut [f64]) -> *mut f64 {
    if v.is_empty() {
        std::ptr::null_mut()
    } else {
        v.as_mut_ptr()
    }
}

/// Everything gathered and validated from the problem before Ipopt runs.
struct Setup {
    n: usize,
    m: usize,
    x_l: Vec<f64>,
    x_u: Vec<f64>,
    g_l: Vec<f64>,
    g_u: Vec<f64>,
    x0: Vec<f64>,
    jac_rows: Vec<Index>,
    jac_cols: Vec<Index>,
    jac_user_nnz: usize,
    hess_rows: Vec<Index>,
    hess_cols: Vec<Index>,
    hessian: HessianMode,
}

impl Setup {
    fn new<P: NlpProblem + ?Sized>(problem: &P, settings: &IpoptSettings) -> Result<Self, IpoptError> {
        let invalid = |s: String| Err(IpoptError::InvalidProblem(s));
        let n = problem.num_variables();
        let m = problem.num_constraints();
        if n == 0 {
            return invalid("Ipopt needs at least one variable".into());
        }
        let fits = |k: usize| Index::try_from(k).is_ok();
        if !fits(n) || !fits(m) {
            return invalid(format!("n = {n} or m = {m} exceeds Ipopt's 32-bit index"));
        }

        let mut x_l = vec![f64::NEG_INFINITY; n];
        let mut x_u = vec![f64::INFINITY; n];
        problem.variable_bounds(&mut x_l, &mut x_u);
        let mut g_l = vec![f64::NEG_INFINITY; m];
        let mut g_u = vec![f64::INFINITY; m];
        problem.constraint_bounds(&mut g_l, &mut g_u);
        check_bounds("variable", &x_l, &x_u)?;
        check_bounds("constraint", &g_l, &g_u)?;

        let mut x0 = vec![0.0; n];
        problem.initial_point(&mut x0);
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return invalid(format!("initial point x0[{i}] = {} is not finite", x0[i]));
        }

        let jac = problem.jacobian_structure();
        if m == 0 && !jac.is_empty() {
            return invalid("Jacobian structure given for a problem without constraints".into());
        }
        let (mut jac_rows, mut jac_cols) = to_triplets("Jacobian", &jac, m, n, false)?;
        let jac_user_nnz = jac_rows.len();
        if m > 0 && jac_user_nnz == 0 {
            // Ipopt 3.11's CreateIpoptProblem rejects m > 0 with zero Jacobian
            // nonzeros; add one structural entry whose value is always 0.
            jac_rows.push(0);
            jac_cols.push(0);
        }

        let (hessian, hess_rows, hess_cols) = match settings.hessian {
            HessianMode::LimitedMemory => (HessianMode::LimitedMemory, Vec::new(), Vec::new()),
            HessianMode::Exact => match problem.hessian_structure() {
                None => (HessianMode::LimitedMemory, Vec::new(), Vec::new()),
                Some(h) => {
                    let (r, c) = to_triplets("Hessian", &h, n, n, true)?;
                    (HessianMode::Exact, r, c)
                }
            },
        };
        if !fits(jac_rows.len()) || !fits(hess_rows.len()) {
            return invalid("number of nonzeros exceeds Ipopt's 32-bit index".into());
        }

        Ok(Setup { n, m, x_l, x_u, g_l, g_u, x0, jac_rows, jac_cols, jac_user_nnz, hess_rows, hess_cols, hessian })
    }
}

fn check_bounds(what: &str, lo: &[f64], hi: &[f64]) -> Result<(), IpoptError> {
    for (i, (&l, &u)) in lo.iter().zip(hi).enumerate() {
        if l.is_nan() || u.is_nan() {
            return Err(IpoptError::InvalidProblem(format!("{what} bound {i} is NaN ([{l}, {u}])")));
        }
        if l > u {
            return Err(IpoptError::InvalidProblem(format!(
                "{what} bounds {i} are inconsistent: lower {l} > upper {u}"
            )));
        }
    }
    Ok(())
}

fn to_triplets(
    what: &str,
    entries: &[(usize, usize)],
    rows: usize,
    cols: usize,
    lower_triangular: bool,
) -> Result<(Vec<Index>, Vec<Index>), IpoptError> {
    let mut r = Vec::with_capacity(entries.len());
    let mut c = Vec::with_capacity(entries.len());
    for (k, &(i, j)) in entries.iter().enumerate() {
        if i >= rows || j >= cols {
            return Err(IpoptError::InvalidProblem(format!(
                "{what} structure entry {k} = ({i}, {j}) is outside {rows}x{cols}"
            )));
        }
        if lower_triangular && i < j {
            return Err(IpoptError::InvalidProblem(format!(
                "{what} structure entry {k} = ({i}, {j}) is above the diagonal \
                 (only the lower triangle, row >= col, may be given)"
            )));
        }
        // Both fit: rows/cols were checked against Index::MAX.
        r.push(i as Index);
        c.push(j as Index);
    }
    Ok((r, c))
}

/// Owns an `IpoptProblem` and frees it on drop.
struct Handle(ffi::IpoptProblem);

impl Handle {
    /// Creates the Ipopt problem with the trampolines for `Context<P, F>`.
    fn create<P, F>(s: &Setup) -> Result<Self, IpoptError>
    where
        P: NlpProblem + ?Sized,
        F: FnMut(&IterStats) -> ControlFlow<()>,
    {
        let mut x_l = s.x_l.clone();
        let mut x_u = s.x_u.clone();
        let mut g_l = s.g_l.clone();
        let mut g_u = s.g_u.clone();
        // SAFETY: arrays have the sizes passed; Ipopt copies them. The
        // callbacks are generic trampolines that match the header typedefs;
        // their user_data type is fixed by `IpoptSolve` in the caller.
        let p = unsafe {
            ffi::CreateIpoptProblem(
                s.n as Index,
                x_l.as_mut_ptr(),
                x_u.as_mut_ptr(),
                s.m as Index,
                ptr_or_null(&mut g_l),
                ptr_or_null(&mut g_u),
                s.jac_rows.len() as Index,
                s.hess_rows.len() as Index,
                0,
                Some(eval_f_tramp::<P, F>),
                Some(eval_g_tramp::<P, F>),
                Some(eval_grad_f_tramp::<P, F>),
                Some(eval_jac_g_tramp::<P, F>),
                Some(eval_h_tramp::<P, F>),
            )
        };
        if p.is_null() {
            Err(IpoptError::CreateFailed)
        } else {
            Ok(Handle(p))
        }
    }

    fn add_option(&mut self, name: &str, value: &OptionValue) -> Result<(), IpoptError> {
        let rejected = || IpoptError::OptionRejected { option: name.to_owned(), value: value.to_string() };
        let key = CString::new(name).map_err(|_| rejected())?;
        // SAFETY: live handle, NUL-terminated strings; Ipopt copies them.
        let ok = unsafe {
            match value {
                OptionValue::Str(s) => {
                    let v = CString::new(s.as_str()).map_err(|_| rejected())?;
                    ffi::AddIpoptStrOption(self.0, key.as_ptr().cast_mut(), v.as_ptr().cast_mut())
                }
                OptionValue::Int(i) => ffi::AddIpoptIntOption(self.0, key.as_ptr().cast_mut(), *i),
                OptionValue::Num(x) => ffi::AddIpoptNumOption(self.0, key.as_ptr().cast_mut(), *x),
            }
        };
        if ok == FALSE {
            Err(rejected())
        } else {
            Ok(())
        }
    }

    fn open_log(&mut self, path: &std::path::Path, level: i32) -> Result<(), IpoptError> {
        let rejected = || IpoptError::OptionRejected {
            option: "log_file".to_owned(),
            value: format!("{} (level {level})", path.display()),
        };
        let name = CString::new(path.to_string_lossy().as_bytes()).map_err(|_| rejected())?;
        // SAFETY: live handle, NUL-terminated path.
        let ok = unsafe { ffi::OpenIpoptOutputFile(self.0, name.as_ptr().cast_mut(), level) };
        if ok == FALSE {
            Err(rejected())
        } else {
            Ok(())
        }
    }
}

impl Drop for Handle {
    fn drop(&mut self) {
        // SAFETY: created by CreateIpoptProblem, freed exactly once.
        unsafe { ffi::FreeIpoptProblem(self.0) }
    }
}

// ---------------------------------------------------------------------------
// Trampolines
// ---------------------------------------------------------------------------

enum Fault {
    Panic { callback: Callback, message: String },
    NonFinite { callback: Callback, index: usize, value: f64 },
}

/// Outcome of a guarded user call.
enum Outcome {
    Ok,
    Failed,
    NonFinite(usize, f64),
}

impl Outcome {
    fn from_values(r: EvalResult, values: &[f64]) -> Self {
        match r {
            Err(EvalError) => Outcome::Failed,
            Ok(()) => match values.iter().position(|v| !v.is_finite()) {
                None => Outcome::Ok,
                Some(i) => Outcome::NonFinite(i, values[i]),
            },
        }
    }
}

/// State shared with the trampolines through Ipopt's `user_data`.
struct Context<'a, P: ?Sized, F> {
    problem: &'a mut P,
    on_iter: F,
    n: usize,
    m: usize,
    jac_rows: Vec<Index>,
    jac_cols: Vec<Index>,
    jac_user_nnz: usize,
    hess_rows: Vec<Index>,
    hess_cols: Vec<Index>,
    exact_hessian: bool,
    nonfinite: NonFinitePolicy,
    first_nonfinite: Option<NonFiniteValue>,
    fault: Option<Fault>,
    iterations: usize,
    last_iter: Option<IterStats>,
    evals: EvalCounts,
    start: Instant,
}

impl<P: ?Sized, F> Context<'_, P, F> {
    /// Runs a user call unless a fault already happened, catching panics and
    /// recording faults. Returns the `Bool` for Ipopt.
    fn guard(&mut self, which: Callback, f: impl FnOnce(&mut Self) -> Outcome) -> Bool {
        if self.fault.is_some() {
            return FALSE;
        }
        match catch_unwind(AssertUnwindSafe(|| f(self))) {
            Ok(Outcome::Ok) => TRUE,
            Ok(Outcome::Failed) => {
                self.evals.failed += 1;
                FALSE
            }
            Ok(Outcome::NonFinite(index, value)) => {
                self.evals.failed += 1;
                self.first_nonfinite.get_or_insert(NonFiniteValue {
                    callback: which,
                    index,
                    value,
                    iter: self.iterations,
                });
                if self.nonfinite == NonFinitePolicy::Abort {
                    self.fault = Some(Fault::NonFinite { callback: which, index, value });
                }
                FALSE
            }
            Err(payload) => {
                self.fault = Some(Fault::Panic { callback: which, message: panic_message(payload) });
                FALSE
            }
        }
    }

    fn sizes_ok(&self, n: Index, m: Index) -> bool {
        usize::try_from(n) == Ok(self.n) && usize::try_from(m) == Ok(self.m)
    }
}

fn panic_message(payload: Box<dyn std::any::Any + Send>) -> String {
    let msg = if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "<non-string panic payload>".to_owned()
    };
    // Dropping a payload can itself panic; never let that reach C++.
    let _ = catch_unwind(AssertUnwindSafe(move || drop(payload)));
    msg
}

/// # Safety
/// `p` must be null or valid for reading `len` values for the returned lifetime.
unsafe fn slice<'s>(p: *const f64, len: usize) -> Option<&'s [f64]> {
    if len == 0 {
        Some(&[])
    } else if p.is_null() {
        None
    } else {
        // SAFETY: caller contract.
        Some(unsafe { std::slice::from_raw_parts(p, len) })
    }
}

/// # Safety
/// `p` must be null or valid for writing `len` values for the returned
/// lifetime, without other live references.
unsafe fn slice_mut<'s>(p: *mut f64, len: usize) -> Option<&'s mut [f64]> {
    if len == 0 {
        Some(&mut [])
    } else if p.is_null() {
        None
    } else {
        // SAFETY: caller contract.
        Some(unsafe { std::slice::from_raw_parts_mut(p, len) })
    }
}

/// Copies a sparsity structure into Ipopt's index arrays.
///
/// # Safety
/// `i_row`/`j_col` must be valid for writing `rows.len()` indices.
unsafe fn write_structure(rows: &[Index], cols: &[Index], i_row: *mut Index, j_col: *mut Index) {
    // SAFETY: caller contract; Ipopt's arrays do not overlap ours.
    unsafe {
        std::ptr::copy_nonoverlapping(rows.as_ptr(), i_row, rows.len());
        std::ptr::copy_nonoverlapping(cols.as_ptr(), j_col, cols.len());
    }
}

// The trampolines below are only ever registered together with a
// `user_data` pointing at a live `Context<'_, P, F>` (see
// `solve_with_callback`), and Ipopt calls them sequentially on the solving
// thread, so the `&mut Context` they create never aliases.

unsafe extern "C" fn eval_f_tramp<P: NlpProblem + ?Sized, F>(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    obj_value: *mut Number,
    user_data: UserDataPtr,
) -> Bool {
    // SAFETY: see comment above.
    let ctx = unsafe { &mut *(user_data as *mut Context<'_, P, F>) };
    if usize::try_from(n) != Ok(ctx.n) || obj_value.is_null() {
        return FALSE;
    }
    // SAFETY: Ipopt passes `n` values.
    let Some(x) = (unsafe { slice(x, ctx.n) }) else {
        return FALSE;
    };
    ctx.guard(Callback::Objective, |c| {
        c.evals.objective += 1;
        match c.problem.objective(x, new_x != FALSE) {
            Err(EvalError) => Outcome::Failed,
            Ok(v) if v.is_finite() => {
                // SAFETY: checked non-null above.
                unsafe { *obj_value = v };
                Outcome::Ok
            }
            Ok(v) => Outcome::NonFinite(0, v),
        }
    })
}

unsafe extern "C" fn eval_grad_f_tramp<P: NlpProblem + ?Sized, F>(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    grad_f: *mut Number,
    user_data: UserDataPtr,
) -> Bool {
    // SAFETY: see comment above.
    let ctx = unsafe { &mut *(user_data as *mut Context<'_, P, F>) };
    if usize::try_from(n) != Ok(ctx.n) {
        return FALSE;
    }
    // SAFETY: Ipopt passes `n` values for x and an `n`-array for grad_f.
    let (Some(x), Some(grad)) = (unsafe { (slice(x, ctx.n), slice_mut(grad_f, ctx.n)) }) else {
        return FALSE;
    };
    ctx.guard(Callback::Gradient, |c| {
        c.evals.gradient += 1;
        let r = c.problem.gradient(x, new_x != FALSE, grad);
        Outcome::from_values(r, grad)
    })
}

unsafe extern "C" fn eval_g_tramp<P: NlpProblem + ?Sized, F>(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    m: Index,
    g: *mut Number,
    user_data: UserDataPtr,
) -> Bool {
    // SAFETY: see comment above.
    let ctx = unsafe { &mut *(user_data as *mut Context<'_, P, F>) };
    if !ctx.sizes_ok(n, m) {
        return FALSE;
    }
    // SAFETY: Ipopt passes `n` values for x and an `m`-array for g.
    let (Some(x), Some(g)) = (unsafe { (slice(x, ctx.n), slice_mut(g, ctx.m)) }) else {
        return FALSE;
    };
    ctx.guard(Callback::Constraints, |c| {
        c.evals.constraints += 1;
        let r = c.problem.constraints(x, new_x != FALSE, g);
        Outcome::from_values(r, g)
    })
}

#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn eval_jac_g_tramp<P: NlpProblem + ?Sized, F>(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    m: Index,
    nele_jac: Index,
    i_row: *mut Index,
    j_col: *mut Index,
    values: *mut Number,
    user_data: UserDataPtr,
) -> Bool {
    // SAFETY: see comment above.
    let ctx = unsafe { &mut *(user_data as *mut Context<'_, P, F>) };
    let nnz = ctx.jac_rows.len();
    if !ctx.sizes_ok(n, m) || usize::try_from(nele_jac) != Ok(nnz) {
        return FALSE;
    }
    if nnz == 0 {
        return TRUE;
    }
    if values.is_null() {
        if i_row.is_null() || j_col.is_null() {
            return FALSE;
        }
        // SAFETY: Ipopt passes arrays of `nele_jac` indices.
        unsafe { write_structure(&ctx.jac_rows, &ctx.jac_cols, i_row, j_col) };
        return TRUE;
    }
    // SAFETY: Ipopt passes `n` values for x and `nele_jac` values.
    let (Some(x), Some(vals)) = (unsafe { (slice(x, ctx.n), slice_mut(values, nnz)) }) else {
        return FALSE;
    };
    let user_nnz = ctx.jac_user_nnz;
    ctx.guard(Callback::Jacobian, |c| {
        c.evals.jacobian += 1;
        let (user, padding) = vals.split_at_mut(user_nnz);
        padding.fill(0.0);
        let r = c.problem.jacobian_values(x, new_x != FALSE, user);
        Outcome::from_values(r, user)
    })
}

#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn eval_h_tramp<P: NlpProblem + ?Sized, F>(
    n: Index,
    x: *mut Number,
    new_x: Bool,
    obj_factor: Number,
    m: Index,
    lambda: *mut Number,
    new_lambda: Bool,
    nele_hess: Index,
    i_row: *mut Index,
    j_col: *mut Index,
    values: *mut Number,
    user_data: UserDataPtr,
) -> Bool {
    // SAFETY: see comment above.
    let ctx = unsafe { &mut *(user_data as *mut Context<'_, P, F>) };
    let nnz = ctx.hess_rows.len();
    if !ctx.exact_hessian || !ctx.sizes_ok(n, m) || usize::try_from(nele_hess) != Ok(nnz) {
        return FALSE;
    }
    if values.is_null() {
        if nnz == 0 {
            return TRUE;
        }
        if i_row.is_null() || j_col.is_null() {
            return FALSE;
        }
        // SAFETY: Ipopt passes arrays of `nele_hess` indices.
        unsafe { write_structure(&ctx.hess_rows, &ctx.hess_cols, i_row, j_col) };
        return TRUE;
    }
    // SAFETY: Ipopt passes `n` values for x, `m` multipliers and
    // `nele_hess` values.
    let (Some(x), Some(lambda), Some(vals)) =
        (unsafe { (slice(x, ctx.n), slice(lambda, ctx.m), slice_mut(values, nnz)) })
    else {
        return FALSE;
    };
    ctx.guard(Callback::Hessian, |c| {
        c.evals.hessian += 1;
        let r = c.problem.hessian_values(x, new_x != FALSE, obj_factor, lambda, new_lambda != FALSE, vals);
        Outcome::from_values(r, vals)
    })
}

#[allow(clippy::too_many_arguments)]
unsafe extern "C" fn intermediate_cb<P: ?Sized, F: FnMut(&IterStats) -> ControlFlow<()>>(
    alg_mod: Index,
    iter_count: Index,
    obj_value: Number,
    inf_pr: Number,
    inf_du: Number,
    mu: Number,
    d_norm: Number,
    regularization_size: Number,
    alpha_du: Number,
    alpha_pr: Number,
    ls_trials: Index,
    user_data: UserDataPtr,
) -> Bool {
    // SAFETY: see comment above.
    let ctx = unsafe { &mut *(user_data as *mut Context<'_, P, F>) };
    if ctx.fault.is_some() {
        // A user callback failed fatally: make Ipopt stop now.
        return FALSE;
    }
    let stats = IterStats {
        iter: usize::try_from(iter_count).unwrap_or(0),
        restoration: alg_mod == 1,
        obj: obj_value,
        inf_pr,
        inf_du,
        mu,
        d_norm,
        regularization: regularization_size,
        alpha_du,
        alpha_pr,
        ls_trials: usize::try_from(ls_trials).unwrap_or(0),
        elapsed: ctx.start.elapsed(),
    };
    ctx.iterations = stats.iter;
    ctx.last_iter = Some(stats);
    let on_iter = &mut ctx.on_iter;
    match catch_unwind(AssertUnwindSafe(|| on_iter(&stats))) {
        Ok(ControlFlow::Continue(())) => TRUE,
        Ok(ControlFlow::Break(())) => FALSE,
        Err(payload) => {
            ctx.fault = Some(Fault::Panic { callback: Callback::Intermediate, message: panic_message(payload) });
            FALSE
        }
    }
}
