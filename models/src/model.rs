//! The immutable robot model: a planar floating-base tree of a torso and two legs of `n` links
//! each (any `n >= 1`: hip, knee, ... joints), with point feet.
//!
//! Generalized coordinates (eq. 1, planar): `q = (x, z, pitch, q_leg0[0..n], q_leg1[0..n])`, the
//! base being the torso frame at the hip axis, so `d = 3 + 2 n`; the state is `x = (q, qdot)`
//! (eq. 4) in R^2d and the MPC input `u = (qdd_j, lambda_0, lambda_1)` (eq. 15) in R^(2n + 4), with
//! `lambda_i = (f_x, f_z)` the world-frame contact force at foot `i`. Legs are numbered 0 and 1 in
//! the order the description file lists them (for `amber3m.urdf`: 0 = left, 1 = right).
//!
//! The rigid-body algorithms of this crate are generic over the coordinate count (`const NQ`, the
//! length of the `q` arrays they are given; the model's own count must match, checked in debug
//! builds and by [`Model::require_nq`] where a model enters a fixed-size layer). The constants
//! below are the two-joint-per-leg class (AMBER-3M, RABBIT: `n = 2`) that the MPC and the driver
//! are still built for.

use std::f64::consts::TAU;

use serde::Serialize;

use crate::urdf::ModelError;

/// Number of generalized coordinates d (eq. 1) of a robot with two joints per leg.
pub const NQ: usize = 7;
/// Number of base coordinates (x, z, pitch).
pub const NB: usize = 3;
/// Number of actuated joints (two per leg).
pub const NJ: usize = 4;
/// State dimension (eq. 4).
pub const NX: usize = 2 * NQ;
/// Number of feet.
pub const NFEET: usize = 2;
/// Contact-force dimension (2-D force per point foot).
pub const NLAMBDA: usize = 2 * NFEET;
/// MPC input dimension (eq. 15).
pub const NU: usize = NJ + NLAMBDA;
/// Number of rigid links with two joints per leg (torso, 2 thighs, 2 shins).
pub const NLINKS: usize = 5;
/// Joints per leg the loader accepts (1: a compass biped; 2: hip and knee; 3: with an ankle; 4).
pub const MAX_JOINTS_PER_LEG: usize = 4;
/// The largest coordinate count, with [`MAX_JOINTS_PER_LEG`].
pub const MAX_NQ: usize = NB + NFEET * MAX_JOINTS_PER_LEG;
/// Evaluate `$body` with the constant `$n` set to `$nq`, a model's coordinate count, for every
/// count the loader accepts (1 to [`MAX_JOINTS_PER_LEG`] joints per leg): the one place where a
/// model's run-time size becomes the compile-time size of the generic algorithms.
///
/// ```
/// let model = models::Model::amber3m();
/// let d00 = models::with_nq!(model.nq(), N => models::dynamics::mass_matrix(&model, &[0.0; N])[0][0]);
/// assert!((d00 - model.total_mass()).abs() < 1e-12);
/// ```
#[macro_export]
macro_rules! with_nq {
    ($nq:expr, $n:ident => $body:expr) => {
        match $nq {
            5 => {
                const $n: usize = 5;
                $body
            }
            7 => {
                const $n: usize = 7;
                $body
            }
            9 => {
                const $n: usize = 9;
                $body
            }
            11 => {
                const $n: usize = 11;
                $body
            }
            other => unreachable!("a model of {other} coordinates (the loader makes 5, 7, 9 or 11)"),
        }
    };
}

/// Standard gravity, m/s^2.
pub const GRAVITY: f64 = 9.81;

/// Index of the base x coordinate in `q`.
pub const IX: usize = 0;
/// Index of the base z coordinate in `q`.
pub const IZ: usize = 1;
/// Index of the torso pitch in `q`.
pub const IPITCH: usize = 2;

/// One rigid link. Positions are in the parent's frame, 2-D in the sagittal plane as `(x, z)`.
#[derive(Clone, Debug, Serialize)]
pub struct Link {
    /// Link name in the description file.
    pub name: String,
    /// Parent link index (`None` for the torso, which carries the floating base).
    pub parent: Option<usize>,
    /// Position of this link's joint in the parent frame.
    pub joint_origin: [f64; 2],
    /// Fixed pitch of the joint frame relative to the parent frame (rad).
    pub joint_pitch: f64,
    /// +1 when the joint turns about +y, -1 about -y.
    pub axis_sign: f64,
    /// Mass, kg.
    pub mass: f64,
    /// Centre of mass in the link frame.
    pub com: [f64; 2],
    /// Moment of inertia about the pitch axis through the COM, kg m^2.
    pub inertia: f64,
}

