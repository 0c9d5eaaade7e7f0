//! The gait library format against the shipped `gaits/amber3m.json`: round trip, every loader
//! rejection, reference reconstruction at the collocation times and across steps, speed lookup
//! and blending.

use std::path::PathBuf;

use models::gait::{GaitError, GaitLibrary, FORMAT};
use models::impact::impact_map;
use models::{Model, NB, NQ, NX};

fn shipped() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../gaits/amber3m.json")
}

fn load() -> (Model, GaitLibrary) {
    let model = Model::amber3m();
    let lib = GaitLibrary::load(shipped(), &model).expect("the shipped library loads");
    (model, lib)
}

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("amber-gait-test-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn shipped_library_covers_the_speeds_and_round_trips() {
    let (model, lib) = load();
    assert_eq!(lib.format, FORMAT);
    let speeds = lib.speeds();
    for v in [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0] {
        assert!(speeds.iter().any(|s| (s - v).abs() < 1e-9), "no gait at {v} m/s");
    }
    let dir = tmpdir("roundtrip");
    let p = dir.join("lib.json");
    lib.save(&p, &model).unwrap();
    let again = GaitLibrary::load(&p, &model).unwrap();
    assert_eq!(lib, again);
    // Atomic write: nothing but the file is left in the directory.
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn loader_rejects_format_version_model_dimensions_and_non_finite() {
    let (model, lib) = load();
    let text = lib.to_json_string(&model).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let check = |v: &serde_json::Value, m: &Model| GaitLibrary::from_json_str(&v.to_string(), m);

    let mut w = v.clone();
    w["format"] = "some-other-format".into();
    assert!(matches!(check(&w, &model), Err(GaitError::Format { found }) if found == "some-other-format"));

    let mut w = v.clone();
    w["version"] = 2.into();
    let e = check(&w, &model).unwrap_err();
    assert_eq!(e, GaitError::Version { found: 2 });
    assert!(e.to_string().contains("version 2"));

    // Another robot (other parameters): the hash differs.
    let other = model.with_torque_limit(50.0);
    let e = check(&v, &other).unwrap_err();
    assert!(matches!(e, GaitError::ModelMismatch { .. }), "{e}");
    assert!(e.to_string().contains("re-synthesize"));

    let mut w = v.clone();
    w["gaits"][0]["alpha"][2].as_array_mut().unwrap().pop();
    let e = check(&w, &model).unwrap_err();
    assert!(matches!(&e, GaitError::Dimension { path, .. } if path == "gaits[0].alpha[2]"), "{e}");

    let mut w = v.clone();
    w["gaits"][1]["samples"]["tau"].as_array_mut().unwrap().pop();
    let e = check(&w, &model).unwrap_err();
    assert!(matches!(&e, GaitError::Dimension { path, .. } if path == "gaits[1].samples.tau"), "{e}");

    // A state of 13 numbers is not a state.
    let mut w = v.clone();
    w["gaits"][0]["samples"]["x"][3].as_array_mut().unwrap().pop();
    assert!(matches!(check(&w, &model), Err(GaitError::Parse { .. })));

    // serde_json writes NaN / infinity as null.
    let mut w = v.clone();
    w["gaits"][0]["samples"]["x"][5][9] = serde_json::Value::Null;
    let e = check(&w, &model).unwrap_err();
    assert_eq!(e, GaitError::NonFinite { path: "library.gaits[0].samples.x[5][9]".into() });

    // Nothing non-finite is ever written.
    let mut bad = lib.clone();
    bad.gaits[0].step_length = f64::NAN;
    assert!(matches!(bad.save(std::env::temp_dir().join("never.json"), &model), Err(GaitError::NonFinite { .. })));
    assert!(!std::env::temp_dir().join("never.json").exists());

    assert!(matches!(GaitLibrary::from_json_str("{ not json", &model), Err(GaitError::Parse { .. })));
    assert!(matches!(GaitLibrary::load("/nonexistent/x.json", &model), Err(GaitError::Io { .. })));
    v["gaits"][0]["phase"]["definition"] = "time".into();
    assert!(matches!(check(&v, &model), Err(GaitError::Invalid { .. })));
}

#[test]
fn reference_reproduces_the_samples_and_is_continuous_across_steps() {
    let (model, lib) = load();
    for g in &lib.gaits {
        let n = g.samples.t.len();
        for k in 0..n {
            // The last sample belongs to the step's end: evaluate just before it.
            let t = if k == n - 1 { g.samples.t[k] * (1.0 - 1e-12) } else { g.samples.t[k] };
            let r = g.reference(&model, t);
            let knot = k % 2 == 0; // Hermite-Simpson: even points are knots
                                   // Knots: the Bezier outputs hold there (y = 0, dy/dt = 0), up to the stance-foot drift of
                                   // the collocation (the reference takes the phase from the base x); midpoints: the
                                   // joints of the samples follow the Hermite interpolant, the reference the Bezier.
            for i in 0..NX {
                let tol = match (knot, i < NQ) {
                    (true, true) => 1e-4,
                    (true, false) => 5e-4,
                    (false, true) => 2e-3,
                    (false, false) => 2e-2,
                };
                let e = (r.x[i] - g.samples.x[k][i]).abs();
                assert!(e < tol, "{} m/s sample {k} state {i}: {} vs {}", g.speed, r.x[i], g.samples.x[k][i]);
            }
            assert!((r.u[4..].iter().zip(&g.samples.lambda[k]).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)) < 1e-9);
            // The stance foot is at rest at the origin.
            assert!(r.feet_pos[0][0].abs() < 1e-4 && r.feet_pos[0][1].abs() < 1e-4, "{:?}", r.feet_pos[0]);
        }
        // Across the first three step boundaries: positions continuous (legs relabelled, x advanced
        // by a step), velocities jump by the impact map.
        let dt = 1e-9;
        for step in 1..=3 {
            let tb = step as f64 * g.step_duration;
            let (a, b) = (g.reference(&model, tb - dt), g.reference(&model, tb + dt));
            assert_eq!(a.stance_leg, 1 - b.stance_leg);
            assert_eq!(b.step, step as i64);
            for i in 0..NQ {
                assert!((a.x[i] - b.x[i]).abs() < 1e-4, "{} m/s step {step} q[{i}]: {} vs {}", g.speed, a.x[i], b.x[i]);
            }
            for f in 0..2 {
                for c in 0..2 {
                    assert!((a.feet_pos[f][c] - b.feet_pos[f][c]).abs() < 1e-4);
                }
            }
            let q: [f64; NQ] = core::array::from_fn(|i| a.x[i]);
            let qd: [f64; NQ] = core::array::from_fn(|i| a.x[NQ + i]);
            let imp = impact_map(&model, &q, &qd, a.stance_leg ^ 1).unwrap();
            for i in 0..NQ {
                assert!((imp.qd_plus[i] - b.x[NQ + i]).abs() < 1e-3, "{} m/s step {step} qd[{i}]", g.speed);
            }
            // The new stance foot is where the old swing foot landed, one step ahead.
            assert!((b.feet_pos[b.stance_leg][0] - step as f64 * g.step_length).abs() < 1e-4);
        }
        // Joint accelerations by the chain rule agree with differences of the joint rates.
        let t = 0.37 * g.step_duration;
        let h = 1e-6;
        let (m, p) = (g.reference(&model, t - h), g.reference(&model, t + h));
        let r = g.reference(&model, t);
        for j in 0..4 {
            let fd = (p.x[NQ + NB + j] - m.x[NQ + NB + j]) / (2.0 * h);
            assert!((fd - r.u[j]).abs() < 1e-3 * (1.0 + fd.abs()), "{} m/s qdd_{j}: {} vs {fd}", g.speed, r.u[j]);
        }
    }
}

#[test]
fn speed_lookup_and_blending() {
    let (_, lib) = load();
    let g = lib.gait_for_speed(0.5).unwrap();
    assert!((g.speed - 0.5).abs() < 1e-12 && g.stability.is_some());
    let b = lib.gait_for_speed(0.45).unwrap();
    let (lo, hi) = (lib.gait_for_speed(0.4).unwrap(), lib.gait_for_speed(0.5).unwrap());
    assert!((b.speed - 0.45).abs() < 1e-9);
    assert!((b.step_length - 0.5 * (lo.step_length + hi.step_length)).abs() < 1e-9);
    assert!(b.stability.is_none());
    assert!(b.validate("blend").is_ok());
    assert!(matches!(lib.gait_for_speed(1.7), Err(GaitError::NoGait { .. })));
}
