//! The plan: what a receding-horizon planner publishes and a tracking controller consumes
//! (Fig. 3): the optimized trajectory, its Riccati feedback gains and a phase label per node
//! (for a legged robot, which feet are in contact). They share nothing else.

use std::sync::Arc;

use nalgebra::{SMatrix, SVector};

use crate::sqp::SqpSolver;
use crate::stats::SolveStats;

/// An optimized trajectory with its Riccati feedback; `P` labels each node's phase.
#[derive(Clone, Debug)]
pub struct Plan<const NX: usize, const NU: usize, P> {
    /// Time of node 0 (the measured state's time), s.
    pub t0: f64,
    /// Nominal shooting interval, s.
    pub dt: f64,
    /// Node times t_0..t_N (intervals may be cut at phase switches).
    pub times: Vec<f64>,
    /// States x_0..x_N.
    pub x: Vec<[f64; NX]>,
    /// Inputs u_0..u_{N-1}.
    pub u: Vec<[f64; NU]>,
    /// Feedback gains K_k of the last QP: du = K_k dx (Riccati).
    pub gains: Vec<SMatrix<f64, NU, NX>>,
    /// The phase of every node.
    pub phase: Vec<P>,
    /// Statistics of the solve that produced the plan.
    pub stats: SolveStats,
    /// Monotone plan number.
    pub seq: u64,
}

/// The plan interpolated at one time.
#[derive(Clone, Copy, Debug)]
pub struct PlanSample<const NX: usize, const NU: usize, P> {
    /// Interpolated state.
    pub x: [f64; NX],
    /// Interpolated input.
    pub u: [f64; NU],
    /// Interval index.
    pub k: usize,
    /// Phase of the interval.
    pub phase: P,
}

impl<const NX: usize, const NU: usize, P: Copy + PartialEq> Plan<NX, NU, P> {
    /// An empty plan with room for `n` intervals (what [`Plan::fill`] writes without allocating).
    pub fn with_capacity(n: usize) -> Self {
        Plan {
            t0: 0.0,
            dt: 0.0,
            times: Vec::with_capacity(n + 1),
            x: Vec::with_capacity(n + 1),
            u: Vec::with_capacity(n),
            gains: Vec::with_capacity(n),
            phase: Vec::with_capacity(n + 1),
            stats: SolveStats::default(),
            seq: 0,
        }
    }

    /// Overwrite the plan with the SQP's solution at `nodes` (time and phase of every node; the
    /// buffers are reused: no allocation once they have the horizon's size).
    pub fn fill(
        &mut self,
        (t0, dt): (f64, f64),
        nodes: impl Iterator<Item = (f64, P)> + Clone,
        sqp: &SqpSolver<NX, NU>,
        stats: SolveStats,
        seq: u64,
    ) {
        self.t0 = t0;
        self.dt = dt;
        self.times.clear();
        self.times.extend(nodes.clone().map(|n| n.0));
        self.phase.clear();
        self.phase.extend(nodes.map(|n| n.1));
        self.x.clear();
        self.x.extend(sqp.xs.iter().map(|v| -> [f64; NX] { core::array::from_fn(|i| v[i]) }));
        self.u.clear();
        self.u.extend(sqp.us.iter().map(|v| -> [f64; NU] { core::array::from_fn(|i| v[i]) }));
        self.gains.clone_from(&sqp.gains);
        self.stats = stats;
        self.seq = seq;
    }

    /// Number of intervals.
    pub fn horizon(&self) -> usize {
        self.u.len()
    }

    /// End time of the plan.
    pub fn end_time(&self) -> f64 {
        self.times[self.horizon()]
    }

    /// Interval k with t_k <= t < t_{k+1} (clamped to the plan).
    fn interval(&self, t: f64) -> usize {
        self.times.partition_point(|&tk| tk <= t).saturating_sub(1).min(self.horizon() - 1)
    }

    /// The planned phase at `t` (clamped to the plan), without interpolating the rest.
    pub fn phase_at(&self, t: f64) -> P {
        self.phase[self.interval(t)]
    }

    /// Interpolate at `t` (clamped to the plan): states and inputs linearly between nodes.
    pub fn sample(&self, t: f64) -> PlanSample<NX, NU, P> {
        let n = self.horizon();
        let ts = &self.times;
        let k = self.interval(t);
        let a = ((t - ts[k]) / (ts[k + 1] - ts[k])).clamp(0.0, 1.0);
        let x = core::array::from_fn(|i| (1.0 - a) * self.x[k][i] + a * self.x[k + 1][i]);
        let u = if k + 1 < n {
            core::array::from_fn(|i| (1.0 - a) * self.u[k][i] + a * self.u[k + 1][i])
        } else {
            self.u[k]
        };
        PlanSample { x, u, k, phase: self.phase[k] }
    }

    /// Whether interval `k` touches a phase switch of the plan (it ends where the phase
    /// changes, or starts there).
    pub fn near_switch(&self, k: usize) -> bool {
        let c = |i: usize| self.phase.get(i).copied();
        c(k) != c(k + 1) || (k > 0 && c(k - 1) != c(k))
    }

