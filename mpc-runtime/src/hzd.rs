//! The HZD reference of Sec. III-C a: x_ref(t), u_ref(t) and the feet references rebuilt from a
//! gait of the library (Bezier virtual constraints + sampled base trajectory, `models::gait`),
//! aligned with the contact schedule: each single-support phase of the schedule is one step of the
//! gait, with that phase's stance leg, anchored at the stance foot's actual position (the gait is
//! defined relative to the stance foot; the MPC is free to place the feet elsewhere). Modes
//! without a gait (standing, stepping in place when the library has no speed-0 gait) use a
//! fallback reference: the heuristic one for two joints per leg, [`crate::reference::HoldReference`]
//! for other leg lengths. A speed command picks the library's gait for that speed (a blend of the
//! two neighbours between stored speeds) and the schedule's step duration follows it.

use models::gait::{Gait, GaitLibrary};
use models::kinematics::{foot_position, forward_kinematics};
use models::Model;

use crate::reference::{descend_late_swing, late_overrun, smoothstep5, NodeReference, Reference};
use crate::schedule::{ContactSchedule, Mode};

/// The HZD reference, for a robot of `NQ` coordinates (AMBER-3M's by default).
pub struct HzdReference<
    const NQ: usize = { models::NQ },
    const NJ: usize = { models::NJ },
    const NX: usize = { models::NX },
    const NU: usize = { models::NU },
> {
    model: Model,
    library: GaitLibrary,
    gait: Gait,
    /// A gait for a new speed, taking over with the phases that start at or after its time (set
    /// at the end of the phase under way when the command arrives).
    next: Option<(f64, Gait)>,
    pending: Option<Gait>,
    speed: f64,
    fallback: Box<dyn Reference<NX, NU>>,
    /// World x of the stance foot of the phase that contains the anchor time, and that phase.
    anchor: Option<(f64, f64, usize)>,
    /// When walking began (the first single-support phase of a walking schedule that followed
    /// another mode).
    walk_start: Option<f64>,
    /// Whether the last update was in a walking schedule (None before the first update).
    was_walking: Option<bool>,
    /// Over this time after walking begins from another mode, the reference blends from the
    /// heuristic one into the gait (the gait's state at its first step is far from a robot that
    /// was standing or stepping in place), s; two of the gait's steps by default
    /// ([`DEFAULT_BLEND_STEPS`]). Measured in MuJoCo: walking straight from stepping in place
    /// into the 0.5 m/s gait falls without it and walks with two steps of blending, and so does
    /// walking straight from standing.
    pub blend_time: f64,
    /// Raibert-style speed feedback on the footholds (our addition to the paper's HZD
    /// reference): the next foothold moves by this gain times the measured base speed minus the
    /// gait's base speed at the same instant (s; default 0.3; 0 gives the plain gait, as the
    /// paper). The swing foot's reference moves with it over the step (minimum-jerk), and the
    /// following steps are anchored at the moved foothold. Measured in MuJoCo (`amber eval
    /// push`, 0.5 s-step gait, rho 0.1): the largest push survived at 2.0 / 0.5 / 0.2 s horizons
    /// goes from 18 / 45 / 34 N without it to 38 / 49 / 48 N with 0.15, 41 / 50 / 53 N with 0.2
    /// and 36 / 48 / 52 N with 0.3. On `amber eval robust`'s randomized plants 0.3 halves the
    /// step-length asymmetry of 0.2 (mean 0.067 against 0.134 m over 20 trials, same survivals):
    /// the feedback damps the limp, a long step followed by a short one.
    pub foothold_speed_gain: f64,
    /// The foothold offset of the latest update (m) and the time from which it applies (the end
    /// of the phase under way).
    foothold_offset: (f64, f64),
}

/// Steps of the gait over which the reference blends in from the heuristic one when walking
/// begins ([`HzdReference::blend_time`]).
pub const DEFAULT_BLEND_STEPS: f64 = 2.0;

/// The foothold speed feedback gain of [`HzdReference::foothold_speed_gain`] by default, s
/// (AMBER-3M's; [`crate::MpcSetup`] takes the robot's, `RobotSettings::foothold_gain`).
pub const DEFAULT_FOOTHOLD_GAIN: f64 = models::robot_settings::amber3m::FOOTHOLD_GAIN;

