//! The coordinator's own signal handling: SIGINT, SIGTERM and SIGHUP set a flag (and nothing
//! else: the handler is async-signal-safe), installed at the very start of `coordinator run`,
//! so that a signal at any time — during startup too, before iceoryx2 installs its own
//! SIGINT/SIGTERM capture, and SIGHUP, which iceoryx2 does not capture — ends the run
//! cleanly with exit code 130 and a closed log. The tick loop and every wait check
//! [`requested`] (besides iceoryx2's own capture, see `ipc::CoordinatorPorts::interrupted`).

use std::sync::atomic::{AtomicI32, Ordering};

/// The last signal received (0: none).
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(sig: libc::c_int) {
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// Installs the handler for SIGINT, SIGTERM and SIGHUP (idempotent). Returns an error naming
/// the signal when `sigaction` fails.
#[allow(unsafe_code)]
pub fn install() -> std::io::Result<()> {
    for sig in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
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
