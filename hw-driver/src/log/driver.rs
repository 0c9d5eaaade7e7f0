//! The driver's log: the 1 kHz control thread hands plain fixed-size data ([`DriverEntry`]) to
//! a bounded queue with `try_send` and goes on ([`super::Feed`]); the MCAP writer's thread
//! builds and encodes every record from it: `/state`, `/estimate`, `/torques` of a cycle, the
//! `/plan` of a new plan with its eq. 14 torques at every node, its `/mpc_stats`, and `/events`;
//! the 3D view ([`super::scene`]): the robot's frames at the estimate (`/tf`, 100 Hz of robot
//! time) and its body (`/scene/robot`, 1 Hz), each plan's predicted paths (`/scene/plan`) and
//! its planned contact forces (`/contact_forces` with source `planned`, and their arrows).
//! A full queue drops the entry and counts it ([`super::LogHandle::dropped`]).

use std::sync::Arc;

use models::{dynamics, Model, NJ, NQ};
use mpc_runtime::runner::MpcCommand;
use mpc_runtime::{Mode, Plan};

use super::contacts::{ContactEntry, ContactSource};
use super::messages::{EstimateRecord, EventRecord, MpcStatsRecord, PlanRecord, StateRecord, TorqueRecord};
use super::scene::{self, PlanSceneRecord, RobotSceneRecord, TransformsRecord};
use super::{Feed, LogError, LogHandle, RecordSink};
use crate::error::RobotError;
use crate::estimator::Estimate;
use crate::robot::{Fault, RobotMode, SensorSample, NUM_JOINTS};
use crate::safety::{FaultSet, SafetyFault};

/// Entries the queue holds (2 s of cycles at 1 kHz; the writer drains it every
/// [`super::WRITER_POLL`]).
pub const DRIVER_QUEUE: usize = 2048;

/// What one logged control cycle hands over.
#[derive(Clone, Copy, Debug)]
pub struct CycleEntry {
    /// Robot time of the cycle (s).
    pub t: f64,
    /// The fresh sample, if there was one, with the robot's mode and the fault code (0: none,
    /// 5: a safety fault latched).
    pub sample: Option<(SensorSample, RobotMode, u16)>,
    /// The estimate.
    pub estimate: Option<Estimate>,
    /// Torque written (N m).
    pub commanded: [f64; NUM_JOINTS],
    /// tau_MPC (eq. 14 on the plan).
    pub feedforward: [f64; NUM_JOINTS],
    /// PD + friction compensation (or the whole torque when no controller ran).
    pub feedback: [f64; NUM_JOINTS],
    /// Joints saturated by the safety layer.
    pub saturated: [bool; NUM_JOINTS],
}

/// An event of the driver, as data: its text is written on the writer's thread.
#[derive(Clone, Debug)]
pub enum DriverEvent {
    /// A fixed text.
    Text {
        /// `info`, `warn`, `error`.
        level: &'static str,
        /// The event's kind.
        kind: &'static str,
        /// Its text.
        text: &'static str,
    },
    /// A command to the MPC.
    Command(MpcCommand),
    /// A mode change.
    Mode(Mode),
    /// The contact detector saw foot `leg` land before the plan.
    TouchdownEarly {
        /// The foot.
        leg: usize,
    },
    /// The robot reported a fault.
    RobotFault(Fault),
    /// Writing the torques failed.
    WriteError(RobotError),
    /// The safety layer switched the motors off with these faults latched.
    TorqueOff(FaultSet),
    /// The safety state changed.
    SafetyState {
        /// The state before.
        from: &'static str,
        /// The state now.
        to: &'static str,
    },
    /// A fault was latched.
    Fault(SafetyFault),
}

impl DriverEvent {
    /// The `/events` record at robot time `t`.
    pub fn record(&self, t: f64) -> EventRecord {
        match self {
            DriverEvent::Text { level, kind, text } => EventRecord::new(t, level, kind, *text),
            DriverEvent::Command(c) => EventRecord::new(t, "info", "command", format!("{c:?}")),
            DriverEvent::Mode(m) => EventRecord::new(t, "info", "mode", format!("{m:?}")),
            DriverEvent::TouchdownEarly { leg } => {
                EventRecord::new(t, "info", "touchdown_early", format!("foot {leg} landed before the plan"))
            }
            DriverEvent::RobotFault(f) => EventRecord::new(t, "error", "robot_fault", f.to_string()),
            DriverEvent::WriteError(e) => EventRecord::new(t, "error", "write", e.to_string()),
            DriverEvent::TorqueOff(faults) => EventRecord::new(
                t,
                "error",
                "torque_off",
                format!("safety: motors off ({:?})", faults.iter().collect::<Vec<_>>()),
            ),
            DriverEvent::SafetyState { from, to } => {
                EventRecord::new(t, "warn", "safety_state", format!("{from} -> {to}"))
            }
            DriverEvent::Fault(f) => EventRecord::new(t, "error", f.name(), format!("fault latched: {}", f.name())),
        }
    }
}

