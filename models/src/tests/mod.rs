//! Unit tests of the models crate: derivatives against an independent AD (num-dual) and finite
//! differences, physics sanity, and the loader's validation.

mod derivatives;
mod loader;
mod oracle;
mod physics;

/// Norm-wise relative error of `a` against the reference `b`: max|a - b| / max(1, max|b|).
pub fn rel_err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
}
