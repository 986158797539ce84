//! SIGINT / SIGTERM / SIGHUP -> a shutdown flag.
//!
//! SIGHUP (a terminal or an ssh session closing sends it to the process group) is an
//! interruption like Ctrl-C: every process writes what it has, the launchers exit 130. A SIGHUP
//! that was already ignored when the process started (`nohup`) stays ignored.
//!
//! The handler only stores to an atomic. It is installed without `SA_RESTART`, so a blocking
//! `clock_nanosleep` or `ppoll` returns `EINTR` and the loop sees the flag at once. iceoryx2's own
//! signal handling is disabled on our nodes (see [`super::ports::create_node`]).

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};

static SHUTDOWN: AtomicBool = AtomicBool::new(false);
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// The signals that request a shutdown.
pub const SHUTDOWN_SIGNALS: [libc::c_int; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

/// Whether `sig` is ignored now (`SIG_IGN`, as `nohup` leaves SIGHUP).
fn ignored(sig: libc::c_int) -> std::io::Result<bool> {
    // SAFETY: a null new action only queries the current one into `old`.
    let (rc, old) = unsafe {
        let mut old: libc::sigaction = std::mem::zeroed();
        let rc = libc::sigaction(sig, std::ptr::null(), &mut old);
        (rc, old)
    };
    if rc != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(old.sa_sigaction == libc::SIG_IGN)
}

/// Installs the handler for SIGINT, SIGTERM and SIGHUP (unless SIGHUP is ignored, as under
/// `nohup`). Call once at start-up.
pub fn install_shutdown_handler() -> std::io::Result<()> {
    for sig in SHUTDOWN_SIGNALS {
        if sig == libc::SIGHUP && ignored(sig)? {
            continue;
        }
        // SAFETY: a zeroed sigaction is a valid starting point; the handler is async-signal-safe
        // (it only stores to atomics).
        let rc = unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as libc::sighandler_t;
            sa.sa_flags = 0; // no SA_RESTART: interrupt blocking waits
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Whether SIGINT, SIGTERM or SIGHUP has arrived (or [`request_shutdown`] was called).
#[inline]
pub fn shutdown_requested() -> bool {
    SHUTDOWN.load(Ordering::Relaxed)
}

/// The signal that requested the shutdown, 0 if none.
pub fn shutdown_signal() -> i32 {
    SIGNAL.load(Ordering::Relaxed)
}

/// Sets the shutdown flag from code (for example at the end of `--duration`).
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::SeqCst);
}