/// One actuated revolute joint.
#[derive(Clone, Debug, Serialize)]
pub struct Joint {
    /// Joint name in the description file.
    pub name: String,
    /// Lower position limit, rad.
    pub lower: f64,
    /// Upper position limit, rad.
    pub upper: f64,
    /// Speed limit, rad/s.
    pub velocity_limit: f64,
    /// Torque limit, N m (symmetric).
    pub torque_limit: f64,
    /// Gear ratio N of the transmission.
    pub gear_ratio: f64,
    /// Rotor inertia on the motor side, kg m^2.
    pub rotor_inertia: f64,
}

impl Joint {
    /// Joint-side reflected rotor inertia N^2 I_rotor, kg m^2.
    pub fn reflected_inertia(&self) -> f64 {
        self.gear_ratio * self.gear_ratio * self.rotor_inertia
    }
}

/// A point foot: a frame fixed in a shin.
#[derive(Clone, Debug, Serialize)]
pub struct Foot {
    /// Frame name in the description file.
    pub name: String,
    /// Link the foot is fixed to.
    pub link: usize,
    /// Foot position in that link's frame.
    pub offset: [f64; 2],
}

/// The immutable robot model. Link `i >= 1` is moved by joint `i - 1`, i.e. coordinate `NB + i - 1`.
///
/// Links: 0 torso, then leg 0's `n` links from the hip down (`1..=n`), then leg 1's
/// (`n + 1..=2 n`); each link's parent is the one above it in its leg, the first's the torso.
/// With two joints per leg: 0 torso, 1 thigh 0, 2 shin 0, 3 thigh 1, 4 shin 1.
#[derive(Clone, Debug, Serialize)]
pub struct Model {
    /// Robot name.
    pub name: String,
    /// Links in the fixed order above (`1 + 2 n`).
    pub links: Vec<Link>,
    /// Actuated joints, ordered as in `q` (leg 0 from the hip down, then leg 1; `2 n`).
    pub joints: Vec<Joint>,
    /// Feet 0 and 1.
    pub feet: [Foot; NFEET],
    /// Gravity, m/s^2 (acts along -z).
    pub gravity: f64,
    /// Whether the reflected rotor inertia is added to the mass matrix (switchable: the MPC and the
    /// simulator must agree).
    pub rotor_inertia_enabled: bool,
}

/// The model's identity: gait files and logs carry it so that data cannot be used with another
/// robot silently.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct ModelIdentity {
    /// Robot name.
    pub name: String,
    /// FNV-1a 64-bit hash of every physical parameter, as 16 hex digits.
    pub hash: String,
}

impl Model {
    /// Number of generalized coordinates d = 3 + 2 n (eq. 1).
    #[inline(always)]
    pub fn nq(&self) -> usize {
        NB + self.joints.len()
    }

    /// Number of actuated joints 2 n.
    #[inline(always)]
    pub fn nj(&self) -> usize {
        self.joints.len()
    }

    /// Joints (and links) per leg, n.
    #[inline(always)]
    pub fn joints_per_leg(&self) -> usize {
        self.joints.len() / NFEET
    }

    /// The links of leg `leg`, from the hip down (the last carries the foot).
    pub fn leg_links(&self, leg: usize) -> core::ops::Range<usize> {
        let n = self.joints_per_leg();
        1 + leg * n..1 + (leg + 1) * n
    }

    /// The links as an array of `NL` (checked once), for code built for one leg length: a
    /// loop over it has a length known at compile time, as over `Kinematics`' arrays.
    #[inline(always)]
    pub fn link_array<const NL: usize>(&self) -> &[Link; NL] {
        self.links.as_slice().try_into().expect("the model's link count is the code's")
    }

    /// Refuse a model whose coordinate count is not `nq` (where a model enters code built for one
    /// leg length), naming what the code supports.
    pub fn require_nq(&self, nq: usize, what: &str) -> Result<(), ModelError> {
        if self.nq() == nq {
            return Ok(());
        }
        Err(ModelError::Unsupported {
            reason: format!(
                "{what} supports {} joints per leg; robot '{}' has {} ({} coordinates)",
                (nq - NB) / NFEET,
                self.name,
                self.joints_per_leg(),
                self.nq()
            ),
        })
    }

