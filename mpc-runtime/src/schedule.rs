//! The contact schedule given by the user through a locomotion mode (Sec. III: the sequence of
//! contact modes and the switching times are fixed, not optimized).
//!
//! A schedule is a sequence of phases on absolute time. Walking and stepping in place alternate
//! single-support phases of one step duration (leg 0 stance first unless told otherwise), with an
//! optional double-support phase between steps; standing is double support forever. Changing the
//! mode keeps the phase that is under way and starts the new pattern at its end, so the robot is
//! never asked to lift a loaded foot mid-phase.
//!
//! The switching times follow the robot (our addition; the paper's schedule runs on a fixed
//! clock): a touchdown detected before its scheduled time ends the swing there
//! ([`ContactSchedule::touchdown`]), one that has not come by its time extends the swing
//! ([`ContactSchedule::extend_swing`]); either way every later phase moves by the same amount,
//! so step durations stay as the mode sets them.

use serde::{Deserialize, Serialize};

/// Times this close to a contact switch (s) are at the switch: far below any physical time, far
/// above the rounding of sums of times (about 1e-14 s at a minute). Without it, whether a grid
/// point or a measured time that meets a switch exactly lies before or after it was left to
/// rounding, and changed with the exponent of the time.
pub const SWITCH_TIE: f64 = 1e-9;
/// Which feet are in contact.
pub type Contact = [bool; 2];

/// A contact event measured on the robot (the driver's contact detector), for the schedule to
/// follow.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ContactEvent {
    /// `leg` touched down at time `t`.
    Touchdown {
        /// The leg.
        leg: usize,
        /// Robot time, s.
        t: f64,
    },
    /// The scheduled touchdown of `leg` has not come by time `t`.
    Late {
        /// The leg.
        leg: usize,
        /// Robot time, s.
        t: f64,
    },
}

/// A locomotion mode with its command.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "mode")]
pub enum Mode {
    /// Double support.
    Stand,
    /// Alternating single support without forward motion.
    StepInPlace {
        /// Duration of one single-support phase, s.
        step_duration: f64,
    },
    /// Walking at a commanded forward speed.
    Walk {
        /// Commanded forward speed, m/s.
        speed: f64,
        /// Duration of one single-support phase, s.
        step_duration: f64,
    },
}

impl Mode {
    /// Commanded forward speed.
    pub fn speed(&self) -> f64 {
        match self {
            Mode::Walk { speed, .. } => *speed,
            _ => 0.0,
        }
    }

    /// Step duration (None when standing).
    pub fn step_duration(&self) -> Option<f64> {
        match self {
            Mode::Stand => None,
            Mode::StepInPlace { step_duration } | Mode::Walk { step_duration, .. } => Some(*step_duration),
        }
    }

    /// Check the command: a finite speed, a finite step duration of at least
    /// [`MIN_STEP_DURATION`].
    pub fn validate(&self) -> Result<(), String> {
        if !self.speed().is_finite() {
            return Err(format!("{self:?}: the speed must be finite"));
        }
        match self.step_duration() {
            Some(d) if !(d.is_finite() && d >= MIN_STEP_DURATION) => {
                Err(format!("{self:?}: the step duration must be at least {MIN_STEP_DURATION} s"))
            }
            _ => Ok(()),
        }
    }
}

/// Shortest step duration a schedule accepts, s (a few shooting intervals of the MPC).
pub const MIN_STEP_DURATION: f64 = 0.05;

/// One phase of constant contact.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Phase {
    /// Start time, s.
    pub start: f64,
    /// End time, s (infinite for the last phase of a standing schedule).
    pub end: f64,
    /// Feet in contact.
    pub contact: Contact,
    /// The duration the mode gave the phase (s; `end - start` until the robot's touchdown
    /// re-times it).
    pub duration: f64,
}

impl Phase {
    fn new(start: f64, end: f64, contact: Contact) -> Self {
        Phase { start, end, contact, duration: end - start }
    }
}

/// A contact schedule on absolute time.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ContactSchedule {
    phases: Vec<Phase>,
    mode: Mode,
    double_support: f64,
}

