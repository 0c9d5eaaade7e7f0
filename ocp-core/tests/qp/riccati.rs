//! Riccati solver vs. Clarabel on random QPs of the MPC's shape, plus the
//! policy, KKT and error-path checks.

use nalgebra::SVector;
use ocp_core::qp::error::QpField;
use ocp_core::qp::testgen::{drive_velocity_rows, random_qp, random_semi_implicit_qp, SplitMix64};
use ocp_core::qp::{
    kkt_residual, solve_clarabel, BenchQp, BenchQpSolution, BenchRiccati, ClarabelOptions, DrivenVelocityRows, QpError,
    QpSolution, RiccatiSolver, SimdLevel, SolutionSegment, BENCH_NU, BENCH_NX,
};

const NX: usize = BENCH_NX;
const NU: usize = BENCH_NU;

fn riccati(qp: &BenchQp) -> (BenchRiccati, BenchQpSolution) {
    let n = qp.horizon();
    let mut solver = BenchRiccati::new(n);
    let mut sol = QpSolution::zeros(n);
    solver.solve(qp, &mut sol).expect("Riccati solve");
    (solver, sol)
}

/// Scale of a solution, for relative residuals.
/// The backward pass of `qp` in segments cut at `cuts` (the SQP's parts), last segment first;
/// returns the segments' bounds `[0, cuts.., N]`.
fn backward_in_segments(seg: &mut BenchRiccati, qp: &BenchQp, cuts: &[usize]) -> Vec<usize> {
    let n = qp.stages.len();
    let mut bounds = vec![0];
    bounds.extend(cuts);
    bounds.push(n);
    for w in bounds.windows(2).rev() {
        let terminal = (w[1] == n).then_some((&qp.Q_N, &qp.q_N));
        seg.backward_segment(w[0], &qp.stages[w[0]..w[1]], terminal).expect("segment");
    }
    bounds
}

fn scale(sol: &BenchQpSolution) -> f64 {
    let m = |v: &[SVector<f64, NX>]| v.iter().map(|x| x.amax()).fold(1.0, f64::max);
    let mu = sol.du.iter().map(|x| x.amax()).fold(1.0, f64::max);
    m(&sol.dx).max(m(&sol.lambda)).max(mu)
}

#[test]
fn riccati_matches_clarabel() {
    for (n, seeds) in [(5usize, 0..6u64), (14, 10..14), (134, 20..22)] {
        for seed in seeds {
            let qp = random_qp::<NX, NU>(n, 5, seed);
            let counts: Vec<usize> = qp.stages.iter().map(|s| s.eq.n_eq).collect();
            // Equality counts vary over the horizon (0..=5).
            assert!(n < 14 || (counts.contains(&0) && counts.iter().any(|&m| m >= 3)));
            let (_, sol) = riccati(&qp);
            let reference = solve_clarabel(&qp, None, &ClarabelOptions::tight()).expect("Clarabel");
            assert_eq!(reference.status, clarabel::solver::SolverStatus::Solved);
            let (dp, dl, dn) = sol.rel_diff(&reference.sol);
            assert!(
                dp < 1e-8 && dl < 1e-8 && dn < 1e-8,
                "N={n} seed={seed}: primal {dp:e}, costate {dl:e}, eq-mult {dn:e}"
            );
            // Objective values agree too.
            let j = qp.objective(&sol.dx, &sol.du);
            let jr = qp.objective(&reference.sol.dx, &reference.sol.du);
            assert!((j - jr).abs() <= 1e-8 * j.abs().max(1.0), "objective {j} vs {jr}");
        }
    }
}

#[test]
fn equalities_and_kkt_residual() {
    for (n, seed) in [(5usize, 1u64), (14, 2), (134, 3), (134, 4)] {
        let qp = random_qp::<NX, NU>(n, 5, seed);
        let (_, sol) = riccati(&qp);
        let res = kkt_residual(&qp, &sol);
        let s = scale(&sol);
        assert!(res.equalities < 1e-10, "N={n}: equalities {:e}", res.equalities);
        assert!(res.dynamics < 1e-10 * s, "N={n}: dynamics {:e}", res.dynamics);
        assert!(res.stationarity < 1e-10 * s, "N={n}: stationarity {:e}", res.stationarity);
        // Multipliers of inactive rows are zero.
        for (st, nu) in qp.stages.iter().zip(&sol.nu) {
            assert!(nu.rows(st.eq.n_eq, NU - st.eq.n_eq).iter().all(|&v| v == 0.0));
        }
    }
}

