//! The processes' one logging setup (agent and coordinator): `tracing` lines on stderr,
//! filtered by `LOCALGAMES_LOG` (an `EnvFilter` directive) or the process's own default.
//! Beside [`crate::clock`] and [`crate::signals`] because, like them, both processes need
//! exactly the same behaviour.

/// Installs the stderr subscriber once (later calls do nothing). `default` is the filter
/// without `LOCALGAMES_LOG`, e.g. `"warn"`. A failing stderr (a full disk, where an agent's
/// stderr is a file in the run directory) must not turn into a panic (exit 101): internal
/// logging errors are dropped and the process goes on without its log.
pub fn init_stderr_logging(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_env("LOCALGAMES_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .log_internal_errors(false)
        .try_init();
}
