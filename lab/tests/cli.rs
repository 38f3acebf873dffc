//! The coordinator's command line: clear errors and a non-zero exit for bad input. (Having an
//! integration test also makes `cargo test` build the `coordinator` binary, which the
//! multi-process tests in `tests/` run.)

use std::process::{Command, Output};

fn coordinator(args: &[&str]) -> std::io::Result<Output> {
    Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .args(args)
        .output()
}

fn scenario(name: &str) -> String {
    format!("{}/../scenarios/{name}", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn usage_errors_exit_2() -> std::io::Result<()> {
    let out = coordinator(&[])?;
    assert_eq!(out.status.code(), Some(2));
    let out = coordinator(&["run", &scenario("grid3x3.toml"), "--method", "magic"])?;
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown player-selection method") && err.contains("none"),
        "{err}"
    );
    Ok(())
}

#[test]
fn invalid_scenario_and_overrides_are_named() -> std::io::Result<()> {
    let out = coordinator(&["run", "/nonexistent/scenario.toml"])?;
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cannot read scenario /nonexistent/scenario.toml"),
        "{err}"
    );

    let out = coordinator(&["run", &scenario("grid3x3.toml"), "--players", "9"])?;
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("planning.players") && err.contains("command line"),
        "{err}"
    );
    Ok(())
}

#[test]
fn missing_agent_binary_is_explained() -> std::io::Result<()> {
    let out = coordinator(&[
        "run",
        &scenario("grid3x3.toml"),
        "--agent-bin",
        "/nonexistent/agent",
    ])?;
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("agent executable not found at /nonexistent/agent"),
        "{err}"
    );
    Ok(())
}
