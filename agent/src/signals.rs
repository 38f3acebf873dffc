//! SIGINT/SIGTERM for Zenoh agents. Over shared memory iceoryx2's node captures both (see
//! `ipc`); a Zenoh agent has no iceoryx2 node, so this flag does the same job: the
//! parent-death signal or Ctrl-C ends the tick loop and the agent closes its session
//! cleanly instead of dying mid-message.

/// Installs the handler ([`messages::signals`]) for SIGINT and SIGTERM.
pub fn install() -> std::io::Result<()> {
    messages::signals::install(&[libc::SIGINT, libc::SIGTERM])
}

/// Whether SIGINT or SIGTERM arrived since [`install`].
pub fn requested() -> bool {
    messages::signals::requested().is_some()
}
