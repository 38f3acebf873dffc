//! `LOCALGAMES_LOG=debug`: debug events per tick and phase from the coordinator and every
//! agent, the same `log.bin` as without it, and nothing extra on stderr by default
//! (iceoryx2's own log output included).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use localgames_tests::{ProcessGuard, binary, exclusive, short_grid3x3, temp_dir};

const TIMEOUT: Duration = Duration::from_secs(120);

/// `coordinator run <scenario> --quiet --out <out>` with `env`; returns its stderr.
fn run(scenario: &Path, out: &Path, env: &[(&str, &str)]) -> Result<String> {
    run_with(scenario, out, env, &[])
}

/// [`run`] with extra arguments.
fn run_with(scenario: &Path, out: &Path, env: &[(&str, &str)], extra: &[&str]) -> Result<String> {
    let err = out.with_extension("stderr");
    let mut cmd = Command::new(binary("coordinator")?);
    cmd.arg("run")
        .arg(scenario)
        .args(extra)
        .arg("--quiet")
        .arg("--out")
        .arg(out)
        .env_remove("LOCALGAMES_LOG")
        .env_remove("IOX2_LOG_LEVEL")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err)?);
    for (k, v) in env {
        cmd.env(k, v);
    }
    let status = ProcessGuard::new(cmd.spawn().context("spawning")?).wait_timeout(TIMEOUT)?;
    let stderr = std::fs::read_to_string(&err)?;
    ensure!(status.success(), "{status}: {stderr}");
    Ok(stderr)
}

#[test]
fn debug_logging_per_tick_and_phase_leaves_the_log_unchanged() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("logging")?;
    let scenario = short_grid3x3(&dir, Some(6))?;
    let plain = dir.join("plain");
    let debug = dir.join("debug");
    let quiet_err = run(&scenario, &plain, &[])?;
    let debug_err = run(&scenario, &debug, &[("LOCALGAMES_LOG", "debug")])?;

    // Default: no debug or iceoryx2 output at all.
    ensure!(
        quiet_err.trim().is_empty(),
        "stderr by default: {quiet_err}"
    );
    let agent0 = std::fs::read_to_string(plain.join("agents/agent-000.log"))?;
    ensure!(!agent0.contains("DEBUG"), "{agent0}");

    // Debug: the coordinator's phases of every tick, inside a tick span.
    for phase in ["publish", "collect", "integrate", "log"] {
        let needle = format!("phase=\"{phase}\"");
        let count = debug_err.lines().filter(|l| l.contains(&needle)).count();
        ensure!(count >= 6, "{count} lines with {needle}:\n{debug_err}");
    }
    ensure!(debug_err.contains("tick{tick=5}"), "{debug_err}");
    // ... and every agent's (its stderr is its log file).
    for r in 0..9 {
        let log = std::fs::read_to_string(debug.join(format!("agents/agent-{r:03}.log")))?;
        for phase in ["selection", "solve", "publish"] {
            let needle = format!("phase=\"{phase}\"");
            let count = log.lines().filter(|l| l.contains(&needle)).count();
            ensure!(count >= 6, "agent {r}: {count} lines with {needle}:\n{log}");
        }
        ensure!(log.contains(&format!("tick{{robot={r} tick=5}}")), "{log}");
    }

    // Logging changes no logged data.
    ensure!(
        std::fs::read(plain.join("log.bin"))? == std::fs::read(debug.join("log.bin"))?,
        "log.bin differs with LOCALGAMES_LOG=debug"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn profile_prints_no_iceoryx2_warning_and_kills_no_agent() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("logging-profile")?;
    let scenario = short_grid3x3(&dir, Some(5))?;
    let err = dir.join("profile.stderr");
    let child = Command::new(binary("coordinator")?)
        .arg("profile")
        .arg(&scenario)
        .args(["--players", "1..2", "--quiet", "--out"])
        .arg(dir.join("profile"))
        .env_remove("LOCALGAMES_LOG")
        .env_remove("IOX2_LOG_LEVEL")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&err)?)
        .spawn()?;
    let status = ProcessGuard::new(child).wait_timeout(TIMEOUT)?;
    let stderr = std::fs::read_to_string(&err)?;
    ensure!(status.success(), "{status}: {stderr}");
    ensure!(!stderr.contains("config file"), "{stderr}");
    ensure!(!stderr.contains("killed"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// Issue 23: a rejected solve is the agent's routine decision, counted in the summary; under
/// `--quiet` it prints no line per fallback (249 of them on a 1,024-robot run), and
/// `LOCALGAMES_LOG=info` shows each.
#[test]
fn solver_fallbacks_are_counted_not_printed_under_quiet() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("logging-fallbacks")?;
    let scenario = short_grid3x3(&dir, Some(8))?;
    let nan = ["--nan-agent", "1", "--at-tick", "2", "--fault-ticks", "3"];
    let quiet = run_with(&scenario, &dir.join("quiet"), &[], &nan)?;
    let s = localgames_tests::FinishedRun {
        out: dir.join("quiet"),
        stdout: String::new(),
        stderr: quiet.clone(),
    }
    .summary()?;
    let count = s
        .fault_counts
        .get(&runlog::FaultKind::SolverFallback)
        .copied()
        .unwrap_or(0);
    ensure!(count >= 3, "fault counts {:?}", s.fault_counts);
    ensure!(
        !quiet.contains("fault:"),
        "per-fallback lines under --quiet:\n{quiet}"
    );
    let info = run_with(
        &scenario,
        &dir.join("info"),
        &[("LOCALGAMES_LOG", "info")],
        &nan,
    )?;
    let lines = info
        .lines()
        .filter(|l| l.contains("solve rejected"))
        .count();
    ensure!(
        lines as u64 == count,
        "{lines} lines for {count} fallbacks:\n{info}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