/// What the control thread hands to the writer.
// The cycle by value: boxing it would allocate on the 1 kHz thread.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum DriverEntry {
    /// One control cycle.
    Cycle(CycleEntry),
    /// A new plan (the MPC's pooled plan: handing it over copies a pointer).
    Plan(Arc<Plan>),
    /// An event at robot time `t`.
    Event {
        /// Robot time (s).
        t: f64,
        /// What happened.
        event: DriverEvent,
    },
}

/// The control thread's end of the driver's log.
pub struct DriverLog(Feed<DriverEntry>);

impl DriverLog {
    /// Attach a new driver log to `handle`'s writer; `model` converts plans to torques (eq. 14)
    /// and gives the 3D view its frames.
    pub fn attach(handle: &LogHandle, model: &Model) -> Result<Self, LogError> {
        let mut source =
            DriverSource { model: model.clone(), next_transforms: f64::NEG_INFINITY, next_body: f64::NEG_INFINITY };
        Feed::attach(handle, DRIVER_QUEUE, move |entry, sink| source.write(entry, sink)).map(DriverLog)
    }

    /// Hand `entry` over without waiting (no allocation); dropped and counted when the queue is
    /// full or the log finished.
    pub fn send(&self, entry: DriverEntry) {
        self.0.send(entry)
    }
}

/// The writer thread's end: builds and encodes the records.
struct DriverSource {
    model: Model,
    /// Robot time of the next `/tf` and `/scene/robot` (every [`scene::TRANSFORM_PERIOD`] and
    /// [`scene::BODY_PERIOD`]).
    next_transforms: f64,
    next_body: f64,
}

impl DriverSource {
    fn write(&mut self, entry: DriverEntry, sink: &mut RecordSink<'_>) {
        match entry {
            DriverEntry::Cycle(c) => {
                if let Some((s, mode, code)) = c.sample {
                    sink.log(&StateRecord::new(&s, mode, code));
                }
                if let Some(e) = c.estimate {
                    sink.log(&EstimateRecord { stamp: e.t, q: e.q, qdot: e.qdot, stance: e.stance_name().into() });
                    self.view(e.t, &e.q, sink);
                }
                sink.log(&TorqueRecord {
                    stamp: c.t,
                    commanded: c.commanded,
                    feedforward: c.feedforward,
                    feedback: c.feedback,
                    saturated: c.saturated,
                });
            }
            DriverEntry::Plan(p) => {
                let tau = (0..p.u.len()).map(|k| dynamics::joint_torques(&self.model, &p.x[k], &p.u[k]).0).collect();
                sink.log(&PlanRecord {
                    stamp: p.t0,
                    t: p.times.clone(),
                    q: p.x.iter().map(|x| core::array::from_fn(|i| x[i])).collect(),
                    qdot: p.x.iter().map(|x| core::array::from_fn(|i| x[NQ + i])).collect(),
                    tau,
                });
                let st = &p.stats;
                sink.log(&MpcStatsRecord {
                    stamp: p.t0,
                    solve_time: st.total_time,
                    sqp_iterations: st.iterations as u32,
                    cost: st.cost,
                    constraint_violation: st.constraint_violation,
                    status: st.termination.map(|t| format!("{t:?}")).unwrap_or_else(|| "unknown".into()),
                });
                sink.log(&PlanSceneRecord { stamp: p.t0, msg: scene::plan_paths(&self.model, &p.x, p.t0) });
                // The planned contact forces at the plan's start (its first input's lambda).
                if let (Some(x), Some(u)) = (p.x.first(), p.u.first()) {
                    let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
                    let contact = ContactEntry {
                        t: p.t0,
                        q,
                        forces: [[u[NJ], u[NJ + 1]], [u[NJ + 2], u[NJ + 3]]],
                        in_contact: p.phase.first().copied().unwrap_or([false; 2]),
                    };
                    contact.write(&self.model, ContactSource::Planned, true, sink);
                }
            }
            DriverEntry::Event { t, event } => sink.log(&event.record(t)),
        }
    }

    /// The 3D view's robot at `q` (the estimate), at its periods of robot time.
    fn view(&mut self, t: f64, q: &[f64; NQ], sink: &mut RecordSink<'_>) {
        if t >= self.next_body {
            sink.log(&RobotSceneRecord { stamp: t, msg: scene::robot_body(&self.model, t) });
            self.next_body = t + scene::BODY_PERIOD;
        }
        if t >= self.next_transforms {
            sink.log(&TransformsRecord { stamp: t, msg: scene::link_transforms(&self.model, q, t) });
            self.next_transforms = scene::next_view(t);
        }
    }
}
