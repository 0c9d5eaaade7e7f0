//! What a MuJoCo trial watches from the ground truth: touchdowns (and step lengths) and falls.
//! Shared by `amber eval push` and `amber eval robust`.

use crate::backends::mujoco::MujocoRobot;

/// One touchdown.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Touchdown {
    /// Time, s.
    pub t: f64,
    /// Which foot (0 left, 1 right).
    pub foot: usize,
    /// Touchdown foot x minus the other foot's x, m.
    pub length: f64,
}

/// Touchdowns from MuJoCo's contacts: a foot that touches the ground after at least
/// [`TouchdownWatch::MIN_AIR`] in the air (shorter gaps are bounces).
#[derive(Clone, Debug)]
pub struct TouchdownWatch {
    contact: [bool; 2],
    lifted: [f64; 2],
    /// Touchdowns so far.
    pub steps: Vec<Touchdown>,
}

impl Default for TouchdownWatch {
    fn default() -> Self {
        TouchdownWatch { contact: [true, true], lifted: [f64::NEG_INFINITY; 2], steps: Vec::new() }
    }
}

impl TouchdownWatch {
    /// Shortest flight of a foot that counts as a step, s.
    pub const MIN_AIR: f64 = 0.08;

    /// Look at the robot at time `t`; the touchdown of this cycle, if any.
    pub fn update<const NQ: usize, const NJ: usize>(
        &mut self,
        t: f64,
        robot: &MujocoRobot<NQ, NJ>,
    ) -> Option<Touchdown> {
        let now = robot.foot_in_contact();
        let feet = robot.foot_positions();
        let mut new = None;
        for f in 0..2 {
            if self.contact[f] && !now[f] {
                self.lifted[f] = t;
            }
            if !self.contact[f] && now[f] && t - self.lifted[f] > Self::MIN_AIR {
                let td = Touchdown { t, foot: f, length: feet[f][0] - feet[1 - f][0] };
                self.steps.push(td);
                new = Some(td);
            }
        }
        self.contact = now;
        new
    }

    /// Over the touchdowns at or after `t`: the mean step length per landing foot (NaN where
    /// there is none) and the mean |difference of consecutive step lengths| (a limp; NaN with
    /// fewer than two steps).
    pub fn step_stats(&self, t: f64) -> ([f64; 2], f64) {
        let steps: Vec<&Touchdown> = self.steps.iter().filter(|s| s.t >= t).collect();
        let mean = |v: Vec<f64>| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
        let per_foot = core::array::from_fn(|f| mean(steps.iter().filter(|s| s.foot == f).map(|s| s.length).collect()));
        (per_foot, mean(steps.windows(2).map(|w| (w[1].length - w[0].length).abs()).collect()))
    }
}

/// A fall: the hip below `height` or the torso pitched past `tilt`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FallCheck {
    /// Lowest hip height, m.
    pub height: f64,
    /// Largest |torso pitch|, rad.
    pub tilt: f64,
}

impl Default for FallCheck {
    /// `amber eval push`'s: hip below 0.55 m or |pitch| above 0.7 rad.
    fn default() -> Self {
        FallCheck { height: 0.55, tilt: 0.7 }
    }
}

impl FallCheck {
    /// Why the state `q` (x, z, pitch, ...) at time `t` is a fall, or `None`.
    pub fn check(&self, t: f64, q: &[f64]) -> Option<String> {
        (q[1] < self.height || q[2].abs() > self.tilt)
            .then(|| format!("fell at t = {t:.2} s (hip {:.2} m, pitch {:+.2} rad)", q[1], q[2]))
    }
}
