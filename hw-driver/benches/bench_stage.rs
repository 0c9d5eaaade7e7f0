//! Per-node timing of the problem's stage functions, `BipedOcp::linearize_stage` and
//! `BipedOcp::evaluate_stage`, on realistic nodes: a short closed-loop walk (Table I's,
//! `hw_driver::bench::walk`: 0.5 m/s, heuristic reference, 2 s horizon, 10 SQP iterations, the
//! driver on the nominal robot) gives the last solve's problem ([`Mpc::problem`]) and the plan's
//! states and inputs, and every stage of the horizon is linearized and evaluated many times.
//!
//! ```sh
//! cargo bench -p hw-driver --bench bench_stage [-- --dump FILE | --compare FILE | --batches N | --sweep]
//! ```
//!
//! (A bench target, not an example: `cargo test` builds every example, and this one instantiates
//! the MPC once more; clippy's `--all-targets` checks it.)
//!
//! `--dump FILE` writes every output (stage matrices, successors, values) to FILE;
//! `--compare FILE` reports the largest difference from such a file (to check that an
//! optimisation changes results at rounding level only). `--sweep` times, on one thread, what an
//! SQP iteration does per stage (linearize into the QP's own stage storage, the Riccati backward
//! and forward passes) over horizons of 8 to 266 stages (the walk's stages repeated), so that a
//! cost per stage that grows with the horizon (the data outgrowing a cache) shows.

use std::hint::black_box;
use std::time::Instant;

use nalgebra::SVector;

use models::{NU, NX};
use mpc_runtime::problem::{BipedOcp, ShootingProblem};
use mpc_runtime::qp::{OcpQp, QpSolution, RiccatiSolver, SolutionSegment, Stage};
use mpc_runtime::Mpc;

/// Timed batches (the figure is the median batch; `--batches N` for more, e.g. to profile) and
/// sweeps over the horizon per batch.
const BATCHES: usize = 15;
const SWEEPS: usize = 60;

/// The problem (the MPC's, of its last solve) and the trajectory it is linearized about.
struct Workload {
    mpc: Mpc,
    xs: Vec<SVector<f64, NX>>,
    us: Vec<SVector<f64, NU>>,
}

impl Workload {
    fn ocp(&self) -> &BipedOcp {
        self.mpc.problem()
    }
}

/// Walk for `seconds` in closed loop (the first second settling into the gait, as Table I's
/// walk) and keep the last solve's problem and trajectory.
fn workload(seconds: f64) -> Workload {
    let settle = mpc_runtime::bench::SETTLE_SOLVES as f64 * hw_driver::backends::nominal::MPC_PERIOD;
    let mpc = hw_driver::bench::walk(2.0, true, seconds - settle).unwrap_or_else(|e| panic!("{e}"));
    let plan = mpc.last_plan().expect("the walk solved at least once").clone();
    Workload {
        xs: plan.x.iter().map(|x| SVector::from_column_slice(x)).collect(),
        us: plan.u.iter().map(|u| SVector::from_column_slice(u)).collect(),
        mpc,
    }
}

/// Median and fastest over batches of the time per node of `f` applied to every node of the
/// horizon, ns (the fastest batch is the least disturbed by other processes on the machine).
fn time_per_node(n: usize, batches: usize, mut f: impl FnMut(usize)) -> (f64, f64) {
    let mut times: Vec<f64> = (0..batches)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..SWEEPS {
                for k in 0..n {
                    f(k);
                }
            }
            t.elapsed().as_secs_f64() * 1e9 / (SWEEPS * n) as f64
        })
        .collect();
    times.sort_by(f64::total_cmp);
    (times[batches / 2], times[0])
}

/// Every output of both stage functions, flattened.
fn outputs(w: &Workload) -> Vec<f64> {
    let mut out = Vec::new();
    let mut st = Stage::<NX, NU>::zeros();
    for k in 0..w.ocp().horizon() {
        let v = w.ocp().linearize_stage(k, &w.xs[k], &w.us[k], &mut st);
        for m in [st.A.as_slice(), st.B.as_slice(), st.b.as_slice(), st.Q.as_slice(), st.S.as_slice()] {
            out.extend_from_slice(m);
        }
        for m in [st.R.as_slice(), st.q.as_slice(), st.r.as_slice()] {
            out.extend_from_slice(m);
        }
        out.push(st.eq.n_eq as f64);
        for i in 0..st.eq.n_eq {
            out.extend(st.eq.C.row(i).iter());
            out.extend(st.eq.D.row(i).iter());
            out.push(st.eq.e[i]);
        }
        out.extend([v.cost, v.eq_violation]);
        let (succ, v) = w.ocp().evaluate_stage(k, &w.xs[k], &w.us[k]);
        out.extend_from_slice(succ.as_slice());
        out.extend([v.cost, v.eq_violation]);
    }
    out
}

