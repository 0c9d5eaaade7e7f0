//! The SQP and the MPC object: convergence and first-order optimality, robustness to bad input,
//! the Clarabel option, the paper's variants, and the MPC thread.

use std::time::{Duration, Instant};

use nalgebra::{SMatrix, SVector};

use models::Model;
use mpc_runtime::problem::{NodeValue, ShootingProblem};
use mpc_runtime::qp::{kkt_residual, QpError, Stage};
use mpc_runtime::reference::{nominal_stance, split_stance};
use mpc_runtime::runner::{MpcCommand, MpcThread};
use mpc_runtime::settings::{ModelVariant, QpSolverKind, SqpSettings, TerminalCost};
use mpc_runtime::sqp::SqpSolver;
use mpc_runtime::stats::Termination;
use mpc_runtime::{ContactSchedule, HeuristicReference, Mode, Mpc, MpcError, MpcSettings};

fn standing(settings: MpcSettings) -> (Mpc, [f64; 14]) {
    let model = Model::amber3m();
    let (h, j) = (0.82, split_stance(&model, 0.1, 0.82).unwrap());
    let mut x0 = nominal_stance(&model, 0.5, 0.0);
    x0[1] = h;
    x0[3..7].copy_from_slice(&j);
    x0[7] = 0.1; // moving: the problem is not trivially at rest
    let reference = HeuristicReference::for_model(&model, 0.0).with_posture(j, h);
    let mpc = Mpc::new(&model, settings, Box::new(reference), ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0)).unwrap();
    (mpc, x0)
}

fn walking(settings: MpcSettings) -> (Mpc, [f64; 14]) {
    let model = Model::amber3m();
    let mut x0 = nominal_stance(&model, 0.5, 0.0);
    x0[7] = 0.4;
    let reference = HeuristicReference::for_model(&model, 0.5);
    let schedule = ContactSchedule::new(Mode::Walk { speed: 0.5, step_duration: 0.35 }, 0.0, 0, 0.0);
    (Mpc::new(&model, settings, Box::new(reference), schedule).unwrap(), x0)
}

#[test]
fn converged_solves_meet_the_constraints_and_first_order_conditions() {
    for (name, make) in [("standing", standing as fn(MpcSettings) -> (Mpc, [f64; 14])), ("walking", walking)] {
        let settings = MpcSettings {
            horizon: 0.5,
            sqp: SqpSettings { max_iterations: 60, step_tolerance: 1e-9, cost_tolerance: 1e-12, ..Default::default() },
            ..Default::default()
        };
        let (mut mpc, x0) = make(settings);
        let plan = mpc.solve(0.0, &x0).unwrap();
        let s = plan.stats;
        eprintln!(
            "{name}: iterations {}, {:?}, max defect {:.1e}, max equality residual {:.1e}, last step {:.1e}",
            s.iterations, s.termination, s.max_defect, s.max_equality, s.step_norm
        );
        assert!(s.max_defect < 1e-6, "defect {}", s.max_defect);
        assert!(s.max_equality < 1e-6, "equality {}", s.max_equality);
        // First-order optimality: the Gauss-Newton QP at the solution has a vanishing step (its
        // KKT system is satisfied at dx = du = 0 up to this step), so the NLP's stationarity for
        // the GN model holds to that accuracy. Standing converges fully; walking from a rough
        // start (a foot in the air at rest) is still creeping after 60 iterations.
        if name == "standing" {
            assert_eq!(s.termination, Some(Termination::Converged));
            assert!(s.step_norm < 1e-5, "step {}", s.step_norm);
        } else {
            assert!(s.step_norm < 1e-3, "step {}", s.step_norm);
        }
        assert!(plan.x[0] == x0, "the plan starts at the measured state");
    }
}

#[test]
fn bad_measurements_keep_the_last_good_plan_with_its_age() {
    let (mut mpc, x0) = standing(MpcSettings { horizon: 0.3, ..Default::default() });
    let good = mpc.solve(0.0, &x0).unwrap();
    let mut bad = x0;
    bad[9] = f64::NAN;
    let f = mpc.solve(0.05, &bad).unwrap_err();
    assert_eq!(f.error, MpcError::NonFiniteState { index: 9 });
    assert_eq!(f.last_plan.as_ref().map(|p| p.seq), Some(good.seq));
    assert!((f.age.unwrap() - 0.05).abs() < 1e-12);
    bad[9] = f64::INFINITY;
    assert!(mpc.solve(0.06, &bad).is_err());
    // And it recovers with the next good measurement.
    assert!(mpc.solve(0.07, &x0).is_ok());
}

