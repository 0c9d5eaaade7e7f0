use super::oracle::{fd_column, num_dual_column};
use super::rel_err;
use crate::derivatives::{
    impact_jacobian, impact_jacobian_dual, impact_map_jacobian, linearize_mpc_dynamics, node_kinematics,
};
use crate::dynamics::{joint_torques, mpc_dynamics};
use crate::impact::impact_map;
use crate::kinematics::{self, forward_accelerations, forward_kinematics, forward_velocities};
use crate::model::{Model, NQ, NU, NX};
use crate::real::Real;
use crate::sampling::{random_input, random_state, Rng};

const STATES: usize = 200;
const TOL: f64 = 1e-7;
/// The closed-form node derivatives against forward-mode AD over the generic code: the same
/// derivative by two routes, so rounding level.
const TOL_AD: f64 = 1e-12;
/// FD step: central differences have error ~h^2, rounding ~eps/h; 1e-5 balances them.
const H: f64 = 1e-5;

/// All node quantities as one generic map of z = (x, u) in R^22, for the oracles.
fn node_map<T: Real>(m: &Model, z: &[T; NX + NU]) -> [T; 30] {
    let x: [T; NX] = core::array::from_fn(|i| z[i]);
    let u: [T; NU] = core::array::from_fn(|i| z[NX + i]);
    let (tau, qdd) = joint_torques(m, &x, &u);
    let q: [T; NQ] = core::array::from_fn(|i| x[i]);
    let qd: [T; NQ] = core::array::from_fn(|i| x[NQ + i]);
    let kin = forward_kinematics(m, &q);
    let vel = forward_velocities(m, &kin, &qd);
    let acc = forward_accelerations(m, &kin, &vel, &qd, &qdd, [T::zero(); 3]);
    let f = mpc_dynamics(m, &x, &u);
    let mut out = [T::zero(); 30];
    out[..4].copy_from_slice(&tau);
    for ft in 0..2 {
        let p = kinematics::foot_position(&kin, ft);
        let v = kinematics::foot_velocity(m, &kin, &vel, ft);
        let a = kinematics::foot_acceleration(m, &kin, &vel, &acc, ft);
        out[4 + 2 * ft..6 + 2 * ft].copy_from_slice(&p);
        out[8 + 2 * ft..10 + 2 * ft].copy_from_slice(&v);
        out[12 + 2 * ft..14 + 2 * ft].copy_from_slice(&a);
    }
    out[16..30].copy_from_slice(&f);
    out
}

/// The crate's structured Jacobians laid out like `node_map`'s rows, columns z = (x, u).
fn structured(m: &Model, x: &[f64; NX], u: &[f64; NU]) -> ([f64; 30], Vec<[f64; NX + NU]>) {
    let lin = linearize_mpc_dynamics(m, x, u);
    let nk = node_kinematics(m, x, u, &lin);
    let mut val = [0.0; 30];
    let mut jac = vec![[0.0; NX + NU]; 30];
    for j in 0..4 {
        val[j] = nk.tau[j];
        for c in 0..NX {
            jac[j][c] = nk.dtau_dx[(j, c)];
        }
        for c in 0..NU {
            jac[j][NX + c] = nk.dtau_du[(j, c)];
        }
    }
    for r in 0..4 {
        let (f, c) = (r / 2, r % 2);
        val[4 + r] = nk.foot_pos[f][c];
        val[8 + r] = nk.foot_vel[f][c];
        val[12 + r] = nk.foot_acc[f][c];
        for k in 0..NX {
            jac[4 + r][k] = nk.dpos_dx[(r, k)];
            jac[8 + r][k] = nk.dvel_dx[(r, k)];
            jac[12 + r][k] = nk.dacc_dx[(r, k)];
        }
        for k in 0..NU {
            jac[12 + r][NX + k] = nk.dacc_du[(r, k)];
        }
    }
    for r in 0..NX {
        val[16 + r] = lin.f[r];
        for k in 0..NX {
            jac[16 + r][k] = lin.a[(r, k)];
        }
        for k in 0..NU {
            jac[16 + r][NX + k] = lin.b[(r, k)];
        }
    }
    (val, jac)
}