/// Per stage and iteration on one thread, ns (fastest of `batches` batches): the linearization
/// into the QP's storage, the Riccati backward pass and the forward pass, over `n` stages (stage
/// `k` linearized at the walk's stage `k mod N`).
fn sweep_iteration(w: &Workload, n: usize, batches: usize) -> [f64; 3] {
    let ocp = w.ocp();
    let big_n = ocp.horizon();
    let mut qp = OcpQp::<NX, NU>::zeros(n);
    let mut ric = RiccatiSolver::<NX, NU>::new(n);
    ric.set_multipliers(false);
    let mut sol = QpSolution::<NX, NU>::zeros(n);
    let (mut qn, mut pn) = (qp.Q_N, qp.q_N);
    ocp.linearize_terminal(&w.xs[big_n], &mut qn, &mut pn);
    (qp.Q_N, qp.q_N) = (qn, pn);
    let sweeps = (20_000 / n).max(4);
    let mut best = [f64::INFINITY; 3];
    for _ in 0..batches {
        let mut t = [0.0; 3];
        for _ in 0..sweeps {
            let t0 = Instant::now();
            for (k, st) in qp.stages.iter_mut().enumerate() {
                let kk = k % big_n;
                black_box(ocp.linearize_stage(kk, &w.xs[kk], &w.us[kk], st));
                st.b -= w.xs[kk + 1];
            }
            let t1 = Instant::now();
            ric.backward_segment(0, &qp.stages, Some((&qp.Q_N, &qp.q_N))).expect("backward pass");
            let t2 = Instant::now();
            let seg = SolutionSegment { dx: &mut sol.dx, du: &mut sol.du, lambda: &mut sol.lambda, nu: &mut sol.nu };
            black_box(ric.forward_segment(0, &qp.stages, &qp.dx0, seg).expect("forward pass"));
            let t3 = Instant::now();
            for (i, d) in [t1 - t0, t2 - t1, t3 - t2].iter().enumerate() {
                t[i] += d.as_secs_f64();
            }
        }
        for i in 0..3 {
            best[i] = best[i].min(t[i] * 1e9 / (sweeps * n) as f64);
        }
    }
    best
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let batches = flag("--batches").map_or(BATCHES, |b| b.parse().expect("--batches N"));
    if args.iter().any(|a| a == "--sweep") {
        let w = workload(1.5);
        println!("per stage and iteration, one thread, fastest of {batches} batches (ns):");
        println!("{:>6} {:>10} {:>10} {:>10} {:>10}", "stages", "linearize", "backward", "forward", "all");
        for n in [8, 16, 33, 67, 100, 133, 200, 266] {
            let t = sweep_iteration(&w, n, batches);
            println!("{n:>6} {:>10.0} {:>10.0} {:>10.0} {:>10.0}", t[0], t[1], t[2], t[0] + t[1] + t[2]);
        }
        return;
    }
    // Two snapshots of the walk (different phases of the gait), timed together.
    let loads = [workload(1.5), workload(1.67)];
    let nodes: usize = loads.iter().map(|w| w.ocp().horizon()).sum();
    let touchdowns = loads
        .iter()
        .map(|w| w.ocp().nodes.windows(2).filter(|p| (0..2).any(|f| !p[0].contact[f] && p[1].contact[f])).count())
        .sum::<usize>();
    println!("{nodes} nodes ({} snapshots of the 2 s horizon, {touchdowns} touchdowns)", loads.len());

    let mut stage = Stage::<NX, NU>::zeros();
    let mut lin = Vec::new();
    let mut eval = Vec::new();
    for w in &loads {
        let n = w.ocp().horizon();
        lin.push(time_per_node(n, batches, |k| {
            black_box(w.ocp().linearize_stage(k, black_box(&w.xs[k]), &w.us[k], &mut stage));
        }));
        eval.push(time_per_node(n, batches, |k| {
            black_box(w.ocp().evaluate_stage(k, black_box(&w.xs[k]), &w.us[k]));
        }));
    }
    let mean = |v: &[(f64, f64)], pick: fn(&(f64, f64)) -> f64| v.iter().map(pick).sum::<f64>() / v.len() as f64;
    for (name, t) in [("linearize_stage", &lin), ("evaluate_stage", &eval)] {
        println!("{name:16} {:8.1} ns per node (median batch), {:8.1} (fastest)", mean(t, |t| t.0), mean(t, |t| t.1));
    }

    let values: Vec<f64> = loads.iter().flat_map(outputs).collect();
    if let Some(path) = flag("--dump") {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        std::fs::write(&path, bytes).expect("write the dump");
        println!("wrote {} values to {path}", values.len());
    }
    if let Some(path) = flag("--compare") {
        let bytes = std::fs::read(&path).expect("read the dump");
        let old: Vec<f64> = bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect();
        assert_eq!(old.len(), values.len(), "different output layout (equality rows?)");
        let (mut worst, mut at) = (0.0f64, 0);
        for (i, (a, b)) in values.iter().zip(&old).enumerate() {
            let d = (a - b).abs() / (1.0 + b.abs());
            if d > worst || d.is_nan() {
                (worst, at) = (d, i);
            }
        }
        println!("largest difference from {path}: {worst:.3e} (relative to 1 + |value|, at value {at})");
    }
}