#[test]
fn all_simd_levels_agree() {
    let qp = random_qp::<NX, NU>(67, 5, 7);
    let (_, best) = riccati(&qp);
    for level in [SimdLevel::Scalar, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
        let mut solver = BenchRiccati::new(67);
        let used = solver.set_simd_level(level);
        assert!(used <= level);
        let mut sol = QpSolution::zeros(67);
        solver.solve(&qp, &mut sol).unwrap();
        let (dp, dl, dn) = sol.rel_diff(&best);
        assert!(dp < 1e-11 && dl < 1e-11 && dn < 1e-11, "{level:?}: {dp:e} {dl:e} {dn:e}");
    }
}

/// `qp` solved at every SIMD level gives the solution of the dense recursion (every stage's
/// `semi_implicit` off) to 1e-10 relative; returns that solution.
fn matches_the_dense_recursion(qp: &BenchQp) -> BenchQpSolution {
    let n = qp.horizon();
    let mut dense = qp.clone();
    for st in dense.stages.iter_mut() {
        st.semi_implicit = None;
    }
    let (_, reference) = riccati(&dense);
    for level in [SimdLevel::Scalar, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
        let mut solver = BenchRiccati::new(n);
        solver.set_simd_level(level);
        let mut sol = QpSolution::zeros(n);
        solver.solve(qp, &mut sol).unwrap();
        let (dp, dl, dn) = sol.rel_diff(&reference);
        assert!(dp < 1e-10 && dl < 1e-10 && dn < 1e-10, "N={n} {level:?}: {dp:e} {dl:e} {dn:e}");
    }
    reference
}

/// The recursion through the semi-implicit Euler structure of A and B gives the dense
/// recursion's solution (to rounding: 1e-10 relative) at every SIMD level, on horizons with
/// dense (impact) stages among the structured ones, with none, 4 (the MPC's joints) and all
/// velocity rows driven by one input each, and Clarabel's.
#[test]
fn semi_implicit_structure_gives_the_dense_solution() {
    for (n, seed, impact_every, driven) in [
        (5usize, 31u64, 0usize, 0usize),
        (67, 32, 9, 0),
        (134, 33, 20, 0),
        (5, 34, 0, 4),
        (67, 35, 9, 4),
        (14, 36, 5, NX / 2),
    ] {
        let mut qp = random_semi_implicit_qp::<NX, NU>(n, 5, seed, 0.015, impact_every);
        drive_velocity_rows(&mut qp, driven);
        for st in &qp.stages {
            assert_eq!(st.driven_velocity_rows(), if st.semi_implicit.is_some() { driven } else { 0 });
            // The declaration the recursion uses is what the search finds.
            let declared = st.driven_rows().map_or(0, |d| NX - d.first_row);
            assert_eq!(declared, if st.semi_implicit.is_some() { driven } else { 0 });
        }
        assert!(qp.stages.iter().all(|s| s.semi_implicit.is_some()) == (impact_every == 0));
        let reference = matches_the_dense_recursion(&qp);
        if n <= 67 {
            let clarabel = solve_clarabel(&qp, None, &ClarabelOptions::tight()).expect("Clarabel");
            let (dp, dl, dn) = reference.rel_diff(&clarabel.sol);
            assert!(dp < 1e-8 && dl < 1e-8 && dn < 1e-8, "N={n} vs Clarabel: {dp:e} {dl:e} {dn:e}");
        }
    }
}

#[test]
fn the_simd_cap_bounds_new_solvers() {
    // Process-wide: the other tests here agree at every level (above), so a cap set meanwhile is
    // harmless to them.
    let cpu = BenchRiccati::new(3).simd_level();
    assert_eq!(SimdLevel::set_cap(SimdLevel::Scalar), SimdLevel::Scalar);
    assert_eq!(BenchRiccati::new(3).simd_level(), SimdLevel::Scalar);
    let capped = SimdLevel::set_cap(SimdLevel::Avx2Fma);
    assert_eq!(capped, cpu.min(SimdLevel::Avx2Fma));
    let mut solver = BenchRiccati::new(3);
    assert_eq!(solver.simd_level(), capped);
    assert!(solver.set_simd_level(SimdLevel::Avx512) <= SimdLevel::Avx2Fma);
    assert_eq!(SimdLevel::set_cap(SimdLevel::Avx512), cpu);
}

