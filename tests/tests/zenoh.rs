//! The Zenoh transport (issue 14) with the real binaries, over loopback TCP on a free port:
//! a 3x3 run whose log is byte-identical to the shared-memory run of the same seed; agents
//! started apart from the coordinator (`--remote-agents`, as on other hosts) of which one
//! "host" vanishes and is handled like dead agents; a startup deadline that names the missing
//! robots; an agent that never sees a coordinator and gives up with a clear error.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use localgames_tests::{
    ProcessGuard, binary, exclusive, short_grid3x3, start_run, temp_dir, wait_dead,
};
use runlog::faults::FaultKind;
use runlog::{AgentStatus, EndReason, RunLog};

const TIMEOUT: Duration = Duration::from_secs(120);

/// A TCP port on loopback that was free a moment ago.
fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

fn listen() -> Result<String> {
    Ok(format!("tcp/127.0.0.1:{}", free_port()?))
}

#[test]
fn zenoh_run_is_byte_identical_to_the_shared_memory_run() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-identical")?;
    let scenario = short_grid3x3(&dir, None)?;
    let shm = start_run(&scenario, &dir.join("shm"), &["--seed", "2"])?.finish(TIMEOUT)?;
    let ep = listen()?;
    let zen = start_run(
        &scenario,
        &dir.join("zenoh"),
        &["--seed", "2", "--transport", "zenoh", "--listen", &ep],
    )?
    .finish(TIMEOUT)?;
    let summary = zen.summary()?;
    ensure!(
        summary.end_reason == EndReason::AllReached && summary.goals_reached == 9,
        "{summary:?}"
    );
    ensure!(
        !summary.statuses.contains_key(&AgentStatus::Missed)
            && summary.discarded_messages == 0
            && summary.rejected_messages.is_empty(),
        "{summary:?}"
    );
    let (a, b) = (shm.log_bytes()?, zen.log_bytes()?);
    ensure!(
        a.len() > 10_000,
        "log suspiciously small: {} bytes",
        a.len()
    );
    ensure!(
        a == b,
        "shared memory and Zenoh logs differ ({} vs {} bytes)",
        a.len(),
        b.len()
    );
    // The agents really went over Zenoh: each says so in its log.
    let agent0 = std::fs::read_to_string(zen.out.join("agents").join("agent-000.log"))?;
    ensure!(agent0.contains("transport=\"zenoh\""), "{agent0}");
    zen.assert_no_leftovers()?;
    shm.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Waits for `agent-commands.txt` of a `--remote-agents` run and returns its lines.