/// Rows of node_map, grouped by quantity, for error reports.
const GROUPS: [(&str, core::ops::Range<usize>); 5] = [
    ("tau (eq. 14)", 0..4),
    ("foot position", 4..8),
    ("foot velocity", 8..12),
    ("foot acceleration", 12..16),
    ("f (eq. 16)", 16..30),
];

#[test]
fn structured_jacobians_match_num_dual_and_finite_differences() {
    let m = Model::amber3m();
    let mut rng = Rng::new(7);
    let mut worst_ad = [0.0f64; 5];
    let mut worst_fd = [0.0f64; 5];
    for _ in 0..STATES {
        let x = random_state(&m, &mut rng);
        let u = random_input(&mut rng);
        let (val, jac) = structured(&m, &x, &u);
        let mut z = [0.0; NX + NU];
        z[..NX].copy_from_slice(&x);
        z[NX..].copy_from_slice(&u);
        let plain = node_map(&m, &z);
        assert!(rel_err(&val, &plain) < 1e-13, "values differ from the plain evaluation");
        let mut ad = vec![[0.0; NX + NU]; 30];
        let mut fd = vec![[0.0; NX + NU]; 30];
        for c in 0..NX + NU {
            let (_, col) = num_dual_column(&z, c, |zz| node_map(&m, zz));
            let colf = fd_column(&z, c, H, |zz| node_map(&m, zz));
            for r in 0..30 {
                ad[r][c] = col[r];
                fd[r][c] = colf[r];
            }
        }
        for (g, (_, rows)) in GROUPS.iter().enumerate() {
            let a: Vec<f64> = rows.clone().flat_map(|r| jac[r]).collect();
            let b: Vec<f64> = rows.clone().flat_map(|r| ad[r]).collect();
            let c: Vec<f64> = rows.clone().flat_map(|r| fd[r]).collect();
            worst_ad[g] = worst_ad[g].max(rel_err(&a, &b));
            worst_fd[g] = worst_fd[g].max(rel_err(&a, &c));
        }
    }
    for (g, (name, _)) in GROUPS.iter().enumerate() {
        eprintln!("{name:>18}: vs num-dual {:.1e}, vs central FD {:.1e}", worst_ad[g], worst_fd[g]);
        assert!(worst_ad[g] < TOL_AD, "{name}: vs num-dual {}", worst_ad[g]);
        assert!(worst_fd[g] < TOL, "{name}: vs FD {}", worst_fd[g]);
    }
}

#[test]
fn impact_map_jacobian_matches_num_dual_and_finite_differences() {
    let m = Model::amber3m();
    let mut rng = Rng::new(11);
    let (mut w_ad, mut w_fd) = (0.0f64, 0.0f64);
    for s in 0..STATES {
        let x = random_state(&m, &mut rng);
        let foot = s % 2;
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let v: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        let (imp, jac) = impact_map_jacobian(&m, &q, &v, foot).expect("regular configuration");
        let f = |z: &[f64; NX]| {
            let q: [f64; NQ] = core::array::from_fn(|i| z[i]);
            let v: [f64; NQ] = core::array::from_fn(|i| z[NQ + i]);
            impact_map(&m, &q, &v, foot).unwrap().qd_plus
        };
        assert!(rel_err(&imp.qd_plus, &f(&x)) < 1e-14);
        for c in 0..NX {
            let (_, col) = num_dual_column(&x, c, |z| {
                let q: [_; NQ] = core::array::from_fn(|i| z[i]);
                let v: [_; NQ] = core::array::from_fn(|i| z[NQ + i]);
                impact_map(&m, &q, &v, foot).unwrap().qd_plus
            });
            let colf = fd_column(&x, c, H, f);
            let mine: Vec<f64> = (0..NQ).map(|r| jac[(r, c)]).collect();
            w_ad = w_ad.max(rel_err(&mine, &col));
            w_fd = w_fd.max(rel_err(&mine, &colf));
        }
    }
    eprintln!("impact map Jacobian: vs num-dual {w_ad:.1e}, vs FD {w_fd:.1e}");
    assert!(w_ad < TOL && w_fd < TOL);
}

