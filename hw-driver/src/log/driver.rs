//! The driver's log: the 1 kHz control thread hands plain fixed-size data ([`DriverEntry`]) to
//! a bounded queue with `try_send` and goes on ([`super::Feed`]); the MCAP writer's thread
//! builds and encodes every record from it: `/state`, `/estimate`, `/torques` of a cycle, the
//! `/plan` of a new plan with its eq. 14 torques at every node, its `/mpc_stats`, and `/events`;
//! the 3D view ([`super::scene`]): the robot's frames at the estimate (`/tf`, 100 Hz of robot
//! time) and its body (`/scene/robot`, 1 Hz), each plan's predicted paths (`/scene/plan`) and
//! its planned contact forces (`/contact_forces` with source `planned`, and their arrows).
//! A full queue drops the entry and counts it ([`super::LogHandle::dropped`]) in real time; a
//! lock-step run waits for the writer instead, so that its log is complete on any machine.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use models::Model;
use mpc_runtime::runner::MpcCommand;
use mpc_runtime::{plan, Mode, Plan};

use super::contacts::{ContactEntry, ContactSource};
use super::messages::{EstimateRecord, EventRecord, MpcStatsRecord, PlanRecord, StateRecord, TorqueRecord};
use super::scene::{self, PlanSceneRecord, RobotSceneRecord, TransformsRecord};
use super::{Feed, LogError, LogHandle, RecordSink};
use crate::error::RobotError;
use crate::estimator::Estimate;
use crate::robot::{Fault, RobotMode, SensorSample};
use crate::safety::{FaultSet, SafetyFault};

/// Entries the queue holds (2 s of cycles at 1 kHz; the writer drains it every
/// [`super::WRITER_POLL`]).
pub const DRIVER_QUEUE: usize = 2048;

/// Plans the log holds at most (queued or being written). Each is one of the MPC's pooled plans
/// ([`mpc_runtime::mpc::PLAN_POOL`]), and a pool with none free makes the MPC allocate: a writer
/// behind by more plans than the pool has would make the solves allocate. Besides the log's,
/// at most three plans are held at once: the MPC's last, the plan slot's, the control thread's.
pub const LOG_PLANS: usize = 4;
const _: () = assert!(LOG_PLANS + 3 < mpc_runtime::mpc::PLAN_POOL);

/// How long a lock-step run waits for the writer to take a plan before it drops it (a writer
/// this slow is stuck: it drains every [`super::WRITER_POLL`]).
const LOCKSTEP_PLAN_WAIT: Duration = Duration::from_secs(10);