fn agent_commands(out: &Path) -> Result<Vec<Vec<String>>> {
    let path = out.join("agent-commands.txt");
    let start = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(&path)
            && text.ends_with('\n')
        {
            return Ok(text
                .lines()
                .map(|l| l.split_whitespace().map(str::to_owned).collect())
                .collect());
        }
        ensure!(
            start.elapsed() < TIMEOUT,
            "{} did not appear",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Starts the agent of one line of `agent-commands.txt` (its first word is `agent`), stderr
/// into `log`.
fn start_agent(line: &[String], log: &Path) -> Result<ProcessGuard> {
    let child = Command::new(binary("agent")?)
        .args(&line[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log)?)
        .spawn()
        .context("spawning an agent")?;
    Ok(ProcessGuard::new(child))
}

fn start_host(
    lines: &[Vec<String>],
    robots: std::ops::Range<usize>,
    dir: &Path,
) -> Result<Vec<ProcessGuard>> {
    robots
        .map(|r| start_agent(&lines[r], &dir.join(format!("remote-{r}.log"))))
        .collect()
}

#[test]
fn agents_of_a_vanished_host_are_handled_like_dead_agents() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-host")?;
    let scenario = short_grid3x3(&dir, Some(40))?;
    let ep = listen()?;
    let run = start_run(
        &scenario,
        &dir.join("run"),
        &["--transport", "zenoh", "--listen", &ep, "--remote-agents"],
    )?;
    let lines = agent_commands(&run.out)?;
    ensure!(lines.len() == 9, "{lines:?}");
    // The secret file is owner-only.
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(run.out.join("agent-secret"))?.permissions(),
    );
    ensure!(mode & 0o077 == 0, "agent-secret mode {mode:o}");
    // Two "hosts": robots 0..5 and 5..9, started apart from the coordinator.
    let mut host_a = start_host(&lines, 0..5, &dir)?;
    let mut host_b = start_host(&lines, 5..9, &dir)?;
    run.wait_for_ticks(5, TIMEOUT)?;
    let b_pids: Vec<u32> = host_b.iter().map(ProcessGuard::pid).collect();
    for g in &mut host_b {
        g.kill();
    }
    wait_dead(&b_pids, TIMEOUT)?;
    let done = run.finish(TIMEOUT)?;
    for g in &mut host_a {
        let status = g.wait_timeout(TIMEOUT)?;
        ensure!(status.success(), "a surviving agent exited with {status}");
    }
    let summary = done.summary()?;
    ensure!(summary.ticks == 40, "ticks {}", summary.ticks);
    let exits: Vec<_> = summary
        .faults
        .iter()
        .filter(|f| f.kind == FaultKind::AgentExited)
        .collect();
    let mut robots: Vec<u32> = exits.iter().map(|f| f.robot).collect();
    robots.sort_unstable();
    ensure!(robots == [5, 6, 7, 8], "faults: {:?}", summary.faults);
    ensure!(
        exits.iter().all(|f| f.detail.contains("liveliness")),
        "{exits:?}"
    );
    // From the tick the loss was noticed on, the host's robots are dead, the others not.
    let log = RunLog::read(&done.out)?;
    let last = log.ticks.last().context("no ticks")?;
    for r in 0..9 {
        let dead = last.agents[r].status == AgentStatus::Dead;
        ensure!(dead == (r >= 5), "robot {r}: {:?}", last.agents[r].status);
    }
    done.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn startup_deadline_names_the_missing_robots_and_the_started_agents_exit() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-missing")?;
    let scenario = short_grid3x3(&dir, Some(20))?;
    let ep = listen()?;
    let run = start_run(
        &scenario,
        &dir.join("run"),
        &[
            "--transport",
            "zenoh",
            "--listen",
            &ep,
            "--remote-agents",
            "--startup-timeout",
            "3",
        ],
    )?;
    let lines = agent_commands(&run.out)?;
    // Robots 4 and 8 never start.
    let mut agents = start_host(&lines, 0..4, &dir)?;
    agents.extend(start_host(&lines, 5..8, &dir)?);
    let done = run.finish_with(TIMEOUT, Some(1))?;
    ensure!(
        done.stderr.contains("missing robots: 4, 8"),
        "stderr:\n{}",
        done.stderr
    );
    // The failed coordinator still stopped the agents it had.
    for g in &mut agents {
        let status = g.wait_timeout(Duration::from_secs(30))?;
        ensure!(status.success(), "a stopped agent exited with {status}");
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn agents_exit_when_their_coordinator_vanishes() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-coordinator-gone")?;
    let scenario = localgames_tests::endless(&dir)?;
    let ep = listen()?;
    let mut run = start_run(
        &scenario,
        &dir.join("run"),
        &["--transport", "zenoh", "--listen", &ep, "--remote-agents"],
    )?;
    let lines = agent_commands(&run.out)?;
    let mut agents = start_host(&lines, 0..9, &dir)?;
    run.wait_for_ticks(3, TIMEOUT)?;
    // SIGKILL: no stop command, only the coordinator's session (and token) going away.
    run.guard.kill();
    for g in &mut agents {
        let status = g.wait_timeout(Duration::from_secs(30))?;
        ensure!(!status.success(), "an orphaned agent exited with {status}");
    }
    let log0 = std::fs::read_to_string(dir.join("remote-0.log"))?;
    ensure!(log0.contains("the coordinator is gone"), "{log0}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn an_agent_without_a_coordinator_gives_up_with_a_clear_error() -> Result<()> {
    let dir = temp_dir("zenoh-nocoord")?;
    let scenario: PathBuf = short_grid3x3(&dir, None)?;
    let port = free_port()?;
    let start = Instant::now();
    let out = Command::new(binary("agent")?)
        .args(["--transport", "zenoh", "--connect"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .args(["--run", "nobody-here", "--robot", "0", "--protocol"])
        .arg(messages::PROTOCOL_VERSION.to_string())
        .arg("--scenario")
        .arg(&scenario)
        .args(["--connect-timeout", "1.5"])
        .stdin(Stdio::null())
        .output()?;
    let took = start.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    ensure!(!out.status.success(), "exit {}: {stderr}", out.status);
    ensure!(
        stderr.contains(&format!(
            "no coordinator reachable at tcp/127.0.0.1:{port} within 1.5 s"
        )),
        "stderr: {stderr}"
    );
    // It kept trying for the whole timeout before giving up.
    ensure!(
        took >= Duration::from_millis(1500),
        "gave up after {took:?}"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
