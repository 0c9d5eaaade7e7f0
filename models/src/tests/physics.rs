use super::for_every_leg_length;
use super::rel_err;
use crate::dynamics::{
    bias_forces, forward_dynamics, joint_torques, joint_torques_of, kinetic_energy, mass_matrix, mpc_dynamics,
    potential_energy, rnea,
};
use crate::impact::{impact_map, relabel, reset_map};
use crate::kinematics::{self, center_of_mass, contact_jacobian, forward_kinematics};
use crate::model::{Model, NB, NQ, NX};
use crate::sampling::{random_input, random_state, Rng};

fn split<const N: usize, const NX: usize>(x: &[f64; NX]) -> ([f64; N], [f64; N]) {
    (core::array::from_fn(|i| x[i]), core::array::from_fn(|i| x[N + i]))
}

#[test]
fn amber3m_is_the_robot_of_the_fact_sheet() {
    let m = Model::amber3m();
    assert!((m.total_mass() - 21.55652).abs() < 1e-9, "{}", m.total_mass());
    assert!((m.leg_mass() / m.total_mass() - 0.3969).abs() < 1e-3);
    for j in &m.joints {
        assert!((j.reflected_inertia() - 0.4263186).abs() < 1e-6, "{}", j.reflected_inertia());
    }
    let names: Vec<&str> = m.joints.iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["left_hip", "left_knee", "right_hip", "right_knee"]);
    assert_eq!(m.feet[0].name, "left_foot");
    // Standing straight: feet 0.8731 m below the hips.
    let kin = forward_kinematics(&m, &[0.0, 0.8731, 0.0, 0.0, 0.0, 0.0, 0.0]);
    for f in 0..2 {
        let p = kinematics::foot_position(&kin, f);
        assert!(p[0].abs() < 1e-12 && p[1].abs() < 1e-12, "{p:?}");
    }
    // A positive hip angle swings the leg backward; a positive knee folds the shin backward.
    let kin = forward_kinematics(&m, &[0.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.5]);
    assert!(kin.feet[0][0] < 0.0 && kin.feet[1][0] < 0.0);
}

#[test]
fn crba_equals_rnea_columns_and_is_symmetric_positive_definite() {
    for_every_leg_length!(crba_equals_rnea_columns);
}

fn crba_equals_rnea_columns<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
    let mut rng = Rng::new(3);
    for _ in 0..200 {
        let (q, _) = split::<N, NX>(&random_state(m, &mut rng));
        let d = mass_matrix(m, &q);
        for k in 0..N {
            let mut e = [0.0; N];
            e[k] = 1.0;
            let col = rnea(m, &q, &[0.0; N], &e, false);
            let dk: Vec<f64> = (0..N).map(|r| d[r][k]).collect();
            assert!(rel_err(&dk, &col) < 1e-13, "{}", m.name);
        }
        let dm = nalgebra::DMatrix::<f64>::from_fn(N, N, |r, c| d[r][c]);
        assert!((&dm - dm.transpose()).abs().max() < 1e-13);
        assert!(dm.cholesky().is_some());
    }
}

#[test]
fn rotor_inertia_switch_changes_exactly_the_joint_diagonal() {
    let m = Model::amber3m();
    let off = m.with_rotor_inertia(false);
    let q = [0.1, 0.9, 0.2, -0.3, 0.4, 0.2, 0.9];
    let (a, b) = (mass_matrix(&m, &q), mass_matrix(&off, &q));
    for r in 0..NQ {
        for c in 0..NQ {
            let expect = if r == c && r >= NB { 0.4263186 } else { 0.0 };
            assert!((a[r][c] - b[r][c] - expect).abs() < 1e-6);
        }
    }
    assert_ne!(m.identity().hash, off.identity().hash);
}

fn energy<const N: usize, const NX: usize>(m: &Model, x: &[f64; NX]) -> f64 {
    let (q, qd) = split::<N, NX>(x);
    kinetic_energy(m, &q, &qd) + potential_energy(m, &q)
}