/// What one logged control cycle hands over (a robot of `NQ` coordinates, `NJ` joints and `NX`
/// states; AMBER-3M's by default).
#[derive(Clone, Copy, Debug)]
pub struct CycleEntry<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
> {
    /// Robot time of the cycle (s).
    pub t: f64,
    /// The fresh sample, if there was one, with the robot's mode and the fault code (0: none,
    /// 5: a safety fault latched).
    pub sample: Option<(SensorSample<NJ>, RobotMode, u16)>,
    /// The estimate.
    pub estimate: Option<Estimate<NQ, NX>>,
    /// Torque written (N m).
    pub commanded: [f64; NJ],
    /// tau_MPC (eq. 14 on the plan).
    pub feedforward: [f64; NJ],
    /// PD + friction compensation (or the whole torque when no controller ran).
    pub feedback: [f64; NJ],
    /// Joints saturated by the safety layer.
    pub saturated: [bool; NJ],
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
pub enum DriverEntry<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
> {
    /// One control cycle.
    Cycle(CycleEntry<NQ, NJ, NX>),
    /// A new plan (the MPC's pooled plan: handing it over copies a pointer).
    Plan(Arc<Plan<NX, NU>>),
    /// An event at robot time `t`.
    Event {
        /// Robot time (s).
        t: f64,
        /// What happened.
        event: DriverEvent,
    },
}

/// The control thread's end of the driver's log.
pub struct DriverLog<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
> {
    feed: Feed<DriverEntry<NQ, NJ, NX, NU>>,
    /// Plans handed over and not yet written ([`LOG_PLANS`] at most): the control thread adds,
    /// the writer subtracts once it has let go of the plan.
    plans: Arc<AtomicUsize>,
    lockstep: bool,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> DriverLog<NQ, NJ, NX, NU> {
    /// Attach a new driver log to `handle`'s writer; `model` (of these sizes) converts plans to
    /// torques (eq. 14) and gives the 3D view its frames. `lockstep`: the loop runs by simulated
    /// time, and a full queue waits for the writer instead of dropping.
    pub fn attach(handle: &LogHandle, model: &Model, lockstep: bool) -> Result<Self, LogError> {
        let plans = Arc::new(AtomicUsize::new(0));
        let mut source = DriverSource::<NQ, NJ, NX, NU> {
            model: model.clone(),
            next_transforms: f64::NEG_INFINITY,
            next_body: f64::NEG_INFINITY,
            plans: plans.clone(),
        };
        let feed = Feed::attach(handle, DRIVER_QUEUE, move |entry, sink| source.write(entry, sink))?;
        Ok(DriverLog { feed, plans, lockstep })
    }

    /// Hand `entry` over (no allocation). In real time without waiting: dropped and counted when
    /// the queue is full, or for a plan when the log holds [`LOG_PLANS`]. In lock-step it waits
    /// for the writer; dropped only when the log finished.
    pub fn send(&self, entry: DriverEntry<NQ, NJ, NX, NU>) {
        let plan = matches!(entry, DriverEntry::Plan(_));
        if plan {
            if !self.room_for_a_plan() {
                self.feed.count_dropped();
                return;
            }
            // Only this thread adds: the room seen above is still there.
            self.plans.fetch_add(1, Ordering::AcqRel);
        }
        let queued = if self.lockstep { self.feed.send_waiting(entry) } else { self.feed.send(entry) };
        if plan && !queued {
            self.plans.fetch_sub(1, Ordering::AcqRel);
        }
    }

    fn room_for_a_plan(&self) -> bool {
        let room = || self.plans.load(Ordering::Acquire) < LOG_PLANS;
        if room() {
            return true;
        }
        if !self.lockstep {
            return false;
        }
        let start = Instant::now();
        while start.elapsed() < LOCKSTEP_PLAN_WAIT {
            std::thread::sleep(super::WRITER_POLL / 4);
            if room() {
                return true;
            }
        }
        false
    }
}

/// The writer thread's end: builds and encodes the records.
struct DriverSource<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> {
    model: Model,
    /// The log's plans in flight ([`DriverLog::plans`]).
    plans: Arc<AtomicUsize>,
    /// Robot time of the next `/tf` and `/scene/robot` (every [`scene::TRANSFORM_PERIOD`] and
    /// [`scene::BODY_PERIOD`]).
    next_transforms: f64,
    next_body: f64,
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> DriverSource<NQ, NJ, NX, NU> {
    fn write(&mut self, entry: DriverEntry<NQ, NJ, NX, NU>, sink: &mut RecordSink<'_>) {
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
                let tau = (0..p.u.len())
                    .map(|k| plan::joint_torques::<NQ, NJ, NX, NU>(&self.model, &p.x[k], &p.u[k]))
                    .collect();
                sink.log(&PlanRecord::<NQ, NJ> {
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
                sink.log(&PlanSceneRecord { stamp: p.t0, msg: scene::plan_paths::<NQ, _>(&self.model, &p.x, p.t0) });
                // The planned contact forces at the plan's start (its first input's lambda).
                if let (Some(x), Some(u)) = (p.x.first(), p.u.first()) {
                    let q: [f64; NQ] = core::array::from_fn(|i| x[i]);
                    let contact = ContactEntry::<NQ> {
                        t: p.t0,
                        q,
                        forces: [[u[NJ], u[NJ + 1]], [u[NJ + 2], u[NJ + 3]]],
                        in_contact: p.phase.first().copied().unwrap_or([false; 2]),
                    };
                    contact.write(&self.model, ContactSource::Planned, true, sink);
                }
                // The plan goes back to the MPC's pool once nobody holds it.
                drop(p);
                self.plans.fetch_sub(1, Ordering::AcqRel);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::{McapLogger, RecordSource};
    use std::sync::mpsc::{channel, Receiver};

    /// A source that holds the writer at every poll until its sender is dropped: attached first,
    /// it keeps the writer from reaching the driver's queue.
    struct Gate(Receiver<()>);

    impl RecordSource for Gate {
        fn drain(&mut self, _: &mut RecordSink<'_>) {
            let _ = self.0.recv();
        }
    }

    #[test]
    fn in_real_time_the_log_holds_at_most_log_plans_and_counts_the_rest_dropped() {
        let dir = std::env::temp_dir().join(format!("amber-log-plans-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut logger = McapLogger::create(dir.join("plans.mcap")).unwrap();
        let (release, gate) = channel();
        logger.handle().attach_source(Box::new(Gate(gate))).unwrap();
        let log: DriverLog = DriverLog::attach(&logger.handle(), &Model::amber3m(), false).unwrap();
        let plans: Vec<Arc<Plan>> = (0..10).map(|_| Arc::new(Plan::with_capacity(0))).collect();
        for p in &plans {
            log.send(DriverEntry::Plan(p.clone()));
        }
        // The writer is held: the log keeps the first LOG_PLANS and let go of the others.
        let held = plans.iter().filter(|p| Arc::strong_count(p) > 1).count();
        assert_eq!(held, LOG_PLANS);
        assert_eq!(logger.handle().dropped(), (10 - LOG_PLANS) as u64);
        drop(release);
        drop(log);
        let summary = logger.finish().unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let written = summary.channels.iter().find(|c| c.topic == "/plan").map(|c| c.messages);
        assert_eq!(written, Some(LOG_PLANS as u64));
        // Every plan written went back: none is held by the log any more.
        assert!(plans.iter().all(|p| Arc::strong_count(p) == 1));
    }
}