#[test]
fn feedback_gains_reproduce_the_solution() {
    for (n, seed) in [(5usize, 30u64), (134, 31)] {
        let mut qp = random_qp::<NX, NU>(n, 5, seed);
        let (mut solver, sol) = riccati(&qp);
        let (k0, kff0) = (solver.feedback_gains()[0], solver.feedforward()[0]);
        // The policy reproduces the solution itself along the horizon.
        for k in 0..n {
            let (gk, fk) = solver.policy(k);
            let du = gk * sol.dx[k] + fk;
            assert!((du - sol.du[k]).amax() <= 1e-12 * (1.0 + sol.du[k].amax()));
            // Costates are the cost-to-go gradients.
            let lam = solver.cost_to_go_hessians()[k] * sol.dx[k] + solver.cost_to_go_gradients()[k];
            assert!((lam - sol.lambda[k]).amax() <= 1e-12 * (1.0 + lam.amax()));
        }
        // A perturbed initial state: the QP is linear in dx0, so the new optimal
        // du_0 is exactly K_0 dx0' + k_0.
        let mut rng = SplitMix64::new(seed);
        let delta: SVector<f64, NX> = rng.matrix(0.5);
        qp.dx0 += delta;
        let mut sol2 = QpSolution::zeros(n);
        solver.solve(&qp, &mut sol2).unwrap();
        let predicted = k0 * qp.dx0 + kff0;
        let err = (predicted - sol2.du[0]).amax();
        assert!(err <= 1e-12 * (1.0 + predicted.amax()), "N={n}: du_0 mismatch {err:e}");
        assert_eq!(solver.feedback_gains()[0], k0, "gains must not depend on dx0");
        // And the re-solve still matches Clarabel.
        if n <= 5 {
            let r = solve_clarabel(&qp, None, &ClarabelOptions::tight()).unwrap();
            let (dp, _, _) = sol2.rel_diff(&r.sol);
            assert!(dp < 1e-8);
        }
    }
}

#[test]
fn fully_determined_and_unconstrained_stages() {
    // n_eq = nu at some stages (w is empty) and n_eq = 0 at others.
    let mut qp = random_qp::<NX, NU>(14, 0, 40);
    let mut rng = SplitMix64::new(41);
    for k in [0usize, 3, 4, 13] {
        let eq = &mut qp.stages[k].eq;
        eq.clear();
        for _ in 0..NU {
            let c: SVector<f64, NX> = rng.matrix(1.0);
            let d: SVector<f64, NU> = rng.matrix(1.0);
            assert!(eq.push_row(&c, &d, 0.1 * rng.uniform()));
        }
        assert!(!eq.push_row(&SVector::zeros(), &SVector::zeros(), 0.0));
    }
    let (_, sol) = riccati(&qp);
    let r = solve_clarabel(&qp, None, &ClarabelOptions::tight()).unwrap();
    let (dp, dl, dn) = sol.rel_diff(&r.sol);
    assert!(dp < 1e-8 && dl < 1e-8 && dn < 1e-8, "{dp:e} {dl:e} {dn:e}");
    assert!(kkt_residual(&qp, &sol).equalities < 1e-10);
}

#[test]
fn indefinite_reduced_hessian_is_reported() {
    let mut qp = random_qp::<NX, NU>(14, 5, 50);
    let k = 6;
    qp.stages[k].eq.clear();
    qp.stages[k].eq.push_row(&SVector::zeros(), &SVector::from_fn(|i, _| (i == 0) as u8 as f64), 0.0);
    // Negative curvature along du_1, which the single equality (on du_0) leaves free.
    qp.stages[k].R[(1, 1)] = -50.0;
    let mut solver = BenchRiccati::new(14);
    let mut sol = QpSolution::zeros(14);
    assert_eq!(solver.solve(&qp, &mut sol), Err(QpError::NotPositiveDefinite { stage: k }));
    // The same curvature on the direction fixed by the equality is harmless.
    let r11 = qp.stages[k].R[(0, 0)];
    qp.stages[k].R.row_mut(0).fill(0.0);
    qp.stages[k].R.column_mut(0).fill(0.0);
    qp.stages[k].S.row_mut(0).fill(0.0);
    qp.stages[k].R[(0, 0)] = -50.0;
    qp.stages[k].R[(1, 1)] = r11;
    assert!(solver.solve(&qp, &mut sol).is_ok());
    // A singular reduced Hessian (zero cost, zero B) is reported as well.
    let mut qp = random_qp::<NX, NU>(5, 0, 51);
    qp.stages[2].R.fill(0.0);
    qp.stages[2].S.fill(0.0);
    qp.stages[2].B.fill(0.0);
    assert_eq!(solver_for(5).solve(&qp, &mut QpSolution::zeros(5)), Err(QpError::NotPositiveDefinite { stage: 2 }));
}

fn solver_for(n: usize) -> BenchRiccati {
    RiccatiSolver::new(n)
}

