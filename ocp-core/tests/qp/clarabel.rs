//! Clarabel path with active inequalities and friction cones: checked against
//! brute-force active-set enumeration, a closed-form cone projection, and the
//! full conic KKT conditions on a problem of the MPC's shape.

use nalgebra::{DMatrix, DVector, SVector};
use ocp_core::qp::testgen::{random_qp, SplitMix64};
use ocp_core::qp::{
    solve_clarabel, ClarabelOptions, FrictionCone, HardConstraints, OcpQp, QpError, QpSolution, RiccatiSolver,
    StageHardConstraints,
};

/// Dense stacked form of an OCP-QP with inequalities: min 1/2 z'Hz + g'z,
/// Aeq z = beq, Ain z <= bin (an independent re-implementation for the tests).
struct Dense {
    h: DMatrix<f64>,
    g: DVector<f64>,
    aeq: DMatrix<f64>,
    beq: DVector<f64>,
    ain: DMatrix<f64>,
    bin: DVector<f64>,
}

fn dense<const NX: usize, const NU: usize>(qp: &OcpQp<NX, NU>, hard: &HardConstraints<NX, NU>) -> Dense {
    let n = qp.horizon();
    let ns = NX + NU;
    let nv = n * ns + NX;
    let mut h = DMatrix::zeros(nv, nv);
    let mut g = DVector::zeros(nv);
    let mut eq_rows: Vec<(DVector<f64>, f64)> = Vec::new();
    let mut in_rows: Vec<(DVector<f64>, f64)> = Vec::new();
    for i in 0..NX {
        let mut a = DVector::zeros(nv);
        a[i] = 1.0;
        eq_rows.push((a, qp.dx0[i]));
    }
    for (k, st) in qp.stages.iter().enumerate() {
        let (ox, ou) = (k * ns, k * ns + NX);
        h.view_mut((ox, ox), (NX, NX)).copy_from(&st.Q);
        h.view_mut((ou, ox), (NU, NX)).copy_from(&st.S);
        h.view_mut((ox, ou), (NX, NU)).copy_from(&st.S.transpose());
        h.view_mut((ou, ou), (NU, NU)).copy_from(&st.R);
        g.rows_mut(ox, NX).copy_from(&st.q);
        g.rows_mut(ou, NU).copy_from(&st.r);
        for i in 0..NX {
            let mut a = DVector::zeros(nv);
            a[(k + 1) * ns + i] = 1.0;
            for j in 0..NX {
                a[ox + j] = -st.A[(i, j)];
            }
            for j in 0..NU {
                a[ou + j] = -st.B[(i, j)];
            }
            eq_rows.push((a, st.b[i]));
        }
        for i in 0..st.eq.n_eq {
            let mut a = DVector::zeros(nv);
            for j in 0..NX {
                a[ox + j] = st.eq.C[(i, j)];
            }
            for j in 0..NU {
                a[ou + j] = st.eq.D[(i, j)];
            }
            eq_rows.push((a, -st.eq.e[i]));
        }
        let hs = &hard.stages[k];
        for i in 0..hs.n_ineq() {
            let mut a = DVector::zeros(nv);
            for j in 0..NX {
                a[ox + j] = hs.G[(i, j)];
            }
            for j in 0..NU {
                a[ou + j] = hs.H[(i, j)];
            }
            in_rows.push((a, hs.h[i]));
        }
    }
    let ox = n * ns;
    h.view_mut((ox, ox), (NX, NX)).copy_from(&qp.Q_N);
    g.rows_mut(ox, NX).copy_from(&qp.q_N);
    let stack = |rows: &[(DVector<f64>, f64)]| {
        let mut a = DMatrix::zeros(rows.len(), nv);
        let mut b = DVector::zeros(rows.len());
        for (i, (r, v)) in rows.iter().enumerate() {
            a.set_row(i, &r.transpose());
            b[i] = *v;
        }
        (a, b)
    };
    let (aeq, beq) = stack(&eq_rows);
    let (ain, bin) = stack(&in_rows);
    Dense { h, g, aeq, beq, ain, bin }
}

