//! Plots of a simulated run (`amber run --plot`, `amber eval push`, `amber demo`): states,
//! torques and contact forces against time with the pushes marked (like the paper's Fig. 5), and
//! a stick-figure strip of the walk. Both read a [`Trace`], MuJoCo's ground truth sampled during
//! the run.

use models::Model;

use crate::plot::{Axes, Figure, PALETTE};

/// What a run records (every 10 ms): MuJoCo's truth and the torques written. Unbounded by
/// default ([`Trace::default`], short runs); [`Trace::windowed`] keeps memory bounded over a long
/// run: the last `window` seconds, the pinned intervals (a push and its response) and the first
/// sample. `NQ` coordinates, `NJ` joints (AMBER-3M's by default).
#[derive(Clone, Debug)]
pub struct Trace<const NQ: usize = { models::NQ }, const NJ: usize = { models::NJ }> {
    /// Times, s.
    pub t: Vec<f64>,
    /// Generalized coordinates.
    pub q: Vec<[f64; NQ]>,
    /// Their rates.
    pub qd: Vec<[f64; NQ]>,
    /// Joint torques written to the robot, N m.
    pub tau: Vec<[f64; NJ]>,
    /// Contact forces (x, z) on the left and right foot, N.
    pub forces: Vec<[[f64; 2]; 2]>,
    /// The first sample's time and coordinates (kept when the window has moved past it).
    pub first: Option<(f64, [f64; NQ])>,
    /// Seconds kept before the last sample (`None`: everything).
    window: Option<f64>,
    /// Intervals (s) kept whatever the window.
    pinned: Vec<(f64, f64)>,
    /// Samples at which the old ones are dropped next.
    compact_at: usize,
}

/// Samples a windowed trace holds at least before it drops old ones.
const MIN_COMPACT: usize = 1024;

// By hand: `[T; N]` has no `Default` for a generic length.
impl<const NQ: usize, const NJ: usize> Default for Trace<NQ, NJ> {
    fn default() -> Self {
        Trace {
            t: Vec::new(),
            q: Vec::new(),
            qd: Vec::new(),
            tau: Vec::new(),
            forces: Vec::new(),
            first: None,
            window: None,
            pinned: Vec::new(),
            compact_at: 0,
        }
    }
}

impl<const NQ: usize, const NJ: usize> Trace<NQ, NJ> {
    /// A trace that keeps the last `window` seconds and the `pinned` intervals: at most twice
    /// the samples of those (old ones are dropped in batches, so that recording stays O(1)).
    pub fn windowed(window: f64, pinned: Vec<(f64, f64)>) -> Self {
        Trace { window: Some(window), pinned, compact_at: MIN_COMPACT, ..Default::default() }
    }

    /// Append one sample.
    pub fn record(&mut self, t: f64, q: [f64; NQ], qd: [f64; NQ], tau: [f64; NJ], forces: [[f64; 2]; 2]) {
        self.first.get_or_insert((t, q));
        self.t.push(t);
        self.q.push(q);
        self.qd.push(qd);
        self.tau.push(tau);
        self.forces.push(forces);
        if self.window.is_some() && self.t.len() >= self.compact_at {
            self.compact();
        }
    }

    /// Drop the samples outside the window and the pinned intervals.
    fn compact(&mut self) {
        let Some(w) = self.window else { return };
        let from = self.end() - w;
        let keep: Vec<bool> =
            self.t.iter().map(|&t| t >= from || self.pinned.iter().any(|&(a, b)| t >= a && t <= b)).collect();
        fn retain<T>(v: &mut Vec<T>, keep: &[bool]) {
            let mut i = 0;
            v.retain(|_| {
                i += 1;
                keep[i - 1]
            });
        }
        retain(&mut self.t, &keep);
        retain(&mut self.q, &keep);
        retain(&mut self.qd, &keep);
        retain(&mut self.tau, &keep);
        retain(&mut self.forces, &keep);
        self.compact_at = (2 * self.t.len()).max(MIN_COMPACT);
    }

    /// Time of the last sample (0 when empty).
    pub fn end(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }
}

/// The finite range of some values.
pub fn range_of<'a>(v: impl Iterator<Item = &'a f64>) -> (f64, f64) {
    v.fold(
        (f64::INFINITY, f64::NEG_INFINITY),
        |(lo, hi), &x| if x.is_finite() { (lo.min(x), hi.max(x)) } else { (lo, hi) },
    )
}

/// The `p` and `1 - p` quantiles of the finite values (infinite when there are none).
fn percentile_range<'a>(v: impl Iterator<Item = &'a f64>, p: f64) -> (f64, f64) {
    let mut v: Vec<f64> = v.copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::INFINITY, f64::NEG_INFINITY);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(p), at(1.0 - p))
}

