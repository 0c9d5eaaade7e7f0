//! Solver statistics: those of one solve, and a run's in bounded memory ([`SolveHistory`]).

use serde::Serialize;

/// Why an SQP solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    /// Step and cost change below their tolerances.
    Converged,
    /// The iteration cap was reached.
    MaxIterations,
    /// The line search found no acceptable step (the last accepted iterate is kept).
    LineSearchFailed,
}

/// Statistics of one MPC solve.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct SolveStats {
    /// SQP iterations done.
    pub iterations: usize,
    /// Total solve time, s.
    pub total_time: f64,
    /// Wall time in linearization and cost/constraint assembly, s: each linearization round
    /// up to the end of the calling thread's own share (the threads linearize in parallel).
    pub linearization_time: f64,
    /// Wall time in the QP solver, s: the part of the Riccati backward recursion not hidden
    /// behind the linearization (the rest of the round), plus the forward pass.
    pub qp_time: f64,
    /// Wall time in the line search, s (trial evaluations; a full step linearized before its
    /// acceptance counts as the next iteration's linearization and QP).
    pub line_search_time: f64,
    /// Wall time of the solve's linearization rounds (each: every stage linearized and, with
    /// the Riccati solver, the backward recursion run part by part behind it), s.
    pub round_time: f64,
    /// Core time the team's threads worked in those rounds (linearization plus recursion, summed
    /// over the threads), s: `round_busy / (threads * round_time)` is how busy the team kept.
    pub round_busy: f64,
    /// Of `round_busy`, the Riccati backward recursion's share, s: one sequential chain over the
    /// horizon, so a round lasts at least this long (plus the last part's linearization).
    pub recursion_chain: f64,
    /// Threads the rounds ran on (the solving thread included).
    pub threads: usize,
    /// Cost of the final iterate (running + terminal).
    pub cost: f64,
    /// Dynamics defects + equality violation (L1) of the final iterate.
    pub constraint_violation: f64,
    /// Largest dynamics defect (inf-norm).
    pub max_defect: f64,
    /// Largest equality residual (inf-norm-ish: L1 per node, max over nodes).
    pub max_equality: f64,
    /// Norm of the last accepted step (scaled by its step length).
    pub step_norm: f64,
    /// Last accepted line-search step length.
    pub step_length: f64,
    /// How the solve ended.
    pub termination: Option<Termination>,
}

/// Solves kept in a [`SolveHistory`]'s window: 4096 (41 s at 100 Hz, 0.5 MB).
pub const SOLVE_WINDOW: usize = 4096;

/// The statistics of a run's solves in bounded memory: running aggregates over every solve, and
/// the last [`SOLVE_WINDOW`] solves' statistics (percentiles, benchmarks). Recording a solve
/// does not allocate (the window is allocated once, at the first solve).
#[derive(Clone, Debug, Default)]
pub struct SolveHistory {
    solves: u64,
    sum_time: f64,
    max_time: f64,
    sum_iterations: u64,
    min_iterations: usize,
    max_iterations: usize,
    window: Vec<SolveStats>,
    /// Next slot of `window` to overwrite once it is full.
    next: usize,
}

impl SolveHistory {
    /// Record one solve.
    pub fn record(&mut self, s: &SolveStats) {
        if self.solves == 0 {
            self.min_iterations = s.iterations;
            self.window.reserve_exact(SOLVE_WINDOW);
        }
        self.solves += 1;
        self.sum_time += s.total_time;
        self.max_time = self.max_time.max(s.total_time);
        self.sum_iterations += s.iterations as u64;
        self.min_iterations = self.min_iterations.min(s.iterations);
        self.max_iterations = self.max_iterations.max(s.iterations);
        if self.window.len() < SOLVE_WINDOW {
            self.window.push(*s);
        } else {
            self.window[self.next] = *s;
            self.next = (self.next + 1) % SOLVE_WINDOW;
        }
    }

    /// Solves recorded.
    pub fn solves(&self) -> u64 {
        self.solves
    }

    /// Mean solve time over every solve (s; 0 before the first).
    pub fn mean_time(&self) -> f64 {
        if self.solves == 0 {
            0.0
        } else {
            self.sum_time / self.solves as f64
        }
    }

    /// Largest solve time (s).
    pub fn max_time(&self) -> f64 {
        self.max_time
    }

    /// Mean SQP iterations per solve.
    pub fn mean_iterations(&self) -> f64 {
        if self.solves == 0 {
            0.0
        } else {
            self.sum_iterations as f64 / self.solves as f64
        }
    }

    /// Fewest and most SQP iterations of a solve.
    pub fn iteration_range(&self) -> (usize, usize) {
        (self.min_iterations, self.max_iterations)
    }

    /// The last solve's statistics.
    pub fn last(&self) -> Option<&SolveStats> {
        if self.window.len() < SOLVE_WINDOW {
            self.window.last()
        } else {
            self.window.get((self.next + SOLVE_WINDOW - 1) % SOLVE_WINDOW)
        }
    }

    /// The window's solves, oldest first (the last `min(solves, SOLVE_WINDOW)`).
    pub fn window(&self) -> Vec<SolveStats> {
        let (newer, older) = self.window.split_at(self.next);
        older.iter().chain(newer).copied().collect()
    }

    /// The `p`-quantile (0..=1) of the solve time over the window (s; NaN when empty).
    pub fn time_quantile(&self, p: f64) -> f64 {
        let mut t: Vec<f64> = self.window.iter().map(|s| s.total_time).collect();
        quantile(&mut t, p)
    }
}

/// The `p`-quantile (0..=1, nearest rank) of `v`, sorting it in place (NaN when empty).
pub fn quantile(v: &mut [f64], p: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p.clamp(0.0, 1.0)).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_keeps_the_last_solves_in_order_and_the_aggregates_all() {
        let mut h = SolveHistory::default();
        let n = SOLVE_WINDOW + 10;
        for k in 0..n {
            h.record(&SolveStats { total_time: k as f64, iterations: k % 3 + 1, ..Default::default() });
        }
        assert_eq!(h.solves(), n as u64);
        let w = h.window();
        assert_eq!(w.len(), SOLVE_WINDOW);
        assert_eq!(w[0].total_time, 10.0);
        assert_eq!(w[SOLVE_WINDOW - 1].total_time, (n - 1) as f64);
        assert_eq!(h.last().unwrap().total_time, (n - 1) as f64);
        assert_eq!(h.max_time(), (n - 1) as f64);
        assert_eq!(h.mean_time(), (n - 1) as f64 / 2.0);
        assert_eq!(h.iteration_range(), (1, 3));
        assert_eq!(h.time_quantile(0.0), 10.0);
        assert_eq!(h.time_quantile(1.0), (n - 1) as f64);
    }
}
