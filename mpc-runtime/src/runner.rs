//! The biped's MPC in its own thread (Fig. 3): the core's planner thread
//! ([`ocp_core::runner::MpcThread`]) running an [`Mpc`], with the commands the driver sends it.

use std::sync::Arc;

use ocp_core::runner::RecedingHorizon;

use crate::mpc::{Mpc, SolveFailure};
use crate::plan::Plan;
use crate::schedule::{Contact, ContactEvent, Mode};

pub use ocp_core::runner::INBOX_COMMANDS;

/// A command to the MPC thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MpcCommand {
    /// Change the locomotion mode.
    SetMode(Mode),
    /// Change the commanded speed.
    SetSpeed(f64),
    /// A contact event of the robot ([`Mpc::contact_event`]).
    Contact(ContactEvent),
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize, const NA: usize, const NS: usize>
    RecedingHorizon<NX, NU> for Mpc<NQ, NJ, NX, NU, NA, NS>
{
    type Phase = Contact;
    type Command = MpcCommand;
    type Failure = SolveFailure<NX, NU>;

    fn apply(&mut self, t: f64, command: MpcCommand) {
        match command {
            MpcCommand::SetMode(m) => self.set_mode(m, t),
            MpcCommand::SetSpeed(v) => self.set_speed(v, t),
            MpcCommand::Contact(e) => {
                self.contact_event(e);
            }
        }
    }

    fn solve(&mut self, t: f64, x: &[f64; NX]) -> Result<Arc<Plan<NX, NU>>, SolveFailure<NX, NU>> {
        Mpc::solve(self, t, x)
    }
}

/// Handle of the biped MPC's thread (AMBER-3M's sizes by default).
pub type MpcThread<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
    const NA: usize = { models::derivatives::NA },
    const NS: usize = { models::derivatives::NS },
> = ocp_core::runner::MpcThread<Mpc<NQ, NJ, NX, NU, NA, NS>, NX, NU>;