/// The closed-form impact Jacobian for every contact set after the impact (one foot, both)
/// against the dual-number one over the generic impact map and central differences: the values
/// bit for bit those of the f64 impact map (the same elimination), the Jacobians to rounding
/// (TOL_AD, relative) and to TOL.
#[test]
fn closed_form_impact_jacobian_matches_dual_numbers_for_every_contact_set() {
    let m = Model::amber3m();
    let mut rng = Rng::new(23);
    let (mut w_ad, mut w_fd) = (0.0f64, 0.0f64);
    for s in 0..STATES {
        let x = random_state(&m, &mut rng);
        let contact = [[true, false], [false, true], [true, true]][s % 3];
        let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
        let v: [f64; NQ] = core::array::from_fn(|i| x[NQ + i]);
        let (qd_plus, f, jac) = impact_jacobian(&m, &q, &v, contact).expect("regular configuration");
        let (qd_dual, f_dual, jac_dual) =
            impact_jacobian_dual::<NQ, NX>(&m, &q, &v, contact).expect("regular configuration");
        let bits = |a: &[f64]| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let plain = crate::contact::impact(&m, &q, &v, contact).expect("regular configuration");
        assert_eq!(bits(&qd_plus), bits(&plain.0), "qd+ against the f64 impact map ({contact:?})");
        assert_eq!(bits(&f), bits(&plain.1), "F against the f64 impact map ({contact:?})");
        // The dual numbers' value parts round differently (their division) by an ulp or so.
        assert!(rel_err(&qd_plus, &qd_dual) < 1e-14 && rel_err(&f, &f_dual) < 1e-14, "{contact:?}");
        w_ad = w_ad.max(rel_err(jac.as_slice(), jac_dual.as_slice()));
        for c in 0..NX {
            let colf = fd_column(&x, c, H, |z: &[f64; NX]| {
                let q: [f64; NQ] = core::array::from_fn(|i| z[i]);
                let v: [f64; NQ] = core::array::from_fn(|i| z[NQ + i]);
                crate::contact::impact(&m, &q, &v, contact).expect("regular configuration").0
            });
            let mine: Vec<f64> = (0..NQ).map(|r| jac[(r, c)]).collect();
            w_fd = w_fd.max(rel_err(&mine, &colf));
        }
    }
    eprintln!("closed-form impact Jacobian: vs num-dual {w_ad:.1e}, vs FD {w_fd:.1e}");
    assert!(w_ad < TOL_AD, "vs num-dual {w_ad}");
    assert!(w_fd < TOL, "vs FD {w_fd}");
}

#[test]
fn unseeded_directions_really_are_invariant() {
    // The structured derivatives skip base x, z and their rates; check with FD that f, tau and the
    // relative foot quantities do not depend on them (beyond the identity terms that are added).
    let m = Model::amber3m();
    let mut rng = Rng::new(3);
    for _ in 0..20 {
        let x = random_state(&m, &mut rng);
        let u = random_input(&mut rng);
        for dir in [0, 1, NQ, NQ + 1] {
            let col = fd_column(&x, dir, 1e-3, |xx| mpc_dynamics(&m, xx, &u));
            // The kinematic rows are qd itself; the acceleration rows must not depend on dir.
            assert!(col[NQ..].iter().all(|v| v.abs() < 1e-9), "qdd depends on x[{dir}]: {col:?}");
            let col = fd_column(&x, dir, 1e-3, |xx| joint_torques(&m, xx, &u).0);
            assert!(col.iter().all(|v| v.abs() < 1e-9), "tau depends on x[{dir}]");
        }
    }
}