/// Minimizer of 1/2 z'Hz + g'z on {A z = b} (rows of A may be dependent);
/// `None` if the rows are inconsistent.
fn eqp(h: &DMatrix<f64>, g: &DVector<f64>, a: &DMatrix<f64>, b: &DVector<f64>) -> Option<DVector<f64>> {
    let nv = h.nrows();
    let (zp, basis) = if a.nrows() == 0 {
        (DVector::zeros(nv), DMatrix::identity(nv, nv))
    } else {
        let zp = a.clone().svd(true, true).pseudo_inverse(1e-10).ok()? * b;
        if (a * &zp - b).amax() > 1e-9 {
            return None;
        }
        // Null space of A from the eigenvectors of A'A with (near) zero eigenvalue.
        let eig = (a.transpose() * a).symmetric_eigen();
        let top = eig.eigenvalues.amax().max(1.0);
        let cols: Vec<_> = (0..nv)
            .filter(|&i| eig.eigenvalues[i] < 1e-10 * top)
            .map(|i| eig.eigenvectors.column(i).into_owned())
            .collect();
        if cols.is_empty() {
            return Some(zp);
        }
        (zp, DMatrix::from_columns(&cols))
    };
    let hr = basis.transpose() * h * &basis;
    let gr = basis.transpose() * (h * &zp + g);
    let w = hr.cholesky()?.solve(&(-gr));
    Some(zp + basis * w)
}

/// Solve a strictly convex QP by enumerating all active sets: every feasible
/// equality-constrained minimizer is a candidate and the optimum is the one
/// with the lowest objective (needs no multipliers, so degenerate sets are fine).
fn brute_force(d: &Dense) -> DVector<f64> {
    let (ne, ni) = (d.aeq.nrows(), d.ain.nrows());
    let obj = |z: &DVector<f64>| 0.5 * z.dot(&(&d.h * z)) + d.g.dot(z);
    let mut best: Option<(f64, DVector<f64>)> = None;
    for mask in 0u32..(1 << ni) {
        let act: Vec<usize> = (0..ni).filter(|i| mask & (1 << i) != 0).collect();
        let mut a = DMatrix::zeros(ne + act.len(), d.h.nrows());
        let mut b = DVector::zeros(ne + act.len());
        a.rows_mut(0, ne).copy_from(&d.aeq);
        b.rows_mut(0, ne).copy_from(&d.beq);
        for (c, &i) in act.iter().enumerate() {
            a.set_row(ne + c, &d.ain.row(i));
            b[ne + c] = d.bin[i];
        }
        let Some(z) = eqp(&d.h, &d.g, &a, &b) else { continue };
        if (&d.ain * &z - &d.bin).iter().all(|&v| v <= 1e-9) {
            let j = obj(&z);
            if best.as_ref().is_none_or(|(jb, _)| j < *jb) {
                best = Some((j, z));
            }
        }
    }
    best.expect("no feasible point").1
}

fn stacked<const NX: usize, const NU: usize>(sol: &QpSolution<NX, NU>) -> DVector<f64> {
    let n = sol.horizon();
    let mut z = Vec::new();
    for k in 0..n {
        z.extend(sol.dx[k].iter());
        z.extend(sol.du[k].iter());
    }
    z.extend(sol.dx[n].iter());
    DVector::from_vec(z)
}