impl ContactSchedule {
    /// A schedule of `mode` starting at `t0`, the first single-support phase with `first_stance`
    /// on the ground, and `double_support` seconds of double support between steps.
    ///
    /// # Panics
    /// If `mode` fails [`Mode::validate`] (a schedule of steps of no duration never ends).
    pub fn new(mode: Mode, t0: f64, first_stance: usize, double_support: f64) -> Self {
        if let Err(e) = mode.validate() {
            panic!("ContactSchedule::new: {e}");
        }
        let mut s = ContactSchedule { phases: Vec::new(), mode, double_support: double_support.max(0.0) };
        s.extend_from(t0, first_stance);
        s
    }

    /// The current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    fn extend_from(&mut self, t0: f64, first_stance: usize) {
        match self.mode.step_duration() {
            None => self.phases.push(Phase::new(t0, f64::INFINITY, [true, true])),
            Some(ts) => {
                let mut t = t0;
                let mut leg = first_stance;
                // Enough phases for any horizon; `extend` adds more on demand.
                for _ in 0..64 {
                    let mut c = [false; 2];
                    c[leg] = true;
                    self.phases.push(Phase::new(t, t + ts, c));
                    t += ts;
                    if self.double_support > 0.0 {
                        self.phases.push(Phase::new(t, t + self.double_support, [true, true]));
                        t += self.double_support;
                    }
                    leg = 1 - leg;
                }
            }
        }
    }

    /// Make sure the schedule covers `[.., t_end]`.
    pub fn extend(&mut self, t_end: f64) {
        while let Some(last) = self.phases.last().copied() {
            if last.end >= t_end {
                break;
            }
            let next_stance = if last.contact == [true, false] { 1 } else { 0 };
            self.extend_from(last.end, next_stance);
        }
    }

    /// Switch to `mode` at the end of the phase that contains `t` (immediately when standing).
    ///
    /// # Panics
    /// If `mode` fails [`Mode::validate`] (the driver and the command line check modes first).
    pub fn set_mode(&mut self, mode: Mode, t: f64) {
        self.set_mode_with_stance(mode, t, 0);
    }

    /// [`ContactSchedule::set_mode`], where stepping begins from double support with
    /// `first_stance` on the ground (from single support the legs keep alternating).
    ///
    /// # Panics
    /// If `mode` fails [`Mode::validate`].
    pub fn set_mode_with_stance(&mut self, mode: Mode, t: f64, first_stance: usize) {
        if let Err(e) = mode.validate() {
            panic!("ContactSchedule::set_mode: {e}");
        }
        if mode == self.mode {
            return;
        }
        let idx = self.phase_index(t);
        let cur = self.phases[idx];
        self.phases.truncate(idx + 1);
        let (start, next_stance) = if cur.contact == [true, true] {
            self.phases[idx].end = t;
            (t, first_stance.min(1))
        } else {
            (cur.end, if cur.contact[0] { 1 } else { 0 })
        };
        if cur.contact == [true, true] {
            self.phases.pop();
            if self.phases.is_empty() || self.phases.last().map(|p| p.end) != Some(start) {
                self.phases.push(Phase::new(cur.start.min(t), t, [true, true]));
            }
        }
        self.mode = mode;
        self.extend_from(start, next_stance);
    }

    /// Move every phase from index `i` on by `shift` seconds (the start of phase `i` included).
    fn shift_from(&mut self, i: usize, shift: f64) {
        for p in &mut self.phases[i..] {
            p.start += shift;
            p.end += shift;
        }
    }

    /// The swing phase of `leg` that contains `t`, or that ended at most `lookback` seconds
    /// before it: its index.
    fn swing_phase_near(&self, leg: usize, t: f64, lookback: f64) -> Option<usize> {
        let i = self.phase_index(t);
        let swings = |p: &Phase| !p.contact[leg] && p.contact[1 - leg];
        if swings(&self.phases[i]) && self.phases[i].start <= t {
            return Some(i);
        }
        (0..i).rev().take_while(|&j| self.phases[j].end >= t - lookback).find(|&j| swings(&self.phases[j]))
    }

    /// A touchdown of `leg` detected at `t`. If `leg` is swinging in the phase that contains
    /// `t` (the touchdown came early), that phase ends at `t` and every later phase moves
    /// earlier by the same amount. Returns the shift (s, negative), or `None` when the schedule
    /// already has `leg` on the ground at `t`.
    pub fn touchdown(&mut self, leg: usize, t: f64) -> Option<f64> {
        let i = self.phase_index(t);
        let p = self.phases[i];
        if p.contact[leg] || !p.contact[1 - leg] || t < p.start || t >= p.end {
            return None;
        }
        let shift = t - p.end;
        self.phases[i].end = t;
        self.shift_from(i + 1, shift);
        Some(shift)
    }

    /// The touchdown of `leg` has not come by `t`: the swing phase of `leg` that contains `t`
    /// (or that ended a moment ago) is extended to end no earlier than `t + lead`, but never
    /// more than `max_extension` s beyond its duration as scheduled (past that the schedule
    /// goes on as if the foot had landed). Every later phase moves by the same amount. Returns
    /// the extension made (s, > 0), or `None` when there is nothing to extend.
    pub fn extend_swing(&mut self, leg: usize, t: f64, lead: f64, max_extension: f64) -> Option<f64> {
        let i = self.swing_phase_near(leg, t, lead.max(0.0) + 0.05)?;
        let p = self.phases[i];
        let latest = p.start + p.duration + max_extension.max(0.0);
        let end = (t + lead).min(latest);
        if end <= p.end {
            return None;
        }
        let shift = end - p.end;
        self.phases[i].end = end;
        self.shift_from(i + 1, shift);
        Some(shift)
    }

    /// Drop phases that ended before `t` (keeps the schedule small in long runs).
    pub fn forget_before(&mut self, t: f64) {
        let keep = self.phases.iter().position(|p| p.end > t).unwrap_or(self.phases.len().saturating_sub(1));
        if keep > 1 {
            self.phases.drain(..keep - 1);
        }
    }

    fn phase_index(&self, t: f64) -> usize {
        // A time within rounding of a switch is at the switch (see `SWITCH_TIE`).
        match self.phases.iter().position(|p| t < p.end - SWITCH_TIE) {
            Some(i) => i,
            None => self.phases.len() - 1,
        }
    }

    /// The phase at time `t` (times before the first phase belong to it).
    pub fn phase_at(&self, t: f64) -> Phase {
        self.phases[self.phase_index(t)]
    }

    /// The first contact switch strictly after `t` (the end of the phase containing `t`).
    pub fn next_switch_after(&self, t: f64) -> f64 {
        let i = self.phase_index(t);
        let p = self.phases[i];
        if p.end > t {
            p.end
        } else {
            f64::INFINITY
        }
    }

    /// Contact at time `t`.
    pub fn contact_at(&self, t: f64) -> Contact {
        self.phase_at(t).contact
    }

    /// All phases.
    pub fn phases(&self) -> &[Phase] {
        &self.phases
    }

    /// The contiguous interval of contact (or swing, if `in_contact` is false) of `leg` around
    /// time `t`: `(start, end)`; ends are infinite where the schedule does not change.
    pub fn leg_interval(&self, leg: usize, t: f64, in_contact: bool) -> (f64, f64) {
        let i = self.phase_index(t);
        let same = |p: &Phase| p.contact[leg] == in_contact;
        let mut a = i;
        while a > 0 && same(&self.phases[a - 1]) {
            a -= 1;
        }
        let mut b = i;
        while b + 1 < self.phases.len() && same(&self.phases[b + 1]) {
            b += 1;
        }
        (self.phases[a].start, self.phases[b].end)
    }

    /// The next stance interval of `leg` that begins after time `t`.
    pub fn next_stance(&self, leg: usize, t: f64) -> Option<(f64, f64)> {
        let i = self.phase_index(t);
        let j = (i..self.phases.len()).find(|&j| self.phases[j].contact[leg] && self.phases[j].start > t)?;
        Some(self.leg_interval(leg, self.phases[j].start, true))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stepping_from_standing_begins_on_the_given_stance_leg_and_walking_keeps_alternating() {
        let mut s = ContactSchedule::new(Mode::Stand, 0.0, 0, 0.0);
        s.set_mode_with_stance(Mode::Walk { speed: 0.5, step_duration: 0.4 }, 1.0, 1);
        assert_eq!(s.contact_at(1.1), [false, true], "leg 1 stands first");
        assert_eq!(s.contact_at(1.5), [true, false]);
        // From single support the stance leg given does not matter: the legs alternate.
        s.set_mode_with_stance(Mode::Walk { speed: 0.3, step_duration: 0.5 }, 1.5, 1);
        assert_eq!(s.contact_at(1.7), [true, false], "the step under way finishes");
        assert_eq!(s.contact_at(1.9), [false, true]);
        assert!((s.phase_at(1.9).duration - 0.5).abs() < 1e-12);
    }

    #[test]
    fn walking_alternates_legs_and_mode_changes_wait_for_the_phase_end() {
        let mut s = ContactSchedule::new(Mode::Walk { speed: 0.5, step_duration: 0.4 }, 0.0, 0, 0.0);
        assert_eq!(s.contact_at(0.1), [true, false]);
        assert_eq!(s.contact_at(0.5), [false, true]);
        assert_eq!(s.leg_interval(1, 0.1, false), (0.0, 0.4));
        let (a, b) = s.next_stance(0, 0.1).unwrap();
        assert!((a - 0.8).abs() < 1e-12 && (b - 1.2).abs() < 1e-12);
        s.set_mode(Mode::Stand, 0.5);
        assert_eq!(s.contact_at(0.7), [false, true], "the step under way finishes");
        assert_eq!(s.contact_at(0.81), [true, true]);
        s.set_mode(Mode::StepInPlace { step_duration: 0.3 }, 2.0);
        assert_eq!(s.contact_at(1.5), [true, true]);
        assert_eq!(s.contact_at(2.1), [true, false]);
        assert_eq!(s.contact_at(2.35), [false, true]);
        s.extend(100.0);
        assert!(s.phase_at(99.0).end >= 99.0);
        s.forget_before(50.0);
        assert!(s.phases()[0].start <= 50.0 && s.phases()[1].end > 50.0, "old phases are dropped");
    }

    #[test]
    fn double_support_between_steps() {
        let s = ContactSchedule::new(Mode::StepInPlace { step_duration: 0.3 }, 1.0, 1, 0.1);
        assert_eq!(s.contact_at(1.1), [false, true]);
        assert_eq!(s.contact_at(1.35), [true, true]);
        assert_eq!(s.contact_at(1.45), [true, false]);
    }

    #[test]
    fn an_early_touchdown_ends_the_swing_and_moves_every_later_phase() {
        let mut s = ContactSchedule::new(Mode::Walk { speed: 0.5, step_duration: 0.4 }, 0.0, 0, 0.0);
        // Leg 1 swings on [0, 0.4]: it lands at 0.35.
        assert_eq!(s.touchdown(1, 0.35), Some(0.35 - 0.4));
        assert_eq!(s.contact_at(0.36), [false, true], "leg 1 stands, leg 0 swings from 0.35");
        let p = s.phase_at(0.36);
        assert!((p.start - 0.35).abs() < 1e-12 && (p.end - 0.75).abs() < 1e-12, "{p:?}");
        assert!((s.phase_at(1.0).start - 0.75).abs() < 1e-12, "later phases keep their durations");
        // A touchdown of a foot the schedule already has down changes nothing.
        assert_eq!(s.touchdown(1, 0.5), None);
        assert_eq!(s.touchdown(0, 0.1), None, "0.1 s is before the phase of the swing of leg 0");
    }

    #[test]
    fn a_late_touchdown_extends_the_swing_up_to_the_limit() {
        let mut s = ContactSchedule::new(Mode::Walk { speed: 0.5, step_duration: 0.4 }, 0.0, 0, 0.0);
        // At 0.398 the touchdown of leg 1 is due and has not come: the swing goes to 0.413.
        let ext = s.extend_swing(1, 0.398, 0.015, 0.1).expect("extended");
        assert!((ext - 0.013).abs() < 1e-12, "{ext}");
        assert_eq!(s.contact_at(0.41), [true, false], "still swinging");
        assert!((s.phase_at(0.5).start - 0.413).abs() < 1e-12);
        // Again and again, never beyond 0.4 + 0.1.
        for k in 0..20 {
            s.extend_swing(1, 0.41 + 0.01 * k as f64, 0.015, 0.1);
        }
        let p = s.phase_at(0.45);
        assert!((p.end - 0.5).abs() < 1e-12 && p.duration == 0.4, "{p:?}");
        assert_eq!(s.extend_swing(1, 0.5, 0.015, 0.1), None, "the limit is reached");
        // The touchdown then comes: the swing ends there.
        let mut s2 = ContactSchedule::new(Mode::Walk { speed: 0.5, step_duration: 0.4 }, 0.0, 0, 0.0);
        s2.extend_swing(1, 0.398, 0.015, 0.1);
        assert!(s2.touchdown(1, 0.405).is_some());
        assert_eq!(s2.contact_at(0.406), [false, true]);
        // The leg that stands is never "late".
        assert_eq!(s2.extend_swing(1, 0.6, 0.015, 0.1), None);
    }
}