/// Vertical dashed lines at every push's start and end on axes whose y range is `lo..hi`.
fn mark_pushes(ax: &mut Axes, pushes: &[(f64, f64)], lo: f64, hi: f64) {
    if !(lo.is_finite() && hi.is_finite()) {
        return;
    }
    for &(a, b) in pushes {
        for t in [a, b] {
            let s = ax.line("", &[t, t], &[lo, hi], Some("#999999"));
            s.dashed = true;
            s.width = 1.0;
        }
    }
}

/// States, joint angles, rates and torques, and both feet's contact forces over `window` (s),
/// the pushes (start, end) marked: the paper's Fig. 5. The joints are named as `model`'s.
pub fn response_figure<const NQ: usize, const NJ: usize>(
    model: &Model,
    title: &str,
    tr: &Trace<NQ, NJ>,
    window: (f64, f64),
    pushes: &[(f64, f64)],
) -> Figure {
    let idx: Vec<usize> = (0..tr.t.len()).filter(|&i| tr.t[i] >= window.0 && tr.t[i] <= window.1).collect();
    let ts: Vec<f64> = idx.iter().map(|&i| tr.t[i]).collect();
    let mut fig = Figure::new(title, 3, 2);
    let col = |f: &dyn Fn(usize) -> f64| -> Vec<f64> { idx.iter().map(|&i| f(i)).collect() };
    {
        let ax = fig.axes(0, 0);
        ax.title = "base: forward speed, hip height, pitch".into();
        ax.xlabel = "t (s)".into();
        let v = col(&|i| tr.qd[i][0]);
        let z = col(&|i| tr.q[i][1]);
        let p = col(&|i| tr.q[i][2]);
        ax.line("x_dot (m/s)", &ts, &v, None);
        ax.line("z (m)", &ts, &z, None);
        ax.line("pitch (rad)", &ts, &p, None);
        let (lo, hi) = range_of(v.iter().chain(&z).chain(&p));
        mark_pushes(ax, pushes, lo, hi);
    }
    // (row, column, title, unit, value at (sample, joint)).
    type Panel<'a> = (usize, usize, &'a str, &'a str, &'a dyn Fn(usize, usize) -> f64);
    let panels: [Panel; 3] = [
        (0, 1, "joint angles", "rad", &|i, j| tr.q[i][3 + j]),
        (1, 0, "joint torques (written)", "N m", &|i, j| tr.tau[i][j]),
        (1, 1, "joint rates", "rad/s", &|i, j| tr.qd[i][3 + j]),
    ];
    for (row, c, title, unit, value) in panels {
        let ax = fig.axes(row, c);
        ax.title = title.into();
        ax.xlabel = "t (s)".into();
        ax.ylabel = unit.into();
        let mut all = Vec::new();
        for (j, joint) in model.joints.iter().enumerate().take(NJ) {
            let name = joint.name.as_str();
            let y = col(&|i| value(i, j));
            ax.line(name, &ts, &y, None);
            all.extend(y);
        }
        let (lo, hi) = range_of(all.iter());
        mark_pushes(ax, pushes, lo, hi);
    }
    for (c, (foot, name)) in [(0usize, "left"), (1, "right")].into_iter().enumerate() {
        let ax = fig.axes(2, c);
        ax.title = format!("{name} foot contact force (MuJoCo)");
        ax.xlabel = "t (s)".into();
        ax.ylabel = "N".into();
        let fx = col(&|i| tr.forces[i][foot][0]);
        let fz = col(&|i| tr.forces[i][foot][1]);
        ax.line("f_x", &ts, &fx, Some(PALETTE[0]));
        ax.line("f_z", &ts, &fz, Some(PALETTE[1]));
        let (lo, hi) = range_of(fx.iter().chain(&fz));
        // The touchdown impulses (MuJoCo's contact force over a step or two, thousands of N)
        // would flatten the stance forces the plot is for: the range is the forces' 1st..99th
        // percentile, and the clipped peaks are named in the title.
        let (plo, phi) = percentile_range(fx.iter().chain(&fz), 0.01);
        if plo.is_finite() && (lo < plo || hi > phi) {
            let margin = 0.15 * (phi - plo).max(50.0);
            let ylim = (plo - margin, phi + margin);
            if lo < ylim.0 || hi > ylim.1 {
                ax.ylim = Some(ylim);
                ax.title = format!("{name} foot contact force (MuJoCo; peaks to {:.0} N cut)", hi.max(-lo));
            }
        }
        let (lo, hi) = ax.ylim.unwrap_or((lo, hi));
        mark_pushes(ax, pushes, lo, hi);
    }
    fig
}