#[test]
fn clarabel_and_riccati_give_the_same_plan() {
    let mk = |qp_solver| MpcSettings {
        horizon: 0.2,
        qp_solver,
        sqp: SqpSettings { max_iterations: 3, fixed_iterations: true, ..Default::default() },
        ..Default::default()
    };
    let (mut a, x0) = standing(mk(QpSolverKind::Riccati));
    let (mut b, _) = standing(mk(QpSolverKind::Clarabel));
    let (pa, pb) = (a.solve(0.0, &x0).unwrap(), b.solve(0.0, &x0).unwrap());
    let mut worst: f64 = 0.0;
    for k in 0..pa.horizon() {
        for i in 0..8 {
            worst = worst.max((pa.u[k][i] - pb.u[k][i]).abs() / (1.0 + pa.u[k][i].abs()));
        }
        for i in 0..14 {
            worst = worst.max((pa.x[k][i] - pb.x[k][i]).abs() / (1.0 + pa.x[k][i].abs()));
        }
    }
    eprintln!("Riccati vs Clarabel plan, worst relative difference {worst:.1e}");
    // Measured 4.4e-11 (README: 4.8e-11): equal to rounding, with a margin of 20x.
    assert!(worst < 1e-9, "{worst}");
}

#[test]
fn the_papers_variants_run_from_the_same_code() {
    for (variant, terminal) in [
        (ModelVariant::WholeBody, TerminalCost::None),
        (ModelVariant::WholeBody, TerminalCost::Lqr { rho: 1.0 }),
        (ModelVariant::LumpedMass, TerminalCost::Lqr { rho: 1.0 }),
    ] {
        let sqp = SqpSettings { max_iterations: 40, ..Default::default() };
        let (mut mpc, x0) =
            walking(MpcSettings { horizon: 0.5, model_variant: variant, terminal, sqp, ..Default::default() });
        let p = mpc.solve(0.0, &x0).unwrap();
        assert!(p.stats.max_defect < 1e-4, "{variant:?} {terminal:?}: {:?}", p.stats);
        if variant == ModelVariant::LumpedMass {
            assert_eq!(mpc.planning_model().leg_mass(), 0.0);
        }
    }
}

/// A two-state problem with a non-convex input cost: the QP's reduced Hessian is indefinite.
struct Indefinite;

impl ShootingProblem<2, 1> for Indefinite {
    fn horizon(&self) -> usize {
        3
    }
    fn linearize_stage(&self, _k: usize, x: &SVector<f64, 2>, u: &SVector<f64, 1>, st: &mut Stage<2, 1>) -> NodeValue {
        st.A = SMatrix::identity();
        st.B = SMatrix::from_column_slice(&[0.0, 1.0]);
        st.b = x + st.B * u;
        st.Q = SMatrix::identity();
        st.R = SMatrix::from_element(-1.0);
        NodeValue::default()
    }
    fn evaluate_stage(&self, _k: usize, x: &SVector<f64, 2>, u: &SVector<f64, 1>) -> (SVector<f64, 2>, NodeValue) {
        (x + SVector::from_column_slice(&[0.0, u[0]]), NodeValue { cost: f64::NAN, ..Default::default() })
    }
    fn linearize_terminal(&self, _x: &SVector<f64, 2>, h: &mut SMatrix<f64, 2, 2>, g: &mut SVector<f64, 2>) -> f64 {
        *h = SMatrix::identity();
        g.fill(0.0);
        0.0
    }
    fn terminal_cost(&self, _x: &SVector<f64, 2>) -> f64 {
        0.0
    }
}

/// A well-posed problem whose nonlinear evaluation is broken (NaN cost): no step is acceptable.
struct BrokenEvaluation;

impl ShootingProblem<2, 1> for BrokenEvaluation {
    fn horizon(&self) -> usize {
        3
    }
    fn linearize_stage(&self, k: usize, x: &SVector<f64, 2>, u: &SVector<f64, 1>, st: &mut Stage<2, 1>) -> NodeValue {
        Indefinite.linearize_stage(k, x, u, st);
        st.R = SMatrix::from_element(1.0);
        st.q = SVector::from_column_slice(&[1.0, 1.0]);
        // The value at the point, as evaluate_stage gives it (the SQP takes it as a trial's).
        NodeValue { cost: f64::NAN, ..Default::default() }
    }
    fn evaluate_stage(&self, k: usize, x: &SVector<f64, 2>, u: &SVector<f64, 1>) -> (SVector<f64, 2>, NodeValue) {
        Indefinite.evaluate_stage(k, x, u)
    }
    fn linearize_terminal(&self, x: &SVector<f64, 2>, h: &mut SMatrix<f64, 2, 2>, g: &mut SVector<f64, 2>) -> f64 {
        Indefinite.linearize_terminal(x, h, g)
    }
    fn terminal_cost(&self, _x: &SVector<f64, 2>) -> f64 {
        0.0
    }
}

