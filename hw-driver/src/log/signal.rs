//! Stop signals: a handler for SIGINT (Ctrl-C), SIGTERM (`kill`, a service manager) and SIGHUP
//! (the terminal went away) that only sets a flag and records the signal, so that a run can
//! stop its loops and finish its log (the summary section) and its outputs properly. A second
//! stop signal while the flag is set ends the process at once (exit status 128 + the signal),
//! for a run that no longer looks at the flag.
//!
//! `signal(2)` through libc (no handler crate); the handler does nothing but atomic operations
//! and `_exit`, both async-signal-safe.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::Once;

static STOP: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);
static INSTALL: Once = Once::new();

/// The signals handled: SIGINT, SIGTERM, SIGHUP.
#[cfg(unix)]
pub const STOP_SIGNALS: [libc::c_int; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

#[cfg(unix)]
extern "C" fn on_stop_signal(sig: libc::c_int) {
    if STOP.swap(true, Ordering::SeqCst) {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(128 + sig) };
    }
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// Install the handler of the stop signals (once; later calls return the same flag) and return
/// the flag it sets. Pass it to loops that take a stop flag (e.g.
/// [`crate::net::RobotServer::run`]).
pub fn install_stop_handler() -> &'static AtomicBool {
    INSTALL.call_once(|| {
        #[cfg(unix)]
        // SAFETY: installs a handler that only touches static atomics and calls _exit.
        unsafe {
            let handler = on_stop_signal as extern "C" fn(libc::c_int);
            for sig in STOP_SIGNALS {
                libc::signal(sig, handler as libc::sighandler_t);
            }
        }
    });
    &STOP
}

/// True once a stop signal arrived (after [`install_stop_handler`]).
pub fn stop_requested() -> bool {
    STOP.load(Ordering::Relaxed)
}

/// The stop signal that arrived (its number), if one did.
pub fn stop_signal() -> Option<i32> {
    match SIGNAL.load(Ordering::Relaxed) {
        0 => None,
        s => Some(s),
    }
}

/// Let a write to a closed pipe end the process quietly, as it does other Unix tools
/// (`amber model info | head`); Rust's runtime ignores SIGPIPE, which turns it into a panic in
/// `println!`.
///
/// And let a write beyond a file-size limit fail (`EFBIG`, reported like a full disk) instead of
/// killing the process (SIGXFSZ), so that the run stops in order with a clear message.
pub fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: sets the disposition of two signals (no handler).
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
}

/// Ask the kernel to kill this process when its parent ends (Linux `PR_SET_PDEATHSIG`), for
/// worker processes whose parent merges their results: without it, killing the parent leaves
/// them computing for nobody. Elsewhere a no-op (the parent kills them on its own stop).
pub fn end_with_parent() {
    #[cfg(target_os = "linux")]
    // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number and touches no memory.
    unsafe {
        let parent = libc::getppid();
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong);
        // The parent may have ended before the call: then the kernel will not tell.
        if libc::getppid() != parent {
            libc::_exit(128 + libc::SIGKILL);
        }
    }
}

/// The signal's name for messages.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        #[cfg(unix)]
        libc::SIGINT => "SIGINT",
        #[cfg(unix)]
        libc::SIGTERM => "SIGTERM",
        #[cfg(unix)]
        libc::SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn each_stop_signal_sets_the_flag_and_is_recorded() {
        let flag = install_stop_handler();
        for sig in STOP_SIGNALS {
            assert!(!flag.load(Ordering::SeqCst));
            // SAFETY: raise delivers the signal to this thread; the handler above is installed.
            unsafe { libc::raise(sig) };
            assert!(flag.load(Ordering::SeqCst));
            assert!(stop_requested());
            assert_eq!(stop_signal(), Some(sig));
            // Leave the flag clear for the next signal (a second one would exit).
            STOP.store(false, Ordering::SeqCst);
            SIGNAL.store(0, Ordering::SeqCst);
        }
    }
}
