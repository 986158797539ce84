//! SIGINT / SIGTERM -> a shutdown flag.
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

/// Installs the handler for SIGINT and SIGTERM. Call once at start-up.
pub fn install_shutdown_handler() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM] {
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

/// Whether SIGINT or SIGTERM has arrived (or [`request_shutdown`] was called).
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