#[test]
fn failed_factorizations_and_line_searches_are_typed_not_panics() {
    let settings = SqpSettings { qp_multipliers: true, ..Default::default() };
    let mut sqp = SqpSolver::<2, 1>::new(3, settings, QpSolverKind::Riccati);
    let x0 = SVector::from_column_slice(&[1.0, 0.0]);
    match sqp.solve(&Indefinite, &x0) {
        Err(MpcError::Qp(QpError::NotPositiveDefinite { .. })) => {}
        other => panic!("expected a failed factorization, got {other:?}"),
    }
    let stats = sqp.solve(&BrokenEvaluation, &x0).unwrap();
    assert_eq!(stats.termination, Some(Termination::LineSearchFailed));
    assert_eq!(sqp.log[0].alpha, 0.0);
    // The QP of the last iteration is consistent (its KKT residual is tiny).
    let (qp, sol) = sqp.last_qp();
    let r = kkt_residual(qp, sol);
    assert!(r.stationarity < 1e-9 && r.dynamics < 1e-12, "{r:?}");
}

/// What the thread does (plans in order, commands applied before the next solve), without timing:
/// it runs until ten plans were seen (at most 60 s, however busy the machine).
#[test]
fn the_mpc_thread_publishes_plans_in_order_and_applies_commands() {
    let (mpc, x0) = standing(MpcSettings { horizon: 0.5, ..Default::default() });
    let thread = MpcThread::spawn(mpc, Some(100.0));
    let start = Instant::now();
    let mut seen = Vec::new();
    while seen.len() < 10 && start.elapsed() < Duration::from_secs(60) {
        thread.observe(start.elapsed().as_secs_f64(), &x0);
        if let Some(p) = thread.latest_plan() {
            if seen.last() != Some(&p.seq) {
                seen.push(p.seq);
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    thread.command(MpcCommand::SetMode(Mode::StepInPlace { step_duration: 0.35 }));
    let before = thread.stats().solves();
    // Commands apply before the next solve: post states until two more solves are done (a solve
    // under way when the command came took its state without it, and finishing counts).
    while thread.stats().solves() < before + 2 && start.elapsed() < Duration::from_secs(60) {
        thread.observe(start.elapsed().as_secs_f64(), &x0);
        std::thread::sleep(Duration::from_millis(1));
    }
    let stats = thread.stats();
    let mpc = thread.stop().expect("the thread returns the MPC");
    assert!(seen.len() >= 10, "plans {}", seen.len());
    assert!(seen.windows(2).all(|w| w[0] < w[1]));
    assert!(stats.solves() as usize >= seen.len());
    assert!(matches!(mpc.schedule().mode(), Mode::StepInPlace { .. }));
}

/// The consumer never waits on the solver: posting a state takes microseconds while the thread
/// solves (a timing assertion: real time, an idle machine).
#[test]
#[ignore = "real time: make test-realtime (idle machine, SCHED_FIFO)"]
fn the_mpc_thread_does_not_block_the_consumer() {
    let (mpc, x0) = standing(MpcSettings { horizon: 0.5, ..Default::default() });
    let thread = MpcThread::spawn(mpc, Some(100.0));
    let start = Instant::now();
    let mut worst_observe = Duration::ZERO;
    let mut plans = 0;
    while start.elapsed() < Duration::from_millis(400) {
        let o = Instant::now();
        thread.observe(start.elapsed().as_secs_f64(), &x0);
        worst_observe = worst_observe.max(o.elapsed());
        plans += thread.latest_plan().is_some() as usize;
        std::thread::sleep(Duration::from_millis(1));
    }
    let stats = thread.stats();
    drop(thread);
    eprintln!("solves {}, worst observe {:?}", stats.solves(), worst_observe);
    assert!(plans > 0 && stats.solves() >= 10, "solves {}", stats.solves());
    assert!(worst_observe < Duration::from_millis(5), "observe blocked for {worst_observe:?}");
}

#[test]
fn one_thread_and_several_plan_bit_for_bit_the_same() {
    // The horizon's cut into per-thread parts (and its balancing from measured times) changes
    // only who computes what: the plans must be identical, whatever the timing.
    let plans: Vec<_> = [1usize, 2, 3]
        .iter()
        .map(|&threads| {
            let mut settings = MpcSettings { horizon: 1.0, ..Default::default() };
            settings.sqp.threads = threads;
            settings.sqp.adaptive_threads = false;
            let (mut mpc, x0) = walking(settings);
            let mut last = None;
            for i in 0..4 {
                last = Some(mpc.solve(0.01 * i as f64, &x0).expect("solve"));
            }
            last.unwrap()
        })
        .collect();
    for p in &plans[1..] {
        assert_eq!(p.x, plans[0].x);
        assert_eq!(p.u, plans[0].u);
        assert_eq!(p.gains, plans[0].gains);
    }
}

#[test]
fn solves_do_not_depend_on_how_far_the_robot_has_walked() {
    // The dynamics and costs are invariant to the base's forward position, so must the solves
    // be: the same walk 1 km further on takes the same iterations and plans the same motion
    // (up to the digits a 1 km coordinate leaves).
    let runs: Vec<_> = [0.0, 1000.0]
        .iter()
        .map(|&shift| {
            let (mut mpc, mut x0) = walking(MpcSettings { horizon: 1.0, ..Default::default() });
            x0[0] += shift;
            let mut iterations = Vec::new();
            let mut last = None;
            for i in 0..8 {
                let plan = mpc.solve(0.01 * i as f64, &x0).expect("solve");
                iterations.push(mpc.history.last().expect("a solve").iterations);
                last = Some(plan);
            }
            (iterations, last.unwrap(), shift)
        })
        .collect();
    let (it0, p0, _) = &runs[0];
    let (it1, p1, shift) = &runs[1];
    assert_eq!(it0, it1, "SQP iterations per solve at x and at x + 1 km");
    for (a, b) in p0.x.iter().zip(&p1.x) {
        assert!((b[0] - shift - a[0]).abs() < 1e-6, "base x {} vs {}", a[0], b[0] - shift);
        for i in 1..a.len() {
            assert!((b[i] - a[i]).abs() < 1e-6, "state {i}: {} vs {}", a[i], b[i]);
        }
    }
}

#[test]
fn the_round_accounting_is_nested_in_the_rounds_wall_time() {
    // `amber bench mpc`'s "busy" and "chain" columns: every part's linearization and recursion
    // is timed inside its round on one thread, so the team's work can never exceed threads x
    // the rounds' wall time, nor the recursion the work, nor the rounds the solve.
    for threads in [1usize, 2] {
        let mut settings = MpcSettings { horizon: 1.0, ..Default::default() };
        settings.sqp.threads = threads;
        settings.sqp.adaptive_threads = false;
        let (mut mpc, x0) = walking(settings);
        for i in 0..3 {
            mpc.solve(0.01 * i as f64, &x0).expect("solve");
        }
        let s = mpc.history.last().expect("a solve");
        assert_eq!(s.threads, threads);
        assert!(s.round_time > 0.0 && s.round_time <= s.total_time, "{s:?}");
        assert!(s.recursion_chain > 0.0 && s.recursion_chain <= s.round_busy, "{s:?}");
        assert!(s.round_busy <= threads as f64 * s.round_time, "{s:?}");
    }
}

/// `x+ = x + u` with the cost `1/2 (x^2 - 1)^2 + rho/2 u^2` on every node (and at the end): from
/// x = 0.3 the Gauss-Newton step overshoots (x ~ 1.8, a higher cost), half of it is accepted.
struct Overshoot;

const OVERSHOOT_RHO: f64 = 1e-3;

impl Overshoot {
    fn stage_cost(x: f64, u: f64) -> f64 {
        0.5 * (x * x - 1.0).powi(2) + 0.5 * OVERSHOOT_RHO * u * u
    }
}

impl ShootingProblem<1, 1> for Overshoot {
    fn horizon(&self) -> usize {
        12
    }
    fn linearize_stage(&self, _k: usize, x: &SVector<f64, 1>, u: &SVector<f64, 1>, st: &mut Stage<1, 1>) -> NodeValue {
        let (x, u) = (x[0], u[0]);
        st.A = SMatrix::identity();
        st.B = SMatrix::identity();
        st.b = SVector::from_element(x + u);
        let j = 2.0 * x;
        st.Q = SMatrix::from_element(j * j);
        st.q = SVector::from_element(j * (x * x - 1.0));
        st.S = SMatrix::zeros();
        st.R = SMatrix::from_element(OVERSHOOT_RHO);
        st.r = SVector::from_element(OVERSHOOT_RHO * u);
        st.eq.clear();
        NodeValue { cost: Self::stage_cost(x, u), ..Default::default() }
    }
    fn evaluate_stage(&self, _k: usize, x: &SVector<f64, 1>, u: &SVector<f64, 1>) -> (SVector<f64, 1>, NodeValue) {
        (x + u, NodeValue { cost: Self::stage_cost(x[0], u[0]), ..Default::default() })
    }
    fn linearize_terminal(&self, x: &SVector<f64, 1>, h: &mut SMatrix<f64, 1, 1>, g: &mut SVector<f64, 1>) -> f64 {
        let x = x[0];
        *h = SMatrix::from_element(4.0 * x * x);
        *g = SVector::from_element(2.0 * x * (x * x - 1.0));
        Self::stage_cost(x, 0.0)
    }
    fn terminal_cost(&self, x: &SVector<f64, 1>) -> f64 {
        Self::stage_cost(x[0], 0.0)
    }
}

#[test]
fn a_rejected_full_step_falls_back_to_backtracking_and_the_solve_converges() {
    // The full step is linearized ahead of its acceptance; here it must be rejected, and the
    // backtracking line search take over, on one thread and on several (bit for bit the same).
    let solves: Vec<_> = [1usize, 2]
        .iter()
        .map(|&threads| {
            let settings = SqpSettings { threads, max_iterations: 30, ..Default::default() };
            let mut sqp = SqpSolver::<1, 1>::new(12, settings, QpSolverKind::Riccati);
            let x0 = SVector::from_element(0.3);
            sqp.xs.iter_mut().for_each(|x| *x = x0);
            let stats = sqp.solve(&Overshoot, &x0).expect("solve");
            (stats, sqp.log.clone(), sqp.xs.clone(), sqp.us.clone())
        })
        .collect();
    let (stats, log, xs, _) = &solves[0];
    assert_eq!(log[0].alpha, 0.5, "{log:?}");
    assert!(log[0].new_cost < log[0].cost);
    // The accepted point is the half step from the start (the rejected full step was undone):
    // its cost from the first QP's step, taken from a one-iteration solve (no look-ahead there).
    let mut one =
        SqpSolver::<1, 1>::new(12, SqpSettings { max_iterations: 1, ..Default::default() }, QpSolverKind::Riccati);
    let x0 = SVector::from_element(0.3);
    one.xs.iter_mut().for_each(|x| *x = x0);
    one.solve(&Overshoot, &x0).expect("solve");
    let (_, sol) = one.last_qp();
    let half: f64 = (0..12).map(|k| Overshoot::stage_cost(0.3 + 0.5 * sol.dx[k][0], 0.5 * sol.du[k][0])).sum::<f64>()
        + Overshoot::stage_cost(0.3 + 0.5 * sol.dx[12][0], 0.0);
    assert!((half - log[0].new_cost).abs() < 1e-12 * half, "{half} vs {}", log[0].new_cost);
    assert!(log.iter().skip(1).any(|l| l.alpha == 1.0), "full steps once near the solution: {log:?}");
    assert_eq!(stats.termination, Some(Termination::Converged), "{stats:?}");
    // The states reach the minimum x = 1 quickly (the input is cheap) and stay there.
    assert!((xs[12][0] - 1.0).abs() < 1e-3, "{:?}", xs[12]);
    assert_eq!(solves[1].2, solves[0].2);
    assert_eq!(solves[1].3, solves[0].3);
}

#[test]
fn the_gains_are_those_of_the_last_qp_solved_after_a_rejected_look_ahead() {
    // The full step is rejected and the line search then fails (min_step above the half step):
    // the look-ahead linearization has run the Riccati backward pass at the rejected point, yet
    // the solver's gains must be those of the QP solved at the start, i.e. the gains of a
    // one-iteration solve from the same start (which makes no look-ahead); one thread and two.
    let x0 = SVector::from_element(0.3);
    let mut one =
        SqpSolver::<1, 1>::new(12, SqpSettings { max_iterations: 1, ..Default::default() }, QpSolverKind::Riccati);
    one.xs.iter_mut().for_each(|x| *x = x0);
    one.solve(&Overshoot, &x0).expect("solve");
    assert!(one.gains.iter().any(|g| g[0] != 0.0), "the problem has feedback");
    for threads in [1usize, 2] {
        let settings = SqpSettings { threads, max_iterations: 30, min_step: 0.75, ..Default::default() };
        let mut sqp = SqpSolver::<1, 1>::new(12, settings, QpSolverKind::Riccati);
        sqp.xs.iter_mut().for_each(|x| *x = x0);
        let stats = sqp.solve(&Overshoot, &x0).expect("solve");
        assert_eq!(stats.termination, Some(Termination::LineSearchFailed), "{stats:?}");
        assert_eq!(sqp.gains, one.gains, "{threads} threads");
    }
}
