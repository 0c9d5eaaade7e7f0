//! Test robots of other sizes than AMBER-3M's, for the unit tests of the generic modules.

use models::Model;

/// The heron's sizes: three joints per leg (hip, knee, ankle).
pub const HERON_NQ: usize = 9;
/// See [`HERON_NQ`].
pub const HERON_NJ: usize = 6;
/// See [`HERON_NQ`].
pub const HERON_NX: usize = 18;

/// `models/tests/heron.urdf`.
pub fn heron() -> Model {
    Model::from_urdf_str(include_str!("../../models/tests/heron.urdf")).expect("heron.urdf is valid")
}
