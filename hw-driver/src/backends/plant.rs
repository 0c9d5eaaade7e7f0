//! A perturbed plant: the link and contact parameters of the simulated AMBER-3M moved away
//! from `models/amber3m.xml`, for the randomized campaign (`crate::campaign`). Only the
//! simulated robot changes; the controller keeps the nominal model.
//!
//! What [`PlantEdit`] changes in the loaded MuJoCo model, per body of [`BODIES`]: the mass
//! (scaled), the centre of mass (shifted along the link's axis, the body z axis of every link
//! of the MJCF), the rotational inertia (scaled); the foot spheres' radius (the floor plane is
//! lowered by the same radius, so a foot point resting on the ground stays at z = 0, as the
//! MJCF's 5 mm feet do); the contact `solimp` of feet and floor. The joint damping, Coulomb
//! friction, armature, contact `solref` and ground friction have their own fields in
//! [`super::mujoco::MujocoConfig`]. After the edits MuJoCo's constant fields (subtree masses,
//! inverse weights used by the constraint solver) are recomputed (`mj_setConst`).

use models::NLINKS;
use mujoco_rs::prelude::{MjData, MjModel};

/// The bodies a [`PlantEdit`] perturbs, in the order of its arrays.
pub const BODIES: [&str; 5] = ["torso", "left_thigh", "left_shin", "right_thigh", "right_shin"];

/// Link and contact perturbations; `Default` = the MJCF as written.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantEdit {
    /// Mass factor per body (1 = nominal).
    pub mass_scale: [f64; NLINKS],
    /// Shift of the centre of mass along the link axis (body z), m.
    pub com_shift: [f64; NLINKS],
    /// Factor on the rotational inertia per body (1 = nominal).
    pub inertia_scale: [f64; NLINKS],
    /// Foot sphere radius, m; `None` = the MJCF's (0.005). MuJoCo needs it > 0.
    pub foot_radius: Option<f64>,
    /// Contact solimp (dmin, dmax, width, midpoint, power) of feet and floor; `None` = the
    /// MJCF's (0.9, 0.95, 0.001, 0.5, 2).
    pub contact_solimp: Option<[f64; 5]>,
}

impl Default for PlantEdit {
    fn default() -> Self {
        PlantEdit {
            mass_scale: [1.0; NLINKS],
            com_shift: [0.0; NLINKS],
            inertia_scale: [1.0; NLINKS],
            foot_radius: None,
            contact_solimp: None,
        }
    }
}

impl PlantEdit {
    /// True when it changes nothing.
    pub fn is_identity(&self) -> bool {
        *self == PlantEdit::default()
    }

    /// Check every number; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (b, name) in BODIES.iter().enumerate() {
            let m = self.mass_scale[b];
            if !(m.is_finite() && m > 0.0) {
                return Err(format!("plant mass_scale of {name} must be finite and > 0, got {m}"));
            }
            let i = self.inertia_scale[b];
            if !(i.is_finite() && i > 0.0) {
                return Err(format!("plant inertia_scale of {name} must be finite and > 0, got {i}"));
            }
            let c = self.com_shift[b];
            if !(c.is_finite() && c.abs() < 0.5) {
                return Err(format!("plant com_shift of {name} must be finite and within 0.5 m, got {c}"));
            }
        }
        if let Some(r) = self.foot_radius {
            if !(r.is_finite() && r > 0.0 && r < 0.2) {
                return Err(format!("plant foot_radius must be in (0, 0.2) m, got {r}"));
            }
        }
        if let Some(s) = self.contact_solimp {
            let [dmin, dmax, width, mid, power] = s;
            let ok = s.iter().all(|v| v.is_finite())
                && 0.0 < dmin
                && dmin <= dmax
                && dmax < 1.0
                && width > 0.0
                && (0.0..=1.0).contains(&mid)
                && power >= 1.0;
            if !ok {
                return Err(format!(
                    "plant contact_solimp {s:?} must have 0 < dmin <= dmax < 1, width > 0, 0 <= midpoint <= 1, power >= 1"
                ));
            }
        }
        Ok(())
    }

    /// Apply to a freshly loaded model whose floor and foot geoms are `floor` and `feet`.
    /// `bodies`: the MuJoCo bodies of the links in [`BODIES`] order.
    pub(crate) fn apply(
        &self,
        model: &mut MjModel,
        bodies: &[usize],
        floor: usize,
        feet: [usize; 2],
    ) -> Result<(), String> {
        self.validate()?;
        if self.is_identity() {
            return Ok(());
        }
        if bodies.len() != NLINKS {
            return Err(format!(
                "plant edits are per link of a robot of {NLINKS} links (two joints per leg); this one has {}",
                bodies.len()
            ));
        }
        for (b, &id) in bodies.iter().enumerate() {
            model.body_mass_mut()[id] *= self.mass_scale[b];
            model.body_ipos_mut()[id][2] += self.com_shift[b];
            for v in model.body_inertia_mut()[id].iter_mut() {
                *v *= self.inertia_scale[b];
            }
        }
        if let Some(r) = self.foot_radius {
            for &g in &feet {
                model.geom_size_mut()[g][0] = r;
                model.geom_rbound_mut()[g] = r;
                let aabb = &mut model.geom_aabb_mut()[g];
                aabb[3..].copy_from_slice(&[r, r, r]);
            }
            model.geom_pos_mut()[floor][2] = -r;
        }
        if let Some(s) = self.contact_solimp {
            for g in [floor, feet[0], feet[1]] {
                model.geom_solimp_mut()[g] = s;
            }
        }
        let mut data = MjData::try_new(&mut *model).map_err(|e| e.to_string())?;
        data.set_const();
        Ok(())
    }
}