#[test]
fn non_finite_data_are_reported() {
    let base = random_qp::<NX, NU>(14, 5, 60);
    let k = (0..14).find(|&k| base.stages[k].eq.n_eq > 0).unwrap();
    type Edit = fn(&mut BenchQp, usize);
    let cases: [(Edit, usize, QpField); 8] = [
        (|qp, k| qp.stages[k].Q[(3, 2)] = f64::NAN, k, QpField::Cost),
        (|qp, k| qp.stages[k].r[7] = f64::INFINITY, k, QpField::Cost),
        (|qp, k| qp.stages[k].A[(0, 13)] = f64::NAN, k, QpField::Dynamics),
        (|qp, k| qp.stages[k].b[5] = f64::NEG_INFINITY, k, QpField::Dynamics),
        (|qp, k| qp.stages[k].eq.D[(0, 1)] = f64::NAN, k, QpField::Equalities),
        (|qp, k| qp.stages[k].eq.e[0] = f64::NAN, k, QpField::Equalities),
        (|qp, _| qp.Q_N[(4, 4)] = f64::NAN, 14, QpField::Cost),
        (|qp, _| qp.dx0[2] = f64::NAN, 0, QpField::InitialState),
    ];
    let mut solver = BenchRiccati::new(14);
    let mut sol = QpSolution::zeros(14);
    for (i, (edit, stage, field)) in cases.into_iter().enumerate() {
        let mut qp = base.clone();
        edit(&mut qp, k);
        assert_eq!(solver.solve(&qp, &mut sol), Err(QpError::NonFinite { stage, field }), "case {i}");
        assert!(matches!(solve_clarabel(&qp, None, &ClarabelOptions::default()), Err(QpError::NonFinite { .. })));
    }
    // NaN in an inactive equality row is not data.
    let mut qp = base.clone();
    let m = qp.stages[k].eq.n_eq;
    if m < NU {
        qp.stages[k].eq.C[(m, 0)] = f64::NAN;
        assert!(solver.solve(&qp, &mut sol).is_ok());
    }
    // The solver recovers after an error.
    assert!(solver.solve(&base, &mut sol).is_ok());
}

#[test]
fn malformed_input_is_reported() {
    let mut qp = random_qp::<NX, NU>(5, 3, 70);
    let mut solver = BenchRiccati::new(5);
    let mut sol = QpSolution::zeros(5);
    // Rank-deficient D: two identical rows.
    let mut bad = qp.clone();
    bad.stages[1].eq.clear();
    let (c, d) = (SVector::from_element(1.0), SVector::from_element(0.5));
    bad.stages[1].eq.push_row(&c, &d, 0.0);
    bad.stages[1].eq.push_row(&c, &d, 1.0);
    assert_eq!(solver.solve(&bad, &mut sol), Err(QpError::RankDeficientEqualities { stage: 1 }));
    // Zero row of D.
    bad.stages[1].eq.clear();
    bad.stages[1].eq.push_row(&c, &SVector::zeros(), 0.0);
    assert_eq!(solver.solve(&bad, &mut sol), Err(QpError::RankDeficientEqualities { stage: 1 }));
    // Too many equalities.
    qp.stages[3].eq.n_eq = NU + 1;
    assert!(matches!(solver.solve(&qp, &mut sol), Err(QpError::TooManyEqualities { stage: 3, .. })));
    qp.stages[3].eq.n_eq = 0;
    // Horizon mismatch.
    let mut short = QpSolution::zeros(4);
    assert!(matches!(solver.solve(&qp, &mut short), Err(QpError::DimensionMismatch { .. })));
    let long = random_qp::<NX, NU>(6, 3, 71);
    assert!(matches!(solver.solve(&long, &mut sol), Err(QpError::DimensionMismatch { .. })));
}

#[test]
fn small_dimensions_work_too() {
    // The solver is generic in NX, NU; check an odd shape against Clarabel.
    let qp = random_qp::<3, 2>(9, 2, 80);
    let mut solver = RiccatiSolver::<3, 2>::new(9);
    let mut sol = QpSolution::zeros(9);
    solver.solve(&qp, &mut sol).unwrap();
    let r = solve_clarabel(&qp, None, &ClarabelOptions::tight()).unwrap();
    let (dp, dl, dn) = sol.rel_diff(&r.sol);
    assert!(dp < 1e-8 && dl < 1e-8 && dn < 1e-8, "{dp:e} {dl:e} {dn:e}");
}