/// Largest foothold offset of the speed feedback, m.
const MAX_FOOTHOLD_OFFSET: f64 = 0.3;

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> HzdReference<NQ, NJ, NX, NU> {
    /// A reference from `library`, walking at `speed`, with `fallback` for modes without a gait.
    pub fn new(
        model: &Model,
        library: GaitLibrary,
        speed: f64,
        fallback: Box<dyn Reference<NX, NU>>,
    ) -> Result<Self, String> {
        if let Some(g) = library.gaits.iter().find(|g| g.coordinates() != NQ) {
            return Err(format!("a gait of {} coordinates for a robot of {NQ}", g.coordinates()));
        }
        let gait = library.gait_for_speed(speed).map_err(|e| e.to_string())?;
        let blend_time = DEFAULT_BLEND_STEPS * gait.step_duration;
        Ok(HzdReference {
            model: model.clone(),
            library,
            gait,
            next: None,
            pending: None,
            speed,
            fallback,
            anchor: None,
            walk_start: None,
            was_walking: None,
            blend_time,
            foothold_speed_gain: DEFAULT_FOOTHOLD_GAIN,
            foothold_offset: (0.0, f64::INFINITY),
        })
    }

    /// Blend into the gait over `steps` steps of it when walking begins from another mode.
    pub fn with_blend_steps(mut self, steps: f64) -> Self {
        self.blend_time = steps.max(0.0) * self.gait.step_duration;
        self
    }

    /// Set the foothold speed feedback gain (s).
    pub fn with_foothold_gain(mut self, gain: f64) -> Self {
        self.foothold_speed_gain = if gain.is_finite() { gain.max(0.0) } else { 0.0 };
        self
    }

    /// The gait in use.
    pub fn gait(&self) -> &Gait {
        &self.gait
    }

    /// The gait for a single-support phase that starts at `start`.
    fn gait_for_phase(&self, start: f64) -> &Gait {
        match &self.next {
            Some((t, g)) if start >= *t - 1e-9 => g,
            _ => &self.gait,
        }
    }

    fn walking(schedule: &ContactSchedule) -> bool {
        matches!(schedule.mode(), Mode::Walk { .. })
    }
}