fn free_flight<const N: usize, const NJ: usize, const NX: usize>(m: &Model, x: &[f64; NX]) -> [f64; NX] {
    let (q, qd) = split::<N, NX>(x);
    let qdd = forward_dynamics(m, &q, &qd, &[0.0; NJ], &[0.0; 4]).unwrap();
    core::array::from_fn(|i| if i < N { qd[i] } else { qdd[i - N] })
}

#[test]
fn energy_is_conserved_in_free_flight_with_zero_torque() {
    for_every_leg_length!(energy_is_conserved);
}

fn energy_is_conserved<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
    for rotor in [true, false] {
        let m = m.with_rotor_inertia(rotor);
        // Base at 1 m, pitch 0.2; the joints and all rates from a fixed pattern.
        let pattern = [-0.4, 0.6, 0.5, 0.1, -0.3, 0.7, 0.2, -0.5];
        let rates = [0.3, 1.0, -1.5, 2.0, -1.0, 3.0, -2.0, 1.5, -0.5, 1.2, 0.8];
        let mut x: [f64; NX] = core::array::from_fn(|i| match i {
            0 => 0.0,
            1 => 1.0,
            2 => 0.2,
            i if i < N => pattern[i - NB],
            i => rates[i - N],
        });
        let e0 = energy::<N, NX>(&m, &x);
        let (q, qd) = split::<N, NX>(&x);
        let scale = kinetic_energy(&m, &q, &qd) + potential_energy(&m, &q).abs();
        let dt = 1e-4;
        let mut worst: f64 = 0.0;
        let f = |x: &[f64; NX]| free_flight::<N, NJ, NX>(&m, x);
        for _ in 0..20_000 {
            // Classical RK4.
            let k1 = f(&x);
            let k2 = f(&core::array::from_fn(|i| x[i] + 0.5 * dt * k1[i]));
            let k3 = f(&core::array::from_fn(|i| x[i] + 0.5 * dt * k2[i]));
            let k4 = f(&core::array::from_fn(|i| x[i] + dt * k3[i]));
            x = core::array::from_fn(|i| x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
            worst = worst.max((energy::<N, NX>(&m, &x) - e0).abs() / scale);
        }
        eprintln!("{} rotor {rotor}: worst relative energy drift over 2 s: {worst:.2e}", m.name);
        assert!(worst < 1e-6, "{}: energy drift {worst}", m.name);
        // Gravity acted: the COM fell as a ballistic point (z drops by g t^2 / 2 from its own rate).
        assert!(x[1] < 0.0);
    }
}

#[test]
fn impact_removes_energy_and_stops_the_impacting_foot() {
    for_every_leg_length!(impact_removes_energy);
}

fn impact_removes_energy<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
    let mut rng = Rng::new(5);
    for s in 0..200 {
        let (q, qd) = split::<N, NX>(&random_state(m, &mut rng));
        let foot = s % 2;
        let imp = impact_map(m, &q, &qd, foot).unwrap();
        let jc = contact_jacobian(m, &forward_kinematics(m, &q));
        for r in [2 * foot, 2 * foot + 1] {
            let v: f64 = (0..N).map(|k| jc[r][k] * imp.qd_plus[k]).sum();
            assert!(v.abs() < 1e-11, "{}: foot velocity after impact {v}", m.name);
        }
        let (e0, e1) = (kinetic_energy(m, &q, &qd), kinetic_energy(m, &q, &imp.qd_plus));
        assert!(e1 <= e0 + 1e-9, "{}: impact added energy: {e0} -> {e1}", m.name);
        // eq. 6: D (qd+ - qd-) = J^T F.
        let d = mass_matrix(m, &q);
        for r in 0..N {
            let lhs: f64 = (0..N).map(|c| d[r][c] * (imp.qd_plus[c] - qd[c])).sum();
            let rhs = jc[2 * foot][r] * imp.impulse[0] + jc[2 * foot + 1][r] * imp.impulse[1];
            assert!((lhs - rhs).abs() < 1e-9 * (1.0 + rhs.abs()));
        }
    }
}

