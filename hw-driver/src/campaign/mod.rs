//! The randomized robustness campaign of `amber eval robust` (issue 11, part 3), and the trial
//! machinery it shares with `amber eval push` ([`push`]).
//!
//! A trial is a pure function of (spec, seed, controller) given the gait library:
//! [`Campaign::run_trial`] draws a plant from the spec ([`CampaignSpec::draw`]: links, joint
//! friction, ground contact, foot radius, sensors, latencies, a push and a kick, the commands),
//! loads `models/amber3m.xml` with that draw applied ([`crate::backends::plant`],
//! [`crate::sensors`]), runs one of the controllers ([`Controller`]) on it in lock-step (the
//! controller keeps the nominal `Model::amber3m()`), and scores it ([`TrialResult`]: survived,
//! why and when it failed, speed error, step-length asymmetry, torque saturation share). Same
//! seed, same draw for every controller; same (seed, controller), same result, bit for bit.
//!
//! - [`spec`]: the spec (JSON), its defaults and the draw.
//! - [`controllers`]: how each controller is built (one place for every evaluation).
//! - [`watch`]: touchdowns and falls from the ground truth.
//! - [`report`]: the trials.csv row every runner writes, its reading back, the summary, shards
//!   (`--shard K/N`) and the campaign's identity (`campaign.json`).
//! - [`trial`]: the trial.
//! - [`push`]: one push trial of `amber eval push` (Table II).

pub mod controllers;
pub mod push;
pub mod report;
pub mod spec;
pub mod trial;
pub mod watch;

pub use report::Shard;
pub use spec::{trial_seed, CampaignSpec, Draw};
pub use trial::{Campaign, Controller, TrialResult};
