//! Gait synthesis for other leg lengths (issue 14): the exact derivatives of the NLP for one and
//! three joints per leg against finite differences, and a heron gait (three joints per leg)
//! synthesized from the default guess against every constraint, its periodicity through the
//! impact map, and its HZD Poincare stability; its library record written and read back.

use std::ops::ControlFlow;
use std::path::PathBuf;

use gait_synth::collocation::{GaitOptions, Scheme};
use gait_synth::constraints::{theta, STANCE, SWING};
use gait_synth::initial_guess::default_guess;
use gait_synth::ipopt::{check_derivatives, DerivativeCheckOptions};
use gait_synth::library::{default_settings, solve_gait};
use gait_synth::nlp::GaitNlp;
use gait_synth::poincare::{analyse_gait, Controller, HybridSystem};
use models::gait::{GaitError, GaitLibrary};
use models::impact::{impact_map, relabel};
use models::kinematics::forward_kinematics;
use models::{bezier, Model, NB};

fn robot(name: &str) -> Model {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../models/tests/{name}.urdf"));
    Model::from_urdf_file(p).expect("test robot")
}

fn check_derivatives_of(model: &Model, opts: &GaitOptions) {
    let x0 = default_guess(model, opts);
    let mut nlp = GaitNlp::new(model, opts, x0.clone());
    let mut x = x0;
    for (i, v) in x.iter_mut().enumerate() {
        *v += 1e-3 * ((i * 7919 % 13) as f64 - 6.0);
    }
    let rep = check_derivatives(&mut nlp, &x, &DerivativeCheckOptions::default()).unwrap();
    let name = &model.name;
    assert!(rep.gradient.max_rel_error < 1e-6, "{name}: gradient {:?}", rep.gradient);
    assert!(rep.jacobian.max_rel_error < 1e-6, "{name}: jacobian {:?}", rep.jacobian);
    let h = rep.hessian.expect("the NLP has an exact Hessian");
    assert!(h.max_rel_error < 1e-5, "{name}: hessian {h:?}");
}

#[test]
fn derivatives_match_finite_differences_for_one_and_three_joints_per_leg() {
    for name in ["heron", "compass"] {
        let model = robot(name);
        let mut o = GaitOptions::new(0.5);
        o.intervals = 3;
        check_derivatives_of(&model, &o);
        let mut o = GaitOptions::new(0.7);
        o.intervals = 4;
        o.degree = 4;
        o.scheme = Scheme::Trapezoidal;
        o.cost = gait_synth::collocation::Cost::CostOfTransport;
        check_derivatives_of(&model, &o);
    }
}

/// Three joints per leg: 9 coordinates, 6 joints.
const N: usize = 9;
const NJ: usize = N - NB;

