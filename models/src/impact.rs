//! The impact map of eqs. 6-8 (plastic, no-slip impact of a point foot) and the leg relabelling
//! used by symmetric gaits.

use crate::model::{Model, NB, NQ, NX};
use crate::real::Real;

/// Result of an impact.
#[derive(Clone, Copy, Debug)]
pub struct Impact<T, const NQ: usize = 7> {
    /// Post-impact velocity qd^+ (eq. 8).
    pub qd_plus: [T; NQ],
    /// Impulse F at the impacting foot, world (x, z), N s (eq. 6).
    pub impulse: [T; 2],
}

/// Eqs. 6-8: foot `foot` strikes the ground at configuration `q` with velocity `qd_minus`; the other
/// foot leaves the ground. Solves `D (qd+ - qd-) = J^T F`, `J qd+ = 0` as one KKT system
/// ([`crate::contact::impact`] with that foot alone in contact).
/// `None` when the KKT matrix is singular (a degenerate configuration) or the data are not finite.
pub fn impact_map<T: Real, const NQ: usize>(
    model: &Model,
    q: &[T; NQ],
    qd_minus: &[T; NQ],
    foot: usize,
) -> Option<Impact<T, NQ>> {
    let contact = [foot == 0, foot == 1];
    let (qd_plus, f) = crate::contact::impact(model, q, qd_minus, contact)?;
    Some(Impact { qd_plus, impulse: [f[2 * foot], f[2 * foot + 1]] })
}

/// Leg relabelling for symmetric gaits: swap legs 0 and 1 (joints and their velocities) of a
/// state of any leg length (`NX = 2 NQ`); the base is unchanged.
pub fn relabel<T: Real, const NX: usize>(x: &[T; NX]) -> [T; NX] {
    let nq = NX / 2;
    let n = (nq - NB) / 2;
    let mut y = *x;
    for off in [0, nq] {
        for j in 0..n {
            y[off + NB + j] = x[off + NB + n + j];
            y[off + NB + n + j] = x[off + NB + j];
        }
    }
    y
}

/// The reset map of a symmetric gait: impact of `foot` then relabelling, on the full state.
pub fn reset_map<T: Real>(model: &Model, x: &[T; NX], foot: usize) -> Option<[T; NX]> {
    let q: [T; NQ] = core::array::from_fn(|i| x[i]);
    let qd: [T; NQ] = core::array::from_fn(|i| x[NQ + i]);
    let imp = impact_map(model, &q, &qd, foot)?;
    let mut y = [T::zero(); NX];
    y[..NQ].copy_from_slice(&q);
    y[NQ..].copy_from_slice(&imp.qd_plus);
    Some(relabel(&y))
}
