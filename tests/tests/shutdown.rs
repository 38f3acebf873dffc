//! Shutdown paths: SIGINT ends a run cleanly (exit 130, agents gone, log closed, no
//! shared-memory files left), and after a SIGKILL of the coordinator the agents exit by
//! themselves (parent-death signal) and the next run removes the dead run's files.

use std::time::Duration;

use anyhow::{Result, ensure};
use localgames_tests::{
    endless, exclusive, scenario_variant, send_signal, start_run, temp_dir, wait_dead,
};
use runlog::{EndReason, RunLog};

const TIMEOUT: Duration = Duration::from_secs(60);

#[test]
fn sigint_stops_the_run_cleanly() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sigint")?;
    let run = start_run(&endless(&dir)?, &dir.join("run"), &[])?;
    run.wait_for_ticks(5, TIMEOUT)?;
    let agents = run.agent_pids();
    ensure!(agents.len() == 9, "agents: {agents:?}");
    send_signal(run.guard.pid(), libc::SIGINT);
    let done = run.finish_with(TIMEOUT, Some(i32::from(coordinator::EXIT_INTERRUPTED)))?;
    wait_dead(&agents, Duration::from_secs(5))?;
    let summary = done.summary()?;
    ensure!(
        summary.end_reason == EndReason::Interrupted,
        "{:?}",
        summary.end_reason
    );
    let log = RunLog::read(&done.out)?;
    ensure!(!log.truncated && log.end.is_some(), "log not closed");
    ensure!(
        log.ticks.len() as u64 == summary.ticks,
        "ticks {} vs {}",
        log.ticks.len(),
        summary.ticks
    );
    done.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn after_sigkill_agents_exit_and_the_next_run_cleans_up() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sigkill")?;
    let mut run = start_run(&endless(&dir)?, &dir.join("killed"), &[])?;
    run.wait_for_ticks(5, TIMEOUT)?;
    let agents = run.agent_pids();
    ensure!(agents.len() == 9, "agents: {agents:?}");
    let coordinator_pid = run.guard.pid();
    send_signal(coordinator_pid, libc::SIGKILL);
    let status = run.guard.wait_timeout(TIMEOUT)?;
    ensure!(
        status.code().is_none(),
        "coordinator was not killed: {status}"
    );
    // The agents get SIGTERM from the kernel (PR_SET_PDEATHSIG) and leave their loops.
    wait_dead(&agents, Duration::from_secs(10))?;
    // The log is readable up to its last complete tick.
    let log = RunLog::read(&dir.join("killed"))?;
    ensure!(
        log.ticks.len() >= 5 && log.end.is_none(),
        "{} ticks, end {:?}",
        log.ticks.len(),
        log.end
    );
    // The killed coordinator could not remove its files (at least its `global_mgmt`
    // segment stays); run ids encode the coordinator's pid.
    let marker = format!("lg_{coordinator_pid:x}-");
    let stale = || {
        std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .filter(|e| e.file_name().to_string_lossy().starts_with(&marker))
                    .count()
            })
            .unwrap_or(0)
    };
    ensure!(
        stale() > 0,
        "expected shared-memory files of the killed run"
    );
    // The next run removes them at its start.
    let short = scenario_variant("grid3x3.toml", &dir, |s| s.planning.horizon = 10)?;
    let next = start_run(&short, &dir.join("next"), &["--max-ticks", "3"])?.finish(TIMEOUT)?;
    ensure!(
        stale() == 0,
        "files of the killed run are still in /dev/shm"
    );
    next.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
