//! Unit tests of the models crate: derivatives against an independent AD (num-dual) and finite
//! differences, physics sanity, and the loader's validation.

mod derivatives;
mod legs;
mod loader;
mod oracle;
mod physics;

/// Norm-wise relative error of `a` against the reference `b`: max|a - b| / max(1, max|b|).
pub fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}

/// The test robot with three joints per leg (`models/tests/heron.urdf`).
pub fn heron() -> crate::Model {
    crate::Model::from_urdf_str(include_str!("../../tests/heron.urdf")).expect("heron.urdf is valid")
}

/// The test robot with one joint per leg (`models/tests/compass.urdf`).
pub fn compass() -> crate::Model {
    crate::Model::from_urdf_str(include_str!("../../tests/compass.urdf")).expect("compass.urdf is valid")
}

/// Run the generic check `$check::<NQ, NJ, NX>` on a robot of every leg length the tests have:
/// AMBER-3M (two joints per leg), the heron (three) and the compass (one).
macro_rules! for_every_leg_length {
    ($check:ident) => {
        $check::<7, 4, 14>(&crate::Model::amber3m());
        $check::<9, 6, 18>(&crate::tests::heron());
        $check::<5, 2, 10>(&crate::tests::compass());
    };
}
pub(crate) use for_every_leg_length;