#[test]
fn active_inequalities_match_brute_force() {
    const NX: usize = 2;
    const NU: usize = 2;
    let mut n_active_total = 0;
    for seed in 0..6u64 {
        let n = 3;
        let mut qp = random_qp::<NX, NU>(n, 1, 100 + seed);
        // Larger gradients push the unconstrained optimum out of the box; the
        // equalities are shifted to hold on the free response (du = 0), which
        // thus is strictly feasible (Slater) for the bounds below.
        let mut x = qp.dx0;
        let mut free = vec![x];
        for st in qp.stages.iter_mut() {
            st.r *= 3.0;
            for i in 0..st.eq.n_eq {
                st.eq.e[i] = -(st.eq.C.row(i) * x)[0];
            }
            x = st.A * x + st.b;
            free.push(x);
        }
        let mut hard = HardConstraints::<NX, NU>::none(n);
        for (k, hs) in hard.stages.iter_mut().enumerate() {
            // |du_i| <= 0.4 for both inputs, plus a state bound at stage 2.
            let extra = usize::from(k == 2);
            let rows = 4 + extra;
            hs.G = DMatrix::zeros(rows, NX);
            hs.H = DMatrix::zeros(rows, NU);
            hs.h = DVector::from_element(rows, 0.4);
            for i in 0..NU {
                hs.H[(2 * i, i)] = 1.0;
                hs.H[(2 * i + 1, i)] = -1.0;
            }
            if extra == 1 {
                hs.G[(4, 0)] = 1.0;
                hs.G[(4, 1)] = 0.5;
                hs.h[4] = free[k][0] + 0.5 * free[k][1] + 0.03;
            }
        }
        let d = dense(&qp, &hard);
        let z_bf = brute_force(&d);
        n_active_total += (&d.ain * &z_bf - &d.bin).iter().filter(|&&v| v > -1e-9).count();
        let r = solve_clarabel(&qp, Some(&hard), &ClarabelOptions::tight()).unwrap();
        let z = stacked(&r.sol);
        let err = (&z - &z_bf).amax() / z_bf.amax().max(1.0);
        assert!(err < 1e-7, "seed {seed}: primal error {err:e}");
        // Clarabel's multipliers: nonnegative, complementary, and stationary.
        let mu: Vec<f64> = r.ineq_dual.iter().flat_map(|v| v.iter().copied()).collect();
        let mu = DVector::from_vec(mu);
        let slack = &d.bin - &d.ain * &z;
        assert!(mu.iter().all(|&m| m >= -1e-9) && slack.dot(&mu).abs() < 1e-8);
        // Rows of `dense`: dx0, then per stage the dynamics and the equalities.
        let mut y: Vec<f64> = (-r.sol.lambda[0]).iter().copied().collect();
        for k in 0..n {
            y.extend((-r.sol.lambda[k + 1]).iter());
            y.extend(r.sol.nu[k].rows(0, qp.stages[k].eq.n_eq).iter());
        }
        let y = DVector::from_vec(y);
        let stat = &d.h * &z + &d.g + d.aeq.transpose() * y + d.ain.transpose() * &mu;
        assert!(stat.amax() < 1e-7, "seed {seed}: stationarity {:e}", stat.amax());
    }
    assert!(n_active_total >= 6, "test problems should have active constraints");
}

/// Euclidean projection of `(x, z)` onto the wedge `|x| <= mu z`.
fn project_wedge(x: f64, z: f64, mu: f64) -> (f64, f64) {
    if x.abs() <= mu * z {
        return (x, z);
    }
    // Polar cone: projection is the apex.
    if mu * x.abs() + z <= 0.0 {
        return (0.0, 0.0);
    }
    let (dx, dz) = (mu * x.signum(), 1.0);
    let t = (x * dx + z * dz) / (dx * dx + dz * dz);
    (t * dx, t * dz)
}

#[test]
fn friction_cone_is_a_projection() {
    // One stage, du = argmin 1/2 |du - target|^2 s.t. |u_t + du_0| <= mu (u_n + du_1).
    const NX: usize = 1;
    const NU: usize = 2;
    let cases = [
        ((2.0, 0.0), 0.5, (0.2, 1.0)),   // outside: projected onto the ray
        ((-3.0, 0.5), 0.8, (-0.1, 0.7)), // outside on the other side
        ((0.1, 0.2), 0.5, (0.2, 1.0)),   // inside: cone inactive
        ((0.0, -4.0), 0.6, (0.0, 1.0)),  // in the polar cone: apex
    ];
    for (target, mu, (u_t, u_n)) in cases {
        let mut qp = OcpQp::<NX, NU>::zeros(1);
        let st = &mut qp.stages[0];
        st.A[(0, 0)] = 1.0;
        st.Q[(0, 0)] = 1.0;
        st.R = nalgebra::SMatrix::identity();
        st.r = SVector::from([-target.0, -target.1]);
        qp.Q_N[(0, 0)] = 1.0;
        let mut hard = HardConstraints::<NX, NU>::none(1);
        hard.stages[0].cones.push(FrictionCone { i_t: 0, i_n: 1, mu, u_t, u_n });
        let r = solve_clarabel(&qp, Some(&hard), &ClarabelOptions::tight()).unwrap();
        let (px, pz) = project_wedge(u_t + target.0, u_n + target.1, mu);
        let expect = (px - u_t, pz - u_n);
        let du = r.sol.du[0];
        assert!(
            (du[0] - expect.0).abs() < 1e-7 && (du[1] - expect.1).abs() < 1e-7,
            "target {target:?}: got {du:?}, expected {expect:?}"
        );
        // Stationarity: du - target + A_c' y = 0 with A_c' y = (-y_t, -mu y_n).
        let y = r.cone_dual[0][0];
        assert!((du[0] - target.0 - y[1]).abs() < 1e-7);
        assert!((du[1] - target.1 - mu * y[0]).abs() < 1e-7);
        assert!(y[0] >= y[1].abs() - 1e-9, "cone dual must lie in the cone");
    }
}