    /// Check every parameter against a physical range for a robot of this kind (a leg of
    /// metres, links of kilograms): masses in (0, 1000] kg, inertias in (0, 100] kg m^2,
    /// offsets within 10 m, joint ranges within +-2 pi rad, speed limits in (0, 1000] rad/s,
    /// torque limits in (0, 10^4] N m, gears in (0, 1000], rotor inertias in [0, 1] kg m^2 and
    /// reflected (gear^2 rotor) in [0, 100] kg m^2, gravity in (0, 100] m/s^2. Outside them
    /// the dynamics overflow or lose every digit, so such a model is refused, naming the
    /// parameter and its range.
    pub fn check_physical(&self) -> Result<(), ModelError> {
        let within = |parameter: String, v: f64, lo: f64, hi: f64, open_lo: bool| {
            let ok = v.is_finite() && v <= hi && if open_lo { v > lo } else { v >= lo };
            if ok {
                Ok(())
            } else {
                Err(ModelError::OutOfRange { parameter, value: v, lo, hi })
            }
        };
        for l in &self.links {
            let n = &l.name;
            within(format!("link '{n}' mass (kg)"), l.mass, 0.0, 1000.0, true)?;
            within(format!("link '{n}' inertia iyy (kg m^2)"), l.inertia, 0.0, 100.0, true)?;
            for (what, v) in [("joint origin", l.joint_origin), ("centre of mass", l.com)] {
                for (axis, x) in ["x", "z"].iter().zip(v) {
                    within(format!("link '{n}' {what} {axis} (m)"), x, -10.0, 10.0, false)?;
                }
            }
            within(format!("link '{n}' joint pitch (rad)"), l.joint_pitch, -TAU, TAU, false)?;
        }
        for f in &self.feet {
            for (axis, x) in ["x", "z"].iter().zip(f.offset) {
                within(format!("foot '{}' offset {axis} (m)", f.name), x, -10.0, 10.0, false)?;
            }
        }
        for j in &self.joints {
            let n = &j.name;
            within(format!("joint '{n}' lower limit (rad)"), j.lower, -TAU, TAU, false)?;
            within(format!("joint '{n}' upper limit (rad)"), j.upper, -TAU, TAU, false)?;
            within(format!("joint '{n}' velocity limit (rad/s)"), j.velocity_limit, 0.0, 1000.0, true)?;
            within(format!("joint '{n}' torque limit (N m)"), j.torque_limit, 0.0, 1e4, true)?;
            within(format!("joint '{n}' gear ratio"), j.gear_ratio, 0.0, 1000.0, true)?;
            within(format!("joint '{n}' rotor inertia (kg m^2)"), j.rotor_inertia, 0.0, 1.0, false)?;
            let reflected = j.gear_ratio * j.gear_ratio * j.rotor_inertia;
            within(format!("joint '{n}' reflected rotor inertia (kg m^2)"), reflected, 0.0, 100.0, false)?;
        }
        within("gravity (m/s^2)".into(), self.gravity, 0.0, 100.0, true)
    }

