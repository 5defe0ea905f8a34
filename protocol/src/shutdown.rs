//! The one owner of SIGINT/SIGTERM in every proxima process (iceoryx2's own signal
//! handling is disabled in [`crate::open_node`], so the two never fight).
//!
//! [`install`] sets a handler that only counts signals; main loops poll [`requested`] and
//! shut down in order. `launch` uses [`count`] to tell a second Ctrl-C (force) from the first.

use std::sync::atomic::{AtomicUsize, Ordering};

static SIGNALS: AtomicUsize = AtomicUsize::new(0);
static LAST_SIGNAL: AtomicUsize = AtomicUsize::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    // Only async-signal-safe work here: two atomic stores.
    LAST_SIGNAL.store(sig as usize, Ordering::SeqCst);
    SIGNALS.fetch_add(1, Ordering::SeqCst);
}

/// Installs the counting handler for SIGINT and SIGTERM (idempotent).
pub fn install() {
    // SAFETY: sigaction with a handler that only touches atomics; the struct is zeroed and
    // then filled as POSIX requires.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
        action.sa_flags = libc::SA_RESTART;
        libc::sigemptyset(&mut action.sa_mask);
        libc::sigaction(libc::SIGINT, &action, std::ptr::null_mut());
        libc::sigaction(libc::SIGTERM, &action, std::ptr::null_mut());
    }
}

/// True once SIGINT or SIGTERM has arrived (or [`request`] was called).
pub fn requested() -> bool {
    SIGNALS.load(Ordering::SeqCst) > 0
}

/// How many shutdown signals have arrived.
pub fn count() -> usize {
    SIGNALS.load(Ordering::SeqCst)
}

/// The number of the last signal (0 if none, or after [`request`]).
pub fn last_signal() -> i32 {
    LAST_SIGNAL.load(Ordering::SeqCst) as i32
}

/// Asks for shutdown from inside the process, as a signal would.
pub fn request() {
    SIGNALS.fetch_add(1, Ordering::SeqCst);
}