/// Full conic KKT check of a Clarabel solution (equalities, inequalities, cones).
#[test]
fn conic_kkt_on_mpc_shape() {
    const NX: usize = 14;
    const NU: usize = 8;
    let n = 14;
    let qp = random_qp::<NX, NU>(n, 3, 200);
    let mut rng = SplitMix64::new(201);
    let mut hard = HardConstraints::<NX, NU>::none(n);
    for hs in hard.stages.iter_mut() {
        // Box on all inputs and a random state-input half-space.
        let rows = 2 * NU + 1;
        hs.G = DMatrix::zeros(rows, NX);
        hs.H = DMatrix::zeros(rows, NU);
        hs.h = DVector::from_element(rows, 0.3);
        for i in 0..NU {
            hs.H[(2 * i, i)] = 1.0;
            hs.H[(2 * i + 1, i)] = -1.0;
        }
        for j in 0..NX {
            hs.G[(2 * NU, j)] = rng.uniform();
        }
        for j in 0..NU {
            hs.H[(2 * NU, j)] = rng.uniform();
        }
        hs.h[2 * NU] = 0.05;
        // Two contact points: (f_x, f_z) = inputs (4, 5) and (6, 7).
        for (i_t, i_n) in [(4, 5), (6, 7)] {
            hs.cones.push(FrictionCone { i_t, i_n, mu: 0.3, u_t: 0.05 * rng.uniform(), u_n: 0.1 });
        }
    }
    // With cones the interior-point method stops short of 1e-12 (AlmostSolved).
    let opts = ClarabelOptions { tol: 1e-10, ..ClarabelOptions::default() };
    let r = solve_clarabel(&qp, Some(&hard), &opts).unwrap();
    let s = &r.sol;
    let tol = 1e-7;
    let (mut n_act, mut n_cone_act) = (0, 0);
    for (k, st) in qp.stages.iter().enumerate() {
        let hs = &hard.stages[k];
        let (x, u, l, l1) = (&s.dx[k], &s.du[k], &s.lambda[k], &s.lambda[k + 1]);
        let m = st.eq.n_eq;
        let nu = s.nu[k].rows(0, m);
        let mu = &r.ineq_dual[k];
        let xd = DVector::from_column_slice(x.as_slice());
        let ud = DVector::from_column_slice(u.as_slice());
        let slack = &hs.h - &hs.G * &xd - &hs.H * &ud;
        assert!(slack.iter().all(|&v| v >= -tol), "primal infeasible at {k}");
        assert!(mu.iter().all(|&v| v >= -tol), "negative multiplier at {k}");
        assert!(slack.dot(mu).abs() < 1e-6, "complementarity at {k}");
        n_act += mu.iter().filter(|&&v| v > 1e-6).count();
        let gmu = hs.G.transpose() * mu;
        let mut hmu = hs.H.transpose() * mu;
        for (c, y) in hs.cones.iter().zip(&r.cone_dual[k]) {
            let sn = c.mu * (c.u_n + u[c.i_n]);
            let stn = c.u_t + u[c.i_t];
            assert!(sn >= stn.abs() - tol, "friction cone violated at {k}");
            assert!(y[0] >= y[1].abs() - tol, "cone dual outside the cone at {k}");
            assert!((sn * y[0] + stn * y[1]).abs() < 1e-6, "cone complementarity at {k}");
            if y[0] > 1e-6 {
                n_cone_act += 1;
            }
            hmu[c.i_n] -= c.mu * y[0];
            hmu[c.i_t] -= y[1];
        }
        let rx =
            st.Q * x + st.S.transpose() * u + st.q + st.A.transpose() * l1 - l + st.eq.C.rows(0, m).transpose() * nu;
        let ru = st.S * x + st.R * u + st.r + st.B.transpose() * l1 + st.eq.D.rows(0, m).transpose() * nu;
        let rx = DVector::from_column_slice(rx.as_slice()) + gmu;
        let ru = DVector::from_column_slice(ru.as_slice()) + hmu;
        assert!(rx.amax() < 1e-7 && ru.amax() < 1e-7, "stationarity at {k}");
        let re = st.eq.C.rows(0, m) * x + st.eq.D.rows(0, m) * u + st.eq.e.rows(0, m);
        assert!(m == 0 || re.amax() < 1e-9);
        assert!((s.dx[k + 1] - st.A * x - st.B * u - st.b).amax() < 1e-9);
    }
    assert!((qp.Q_N * s.dx[n] + qp.q_N - s.lambda[n]).amax() < 1e-7);
    assert!(n_act > 0 && n_cone_act > 0, "{n_act} inequalities, {n_cone_act} cones active");
}

