//! Nothing in steady state allocates: the control cycle (`control_cycle`: the driver with the
//! MCAP log on, MuJoCo, lock-step; the control thread's side of the MPC thread) and a solve of the
//! MPC (`solve`: the nominal closed loop, every thread counted). One binary, so that the MPC and
//! the driver are instantiated once for all of them, with its own harness (`harness = false`):
//! the tests run one after the other on the main thread, so that a count of every thread sees
//! no other test's (nor the test harness's) allocations. `cargo test --test no_alloc -- NAME`
//! runs the tests whose names contain NAME; `--list` lists them.

#[cfg(feature = "mujoco")]
mod control_cycle;
#[cfg(feature = "mujoco")]
#[path = "../driver_setup/mod.rs"]
mod driver_setup;
mod solve;

/// The counting global allocator: allocations and reallocations are counted while the allocating
/// thread has a [`Counted::this_thread`] guard, or while a [`Counted::every_thread`] guard
/// lives.
mod counting {
    use std::alloc::{GlobalAlloc, Layout, System};
    use std::cell::Cell;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

    pub static ALLOCS: AtomicU64 = AtomicU64::new(0);
    static EVERY_THREAD: AtomicBool = AtomicBool::new(false);

    thread_local! {
        /// Whether this thread's allocations are counted (const-initialized: no allocation).
        static THIS_THREAD: Cell<bool> = const { Cell::new(false) };
    }

    fn count() {
        if EVERY_THREAD.load(Ordering::Relaxed) || THIS_THREAD.with(|c| c.get()) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
    }

    struct Counting;

    unsafe impl GlobalAlloc for Counting {
        unsafe fn alloc(&self, l: Layout) -> *mut u8 {
            count();
            // SAFETY: forwarded unchanged to the system allocator.
            unsafe { System.alloc(l) }
        }
        unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
            // SAFETY: `p` came from `alloc` above with the same layout.
            unsafe { System.dealloc(p, l) }
        }
        unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
            count();
            // SAFETY: as for `dealloc`; `n` is the caller's new size.
            unsafe { System.realloc(p, l, n) }
        }
    }

    #[global_allocator]
    static A: Counting = Counting;

    /// Allocations are counted while this lives (see [`counting`](self)).
    pub struct Counted {
        every_thread: bool,
    }

    impl Counted {
        /// Count the calling thread's allocations.
        pub fn this_thread() -> Counted {
            THIS_THREAD.with(|c| c.set(true));
            Counted { every_thread: false }
        }

        /// Count every thread's allocations.
        pub fn every_thread() -> Counted {
            EVERY_THREAD.store(true, Ordering::Relaxed);
            Counted { every_thread: true }
        }
    }

    impl Drop for Counted {
        fn drop(&mut self) {
            if self.every_thread {
                EVERY_THREAD.store(false, Ordering::Relaxed);
            } else {
                THIS_THREAD.with(|c| c.set(false));
            }
        }
    }
}

fn main() {
    let tests: &[(&str, fn())] = &[
        #[cfg(feature = "mujoco")]
        (
            "control_cycle::a_control_cycle_allocates_nothing_in_steady_state",
            control_cycle::a_control_cycle_allocates_nothing_in_steady_state,
        ),
        #[cfg(feature = "mujoco")]
        (
            "control_cycle::handing_states_and_commands_to_the_mpc_thread_allocates_nothing",
            control_cycle::handing_states_and_commands_to_the_mpc_thread_allocates_nothing,
        ),
        ("solve::a_steady_state_solve_allocates_nothing", solve::a_steady_state_solve_allocates_nothing),
    ];
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--list") {
        for (name, _) in tests {
            println!("{name}: test");
        }
        return;
    }
    // libtest's options (`--test-threads`, `--nocapture`, ...) mean nothing here; the other
    // arguments are name filters. `--ignored`: there are no ignored tests.
    if args.iter().any(|a| a == "--ignored") {
        println!("running 0 tests");
        return;
    }
    let filters: Vec<&str> = args.iter().map(String::as_str).filter(|a| !a.starts_with('-')).collect();
    let chosen: Vec<_> =
        tests.iter().filter(|(name, _)| filters.is_empty() || filters.iter().any(|f| name.contains(f))).collect();
    println!("running {} tests, one at a time", chosen.len());
    for (name, test) in &chosen {
        println!("test {name} ...");
        test();
        println!("test {name} ... ok");
    }
    println!("test result: ok. {} passed; 0 failed", chosen.len());
}