#[test]
fn backward_segments_reproduce_the_one_pass_solve_exactly() {
    let n = 134;
    let qp = random_qp::<NX, NU>(n, 5, 77);
    let (whole, sol) = riccati(&qp);
    for cuts in [vec![67usize], vec![1, 100], vec![40, 41, 90], vec![133]] {
        let mut seg = BenchRiccati::new(n);
        let bounds = backward_in_segments(&mut seg, &qp, &cuts);
        let mut sol2 = QpSolution::zeros(n);
        seg.forward(&qp, &mut sol2).expect("forward");
        // The forward pass in the same segments, first to last, gives the same bits too.
        let mut sol3 = QpSolution::zeros(n);
        let mut x = qp.dx0;
        for w in bounds.windows(2) {
            let end = if w[1] == n { n + 1 } else { w[1] };
            let part = SolutionSegment {
                dx: &mut sol3.dx[w[0]..end],
                du: &mut sol3.du[w[0]..w[1]],
                lambda: &mut sol3.lambda[w[0]..end],
                nu: &mut sol3.nu[w[0]..w[1]],
            };
            x = seg.forward_segment(w[0], &qp.stages[w[0]..w[1]], &x, part).expect("forward segment");
        }
        assert_eq!(x, sol.dx[n]);
        assert_eq!((&sol3.dx, &sol3.du, &sol3.lambda, &sol3.nu), (&sol.dx, &sol.du, &sol.lambda, &sol.nu));
        // The same arithmetic in the same order: bit for bit.
        assert_eq!(sol2.dx, sol.dx, "cuts {cuts:?}");
        assert_eq!(sol2.du, sol.du);
        assert_eq!(sol2.lambda, sol.lambda);
        assert_eq!(sol2.nu, sol.nu);
        assert_eq!(seg.feedback_gains(), whole.feedback_gains());
    }
    // A segment that does not end at N needs no terminal cost; the one that does needs it.
    let mut seg = BenchRiccati::new(n);
    assert!(matches!(
        seg.backward_segment(0, &qp.stages[..10], Some((&qp.Q_N, &qp.q_N))),
        Err(QpError::DimensionMismatch { .. })
    ));
    assert!(matches!(seg.backward_segment(100, &qp.stages[100..], None), Err(QpError::DimensionMismatch { .. })));
    assert!(matches!(seg.backward_segment(100, &qp.stages[..40], None), Err(QpError::DimensionMismatch { .. })));
    // Bad data are located in the segment.
    let mut bad = qp.clone();
    bad.stages[120].A[(3, 4)] = f64::NAN;
    let e = seg.backward_segment(100, &bad.stages[100..], Some((&bad.Q_N, &bad.q_N))).unwrap_err();
    assert!(matches!(e, QpError::NonFinite { stage: 120, .. }), "{e:?}");
}

#[test]
fn without_multipliers_the_primal_solution_is_the_same() {
    let n = 67;
    let qp = random_qp::<NX, NU>(n, 5, 91);
    let (_, sol) = riccati(&qp);
    let mut solver = BenchRiccati::new(n);
    solver.set_multipliers(false);
    let mut lean = QpSolution::zeros(n);
    solver.solve(&qp, &mut lean).expect("solve");
    assert_eq!((&lean.dx, &lean.du), (&sol.dx, &sol.du));
    assert_eq!(solver.feedback_gains(), riccati(&qp).0.feedback_gains());
    assert!(lean.lambda.iter().chain([&lean.lambda[n]]).all(|l| l.iter().all(|v| v.is_nan())));
    assert!(lean.nu.iter().all(|l| l.iter().all(|v| v.is_nan())));
    // Bad data are still found.
    let mut bad = qp.clone();
    bad.stages[30].b[2] = f64::INFINITY;
    assert!(matches!(solver.solve(&bad, &mut lean), Err(QpError::NonFinite { stage: 30, .. })));
    // Without multipliers the cost-to-go is kept only at each segment's start: chained segments
    // (the SQP's parts) still give the same bits, and P_0 is the full recursion's.
    for cuts in [vec![20usize], vec![1, 33, 66]] {
        let mut seg = BenchRiccati::new(n);
        seg.set_multipliers(false);
        backward_in_segments(&mut seg, &qp, &cuts);
        let mut chained = QpSolution::zeros(n);
        seg.forward(&qp, &mut chained).expect("forward");
        assert_eq!((&chained.dx, &chained.du), (&sol.dx, &sol.du), "cuts {cuts:?}");
        let whole = riccati(&qp).0;
        assert_eq!(seg.feedback_gains(), whole.feedback_gains());
        assert_eq!(seg.cost_to_go_hessians()[0], whole.cost_to_go_hessians()[0]);
    }
}

