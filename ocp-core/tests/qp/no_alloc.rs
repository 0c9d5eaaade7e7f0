//! `RiccatiSolver::solve` must not allocate (counting global allocator).
//!
//! Only the allocations of the thread that solves are counted: the test harness's own thread
//! allocates now and then while a test runs (a few times right after it starts the test), which
//! made a global count fail at random once the solves got short.

use ocp_core::qp::testgen::random_qp;
use ocp_core::qp::{QpSolution, RiccatiSolver};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Whether this thread's allocations are counted (const-initialized: no allocation).
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTED.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn solve_does_not_allocate() {
    let qp = random_qp::<14, 8>(134, 5, 9);
    let mut solver = RiccatiSolver::<14, 8>::new(134);
    let mut sol = QpSolution::zeros(134);
    solver.solve(&qp, &mut sol).unwrap();
    COUNTED.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..10 {
        solver.solve(&qp, &mut sol).unwrap();
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    COUNTED.with(|c| c.set(false));
    assert_eq!(after, before);
}