impl<const NQ: usize, const NJ: usize, const NX: usize, const NU: usize> Reference<NX, NU>
    for HzdReference<NQ, NJ, NX, NU>
{
    fn update(&mut self, t0: f64, x0: &[f64; NX], schedule: &ContactSchedule) {
        self.fallback.update(t0, x0, schedule);
        let phase = schedule.phase_at(t0);
        // A gait change whose phase has begun makes the new gait the current one; only then a
        // pending speed change is set to take over at the end of the phase under way (the other
        // order let a command every step, as a stop or the speed loop gives, replace the next
        // gait before it ever took over: the reference stayed in the first gait while the
        // schedule's steps followed the commands).
        if let Some((t, _)) = &self.next {
            if phase.start >= *t - 1e-9 {
                self.gait = self.next.take().map(|n| n.1).expect("checked");
            }
        }
        if let Some(g) = self.pending.take() {
            self.next = Some((phase.end, g));
        }
        let single = phase.contact[0] != phase.contact[1];
        let walking = Self::walking(schedule);
        if walking && self.was_walking == Some(false) {
            // Walking begins now, after standing or stepping in place: blend into the gait from
            // the start of the first walking phase.
            let start = schedule.phases().iter().find(|p| p.end > t0 && p.contact[0] != p.contact[1]).map(|p| p.start);
            self.walk_start = start.or(Some(t0));
        }
        if !walking {
            self.walk_start = None;
        }
        self.was_walking = Some(walking);
        if !single {
            self.anchor = None;
            return;
        }
        let leg = if phase.contact[0] { 0 } else { 1 };
        // Keep the anchor for the whole phase: it is the stance foot, which does not move.
        let keep = matches!(self.anchor, Some((_, start, l)) if start == phase.start && l == leg);
        if !keep {
            let q: [f64; NQ] = core::array::from_fn(|i| x0[i]);
            let p = foot_position(&forward_kinematics(&self.model, &q), leg);
            self.anchor = Some((p[0], phase.start, leg));
        }
        // The speed feedback on the next foothold, from the speed now against the gait's.
        self.foothold_offset = (0.0, phase.end);
        if self.foothold_speed_gain > 0.0 && walking && x0[NQ].is_finite() {
            let gait = self.gait_for_phase(phase.start);
            let v_ref =
                gait.reference_with_n::<NQ, NJ, NX, NU>(&self.model, (t0 - phase.start).max(0.0), leg, 0.0).x[NQ];
            let d = self.foothold_speed_gain * (x0[NQ] - v_ref);
            self.foothold_offset.0 = d.clamp(-MAX_FOOTHOLD_OFFSET, MAX_FOOTHOLD_OFFSET);
        }
    }

    fn evaluate(&self, t: f64, schedule: &ContactSchedule) -> NodeReference<NX, NU> {
        let Some((foot_x, anchor_start, _)) = self.anchor.filter(|_| Self::walking(schedule)) else {
            return self.fallback.evaluate(t, schedule);
        };
        let phase = schedule.phase_at(t);
        if phase.contact[0] == phase.contact[1] {
            return self.fallback.evaluate(t, schedule);
        }
        let leg = if phase.contact[0] { 0 } else { 1 };
        // The stance foot of this phase: the anchored foot plus the step length of every
        // single-support phase in between (each with its own gait).
        let mut x_offset = foot_x;
        for p in schedule.phases() {
            if p.start >= anchor_start - 1e-9 && p.start < phase.start - 1e-9 && p.contact[0] != p.contact[1] {
                x_offset += self.gait_for_phase(p.start).step_length;
            }
        }
        let (offset, from) = self.foothold_offset;
        if phase.start >= from - 1e-9 {
            x_offset += offset;
        }
        let gait = self.gait_for_phase(phase.start);
        // A late touchdown: the gait's step holds at its end (the base going on at its speed)
        // and the swing foot descends until it lands.
        let overrun = late_overrun(&phase, t);
        let tau = (t - phase.start).clamp(0.0, gait.step_duration * (1.0 - 1e-9));
        let g = gait.reference_with_n::<NQ, NJ, NX, NU>(&self.model, tau, leg, x_offset);
        let mut r = NodeReference { x: g.x, u: g.u, foot_pos: g.feet_pos, foot_vel: g.feet_vel, foot_acc: g.feet_acc };
        if overrun > 0.0 {
            r.x[0] += r.x[NQ] * overrun;
            descend_late_swing(&mut r, 1 - leg, overrun);
        }
        if offset != 0.0 && phase.end <= from + 1e-9 {
            // The phase under way: its swing foot goes to the moved foothold.
            let dur = (phase.end - phase.start).max(1e-6);
            let (b0, b1, b2) = smoothstep5((t - phase.start) / dur);
            let swing = 1 - leg;
            r.foot_pos[swing][0] += offset * b0;
            r.foot_vel[swing][0] += offset * b1 / dur;
            r.foot_acc[swing][0] += offset * b2 / (dur * dur);
        }
        // The swing foot lands at ground height: keep the stance foot's reference on the ground.
        r.foot_pos[leg][1] = 0.0;
        // Blend in from the heuristic reference after walking begins.
        let w = match self.walk_start {
            Some(t0) if self.blend_time > 0.0 => ((t - t0) / self.blend_time).clamp(0.0, 1.0),
            _ => 1.0,
        };
        if w < 1.0 {
            let h = self.fallback.evaluate(t, schedule);
            let mix = |a: f64, b: f64| (1.0 - w) * a + w * b;
            for i in 0..NX {
                r.x[i] = mix(h.x[i], r.x[i]);
            }
            for i in 0..r.u.len() {
                r.u[i] = mix(h.u[i], r.u[i]);
            }
            for f in 0..2 {
                for c in 0..2 {
                    r.foot_pos[f][c] = mix(h.foot_pos[f][c], r.foot_pos[f][c]);
                    r.foot_vel[f][c] = mix(h.foot_vel[f][c], r.foot_vel[f][c]);
                    r.foot_acc[f][c] = mix(h.foot_acc[f][c], r.foot_acc[f][c]);
                }
            }
        }
        r
    }

    fn speed(&self) -> f64 {
        self.speed
    }

    fn set_speed(&mut self, speed: f64) {
        self.fallback.set_speed(speed);
        if speed > 0.0 && (speed - self.speed).abs() > 1e-9 {
            if let Ok(g) = self.library.gait_for_speed(speed) {
                self.pending = Some(g);
            }
        }
        self.speed = speed;
    }

    fn step_duration(&self, mode: &Mode) -> Option<f64> {
        match mode {
            Mode::Walk { .. } => {
                Some(self.pending.as_ref().or(self.next.as_ref().map(|n| &n.1)).unwrap_or(&self.gait).step_duration)
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn library(model: &Model) -> GaitLibrary {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../gaits/amber3m.json");
        GaitLibrary::load(&path, model).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
    }

    /// A stop slows down by a new speed at every step (and so does the outer speed loop): each
    /// one's gait must take over at the next step, not be replaced before it ever did.
    #[test]
    fn a_new_speed_every_step_takes_over_at_the_next_step_each_time() {
        let model = Model::amber3m();
        let fallback = Box::new(crate::reference::HeuristicReference::new(&model, 1.0, 0.5, 0.08));
        let mut r = <HzdReference>::new(&model, library(&model), 1.0, fallback).expect("gait");
        let x0 = r.gait().reference_with(&model, 0.0, 0, 0.0).x;
        let walk = |v: f64, r: &HzdReference| Mode::Walk {
            speed: v,
            step_duration: r.step_duration(&Mode::Walk { speed: v, step_duration: 0.5 }).expect("walking"),
        };
        let mut schedule = ContactSchedule::new(walk(1.0, &r), 0.0, 0, 0.0);
        let mut t = 0.001;
        r.update(t, &x0, &schedule);
        let mut in_use = Vec::new();
        for v in [0.8, 0.6, 0.4, 0.2] {
            r.set_speed(v);
            schedule.set_mode(walk(v, &r), t);
            r.update(t, &x0, &schedule);
            t = schedule.phase_at(t).end + 0.001;
            r.update(t, &x0, &schedule);
            in_use.push((r.gait().speed, schedule.phase_at(t).duration));
        }
        for ((speed, duration), v) in in_use.iter().zip([0.8, 0.6, 0.4, 0.2]) {
            assert!((speed - v).abs() < 1e-9, "gaits in use {in_use:?}");
            let gait = library(&model).gait_for_speed(v).expect("gait");
            assert!((duration - gait.step_duration).abs() < 1e-9, "the schedule's steps follow: {in_use:?}");
        }
    }
}
