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
    check_interrupted(run, &agents)?;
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

/// Whether `pid` has a handler installed for `signal` (`SigCgt` of `/proc/PID/status`).
fn catches(pid: u32, signal: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("SigCgt:"))
                .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        })
        .is_some_and(|mask| mask & (1u64 << (signal - 1)) != 0)
}

/// The checks of an interrupted run: exit 130, end reason `interrupted`, the log closed with
/// as many ticks as the summary says, `agents` (its children before the signal) gone, nothing
/// left behind.
fn check_interrupted(run: localgames_tests::CoordinatorRun, agents: &[u32]) -> Result<u64> {
    let done = run.finish_with(TIMEOUT, Some(i32::from(coordinator::EXIT_INTERRUPTED)))?;
    wait_dead(agents, Duration::from_secs(5))?;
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
    Ok(summary.ticks)
}

/// Issue 11: SIGHUP (a closed terminal) is handled like SIGTERM.
#[test]
fn sighup_stops_the_run_cleanly() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sighup")?;
    let run = start_run(&endless(&dir)?, &dir.join("run"), &[])?;
    run.wait_for_ticks(3, TIMEOUT)?;
    let agents = run.agent_pids();
    send_signal(run.guard.pid(), libc::SIGHUP);
    let ticks = check_interrupted(run, &agents)?;
    println!("SIGHUP after {ticks} ticks: exit 130, log closed");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Issue 11: SIGINT during startup — as soon as the coordinator has its handler (before any
/// agent exists), and once the first agents are being spawned — exits 130 with a closed log.
#[test]
fn sigint_during_startup_exits_130() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sigint-startup")?;
    // 25 agents: startup takes long enough to be interrupted in the middle.
    let scenario = scenario_variant("grid5x5.toml", &dir, |s| s.planning.horizon = 10)?;
    for (case, wait_for_agent) in [("early", false), ("agents", true)] {
        let run = start_run(&scenario, &dir.join(case), &[])?;
        let pid = run.guard.pid();
        let start = std::time::Instant::now();
        while !catches(pid, libc::SIGINT)
            || (wait_for_agent && localgames_tests::children_of(pid).is_empty())
        {
            ensure!(
                start.elapsed() < TIMEOUT,
                "{case}: the coordinator never got ready to be interrupted"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        let agents = run.agent_pids();
        send_signal(pid, libc::SIGINT);
        let ticks = check_interrupted(run, &agents)?;
        println!(
            "SIGINT during startup ({case}, {} agents spawned): exit 130 after {ticks} ticks",
            agents.len()
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Issue 11: a full disk ends the run with an error naming the file and the cause, and no
/// process or shared-memory file is left. Needs a tiny tmpfs (root); skipped otherwise.
#[test]
fn a_full_disk_ends_the_run_with_a_clear_error() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("disk-full")?;
    let scenario = localgames_tests::short_grid3x3(&dir, Some(300))?;
    let mnt = dir.join("tiny");
    std::fs::create_dir_all(&mnt)?;
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=96k", "tmpfs"])
        .arg(&mnt)
        .output();
    let cannot = match mounted {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!(
            "cannot mount a tmpfs here ({}); the disk-full case needs root",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Some(format!(
            "cannot run mount ({e}); the disk-full case needs root and the mount tool"
        )),
    };
    if let Some(why) = cannot {
        std::fs::remove_dir_all(&dir)?;
        return localgames_tests::skip_unless_ci(
            "a_full_disk_ends_the_run_with_a_clear_error",
            &why,
        );
    }
    let result = (|| -> Result<()> {
        let out = mnt.join("run");
        // Started by hand (not `start_run`): the coordinator's own stderr stays off the tmpfs.
        let stderr_path = dir.join("coordinator.stderr");
        let status = std::process::Command::new(localgames_tests::binary("coordinator")?)
            .arg("run")
            .arg(&scenario)
            .args(["--quiet", "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&stderr_path)?)
            .status()?;
        let err = std::fs::read_to_string(&stderr_path)?;
        ensure!(status.code() == Some(1), "exit {status}: {err}");
        ensure!(
            err.contains("No space left on device") && err.contains(&mnt.display().to_string()),
            "stderr: {err}"
        );
        ensure!(
            err.matches("No space left on device").count() == 1,
            "the cause is repeated: {err}"
        );
        ensure!(
            localgames_tests::processes_with_arg(&out.display().to_string()).is_empty(),
            "processes of the run left"
        );
        let line = err
            .lines()
            .find(|l| l.contains("No space"))
            .unwrap_or_default();
        println!("disk full (96 KiB tmpfs): exit 1, {line}");
        Ok(())
    })();
    let umount = std::process::Command::new("umount").arg(&mnt).status();
    result?;
    ensure!(umount.is_ok_and(|s| s.success()), "umount failed");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