/// The closed-form node linearization at every leg length (`NodeLinearization<NQ, ..>`) against
/// forward-mode dual numbers over the generic eqs. 13-14 and the feet's kinematics, all
/// `2 NQ + NJ + 4` directions: eq. 16's base rows, eq. 14's torques and the feet's positions,
/// velocities and accelerations with their Jacobians (the unseeded state columns are zero, or
/// the identity for the feet's world position and velocity). Rounding level: `TOL_AD`.
fn closed_form_node_matches_dual_numbers<
    const NQ: usize,
    const NJ: usize,
    const NX: usize,
    const NU: usize,
    const NA: usize,
    const NS: usize,
>(
    m: &Model,
) {
    use crate::derivatives::{NodeLinearization, EQ16_DUAL_LANES};
    use crate::dual::Dual;
    use crate::dynamics::joint_torques_of;
    type D = Dual<EQ16_DUAL_LANES>;
    assert_eq!(m.nq(), NQ);
    let mut rng = Rng::new(41);
    let seeded = NodeLinearization::<NQ, NJ, NX, NU, NA, NS>::SEEDED;
    let mut worst = 0.0f64;
    for _ in 0..40 {
        let (q, qd) = crate::sampling::random_coordinates::<NQ>(m, &mut rng);
        let u: [f64; NU] =
            core::array::from_fn(|i| if i < NJ { rng.range(-30.0, 30.0) } else { rng.range(-200.0, 200.0) });
        let x: [f64; NX] = core::array::from_fn(|i| if i < NQ { q[i] } else { qd[i - NQ] });
        let lin = NodeLinearization::<NQ, NJ, NX, NU, NA, NS>::new(m, &x, &u);
        // The same quantities by dual numbers: state directions 0..NX, input directions NX...
        let xv: [D; NX] = core::array::from_fn(|i| Dual::variable(x[i], i));
        let uv: [D; NU] = core::array::from_fn(|i| Dual::variable(u[i], NX + i));
        let qv: [D; NQ] = core::array::from_fn(|i| xv[i]);
        let qdv: [D; NQ] = core::array::from_fn(|i| xv[NQ + i]);
        let av: [D; NJ] = core::array::from_fn(|i| uv[i]);
        let lv: [D; 4] = core::array::from_fn(|i| uv[NJ + i]);
        let kin = forward_kinematics(m, &qv);
        let vel = forward_velocities(m, &kin, &qdv);
        let (tau, qdd, acc) = joint_torques_of(m, &kin, &vel, &qdv, &av, &lv);
        let mut check = |value: f64, dx: &[f64; NX], du: &[f64; NU], y: &D| {
            let mut err = (value - y.re).abs() / (1.0 + y.re.abs());
            for c in 0..NX {
                err = err.max((dx[c] - y.eps[c]).abs() / (1.0 + y.eps[c].abs()));
            }
            for c in 0..NU {
                err = err.max((du[c] - y.eps[NX + c]).abs() / (1.0 + y.eps[NX + c].abs()));
            }
            worst = worst.max(err);
        };
        let dense = |row: &[f64; NS]| NodeLinearization::<NQ, NJ, NX, NU, NA, NS>::seeded_row(row);
        for i in 0..NX {
            let y = if i < NQ { qdv[i] } else { qdd[i - NQ] };
            // The rows below the base's are the identity `d q / dt = qd` and `qdd_j = u_j`.
            let (dx, du) = match i {
                _ if i < NQ => (core::array::from_fn(|c| if c == NQ + i { 1.0 } else { 0.0 }), [0.0; NU]),
                _ if i < NQ + 3 => (dense(&lin.dqdd_b_dx[i - NQ]), lin.dqdd_b_du[i - NQ]),
                _ => ([0.0; NX], core::array::from_fn(|c| if c == i - NQ - 3 { 1.0 } else { 0.0 })),
            };
            check(lin.f[i], &dx, &du, &y);
        }
        for j in 0..NJ {
            check(lin.tau[j], &dense(&lin.dtau_dx[j]), &lin.dtau_du[j], &tau[j]);
        }
        for f in 0..2 {
            let pos = kinematics::foot_position(&kin, f);
            let fvel = kinematics::foot_velocity(m, &kin, &vel, f);
            let facc = kinematics::foot_acceleration(m, &kin, &vel, &acc, f);
            for i in 0..2 {
                let r = 2 * f + i;
                let (p, v) = (lin.dpos_dx_row(r), lin.dvel_dx_row(r));
                check(lin.foot_pos[f][i], &p, &[0.0; NU], &pos[i]);
                check(lin.foot_vel[f][i], &v, &[0.0; NU], &fvel[i]);
                check(lin.foot_acc[f][i], &dense(&lin.dacc_dx[r]), &lin.dacc_du[r], &facc[i]);
            }
        }
        assert!(seeded.iter().all(|&c| c >= 2 && c != NQ && c != NQ + 1), "no base slider is seeded");
    }
    println!("nq {NQ}: closed-form node against dual numbers {worst:e}");
    assert!(worst < TOL_AD, "nq {NQ}: closed-form node against dual numbers {worst:e}");
}