/// A declaration of driven velocity rows that `A`, `B` do not match (an entry off in a driven row
/// of `A`, then of `B`; the wrong input; a coefficient one rounding off) is refused, so that the recursion
/// runs the general products and gives the dense solution; the right one is kept.
#[test]
fn driven_rows_are_declared_only_where_they_hold() {
    let n = 6;
    let mut qp = random_semi_implicit_qp::<NX, NU>(n, 5, 41, 0.015, 0);
    drive_velocity_rows(&mut qp, 4);
    let right = qp.stages[0].driven_rows().expect("declared by drive_velocity_rows");
    assert_eq!((right.first_row, right.first_input), (NX - 4, 0));
    let mut wrong = qp.clone();
    for (k, st) in wrong.stages.iter_mut().enumerate() {
        // (The position rows follow, so that the stage keeps its semi-implicit structure.)
        let (nq, dt) = (NX / 2, 0.015);
        match k % 4 {
            0 => (st.A[(NX - 2, 3)], st.A[(NX - 2 - nq, 3)]) = (0.25, dt * 0.25),
            1 => (st.B[(NX - 1, 7)], st.B[(NX - 1 - nq, 7)]) = (0.25, dt * 0.25),
            _ => {}
        }
        let d = match k % 4 {
            2 => DrivenVelocityRows { first_input: 1, ..right },
            3 => DrivenVelocityRows { beta: f64::from_bits(right.beta.to_bits() + 1), ..right },
            _ => right,
        };
        assert!(!st.declare_driven_rows(Some(d)), "stage {k}: a false declaration was kept");
        assert!(st.driven_rows().is_none());
        assert_eq!(st.driven_velocity_rows() < 4, k % 4 < 2);
    }
    matches_the_dense_recursion(&wrong);
    let mut st = qp.stages[1].clone();
    assert!(st.declare_driven_rows(Some(right)) && st.driven_rows() == Some(right));
    assert!(!st.declare_driven_rows(None) && st.driven_rows().is_none());
}

/// An equality row `(c, d, e)`: `c' dx + d' du + e = 0`.
type Row = (SVector<f64, NX>, SVector<f64, NU>, f64);

/// Random dense row `(c, d, e)`.
fn dense_row(rng: &mut SplitMix64) -> Row {
    (rng.matrix(1.0), rng.matrix(1.0), 0.1 * rng.uniform())
}

/// The unit row `alpha du_col + e = 0`.
fn unit_row(col: usize, alpha: f64, e: f64) -> Row {
    (SVector::zeros(), SVector::from_fn(|i, _| if i == col { alpha } else { 0.0 }), e)
}

/// Rewrites the equalities of `qp`'s stages with unit rows among dense ones, in patterns that
/// cycle over the stages: none (the stage's own rows), the MPC's single support (three dense
/// rows, then the swing forces on inputs 4, 5 or 6, 7), unit rows before, between and after
/// dense ones with `alpha != 1`, unit rows only, `NU` rows (no free input left) with and without
/// dense ones (in every other cycle); every `e` non-zero.
fn with_unit_rows(qp: &mut BenchQp, seed: u64) {
    let mut rng = SplitMix64::new(seed);
    for (k, st) in qp.stages.iter_mut().enumerate() {
        // `true`: a dense row; `Some((col, alpha))` in `u`: a unit row.
        let pattern: &[Option<(usize, f64)>] = match k % 8 {
            0 => continue,
            // (A stage without a free input leaves the state to its dynamics: twice in 16 stages,
            // so that the horizon stays well conditioned for the 1e-10 comparisons.)
            1 | 5 | 6 if k % 16 < 8 => &[None, None, None, Some((4, 1.0)), Some((5, 1.0))],
            2 => &[None, None, None, Some((6, 1.0)), Some((7, 1.0))],
            3 => &[Some((0, -2.5)), None, Some((3, 0.7)), None],
            4 => &[Some((2, 1.0)), Some((7, -1.0))],
            5 => &[None, Some((1, 3.0)), None, None, Some((6, 1.0)), None, Some((5, 0.5)), None],
            6 => &[
                Some((3, 1.0)),
                Some((0, 1.0)),
                Some((1, 2.0)),
                Some((2, 1.0)),
                Some((7, 1.0)),
                Some((6, 1.0)),
                Some((5, 1.0)),
                Some((4, 1.0)),
            ],
            _ => &[Some((5, 1.0)), None],
        };
        st.eq.clear();
        for row in pattern {
            let (c, d, e) = match row {
                None => dense_row(&mut rng),
                Some((col, alpha)) => unit_row(*col, *alpha, 0.1 + 0.1 * rng.uniform()),
            };
            assert!(st.eq.push_row(&c, &d, e));
        }
        for (i, row) in pattern.iter().enumerate() {
            assert_eq!(st.eq.unit_row(i), row.map(|(col, _)| col), "stage {k}, row {i}");
        }
        assert!(st.eq.unit_rows_hold());
    }
}

