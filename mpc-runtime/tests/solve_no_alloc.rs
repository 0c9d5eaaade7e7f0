//! A steady-state `Mpc::solve` allocates nothing: a counting global allocator around the solves
//! of the nominal closed loop (heuristic reference, walking at 0.5 m/s; the HZD reference,
//! walking at its gait's speed). The plans come from the MPC's pool ([`mpc_runtime::Plan`]s
//! nobody holds any more are refilled in place). Allocations of the simulator and the tracking
//! law between the solves are not counted. One test in this binary (the counter is global).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use models::gait::GaitLibrary;
use models::Model;
use mpc_runtime::nominal::NominalSim;
use mpc_runtime::reference::nominal_stance;
use mpc_runtime::tracking::{tracking_torque, TrackingGains};
use mpc_runtime::{Mpc, MpcSetup, Plan, ReferenceSetup};

struct Counting;

static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: `p` came from `alloc` above with the same layout.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as for `dealloc`; `n` is the caller's new size.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

/// Walk `seconds` in the nominal simulator, solving at 100 Hz; the allocations of the solves
/// after the first `warm_up` seconds (solves, allocations, most in one solve).
fn walk(model: &Model, mpc: &mut Mpc, x0: &[f64; models::NX], seconds: f64, warm_up: f64) -> (u64, u64, u64) {
    let mut sim = NominalSim::new(model, x0, [true, false]);
    let gains = TrackingGains::default();
    let mut plan: Option<Arc<Plan>> = None;
    let (mut solves, mut allocs, mut worst) = (0, 0, 0);
    let steps = (seconds * 1000.0).round() as usize;
    for i in 0..steps {
        let t = sim.t;
        let x = sim.state();
        if i % 10 == 0 {
            let before = ALLOCS.load(Ordering::Relaxed);
            let r = mpc.solve(t, &x);
            let n = ALLOCS.load(Ordering::Relaxed) - before;
            match r {
                Ok(p) => plan = Some(p),
                Err(f) => panic!("solve at t = {t:.3}: {}", f.error),
            }
            if t >= warm_up {
                solves += 1;
                allocs += n;
                worst = worst.max(n);
            }
        }
        let p = plan.as_ref().expect("a plan");
        let tau = tracking_torque(model, p, t, &x, &gains).total;
        let (now, after) = (mpc.schedule().contact_at(t), mpc.schedule().contact_at(t + 1e-3));
        sim.step(&tau, 1e-3, now, after).unwrap_or_else(|e| panic!("the nominal robot fell: {e:?}"));
    }
    (solves, allocs, worst)
}

#[test]
fn a_steady_state_solve_allocates_nothing() {
    let model = Model::amber3m();
    let x0 = nominal_stance(&model, 0.5, 0.0);
    let setup = MpcSetup { speed: 0.5, start_walking: true, ..MpcSetup::heuristic(0.5) };
    let (mut mpc, _) = setup.build(&model).expect("valid settings");
    let (solves, allocs, worst) = walk(&model, &mut mpc, &x0, 4.0, 2.0);
    eprintln!("heuristic reference: {solves} solves, {allocs} allocations (most in one {worst})");
    assert!(solves >= 190, "{solves} solves");
    assert_eq!(allocs, 0, "steady-state solves of the heuristic reference allocated");

    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../gaits/amber3m.json");
    let library = GaitLibrary::load(&path, &model).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let setup = MpcSetup {
        speed: 0.5,
        start_walking: true,
        reference: ReferenceSetup::Hzd { library: library.clone(), blend_steps: 0.0, foothold_gain: None },
        ..MpcSetup::heuristic(0.5)
    };
    let (mut mpc, _) = setup.build(&model).expect("valid settings");
    let gait = library.gait_for_speed(0.5).expect("a 0.5 m/s gait");
    let x0 = gait.reference_with(&model, 0.0, 0, 0.0).x;
    let (solves, allocs, worst) = walk(&model, &mut mpc, &x0, 4.0, 2.0);
    eprintln!("HZD reference: {solves} solves, {allocs} allocations (most in one {worst})");
    assert!(solves >= 190, "{solves} solves");
    assert_eq!(allocs, 0, "steady-state solves of the HZD reference allocated");
}
