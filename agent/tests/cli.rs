//! The agent's command line: clear errors and a non-zero exit for bad arguments. (Having an
//! integration test also makes `cargo test` build the `agent` binary, which the multi-process
//! tests in `tests/` run.)

use std::process::Command;

fn agent() -> Command {
    Command::new(env!("CARGO_BIN_EXE_agent"))
}

fn scenario() -> String {
    format!("{}/../scenarios/grid3x3.toml", env!("CARGO_MANIFEST_DIR"))
}

/// The agent of robot `robot` in run `run_id`, reading the scenario file `scenario`.
fn agent_of(run_id: &str, robot: &str, scenario: &str) -> Command {
    let mut command = agent();
    command.args(["--run-id", run_id, "--robot", robot, "--scenario", scenario]);
    command
}

#[test]
fn missing_arguments_are_a_usage_error() -> std::io::Result<()> {
    let out = agent().output()?;
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--run-id") && err.contains("Usage"), "{err}");
    Ok(())
}

#[test]
fn protocol_mismatch_is_refused() -> std::io::Result<()> {
    let out = agent_of("cli-test", "0", &scenario())
        .args(["--protocol", "999"])
        .output()?;
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("protocol version mismatch"), "{err}");
    Ok(())
}

#[test]
fn bad_run_id_robot_and_scenario_are_named() -> std::io::Result<()> {
    let proto = messages::PROTOCOL_VERSION.to_string();
    let grid = scenario();
    // (run id, robot, scenario file, part of the error)
    let cases = [
        ("Bad/Id", "0", grid.as_str(), "invalid run id"),
        ("cli-test", "9", grid.as_str(), "out of range"),
        (
            "cli-test",
            "0",
            "/nonexistent.toml",
            "cannot read scenario /nonexistent.toml",
        ),
    ];
    for case @ (run_id, robot, file, want) in cases {
        let out = agent_of(run_id, robot, file)
            .args(["--protocol", &proto])
            .output()?;
        assert_eq!(out.status.code(), Some(1), "{case:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{case:?}: {err}");
    }
    Ok(())
}

#[test]
fn without_a_coordinator_the_agent_refuses_and_leaves_nothing() -> std::io::Result<()> {
    let run = format!("no-such-run-{}", std::process::id());
    let out = agent_of(&run, "0", &scenario())
        .args(["--protocol", &messages::PROTOCOL_VERSION.to_string()])
        .output()?;
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("no run {run} on this machine")),
        "{err}"
    );
    // Display text only: no Rust Debug output of an error.
    assert!(!err.contains("Error(") && !err.contains(" { "), "{err}");
    // Refused before a node exists: not even the world-writable management segment of the
    // run's prefix is created.
    let prefix = format!("lg_{run}_");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    Ok(())
}

/// Issue 11: on a full disk the agent's stderr (a file in the run directory) fails; its error
/// line must not turn into a panic (exit 101). `/dev/full` fails every write with ENOSPC.
#[test]
fn a_failing_stderr_is_no_panic() -> std::io::Result<()> {
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full")?;
    let status = agent_of("cli-test", "0", &scenario())
        .args(["--protocol", "999"])
        .stderr(full)
        .status()?;
    assert_eq!(status.code(), Some(1), "{status}");
    Ok(())
}
