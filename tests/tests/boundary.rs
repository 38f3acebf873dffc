//! Values checked at the boundary (issue 11 item 3), with the real binaries: an agent that
//! sends a NaN control and one that sends an absurd (finite) control get the fallback, and the
//! coordinator counts them in `summary.json` `rejected_messages`; a run whose agents are all
//! dead ends with its own end reason and exit code.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Result, anyhow, ensure};
use localgames_tests::{
    binary, children_of, endless, exclusive, short_grid3x3, start_run, temp_dir,
};
use runlog::{AgentStatus, EndReason, RejectKind, RunLog};

const TIMEOUT: Duration = Duration::from_secs(120);

/// An `--agent-bin` wrapper that starts robot `robot`'s agent with `extra` arguments (hidden
/// fault-injection flags) and every other agent unchanged.
pub fn agent_wrapper(dir: &Path, robot: u32, extra: &str) -> Result<PathBuf> {
    let agent = binary("agent")?;
    let path = dir.join(format!("agent-wrapper-{robot}.sh"));
    std::fs::write(
        &path,
        format!(
            "#!/bin/sh\ncase \" $* \" in\n  *\" --robot {robot} \"*) exec '{a}' \"$@\" {extra} ;;\n  *) exec '{a}' \"$@\" ;;\nesac\n",
            a = agent.display()
        ),
    )?;
    let mut perm = std::fs::metadata(&path)?.permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o755);
    std::fs::set_permissions(&path, perm)?;
    Ok(path)
}

/// Robot 3 sends `value` as its control at ticks 4..=6: each of them is rejected as `kind`,
/// the fallback (finite) is applied and logged with status `fallback`, the run finishes.
fn bad_control_gets_the_fallback(value: &str, kind: RejectKind) -> Result<()> {
    let _x = exclusive();
    let dir = temp_dir(&format!("boundary-{}", kind.name()))?;
    let scenario = short_grid3x3(&dir, Some(12))?;
    let wrapper = agent_wrapper(
        &dir,
        3,
        &format!("--inject-control {value} --inject-at-tick 4 --inject-ticks 3"),
    )?;
    let wrapper = wrapper.display().to_string();
    let run = start_run(&scenario, &dir.join("run"), &["--agent-bin", &wrapper])?;
    let done = run.finish(TIMEOUT)?;
    let summary = done.summary()?;
    let log = RunLog::read(&done.out)?;
    ensure!(
        summary.rejected_messages.get(&kind) == Some(&3),
        "rejected: {:?}",
        summary.rejected_messages
    );
    let m = log.header.control_dim;
    for t in &log.ticks {
        let u = &t.controls[3 * m..4 * m];
        ensure!(
            u.iter().all(|v| v.is_finite() && v.abs() < 1e3),
            "tick {}: applied {u:?}",
            t.tick
        );
        let status = t.agents[3].status;
        if (4..=6).contains(&t.tick) {
            ensure!(
                status == AgentStatus::Fallback,
                "tick {}: {status:?}",
                t.tick
            );
        } else {
            ensure!(
                status != AgentStatus::Fallback,
                "tick {}: {status:?}",
                t.tick
            );
        }
    }
    ensure!(
        log.ticks
            .iter()
            .flat_map(|t| &t.states)
            .all(|v| v.is_finite())
    );
    done.assert_no_leftovers()?;
    println!(
        "control {value} from robot 3 at ticks 4-6: {} rejected as {}, fallback applied",
        summary.rejected_messages.get(&kind).copied().unwrap_or(0),
        kind.name()
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn a_nan_control_is_rejected_and_counted() -> Result<()> {
    bad_control_gets_the_fallback("nan", RejectKind::NonFiniteControl)
}

#[test]
fn an_absurd_control_is_rejected_and_counted() -> Result<()> {
    bad_control_gets_the_fallback("1.9e124", RejectKind::ControlOutOfRange)
}

#[test]
fn a_run_with_every_agent_dead_ends_with_its_own_reason() -> Result<()> {
    let _x = exclusive();
    let dir = temp_dir("boundary-all-dead")?;
    let scenario = endless(&dir)?;
    let run = start_run(&scenario, &dir.join("run"), &[])?;
    run.wait_for_ticks(3, TIMEOUT)?;
    let agents = children_of(run.guard.pid());
    ensure!(agents.len() == 9, "agents: {agents:?}");
    for pid in &agents {
        localgames_tests::send_signal(*pid, libc::SIGKILL);
    }
    let done = run.finish_with(TIMEOUT, Some(i32::from(coordinator::EXIT_NO_AGENT)))?;
    let summary = done.summary()?;
    ensure!(
        summary.end_reason == EndReason::NoAgentAlive,
        "end reason {:?}",
        summary.end_reason
    );
    ensure!(
        done.stderr.contains("every agent process has exited"),
        "stderr: {}",
        done.stderr
    );
    let log = RunLog::read(&done.out)?;
    let end = log.end.ok_or_else(|| anyhow!("no end record"))?;
    ensure!(end.reason == EndReason::NoAgentAlive);
    ensure!(
        summary.ticks < 1000,
        "kept ticking: {} ticks",
        summary.ticks
    );
    done.assert_no_leftovers()?;
    println!(
        "all 9 agents killed: the run ended after {} ticks with no_agent_alive",
        summary.ticks
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
