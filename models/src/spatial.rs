//! Planar spatial algebra (Featherstone, Ch. 2, restricted to the sagittal plane).
//!
//! Motion vectors are `(omega, v_x, v_z)`, force vectors `(n, f_x, f_z)`, both expressed in
//! world-aligned axes about one reference point O. This crate takes O to be the point of space where
//! the base (hip axis) is at the instant considered, which makes every dynamic quantity independent
//! of the base position. Rotations are about +y: a positive angle turns +z towards +x.

use crate::real::Real;

/// A planar motion vector `(omega, v_x, v_z)`.
pub type Motion<T> = [T; 3];
/// A planar force vector `(n, f_x, f_z)`.
pub type Force<T> = [T; 3];

/// Rotate a link-frame vector `l` into world axes, given `(sin, cos)` of the link's pitch.
#[inline(always)]
pub fn rotate<T: Real>(sc: (T, T), l: [f64; 2]) -> [T; 2] {
    let (s, c) = sc;
    [c * l[0] + s * l[1], c * l[1] - s * l[0]]
}

/// Velocity of the body-fixed point at `r` (relative to O) of a body moving with `v`.
#[inline(always)]
pub fn point_velocity<T: Real>(v: &Motion<T>, r: &[T; 2]) -> [T; 2] {
    [v[1] + v[0] * r[1], v[2] - v[0] * r[0]]
}

/// Classical acceleration of the body-fixed point at `r` of a body with spatial velocity `v` and
/// spatial acceleration `a`, the point moving with velocity `pv`.
#[inline(always)]
pub fn point_acceleration<T: Real>(v: &Motion<T>, a: &Motion<T>, r: &[T; 2], pv: &[T; 2]) -> [T; 2] {
    [a[1] + a[0] * r[1] + v[0] * pv[1], a[2] - a[0] * r[0] - v[0] * pv[0]]
}

/// Motion cross product `v x m`.
#[inline(always)]
pub fn cross_motion<T: Real>(v: &Motion<T>, m: &Motion<T>) -> Motion<T> {
    [T::zero(), v[0] * m[2] - m[0] * v[2], m[0] * v[1] - v[0] * m[1]]
}

/// Force cross product `v x* f`.
#[inline(always)]
pub fn cross_force<T: Real>(v: &Motion<T>, f: &Force<T>) -> Force<T> {
    [v[2] * f[1] - v[1] * f[2], v[0] * f[2], -(v[0] * f[1])]
}

/// Inner product of a motion and a force vector (power).
#[inline(always)]
pub fn dot<T: Real>(m: &Motion<T>, f: &Force<T>) -> T {
    m[0] * f[0] + m[1] * f[1] + m[2] * f[2]
}

/// The spatial inertia of a rigid body about O: mass `m`, COM at `c` (relative to O), rotational
/// inertia `i` about the COM. Stored as its three independent entries plus mass, as
/// `[[i + m |c|^2, m c_z, -m c_x], [m c_z, m, 0], [-m c_x, 0, m]]`.
#[derive(Clone, Copy, Debug)]
pub struct Inertia<T> {
    /// Rotational inertia about O.
    pub i_o: T,
    /// First moment `m c_z`.
    pub mcz: T,
    /// First moment `m c_x`.
    pub mcx: T,
    /// Mass.
    pub m: T,
}

impl<T: Real> Inertia<T> {
    /// A body of mass `m` and COM inertia `i` whose COM is at `c`.
    #[inline(always)]
    pub fn new(m: f64, i: f64, c: &[T; 2]) -> Self {
        let mcx = c[0] * m;
        let mcz = c[1] * m;
        Inertia { i_o: (c[0] * mcx + c[1] * mcz) + i, mcz, mcx, m: T::cst(m) }
    }

    /// Zero inertia.
    #[inline(always)]
    pub fn zero() -> Self {
        Inertia { i_o: T::zero(), mcz: T::zero(), mcx: T::zero(), m: T::zero() }
    }

    /// Inertia times motion: the momentum (or inertial force) `I v`.
    #[inline(always)]
    pub fn apply(&self, v: &Motion<T>) -> Force<T> {
        [
            self.i_o * v[0] + self.mcz * v[1] - self.mcx * v[2],
            self.mcz * v[0] + self.m * v[1],
            self.m * v[2] - self.mcx * v[0],
        ]
    }

    /// Sum of two inertias (both about O).
    #[inline(always)]
    pub fn add(&self, o: &Self) -> Self {
        Inertia { i_o: self.i_o + o.i_o, mcz: self.mcz + o.mcz, mcx: self.mcx + o.mcx, m: self.m + o.m }
    }
}
