//! The one signal handler of the localgames processes: it stores the signal's number into an
//! atomic and does nothing else (async-signal-safe), so the programs poll [`requested`] where
//! they can stop cleanly. The agent (SIGINT, SIGTERM over Zenoh) and the coordinator (SIGINT,
//! SIGTERM, SIGHUP) install it for their own signals; it lives here, next to [`crate::clock`],
//! because both link this crate and the `unsafe` block then exists once.

use std::sync::atomic::{AtomicI32, Ordering};

/// The last signal received (0: none).
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// Installs the handler for each of `signals` (idempotent). Returns an error naming the
/// signal when `sigaction` fails.
#[allow(unsafe_code)]
pub fn install(signals: &[libc::c_int]) -> std::io::Result<()> {
    for &sig in signals {
        // SAFETY: a zeroed `sigaction` is a valid value (empty mask, no flags); the handler
        // only stores into an atomic, which is async-signal-safe.
        let rc = unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            action.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut action.sa_mask);
            libc::sigaction(sig, &action, std::ptr::null_mut())
        };
        if rc != 0 {
            return Err(std::io::Error::other(format!(
                "installing the handler of signal {sig}: {}",
                std::io::Error::last_os_error()
            )));
        }
    }
    Ok(())
}

/// The signal received since [`install`], if any.
pub fn requested() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}