/// The same equalities without the unit-row records (the rows treated as dense).
fn forget_unit_rows(qp: &BenchQp) -> BenchQp {
    let mut dense = qp.clone();
    for st in dense.stages.iter_mut() {
        let m = st.eq.n_eq;
        st.eq.clear();
        st.eq.n_eq = m;
        assert!((0..m).all(|i| st.eq.unit_row(i).is_none()));
    }
    dense
}

/// Stages whose unit rows are taken out of the projection give the solution of the dense
/// projection (the rows not recorded as unit rows) and of the dense recursion to 1e-10 at every
/// SIMD level, multipliers included (in the rows' order), and without multipliers the same
/// primal solution; Clarabel's to 1e-8.
#[test]
fn unit_rows_give_the_dense_projection() {
    for (n, seed, semi) in
        [(16usize, 101u64, false), (67, 102, false), (16, 103, true), (67, 104, true), (67, 109, true)]
    {
        let mut qp = if semi {
            let mut qp = random_semi_implicit_qp::<NX, NU>(n, 5, seed, 0.015, 7);
            drive_velocity_rows(&mut qp, 4);
            qp
        } else {
            random_qp::<NX, NU>(n, 5, seed)
        };
        with_unit_rows(&mut qp, seed + 1000);
        let dense = forget_unit_rows(&qp);
        let (_, reference) = riccati(&dense);
        let structured = matches_the_dense_recursion(&qp);
        let (dp, dl, dn) = structured.rel_diff(&reference);
        assert!(dp < 1e-10 && dl < 1e-10 && dn < 1e-10, "N={n}: dense projection's {dp:e} {dl:e} {dn:e}");
        for level in [SimdLevel::Scalar, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
            let mut solver = BenchRiccati::new(n);
            solver.set_simd_level(level);
            let mut sol = QpSolution::zeros(n);
            solver.solve(&qp, &mut sol).unwrap();
            let (dp, dl, dn) = sol.rel_diff(&reference);
            assert!(dp < 1e-10 && dl < 1e-10 && dn < 1e-10, "N={n} {level:?}: {dp:e} {dl:e} {dn:e}");
            assert!(kkt_residual(&qp, &sol).equalities < 1e-10);
            solver.set_multipliers(false);
            let mut lean = QpSolution::zeros(n);
            solver.solve(&qp, &mut lean).unwrap();
            assert_eq!((&lean.dx, &lean.du), (&sol.dx, &sol.du), "{level:?} without multipliers");
        }
        if n <= 16 {
            let clarabel = solve_clarabel(&qp, None, &ClarabelOptions::tight()).expect("Clarabel");
            let (dp, dl, dn) = reference.rel_diff(&clarabel.sol);
            assert!(dp < 1e-8 && dl < 1e-8 && dn < 1e-8, "N={n} vs Clarabel: {dp:e} {dl:e} {dn:e}");
        }
    }
}

/// What `push_row` records: a row with `c = 0` and one non-zero, finite entry of `d`; not one
/// with an entry of `c`, two entries of `d`, none, or a non-finite one; a row pushed again over a
/// recorded one (after `n_eq` was lowered) is judged anew, and `clear` forgets every record.
#[test]
fn unit_rows_are_recorded_exactly() {
    let mut eq = ocp_core::qp::StageEqualities::<NX, NU>::none();
    let (c0, d0, _) = unit_row(3, -0.5, 0.0);
    assert!(eq.push_row(&c0, &d0, 1.0));
    let mut c = c0;
    c[13] = 1e-300;
    assert!(eq.push_row(&c, &d0, 1.0));
    let mut d = d0;
    d[4] = 1e-300;
    assert!(eq.push_row(&c0, &d, 1.0));
    assert!(eq.push_row(&c0, &SVector::zeros(), 1.0));
    let mut d = SVector::zeros();
    d[1] = f64::NAN;
    assert!(eq.push_row(&c0, &d, 1.0));
    assert_eq!((0..5).map(|i| eq.unit_row(i)).collect::<Vec<_>>(), [Some(3), None, None, None, None]);
    assert!(eq.unit_rows_hold());
    eq.D[(0, 3)] = 0.0;
    eq.D[(0, 2)] = 1.0;
    assert!(!eq.unit_rows_hold());
    eq.n_eq = 0;
    let (c1, d1, _) = dense_row(&mut SplitMix64::new(5));
    assert!(eq.push_row(&c1, &d1, 0.0));
    assert_eq!(eq.unit_row(0), None);
    assert!(eq.push_row(&c0, &d0, 0.0) && eq.unit_row(1) == Some(3));
    eq.clear();
    eq.n_eq = 2;
    assert!(eq.unit_row(1).is_none() && eq.unit_rows_hold());
}

