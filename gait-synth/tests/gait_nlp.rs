//! The gait NLP: exact derivatives against finite differences, a synthesized gait against every
//! constraint and its periodicity, an infeasible speed, and the Poincare analysis (each shipped
//! gait walks 30 steps from a perturbed fixed point back to it).

use std::ops::ControlFlow;
use std::path::PathBuf;

use gait_synth::collocation::{Cost, GaitOptions, Layout, Scheme};
use gait_synth::constraints::{theta, STANCE, SWING};
use gait_synth::initial_guess::default_guess;
use gait_synth::ipopt::{check_derivatives, DerivativeCheckOptions};
use gait_synth::library::{default_settings, solve_gait};
use gait_synth::nlp::GaitNlp;
use gait_synth::poincare::{Controller, HybridSystem};
use models::gait::GaitLibrary;
use models::impact::reset_map;
use models::kinematics::forward_kinematics;
use models::{bezier, Model, NB, NJ, NQ, NX};

fn check(opts: &GaitOptions) {
    let model = Model::amber3m();
    let x0 = default_guess(&model, opts);
    let mut nlp = GaitNlp::new(&model, opts, x0.clone());
    // Check away from the symmetric guess too.
    let mut x = x0;
    for (i, v) in x.iter_mut().enumerate() {
        *v += 1e-3 * ((i * 7919 % 13) as f64 - 6.0);
    }
    let rep = check_derivatives(&mut nlp, &x, &DerivativeCheckOptions::default()).unwrap();
    assert!(rep.gradient.max_rel_error < 1e-6, "gradient {:?}", rep.gradient);
    assert!(rep.jacobian.max_rel_error < 1e-6, "jacobian {:?}", rep.jacobian);
    let h = rep.hessian.expect("the NLP has an exact Hessian");
    assert!(h.max_rel_error < 1e-5, "hessian {h:?}");
}

#[test]
fn derivatives_match_finite_differences_hermite_simpson_squared_torque() {
    let mut o = GaitOptions::new(0.5);
    o.intervals = 3;
    check(&o);
}

#[test]
fn derivatives_match_finite_differences_trapezoidal_cost_of_transport() {
    let mut o = GaitOptions::new(0.7);
    o.intervals = 4;
    o.degree = 4;
    o.scheme = Scheme::Trapezoidal;
    o.cost = Cost::CostOfTransport;
    check(&o);
}

#[test]
fn synthesized_gait_satisfies_every_constraint_and_is_periodic() {
    let model = Model::amber3m();
    let mut opts = GaitOptions::new(0.6);
    opts.intervals = 10;
    let sol = solve_gait(&model, &opts, None, &default_settings(), |_| ControlFlow::Continue(())).expect("converges");
    assert!(sol.max_violation < 1e-6, "violation {}", sol.max_violation);
    let l: Layout = sol.layout;
    let last = l.points - 1;
    let g = sol.to_gait(&model);
    // Speed, touchdown, clearance.
    assert!((g.step_length / g.step_duration - 0.6).abs() < 1e-6);
    let kin_n = forward_kinematics(&model, &sol.q(last));
    assert!((kin_n.feet[SWING][1] + sol.q(last)[1]).abs() < 1e-6);
    let mid = sol.q(l.mid());
    assert!(forward_kinematics(&model, &mid).feet[SWING][1] + mid[1] >= opts.clearance - 1e-6);
    // Periodicity through impact + relabelling (x shifted by a step).
    let mut xn = [0.0; NX];
    xn[..NQ].copy_from_slice(&sol.q(last));
    xn[NQ..].copy_from_slice(&sol.qd(last));
    let mut next = reset_map(&model, &xn, SWING).unwrap();
    next[0] -= g.step_length;
    let x0 = g.samples.x[0];
    for i in 0..NX {
        assert!((next[i] - x0[i]).abs() < 1e-6, "periodicity {i}: {} vs {}", next[i], x0[i]);
    }
    let limits = model.torque_limits::<NJ>();
    for k in 0..l.points {
        let q = sol.q(k);
        let kin = forward_kinematics(&model, &q);
        // Stance foot pinned at the origin.
        assert!((kin.feet[STANCE][0] + q[0]).abs() < 1e-4 && (kin.feet[STANCE][1] + q[1]).abs() < 1e-4);
        // Friction cone with the normal-force margin, torque and joint limits, pitch bounds.
        let lam = sol.lambda(k);
        assert!(lam[1] >= opts.normal_force_margin - 1e-6 && lam[0].abs() <= opts.mu * lam[1] + 1e-6);
        for j in 0..NJ {
            assert!(sol.tau(k)[j].abs() <= limits[j] + 1e-6);
            assert!(q[NB + j] >= model.joints[j].lower - 1e-6 && q[NB + j] <= model.joints[j].upper + 1e-6);
            assert!(sol.qd(k)[NB + j].abs() <= model.joints[j].velocity_limit + 1e-6);
        }
        assert!(q[2] >= opts.pitch_bounds.0 - 1e-6 && q[2] <= opts.pitch_bounds.1 + 1e-6);
        if k > 0 && k < last {
            assert!(kin.feet[SWING][1] + q[1] >= -1e-6, "swing foot below ground at {k}");
        }
        // Virtual constraints at the knots.
        if k % 2 == 0 {
            let s = g.phase.normalise(theta(&model, &q));
            for j in 0..NJ {
                assert!((q[NB + j] - bezier::value(&g.alpha[j], s)).abs() < 1e-6);
            }
        }
    }
    // The impact impulse is inside the friction cone; the trailing foot lifts off.
    assert!(g.impact_impulse[1] > 0.0 && g.impact_impulse[0].abs() <= opts.mu * g.impact_impulse[1] + 1e-9);
    assert!(g.peak_torque <= g.torque_limit);
}

