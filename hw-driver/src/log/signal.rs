//! Ctrl-C: a SIGINT handler that only sets a flag, so that a run can stop its loops and finish
//! its log (the summary section) properly. A second Ctrl-C while the flag is set ends the
//! process at once (exit status 130), for a run that no longer looks at the flag.
//!
//! `signal(2)` through libc (no handler crate); the handler does nothing but atomic operations
//! and `_exit`, both async-signal-safe.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

static STOP: AtomicBool = AtomicBool::new(false);
static INSTALL: Once = Once::new();

#[cfg(unix)]
extern "C" fn on_sigint(_sig: libc::c_int) {
    if STOP.swap(true, Ordering::SeqCst) {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(130) };
    }
}

/// Install the SIGINT handler (once; later calls return the same flag) and return the flag it
/// sets. Pass it to loops that take a stop flag (e.g. [`crate::net::RobotServer::run`]).
pub fn install_sigint_handler() -> &'static AtomicBool {
    INSTALL.call_once(|| {
        #[cfg(unix)]
        // SAFETY: installs a handler that only touches a static atomic and calls _exit.
        unsafe {
            let handler = on_sigint as extern "C" fn(libc::c_int);
            libc::signal(libc::SIGINT, handler as libc::sighandler_t);
        }
    });
    &STOP
}

/// True once Ctrl-C was pressed (after [`install_sigint_handler`]).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn sigint_sets_the_flag() {
        let flag = install_sigint_handler();
        assert!(!flag.load(Ordering::SeqCst));
        // SAFETY: raise delivers SIGINT to this thread; the handler above is installed.
        unsafe { libc::raise(libc::SIGINT) };
        assert!(flag.load(Ordering::SeqCst));
        assert!(stop_requested());
        // Leave the flag clear for other tests in this process (a second SIGINT would exit).
        STOP.store(false, Ordering::SeqCst);
    }
}