/// With unit rows the typed errors stay: two unit rows on one input, a dense row that the unit
/// rows span (its part on the free inputs zero) and a zero unit coefficient are rank deficient,
/// as in the dense projection; negative curvature along a free input is not positive definite,
/// along a fixed one it is harmless.
#[test]
fn unit_rows_keep_the_typed_errors() {
    let n = 5;
    let k = 2;
    let base = random_qp::<NX, NU>(n, 3, 110);
    let mut rng = SplitMix64::new(111);
    let push = |qp: &mut BenchQp, rows: &[Row]| {
        qp.stages[k].eq.clear();
        for (c, d, e) in rows {
            assert!(qp.stages[k].eq.push_row(c, d, *e));
        }
    };
    let rank_cases: Vec<Vec<Row>> = vec![vec![dense_row(&mut rng), unit_row(4, 1.0, 0.3), unit_row(4, -2.0, 0.1)], {
        // c' dx + du_4 + 2 du_6 + e = 0 with du_4, du_6 fixed: its D part lies in the unit rows'.
        let (c, _, e) = dense_row(&mut rng);
        let d = SVector::from_fn(|i, _| match i {
            4 => 1.0,
            6 => 2.0,
            _ => 0.0,
        });
        vec![unit_row(6, 1.0, 0.2), (c, d, e), unit_row(4, 1.0, 0.1)]
    }];
    for (i, rows) in rank_cases.iter().enumerate() {
        let mut qp = base.clone();
        push(&mut qp, rows);
        assert!((0..rows.len()).any(|r| qp.stages[k].eq.unit_row(r).is_some()));
        for level in [SimdLevel::Scalar, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
            let mut solver = BenchRiccati::new(n);
            solver.set_simd_level(level);
            let mut sol = QpSolution::zeros(n);
            assert_eq!(solver.solve(&qp, &mut sol), Err(QpError::RankDeficientEqualities { stage: k }), "case {i}");
            let dense = forget_unit_rows(&qp);
            assert_eq!(solver.solve(&dense, &mut sol), Err(QpError::RankDeficientEqualities { stage: k }), "case {i}");
        }
    }
    // A recorded unit row whose coefficient was zeroed afterwards (a stale record) is still
    // rank deficient, not a division by zero.
    let mut qp = base.clone();
    push(&mut qp, &[unit_row(1, 1.0, 0.2)]);
    qp.stages[k].eq.D[(0, 1)] = 0.0;
    let mut sol = QpSolution::zeros(n);
    if !cfg!(debug_assertions) {
        assert_eq!(BenchRiccati::new(n).solve(&qp, &mut sol), Err(QpError::RankDeficientEqualities { stage: k }));
    }
    // Negative curvature along du_1 (free) or along du_0 (fixed by a unit row).
    for (fixed, ok) in [(0usize, false), (1, true)] {
        let mut qp = base.clone();
        let rows = [dense_row(&mut rng), unit_row(fixed, 2.0, 0.3), unit_row(5, 1.0, -0.1)];
        push(&mut qp, &rows);
        let st = &mut qp.stages[k];
        st.R.row_mut(1).fill(0.0);
        st.R.column_mut(1).fill(0.0);
        st.S.row_mut(1).fill(0.0);
        st.B.column_mut(1).fill(0.0);
        st.R[(1, 1)] = -50.0;
        for level in [SimdLevel::Scalar, SimdLevel::Avx2Fma, SimdLevel::Avx512] {
            let mut solver = BenchRiccati::new(n);
            solver.set_simd_level(level);
            let res = solver.solve(&qp, &mut sol);
            if ok {
                assert!(res.is_ok(), "{level:?}: {res:?}");
                let mut dense_sol = QpSolution::zeros(n);
                BenchRiccati::new(n).solve(&forget_unit_rows(&qp), &mut dense_sol).unwrap();
                let (dp, dl, dn) = sol.rel_diff(&dense_sol);
                assert!(dp < 1e-10 && dl < 1e-10 && dn < 1e-10, "{level:?}: {dp:e} {dl:e} {dn:e}");
            } else {
                assert_eq!(res, Err(QpError::NotPositiveDefinite { stage: k }), "{level:?}");
            }
        }
    }
}
