//! SIGINT/SIGTERM: recorded by an async-signal-safe handler, checked by the loops.
//!
//! Every wait in the runtime is bounded (at most `runtime.shutdown_poll_ms`, ≤ 100 ms) and a
//! signal also interrupts it (no SA_RESTART), so a process ends cleanly within 100 ms.

use std::sync::atomic::{AtomicU32, Ordering};

static SIGNALS: AtomicU32 = AtomicU32::new(0);
static LAST: AtomicU32 = AtomicU32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNALS.fetch_add(1, Ordering::SeqCst);
    LAST.store(sig as u32, Ordering::SeqCst);
}

/// Installs the handler for SIGINT and SIGTERM. Returns false if the OS refused.
pub fn install() -> bool {
    let mut ok = true;
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction is valid; the handler only touches atomics, which is
        // async-signal-safe; no SA_RESTART so blocking waits return EINTR.
        unsafe {
            let mut sa: libc::sigaction = core::mem::zeroed();
            sa.sa_sigaction = on_signal as *const () as usize;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            ok &= libc::sigaction(sig, &sa, core::ptr::null_mut()) == 0;
        }
    }
    ok
}

/// Whether a termination signal arrived.
pub fn requested() -> bool {
    SIGNALS.load(Ordering::SeqCst) > 0
}

/// How many termination signals arrived (the supervisor exits 130 on the second).
pub fn count() -> u32 {
    SIGNALS.load(Ordering::SeqCst)
}

/// The last signal number received (0 if none).
pub fn last() -> i32 {
    LAST.load(Ordering::SeqCst) as i32
}

/// Records a stop request from inside the process (as if a signal had arrived).
pub fn request() {
    SIGNALS.fetch_add(1, Ordering::SeqCst);
}
