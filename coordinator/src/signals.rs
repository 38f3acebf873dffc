//! The coordinator's own signal handling: SIGINT, SIGTERM and SIGHUP set a flag (and nothing
//! else: the handler is async-signal-safe), installed at the very start of `coordinator run`,
//! so that a signal at any time — during startup too, before iceoryx2 installs its own
//! SIGINT/SIGTERM capture, and SIGHUP, which iceoryx2 does not capture — ends the run
//! cleanly with exit code 130 and a closed log. The tick loop and every wait check
//! [`requested`] (besides iceoryx2's own capture, see `ipc::CoordinatorPorts::interrupted`).

/// Installs the handler for SIGINT, SIGTERM and SIGHUP (idempotent; the handler is
/// [`messages::signals`]'). Returns an error naming the signal when `sigaction` fails.
pub fn install() -> std::io::Result<()> {
    messages::signals::install(&[libc::SIGINT, libc::SIGTERM, libc::SIGHUP])
}

/// The signal received since [`install`], if any.
pub fn requested() -> Option<i32> {
    messages::signals::requested()
}