    /// The input with Riccati feedback at measured state `x_meas`: u* + K (x_meas - x*). On the
    /// intervals next to a phase switch ([`Plan::near_switch`]) the plain u*: there the gains
    /// carry the sensitivity of the predicted switch (for a biped, the impact map's at the
    /// predicted touchdown), and the real switch, milliseconds off the plan, makes
    /// `x_meas - x*` jump (measured in MuJoCo with the feedback on every interval: 700 N m asked
    /// for at every touchdown, 4-8 saturated cycles a second).
    pub fn feedback_input(&self, sample: &PlanSample<NX, NU, P>, x_meas: &[f64; NX]) -> [f64; NU] {
        if self.near_switch(sample.k) {
            return sample.u;
        }
        let dx = SVector::<f64, NX>::from_fn(|i, _| x_meas[i] - sample.x[i]);
        let du = self.gains[sample.k] * dx;
        core::array::from_fn(|i| sample.u[i] + du[i])
    }
}

/// A shared slot holding the latest plan: the planner publishes, the controller reads; the
/// slot is held for an `Arc` clone or swap, and a controller that must never wait reads it with
/// [`PlanSlot::try_latest`].
#[derive(Debug)]
pub struct PlanSlot<T> {
    inner: std::sync::Mutex<Option<Arc<T>>>,
}

impl<T> Default for PlanSlot<T> {
    fn default() -> Self {
        PlanSlot { inner: std::sync::Mutex::new(None) }
    }
}

impl<T> PlanSlot<T> {
    /// Publish a plan (the one it replaces is dropped after the slot is released).
    pub fn publish(&self, plan: Arc<T>) {
        let old = self.inner.lock().unwrap_or_else(|e| e.into_inner()).replace(plan);
        drop(old);
    }

    /// The latest plan, if any.
    pub fn latest(&self) -> Option<Arc<T>> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }

    /// The latest plan without waiting: `None` when the publisher holds the slot at this
    /// instant (the caller keeps the plan it has and asks again next cycle). std's mutex has no
    /// priority inheritance: a real-time control thread that waited here for an MPC thread of
    /// lower priority, preempted while publishing, would wait as long as the MPC thread does.
    pub fn try_latest(&self) -> Option<Option<Arc<T>>> {
        match self.inner.try_lock() {
            Ok(g) => Some(g.clone()),
            Err(std::sync::TryLockError::Poisoned(e)) => Some(e.into_inner().clone()),
            Err(std::sync::TryLockError::WouldBlock) => None,
        }
    }
}
#[cfg(test)]
mod tests {
    use super::*;

    const NX: usize = 14;
    const NU: usize = 8;
    /// A biped's phase: which feet are in contact.
    type TestPlan = Plan<NX, NU, [bool; 2]>;

    /// Four intervals, the phase switching from node 2 to node 3; gains K = 2 everywhere.
    fn plan() -> TestPlan {
        let n = 4;
        let single = [true, false];
        Plan {
            t0: 0.0,
            dt: 0.01,
            times: (0..=n).map(|k| 0.01 * k as f64).collect(),
            x: vec![[0.0; NX]; n + 1],
            u: vec![[1.0; NU]; n],
            gains: vec![SMatrix::from_element(2.0); n],
            phase: vec![single, single, single, [true, true], [true, true]],
            stats: SolveStats::default(),
            seq: 0,
        }
    }

    /// A reader that must not wait (the control thread) gets `None` while the publisher holds
    /// the slot, the plan once it is free.
    #[test]
    fn try_latest_does_not_wait_for_the_publisher() {
        let slot = PlanSlot::default();
        assert_eq!(slot.try_latest().map(|p| p.is_none()), Some(true));
        slot.publish(Arc::new(TestPlan { seq: 7, ..plan() }));
        let held = slot.inner.lock().unwrap();
        assert!(slot.try_latest().is_none(), "busy: no wait, no plan");
        drop(held);
        assert_eq!(slot.try_latest().flatten().map(|p| p.seq), Some(7));
    }

    #[test]
    fn the_feedback_is_u_star_plus_k_dx_away_from_contact_switches() {
        let p = plan();
        let x = [0.5; NX];
        // Interval 0: u* + K dx = 1 + 2 * 14 * 0.5.
        let u = p.feedback_input(&p.sample(0.005), &x);
        assert!(u.iter().all(|&v| (v - (1.0 + 2.0 * NX as f64 * 0.5)).abs() < 1e-12), "{u:?}");
        // Intervals 2 (ends at the switch) and 3 (starts there): u* alone.
        assert_eq!((0..4).map(|k| p.near_switch(k)).collect::<Vec<_>>(), [false, false, true, true]);
        for t in [0.025, 0.035] {
            let s = p.sample(t);
            assert!(p.near_switch(s.k), "interval {}", s.k);
            assert_eq!(p.feedback_input(&s, &x), s.u);
        }
    }
}
