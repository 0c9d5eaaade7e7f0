//! Subcommands.

pub mod bench;
pub mod demo;
pub mod eval;
pub mod gait;
pub mod log;
pub mod model;
pub mod outcome;
pub mod push;
pub mod robotd;
pub mod robust;
pub mod run;
pub mod settings;
pub mod soak;
pub mod stability;
pub mod synth;