/// A stick-figure strip of the walk over `window` (s), one figure every `every` s; during a
/// push a red arrow at the torso.
pub fn stick_strip<const NQ: usize, const NJ: usize>(
    model: &Model,
    title: &str,
    tr: &Trace<NQ, NJ>,
    window: (f64, f64),
    every: f64,
    pushes: &[(f64, f64)],
) -> Figure {
    let mut fig = Figure::new(title, 1, 1);
    fig.width = 1400.0;
    fig.row_height = 320.0;
    let ax = fig.axes(0, 0);
    ax.title = format!(
        "every {every} s (grey: torso, blue: left leg, orange: right leg{})",
        if pushes.is_empty() { "" } else { "; red: the push" }
    );
    ax.xlabel = "x (m)".into();
    ax.ylabel = "z (m)".into();
    ax.equal_aspect = true;
    let mut next = window.0;
    let (mut x_lo, mut x_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (i, &ti) in tr.t.iter().enumerate() {
        if ti + 1e-9 < next || ti > window.1 {
            continue;
        }
        next += every.max(0.01);
        let q = tr.q[i];
        crate::plot::stick_figure(ax, model, &q);
        if pushes.iter().any(|&(a, b)| ti >= a && ti <= b) {
            let (s, c) = q[2].sin_cos();
            let p = [q[0] + 0.3 * s, q[1] + 0.3 * c];
            ax.polyline(&[[p[0] - 0.14, p[1]], p], "#cc0000", 2.0);
        }
        x_lo = x_lo.min(q[0]);
        x_hi = x_hi.max(q[0]);
    }
    if x_lo.is_finite() {
        ax.polyline(&[[x_lo - 0.4, 0.0], [x_hi + 0.4, 0.0]], "#000000", 1.0);
    }
    fig
}

#[cfg(test)]
mod tests {
    use super::*;
    use models::{NJ, NQ};

    /// A walk's contact force: 200 N of stance with a touchdown spike of 6 kN every 500 samples;
    /// the force panel's range leaves the spikes out and says so in its title.
    #[test]
    fn touchdown_spikes_are_cut_from_the_contact_force_range() {
        let mut tr = Trace::default();
        for i in 0..2000 {
            let fz = if i % 500 == 0 { 6000.0 } else { 200.0 + (i % 7) as f64 };
            tr.record(i as f64 * 0.001, [0.0; NQ], [0.0; NQ], [0.0; NJ], [[5.0, fz], [0.0, 0.0]]);
        }
        assert_eq!(percentile_range([1.0, f64::NAN, 3.0, 2.0].iter(), 0.0), (1.0, 3.0));
        let fig = response_figure(&Model::amber3m(), "t", &tr, (0.0, 2.0), &[]);
        let svg = fig.to_svg();
        assert!(svg.contains("peaks to 6000 N cut"), "the title names the cut peak");
        let (lo, hi) = fig_ylim(&fig, "left foot contact force");
        assert!(lo < 0.0 && (206.0..400.0).contains(&hi), "range {lo}..{hi}");
    }

    fn fig_ylim(fig: &Figure, title: &str) -> (f64, f64) {
        fig.axes_iter().find(|a| a.title.starts_with(title)).and_then(|a| a.ylim).expect("a cut range")
    }

    #[test]
    fn a_windowed_trace_keeps_the_window_the_pins_and_the_first_sample_in_bounded_memory() {
        let mut tr = Trace::windowed(10.0, vec![(100.0, 105.0)]);
        let mut most = 0;
        // One hour at 100 Hz.
        for i in 0..360_000 {
            let t = i as f64 * 0.01;
            tr.record(t, [t; NQ], [0.0; NQ], [0.0; NJ], [[0.0; 2]; 2]);
            most = most.max(tr.t.len());
        }
        // Window (1000 samples) + pin (501), at most twice that between compactions.
        assert!(most <= 2 * 1501 + MIN_COMPACT, "{most} samples held");
        assert_eq!(tr.first, Some((0.0, [0.0; NQ])));
        assert!((tr.end() - 3599.99).abs() < 1e-9);
        let last10 = tr.t.iter().filter(|&&t| t >= 3589.99 - 1e-9).count();
        assert_eq!(last10, 1001);
        let pinned = tr.t.iter().filter(|&&t| (100.0..=105.0).contains(&t)).count();
        assert!(pinned >= 500, "{pinned} pinned samples");
        assert!(tr.t.windows(2).all(|w| w[0] < w[1]));
        assert!(tr.t.iter().zip(&tr.q).all(|(t, q)| q[0] == *t));
    }
}