#[test]
fn heron_gait_is_periodic_within_its_limits_and_stable() {
    let model = robot("heron");
    assert_eq!((model.nq(), model.nj()), (N, NJ));
    let mut opts = GaitOptions::new(0.5);
    opts.max_step_duration = Some(0.5);
    let sol = solve_gait(&model, &opts, None, &default_settings(), |_| ControlFlow::Continue(())).expect("converges");
    assert!(sol.status.is_success(), "{:?}", sol.status);
    assert!(sol.max_violation < 1e-6, "violation {}", sol.max_violation);
    let l = sol.layout;
    assert_eq!((l.nq, l.nj()), (N, NJ));
    let last = l.points - 1;
    let g = sol.to_gait(&model);
    assert_eq!(g.alpha.len(), NJ);
    assert_eq!(g.samples.x[0].len(), 2 * N);
    assert!((g.step_length / g.step_duration - 0.5).abs() < 1e-6);
    assert!(g.step_duration <= 0.5 + 1e-12);

    // Periodicity through the impact map and relabelling (x shifted back by a step).
    let (qn, qdn) = (sol.q_of::<N>(last), sol.qd_of::<N>(last));
    let kin_n = forward_kinematics(&model, &qn);
    assert!((kin_n.feet[SWING][1] + qn[1]).abs() < 1e-6, "touchdown on the ground");
    let imp = impact_map(&model, &qn, &qdn, SWING).expect("regular impact");
    let mut xn = [0.0; 2 * N];
    xn[..N].copy_from_slice(&qn);
    xn[N..].copy_from_slice(&imp.qd_plus);
    let mut next = relabel(&xn);
    next[0] -= g.step_length;
    let x0 = g.samples.x[0];
    for i in 0..2 * N {
        assert!((next[i] - x0[i]).abs() < 1e-6, "periodicity {i}: {} vs {}", next[i], x0[i]);
    }
    assert!(imp.impulse[1] > 0.0 && imp.impulse[0].abs() <= opts.mu * imp.impulse[1] + 1e-9);

    // Joint, rate and torque limits, the stance foot pinned, friction, clearance, the virtual
    // constraints at the knots.
    for k in 0..l.points {
        let (q, qd) = (sol.q_of::<N>(k), sol.qd_of::<N>(k));
        let tau = sol.tau_slice(k);
        let kin = forward_kinematics(&model, &q);
        assert!((kin.feet[STANCE][0] + q[0]).abs() < 1e-4 && (kin.feet[STANCE][1] + q[1]).abs() < 1e-4);
        let lam = sol.lambda(k);
        assert!(lam[1] >= opts.normal_force_margin - 1e-6 && lam[0].abs() <= opts.mu * lam[1] + 1e-6);
        for (j, joint) in model.joints.iter().enumerate() {
            assert!(tau[j].abs() <= joint.torque_limit + 1e-6, "point {k} joint {j}: torque {}", tau[j]);
            assert!(q[NB + j] >= joint.lower - 1e-6 && q[NB + j] <= joint.upper + 1e-6, "point {k} joint {j}");
            assert!(qd[NB + j].abs() <= joint.velocity_limit + 1e-6, "point {k} joint {j}: rate");
        }
        assert!(q[2] >= opts.pitch_bounds.0 - 1e-6 && q[2] <= opts.pitch_bounds.1 + 1e-6);
        if k > 0 && k < last {
            assert!(kin.feet[SWING][1] + q[1] >= -1e-6, "swing foot below ground at {k}");
        }
        if k == l.mid() {
            assert!(kin.feet[SWING][1] + q[1] >= opts.clearance - 1e-6);
        }
        if k % 2 == 0 {
            let s = g.phase.normalise(theta(&model, &q));
            for j in 0..NJ {
                assert!((q[NB + j] - bezier::value(&g.alpha[j], s)).abs() < 1e-6, "virtual constraint {j} at {k}");
            }
        }
    }
    assert!(g.peak_torque <= g.torque_limit);

    // HZD Poincare stability, and the closed loop walks back to its fixed point.
    let st = analyse_gait(&model, &g).expect("Poincare analysis");
    assert!(st.hzd.stable && st.hzd.max_abs_eigenvalue < 1.0, "{:?}", st.hzd.eigenvalues);
    assert_eq!(st.hzd.eigenvalues.len(), 2 * (N - 2));
    assert!((st.zero_dynamics_eigenvalue - st.hzd.max_abs_eigenvalue).abs() < 2e-3);
    assert!(st.hzd.residual < 1e-7);
    let sys = HybridSystem::<N, NJ, { 2 * N }, { N + 2 }>::of(&model, &g, Controller::HZD);
    let steps = sys.walk(&st.hzd.fixed_point.to_array(), 5).expect("walks");
    assert!((steps.last().unwrap().step_length - g.step_length).abs() < 1e-3);

    // The library record: written and read back for the heron, refused for another robot.
    let mut g = g;
    g.stability = Some(st);
    let mut lib = GaitLibrary::new(&model, "test");
    lib.gaits.push(g);
    let text = lib.to_json_string(&model).expect("valid library");
    assert_eq!(GaitLibrary::from_json_str(&text, &model).expect("reads back"), lib);
    let amber = Model::amber3m();
    assert!(matches!(GaitLibrary::from_json_str(&text, &amber), Err(GaitError::ModelMismatch { .. })));
    assert!(matches!(analyse_gait(&amber, &lib.gaits[0]), Err(gait_synth::poincare::SimError::WrongJoints { .. })));
    // A state row of the wrong length is not of the schema.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["gaits"][0]["samples"]["x"][2].as_array_mut().unwrap().pop();
    assert!(matches!(GaitLibrary::from_json_str(&v.to_string(), &model), Err(GaitError::Parse { .. })));
}