#[test]
fn inactive_hard_constraints_reproduce_riccati() {
    const NX: usize = 14;
    const NU: usize = 8;
    let qp = random_qp::<NX, NU>(14, 5, 300);
    let mut solver = RiccatiSolver::<NX, NU>::new(14);
    let mut sol = QpSolution::zeros(14);
    solver.solve(&qp, &mut sol).unwrap();
    let mut hard = HardConstraints::<NX, NU>::none(14);
    for hs in hard.stages.iter_mut() {
        *hs = StageHardConstraints {
            G: DMatrix::zeros(NU, NX),
            H: DMatrix::identity(NU, NU),
            h: DVector::from_element(NU, 100.0),
            cones: vec![FrictionCone { i_t: 0, i_n: 1, mu: 1.0, u_t: 0.0, u_n: 100.0 }],
        };
    }
    let r = solve_clarabel(&qp, Some(&hard), &ClarabelOptions::tight()).unwrap();
    let (dp, dl, dn) = sol.rel_diff(&r.sol);
    assert!(dp < 1e-8 && dl < 1e-8 && dn < 1e-8, "{dp:e} {dl:e} {dn:e}");
}

#[test]
fn infeasible_and_malformed_hard_constraints() {
    const NX: usize = 3;
    const NU: usize = 2;
    let qp = random_qp::<NX, NU>(4, 1, 400);
    let mut hard = HardConstraints::<NX, NU>::none(4);
    // du_0 <= -1 and -du_0 <= -1: infeasible.
    hard.stages[1].G = DMatrix::zeros(2, NX);
    hard.stages[1].H = DMatrix::from_row_slice(2, NU, &[1.0, 0.0, -1.0, 0.0]);
    hard.stages[1].h = DVector::from_element(2, -1.0);
    match solve_clarabel(&qp, Some(&hard), &ClarabelOptions::default()) {
        Err(QpError::Clarabel { status }) => assert!(status.contains("Infeasible"), "{status}"),
        other => panic!("expected infeasibility, got {other:?}"),
    }
    let mut bad = HardConstraints::<NX, NU>::none(3);
    assert!(matches!(
        solve_clarabel(&qp, Some(&bad), &ClarabelOptions::default()),
        Err(QpError::DimensionMismatch { .. })
    ));
    bad = HardConstraints::none(4);
    bad.stages[0].cones.push(FrictionCone { i_t: 0, i_n: NU, mu: 0.5, u_t: 0.0, u_n: 1.0 });
    assert!(matches!(
        solve_clarabel(&qp, Some(&bad), &ClarabelOptions::default()),
        Err(QpError::DimensionMismatch { .. })
    ));
    bad.stages[0].cones[0].i_n = 1;
    bad.stages[0].cones[0].mu = f64::NAN;
    assert!(matches!(solve_clarabel(&qp, Some(&bad), &ClarabelOptions::default()), Err(QpError::NonFinite { .. })));
}