#[test]
fn the_closed_form_node_holds_at_every_leg_length() {
    closed_form_node_matches_dual_numbers::<7, 4, 14, 8, 5, 10>(&Model::amber3m());
    closed_form_node_matches_dual_numbers::<9, 6, 18, 10, 7, 14>(&super::heron());
    closed_form_node_matches_dual_numbers::<5, 2, 10, 6, 3, 6>(&super::compass());
}

/// The impact Jacobian of any leg length (`impact_jacobian_of`: dual numbers for other leg
/// lengths) against central differences of the impact map, for the heron and the compass; for
/// AMBER-3M it is the closed form's, bit for bit.
fn impact_jacobian_of_matches_finite_differences<const N: usize, const N2: usize>(m: &Model) {
    use crate::derivatives::impact_jacobian_of;
    let mut rng = Rng::new(29);
    let mut worst = 0.0f64;
    for s in 0..30 {
        let (q, v) = crate::sampling::random_coordinates::<N>(m, &mut rng);
        let contact = [[true, false], [false, true], [true, true]][s % 3];
        let (v_plus, _, jac) = impact_jacobian_of::<N, N2>(m, &q, &v, contact).expect("regular configuration");
        // (The dual numbers' value parts round differently: a few ulps at the compass's ill-conditioned
        // double support.)
        let plain = crate::contact::impact(m, &q, &v, contact).expect("regular configuration").0;
        assert!(
            rel_err(&v_plus, &plain) < 1e-13,
            "qd+ against the f64 impact map: {:e} {contact:?}",
            rel_err(&v_plus, &plain)
        );
        let x: [f64; N2] = core::array::from_fn(|i| if i < N { q[i] } else { v[i - N] });
        for c in 0..N2 {
            let colf = fd_column(&x, c, H, |z: &[f64; N2]| {
                let q: [f64; N] = core::array::from_fn(|i| z[i]);
                let v: [f64; N] = core::array::from_fn(|i| z[N + i]);
                crate::contact::impact(m, &q, &v, contact).expect("regular configuration").0
            });
            let mine: Vec<f64> = (0..N).map(|r| jac[(r, c)]).collect();
            worst = worst.max(rel_err(&mine, &colf));
        }
        if N == NQ {
            let q7: [f64; NQ] = core::array::from_fn(|i| q[i]);
            let v7: [f64; NQ] = core::array::from_fn(|i| v[i]);
            let closed = impact_jacobian(m, &q7, &v7, contact).expect("regular").2;
            assert_eq!(closed.as_slice(), jac.as_slice(), "the closed form at AMBER-3M's size");
        }
    }
    println!("nq {N}: impact Jacobian against central differences {worst:e}");
    assert!(worst < TOL, "nq {N}: impact Jacobian against central differences {worst:e}");
}

#[test]
fn the_impact_jacobian_of_any_leg_length_matches_finite_differences() {
    impact_jacobian_of_matches_finite_differences::<7, 14>(&Model::amber3m());
    impact_jacobian_of_matches_finite_differences::<9, 18>(&super::heron());
    impact_jacobian_of_matches_finite_differences::<5, 10>(&super::compass());
}