#[test]
fn eq14_torques_reproduce_eq16_accelerations_through_forward_dynamics() {
    for_every_leg_length!(eq14_inverts_forward_dynamics);
    // The x, u form of eqs. 14 and 16 the MPC uses.
    let m = Model::amber3m();
    let mut rng = Rng::new(9);
    for _ in 0..50 {
        let x = random_state(&m, &mut rng);
        let u = random_input(&mut rng);
        let (_, qdd) = joint_torques(&m, &x, &u);
        assert!(rel_err(&mpc_dynamics(&m, &x, &u)[NQ..], &qdd) < 1e-12);
    }
}

fn eq14_inverts_forward_dynamics<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
    let mut rng = Rng::new(9);
    for _ in 0..200 {
        let (q, qd) = split::<N, NX>(&random_state(m, &mut rng));
        let qdd_j: [f64; NJ] = core::array::from_fn(|_| rng.range(-30.0, 30.0));
        let lambda: [f64; 4] = core::array::from_fn(|_| rng.range(-200.0, 200.0));
        let kin = forward_kinematics(m, &q);
        let vel = kinematics::forward_velocities(m, &kin, &qd);
        let (tau, qdd, _) = joint_torques_of(m, &kin, &vel, &qd, &qdd_j, &lambda);
        let qdd_fd = forward_dynamics(m, &q, &qd, &tau, &lambda).unwrap();
        assert!(rel_err(&qdd_fd, &qdd) < 1e-10, "{}", m.name);
        assert_eq!(qdd[NB..], qdd_j);
    }
}

#[test]
fn foot_kinematics_are_consistent_with_the_contact_jacobian() {
    for_every_leg_length!(foot_kinematics_are_consistent);
}

fn foot_kinematics_are_consistent<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
    let mut rng = Rng::new(13);
    for _ in 0..100 {
        let (q, qd) = split::<N, NX>(&random_state(m, &mut rng));
        let kin = forward_kinematics(m, &q);
        let jc = contact_jacobian(m, &kin);
        let vel = kinematics::forward_velocities(m, &kin, &qd);
        let h = 1e-6;
        let qp: [f64; N] = core::array::from_fn(|i| q[i] + h * qd[i]);
        let qm: [f64; N] = core::array::from_fn(|i| q[i] - h * qd[i]);
        let (kp, km) = (forward_kinematics(m, &qp), forward_kinematics(m, &qm));
        let jdqd = kinematics::contact_jacobian_dot_times_v(m, &kin, &qd);
        let (jp, jm) = (contact_jacobian(m, &kp), contact_jacobian(m, &km));
        for f in 0..2 {
            let v = kinematics::foot_velocity(m, &kin, &vel, f);
            let (pp, pm) = (kinematics::foot_position(&kp, f), kinematics::foot_position(&km, f));
            for c in 0..2 {
                let r = 2 * f + c;
                let jv: f64 = (0..N).map(|k| jc[r][k] * qd[k]).sum();
                assert!((jv - v[c]).abs() < 1e-12);
                assert!(((pp[c] - pm[c]) / (2.0 * h) - v[c]).abs() < 1e-7, "{}", m.name);
                let d_jv: f64 = (0..N).map(|k| (jp[r][k] - jm[r][k]) / (2.0 * h) * qd[k]).sum();
                assert!((d_jv - jdqd[r]).abs() < 1e-6 * (1.0 + d_jv.abs()), "{d_jv} vs {}", jdqd[r]);
            }
        }
        // Linear momentum: the x and z rows of D qd equal M v_com.
        let d = mass_matrix(m, &q);
        let (cp, cm) = (center_of_mass(m, &kp), center_of_mass(m, &km));
        for (row, c) in [(0usize, 0usize), (1, 1)] {
            let p: f64 = (0..N).map(|k| d[row][k] * qd[k]).sum();
            let vc = (cp[c] - cm[c]) / (2.0 * h);
            assert!((p - m.total_mass() * vc).abs() < 1e-6 * (1.0 + p.abs()));
        }
    }
}

