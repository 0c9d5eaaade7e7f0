//! Contact forces into the log: `/contact_forces` (JSON, for plots) and their arrows at the feet
//! (`/scene/contact_forces`, [`super::scene::contact_arrows`]; measured ones at the 3D view's
//! rate, [`super::scene::TRANSFORM_PERIOD`]), both built on the writer thread from a plain
//! [`ContactEntry`]. A simulator's measured forces come through a [`ContactLog`]
//! (its own bounded queue, [`super::Feed`]); the plans' planned forces through the driver's log
//! ([`super::driver`]).

use models::Model;

use super::messages::ContactRecord;
use super::scene::{contact_arrows, next_view, ContactSceneRecord};
use super::{Feed, LogError, LogHandle, RecordSink};

/// Entries a [`ContactLog`]'s queue holds (2 s at 1 kHz).
pub const CONTACT_QUEUE: usize = 2048;

/// Where contact forces come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ContactSource {
    /// The simulator's (or a force sensor's).
    Measured,
    /// The MPC plan's (its contact forces at the plan's start).
    Planned,
}

impl ContactSource {
    /// Its name in the logs (`source` of `/contact_forces`, the arrows' entity ids).
    pub fn name(self) -> &'static str {
        match self {
            ContactSource::Measured => "measured",
            ContactSource::Planned => "planned",
        }
    }
}

/// The contact forces on both feet at one time, with the robot's configuration (where the feet
/// are).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactEntry<const NQ: usize = { models::NQ }> {
    /// Robot time (s).
    pub t: f64,
    /// The robot's configuration.
    pub q: [f64; NQ],
    /// World `(f_x, f_z)` on the left and right foot (N).
    pub forces: [[f64; 2]; 2],
    /// Contact flags (left, right).
    pub in_contact: [bool; 2],
}

impl<const NQ: usize> ContactEntry<NQ> {
    /// Write `/contact_forces`, and its arrows when `arrows`.
    pub fn write(&self, model: &Model, source: ContactSource, arrows: bool, sink: &mut RecordSink<'_>) {
        sink.log(&ContactRecord {
            stamp: self.t,
            left: self.forces[0],
            right: self.forces[1],
            in_contact: self.in_contact,
            source: source.name().into(),
        });
        if !arrows {
            return;
        }
        let msg = contact_arrows(model, &self.q, self.forces, self.in_contact, source.name(), self.t);
        sink.log(&ContactSceneRecord { stamp: self.t, msg });
    }
}

/// The producer's end of a log of measured contact forces (e.g. MuJoCo's, from the control loop).
pub struct ContactLog<const NQ: usize = { models::NQ }>(Feed<ContactEntry<NQ>>);

impl<const NQ: usize> ContactLog<NQ> {
    /// Attach a new contact log to `handle`'s writer; `model` (of `NQ` coordinates) places the feet.
    pub fn attach(handle: &LogHandle, model: &Model) -> Result<Self, LogError> {
        let model = model.clone();
        let mut next_arrows = f64::NEG_INFINITY;
        Feed::attach(handle, CONTACT_QUEUE, move |e: ContactEntry<NQ>, sink| {
            let arrows = e.t >= next_arrows;
            if arrows {
                next_arrows = next_view(e.t);
            }
            e.write(&model, ContactSource::Measured, arrows, sink)
        })
        .map(ContactLog)
    }

    /// Hand `entry` over without waiting (no allocation, no encoding).
    pub fn send(&self, entry: ContactEntry<NQ>) {
        self.0.send(entry);
    }
}