    /// Total mass, kg.
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }

    /// Mass of both legs, kg.
    pub fn leg_mass(&self) -> f64 {
        self.links[1..].iter().map(|l| l.mass).sum()
    }

    /// Reflected rotor inertia of joint `j` as it enters the mass matrix (0 when switched off).
    pub fn armature(&self, j: usize) -> f64 {
        if self.rotor_inertia_enabled {
            self.joints[j].reflected_inertia()
        } else {
            0.0
        }
    }

    /// The same model with the reflected rotor inertia switched on or off.
    pub fn with_rotor_inertia(&self, enabled: bool) -> Model {
        Model { rotor_inertia_enabled: enabled, ..self.clone() }
    }

    /// Torque limits of the joints (`NJ` = the model's joint count).
    pub fn torque_limits<const NJ: usize>(&self) -> [f64; NJ] {
        debug_assert_eq!(self.nj(), NJ);
        core::array::from_fn(|j| self.joints[j].torque_limit)
    }

    /// The same model with every joint's torque limit set to `limit` N m.
    pub fn with_torque_limit(&self, limit: f64) -> Model {
        let mut m = self.clone();
        for j in &mut m.joints {
            j.torque_limit = limit;
        }
        m
    }

    /// The lumped-mass variant compared in the paper (Sec. IV): all leg mass and inertia moved into
    /// the torso as one rigid body, frozen at configuration `q_nominal` (the legs keep their
    /// kinematics but become massless; the reflected rotor inertia is kept so that the joint
    /// dynamics stay regular).
    pub fn lumped_mass<const NQ: usize>(&self, q_nominal: &[f64; NQ]) -> Model {
        let kin = crate::kinematics::forward_kinematics(self, q_nominal);
        // Composite of all links about the base point, expressed in the world-aligned frame.
        let (m_tot, mut cx, mut cz) = (self.total_mass(), 0.0, 0.0);
        for (i, l) in self.links.iter().enumerate() {
            cx += l.mass * kin.com[i][0];
            cz += l.mass * kin.com[i][1];
        }
        cx /= m_tot;
        cz /= m_tot;
        let mut inertia = 0.0;
        for (i, l) in self.links.iter().enumerate() {
            let (dx, dz) = (kin.com[i][0] - cx, kin.com[i][1] - cz);
            inertia += l.inertia + l.mass * (dx * dx + dz * dz);
        }
        // Express the composite COM in the torso frame.
        let (s, c) = q_nominal[IPITCH].sin_cos();
        let com = [c * cx - s * cz, s * cx + c * cz];
        let mut m = self.clone();
        m.name = format!("{}-lumped", self.name);
        m.links[0].mass = m_tot;
        m.links[0].com = com;
        m.links[0].inertia = inertia;
        for l in &mut m.links[1..] {
            l.mass = 0.0;
            l.inertia = 0.0;
        }
        m
    }

    /// The model's identity: name and a hash of all physical parameters.
    pub fn identity(&self) -> ModelIdentity {
        let mut h = Fnv1a::new();
        h.write(self.name.as_bytes());
        for l in &self.links {
            for v in [
                l.joint_origin[0],
                l.joint_origin[1],
                l.joint_pitch,
                l.axis_sign,
                l.mass,
                l.com[0],
                l.com[1],
                l.inertia,
            ] {
                h.write_f64(v);
            }
        }
        for j in &self.joints {
            for v in [j.lower, j.upper, j.velocity_limit, j.torque_limit, j.gear_ratio, j.rotor_inertia] {
                h.write_f64(v);
            }
        }
        for f in &self.feet {
            h.write_f64(f.offset[0]);
            h.write_f64(f.offset[1]);
            h.write_f64(f.link as f64);
        }
        h.write_f64(self.gravity);
        h.write_f64(if self.rotor_inertia_enabled { 1.0 } else { 0.0 });
        ModelIdentity { name: self.name.clone(), hash: format!("{:016x}", h.0) }
    }

    /// Leg length of leg `i`: the sum of its segments, hip to knee to ... to the foot (the
    /// length of the straightened leg).
    pub fn leg_length(&self, i: usize) -> f64 {
        let norm = |o: [f64; 2]| (o[0] * o[0] + o[1] * o[1]).sqrt();
        let below_hip: f64 = self.leg_links(i).skip(1).map(|l| norm(self.links[l].joint_origin)).sum();
        below_hip + norm(self.feet[i].offset)
    }

    /// Joint position limits as (lower, upper) of the full `q` (the base is unbounded).
    pub fn position_limits<const NQ: usize>(&self) -> ([f64; NQ], [f64; NQ]) {
        debug_assert_eq!(self.nq(), NQ);
        let mut lo = [f64::NEG_INFINITY; NQ];
        let mut hi = [f64::INFINITY; NQ];
        for (j, jt) in self.joints.iter().enumerate() {
            lo[NB + j] = jt.lower;
            hi[NB + j] = jt.upper;
        }
        (lo, hi)
    }
}

/// FNV-1a, 64 bit: a small, stable hash (the same on every platform and build).
struct Fnv1a(u64);

impl Fnv1a {
    fn new() -> Self {
        Fnv1a(0xcbf2_9ce4_8422_2325)
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= u64::from(*b);
            self.0 = self.0.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn write_f64(&mut self, v: f64) {
        // Normalise -0.0 so that equal parameters hash equally.
        let v = if v == 0.0 { 0.0 } else { v };
        self.write(&v.to_bits().to_le_bytes());
    }
}