#[test]
fn bias_forces_are_gravity_at_rest_and_base_invariant() {
    for_every_leg_length!(bias_forces_are_gravity_at_rest);
}

fn bias_forces_are_gravity_at_rest<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
    let pattern = [-0.2, 0.4, 0.3, 0.2, 0.1, -0.1, 0.25, 0.35];
    let q: [f64; N] = core::array::from_fn(|i| [0.3, 0.8, 0.1].get(i).copied().unwrap_or_else(|| pattern[i - NB]));
    let h = bias_forces(m, &q, &[0.0; N]);
    assert!((h[1] - m.total_mass() * m.gravity).abs() < 1e-10, "z row of h at rest is M g");
    assert!(h[0].abs() < 1e-12);
    let mut q2 = q;
    (q2[0], q2[1]) = (-5.0, 3.0);
    assert!(rel_err(&bias_forces(m, &q2, &[0.0; N]), &h) < 1e-14);
}

#[test]
fn relabelling_is_an_involution_and_reset_map_relabels() {
    for_every_leg_length!(relabelling_swaps_the_legs);
    let m = Model::amber3m();
    let mut rng = Rng::new(2);
    let x = random_state(&m, &mut rng);
    let r = reset_map(&m, &x, 1).unwrap();
    let (q, qd) = split::<NQ, NX>(&x);
    let imp = impact_map(&m, &q, &qd, 1).unwrap();
    assert_eq!(r[NQ + 3], imp.qd_plus[5]);
    assert_eq!(r[3], x[5]);
}

fn relabelling_swaps_the_legs<const N: usize, const NJ: usize, const NX: usize>(m: &Model) {
    let mut rng = Rng::new(2);
    let x: [f64; NX] = random_state(m, &mut rng);
    assert_eq!(relabel(&relabel(&x)), x);
    let y = relabel(&x);
    let n = m.joints_per_leg();
    for off in [0, N] {
        assert_eq!(y[off..off + NB], x[off..off + NB]);
        for j in 0..n {
            assert_eq!((y[off + NB + j], y[off + NB + n + j]), (x[off + NB + n + j], x[off + NB + j]));
        }
    }
}

#[test]
fn lumped_mass_model_keeps_mass_and_com_and_empties_the_legs() {
    let m = Model::amber3m();
    let qn = [0.0, 0.85, 0.0, -0.2, 0.4, 0.2, 0.4];
    let l = m.lumped_mass(&qn);
    assert!((l.total_mass() - m.total_mass()).abs() < 1e-12);
    assert_eq!(l.leg_mass(), 0.0);
    let (a, b) = (center_of_mass(&m, &forward_kinematics(&m, &qn)), center_of_mass(&l, &forward_kinematics(&l, &qn)));
    assert!(rel_err(&a, &b) < 1e-12);
    // Same whole-body rotational inertia about the COM at the nominal configuration: the pitch-pitch
    // entry of D about the base point agrees too.
    let (d1, d2) = (mass_matrix(&m, &qn), mass_matrix(&l, &qn));
    assert!((d1[2][2] - d2[2][2]).abs() < 1e-10);
    assert_ne!(m.identity(), l.identity());
}

#[test]
fn identity_hash_is_stable_and_sensitive() {
    let m = Model::amber3m();
    assert_eq!(m.identity(), Model::amber3m().identity());
    let mut m2 = m.clone();
    m2.links[2].mass += 1e-9;
    assert_ne!(m.identity().hash, m2.identity().hash);
    assert_eq!(m.identity().hash.len(), 16);
}