#[test]
fn infeasible_speed_is_reported_with_ipopts_status() {
    let model = Model::amber3m();
    let mut opts = GaitOptions::new(3.0);
    opts.intervals = 6;
    let mut settings = default_settings();
    settings.max_iter = 150;
    let e = solve_gait(&model, &opts, None, &settings, |_| ControlFlow::Continue(())).unwrap_err();
    let status = e.status.expect("Ipopt ran");
    assert!(!status.is_success());
    assert!(e.message.contains(status.ipopt_name()), "{}", e.message);
    let f = e.to_failure();
    assert_eq!(f.status, status.ipopt_name());
}

#[test]
fn options_that_cannot_work_are_rejected_before_ipopt_runs() {
    let model = Model::amber3m();
    type Spoil = fn(&mut GaitOptions);
    let bad: [(&str, Spoil); 7] = [
        ("degree", |o| o.degree = 1),
        ("degree", |o| o.degree = 10),
        ("intervals", |o| o.intervals = 1),
        ("intervals", |o| {
            o.scheme = Scheme::Trapezoidal;
            o.intervals = 3;
            o.degree = 9
        }),
        ("clearance", |o| o.clearance = f64::NAN),
        ("torque limit", |o| o.torque_limit = Some(-1.0)),
        ("pitch bounds", |o| o.pitch_bounds = (0.2, -0.2)),
    ];
    for (what, spoil) in bad {
        let mut opts = GaitOptions::new(0.5);
        spoil(&mut opts);
        let e = solve_gait(&model, &opts, None, &default_settings(), |_| ControlFlow::Continue(())).unwrap_err();
        assert!(e.status.is_none() && e.iterations == 0, "{what}: {e}");
        assert!(e.message.contains(what), "{what}: {}", e.message);
    }
    assert_eq!(GaitOptions::new(0.5).validate(), Ok(()));
}

fn shipped() -> (Model, GaitLibrary) {
    let model = Model::amber3m();
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../gaits/amber3m.json");
    let lib = GaitLibrary::load(p, &model).expect("shipped library");
    (model, lib)
}

#[test]
fn every_shipped_gait_is_stable_and_walks_30_steps_back_to_its_fixed_point() {
    let (model, lib) = shipped();
    assert!(lib.failures.is_empty(), "{:?}", lib.failures);
    for g in &lib.gaits {
        let st = g.stability.as_ref().expect("analysed");
        assert!(st.hzd.stable && st.hzd.max_abs_eigenvalue < 1.0);
        // The zero dynamics carry the dominant eigenvalue of the HZD closed loop.
        assert!((st.zero_dynamics_eigenvalue - st.hzd.max_abs_eigenvalue).abs() < 2e-3, "{} m/s", g.speed);
        let sys = HybridSystem::new(&model, g, Controller::HZD);
        let r_star = HybridSystem::coords_of(&st.hzd.fixed_point);
        // Perturb every rate by 2 % of the largest and the stance hip by 2 mrad.
        let scale = r_star[5..].iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut r0 = r_star;
        for (i, v) in r0[5..].iter_mut().enumerate() {
            *v += 0.02 * scale * if i % 2 == 0 { 1.0 } else { -0.5 };
        }
        r0[1] += 0.002;
        let err = |r: &[f64; 10]| r.iter().zip(&r_star).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        let steps = sys.walk(&sys.state_of(&r0), 30).unwrap_or_else(|e| panic!("{} m/s: {e}", g.speed));
        // After the first step the state is back on the zero dynamics (the transverse eigenvalues
        // are ~0); from there the error decays with the dominant eigenvalue.
        let e1 = err(&HybridSystem::coords_of(&steps[0].x_minus));
        let e30 = err(&HybridSystem::coords_of(&steps.last().unwrap().x_minus));
        let bound = 2.0 * st.hzd.max_abs_eigenvalue.powi(29) * e1 + 1e-9;
        assert!(e30 < bound && e30 < 0.3 * e1, "{} m/s: error {e1:.2e} -> {e30:.2e} after 30 steps", g.speed);
        // Step lengths return to the gait's.
        assert!((steps.last().unwrap().step_length - g.step_length).abs() < 1e-3);
    }
}
