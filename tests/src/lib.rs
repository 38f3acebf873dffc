//! # localgames-tests — helpers of the multi-process integration tests
//!
//! The tests in `tests/tests/` run the real `coordinator` and `agent` executables of the
//! current build (found in the target directory next to the test executable; `cargo test
//! --workspace` builds them because the `agent` and `coordinator` packages have integration
//! tests of their own). Every process a test starts is owned by a [`ProcessGuard`] that kills
//! and reaps it, and every agent it spawned, even when the test fails.

pub mod remote;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail, ensure};
use runlog::{AgentStatus, RunLog, Summary};

pub mod foreign;
pub mod inproc;
pub mod live;

/// The directory holding the workspace's built binaries: the test executable lives in
/// `<target>/<profile>/deps/`, the binaries in `<target>/<profile>/`.
pub fn bin_dir() -> Result<PathBuf> {
    let exe = std::env::current_exe().context("current_exe")?;
    let deps = exe
        .parent()
        .ok_or_else(|| anyhow!("test executable has no directory"))?;
    let dir = deps
        .parent()
        .ok_or_else(|| anyhow!("deps directory has no parent"))?;
    Ok(dir.to_path_buf())
}

/// A built binary of the workspace (`coordinator` or `agent`).
pub fn binary(name: &str) -> Result<PathBuf> {
    let path = bin_dir()?.join(name);
    ensure!(
        path.is_file(),
        "{} not found: run the tests with `cargo test --workspace --release` so that cargo builds it",
        path.display()
    );
    Ok(path)
}

/// The workspace root (parent of this package).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// A fresh, empty directory for one test.
pub fn temp_dir(name: &str) -> Result<PathBuf> {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let dir = std::env::temp_dir()
        .join("localgames-tests")
        .join(format!("{name}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// Whether this is a CI run (`CI=true`, as `.ci/run` sets it).
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v.eq_ignore_ascii_case("true") || v == "1")
}

/// A check that this machine cannot run (`why`: what is missing). Under CI (see [`in_ci`]) an
/// error, so that the test fails instead of passing without its check (`.ci/run` installs
/// what these tests need); elsewhere `Ok(())` and a `SKIPPED` line written straight to the
/// process's stderr, which the test harness does not capture, so it shows without
/// `--nocapture`.
pub fn skip_unless_ci(test: &str, why: &str) -> Result<()> {
    if in_ci() {
        bail!(
            "{test} cannot run on this machine under CI=true: {why} (.ci/run installs what it needs)"
        );
    }
    use std::io::Write as _;
    // Not `eprintln!`: the harness captures that; `io::stderr()` itself it does not.
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {test}: {why} (under CI=true this fails)"
    );
    Ok(())
}

/// Serializes the heavy multi-process tests of one test binary (a 2-core machine should not
/// run two 10-process simulations at once unless a test wants exactly that).
pub fn exclusive() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// The pids of the direct children of `pid` (from `/proc/*/stat`).
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Some(child) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else {
            continue;
        };
        // Field 4 (after the parenthesised command name) is the parent pid.
        let Some(after) = stat.rfind(')').map(|i| &stat[i + 1..]) else {
            continue;
        };
        if after
            .split_whitespace()
            .nth(1)
            .and_then(|s| s.parse::<u32>().ok())
            == Some(pid)
        {
            out.push(child);
        }
    }
    out
}

/// Pids of live processes whose command line contains `needle`.
pub fn processes_with_arg(needle: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        if pid == std::process::id() {
            continue;
        }
        let Ok(cmd) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains(needle) {
            out.push(pid);
        }
    }
    out
}

/// Sends `signal` (e.g. `libc::SIGINT`) to `pid`.
#[allow(unsafe_code)]
pub fn send_signal(pid: u32, signal: i32) {
    if let Ok(pid) = libc::pid_t::try_from(pid) {
        // SAFETY: kill(2) with a pid and a signal number; no memory is passed.
        unsafe {
            libc::kill(pid, signal);
        }
    }
}

fn sigkill(pid: u32) {
    send_signal(pid, libc::SIGKILL);
}

/// Owns a child process: on drop it SIGKILLs the child's own children (the agents), then the
/// child, and reaps it.
#[derive(Debug)]
pub struct ProcessGuard {
    child: Option<Child>,
}

impl ProcessGuard {
    /// Takes ownership of `child`.
    pub fn new(child: Child) -> Self {
        Self { child: Some(child) }
    }

    /// The child's pid.
    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, Child::id)
    }

    /// Waits up to `timeout` for the child to exit; kills everything on timeout.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Result<ExitStatus> {
        let start = Instant::now();
        let child = self.child.as_mut().ok_or_else(|| anyhow!("no child"))?;
        loop {
            if let Some(status) = child.try_wait()? {
                self.child = None;
                return Ok(status);
            }
            if start.elapsed() > timeout {
                self.kill();
                bail!("process did not finish within {timeout:?} (killed)");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Kills the child's children and the child, and reaps the child.
    pub fn kill(&mut self) {
        if let Some(mut child) = self.child.take() {
            for grandchild in children_of(child.id()) {
                sigkill(grandchild);
            }
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

impl Drop for ProcessGuard {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Runs `coordinator <args>` with its stdout and stderr going to `<dir>/<tag>.stdout` and
/// `<dir>/<tag>.stderr`, waiting up to `timeout`; returns (exit code, stdout, stderr).
pub fn run_coordinator(
    dir: &Path,
    tag: &str,
    args: &[&str],
    timeout: Duration,
) -> Result<(Option<i32>, String, String)> {
    let out = dir.join(format!("{tag}.stdout"));
    let err = dir.join(format!("{tag}.stderr"));
    let child = Command::new(binary("coordinator")?)
        .args(args)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&out)?)
        .stderr(std::fs::File::create(&err)?)
        .spawn()
        .context("spawning the coordinator")?;
    let status = ProcessGuard::new(child).wait_timeout(timeout)?;
    Ok((
        status.code(),
        std::fs::read_to_string(out)?,
        std::fs::read_to_string(err)?,
    ))
}

/// A started `coordinator run`, with its stdout/stderr going to files in `out`.
#[derive(Debug)]
pub struct CoordinatorRun {
    /// The process.
    pub guard: ProcessGuard,
    /// The run directory (`--out`).
    pub out: PathBuf,
}

/// Starts `coordinator run <scenario> --quiet --out <out> <extra...>`.
pub fn start_run(scenario: &Path, out: &Path, extra: &[&str]) -> Result<CoordinatorRun> {
    std::fs::create_dir_all(out)?;
    let stdout = std::fs::File::create(out.with_extension("stdout"))?;
    let stderr = std::fs::File::create(out.with_extension("stderr"))?;
    let child = Command::new(binary("coordinator")?)
        .arg("run")
        .arg(scenario)
        .arg("--quiet")
        .arg("--out")
        .arg(out)
        .args(extra)
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .context("spawning the coordinator")?;
    Ok(CoordinatorRun {
        guard: ProcessGuard::new(child),
        out: out.to_path_buf(),
    })
}

impl CoordinatorRun {
    /// Waits for the coordinator; fails with its stderr if it did not exit 0.
    pub fn finish(self, timeout: Duration) -> Result<FinishedRun> {
        self.finish_with(timeout, Some(0))
    }

    /// Waits for the coordinator; fails with its stderr unless it exited with `code`
    /// (`None`: killed by a signal).
    pub fn finish_with(mut self, timeout: Duration, code: Option<i32>) -> Result<FinishedRun> {
        let status = self.guard.wait_timeout(timeout);
        let stdout = std::fs::read_to_string(self.out.with_extension("stdout")).unwrap_or_default();
        let stderr = std::fs::read_to_string(self.out.with_extension("stderr")).unwrap_or_default();
        let status = status.with_context(|| format!("coordinator stderr:\n{stderr}"))?;
        ensure!(
            status.code() == code,
            "coordinator exited with {status}, expected code {code:?}\nstdout:\n{stdout}\nstderr:\n{stderr}"
        );
        Ok(FinishedRun {
            out: self.out,
            stdout,
            stderr,
        })
    }

    /// The pids of the agents the coordinator has spawned so far.
    pub fn agent_pids(&self) -> Vec<u32> {
        children_of(self.guard.pid())
    }

    /// Waits until `log.bin` holds at least `ticks` tick records.
    pub fn wait_for_ticks(&self, ticks: usize, timeout: Duration) -> Result<()> {
        let start = Instant::now();
        loop {
            if let Ok(log) = runlog::RunLog::read(&self.out)
                && log.ticks.len() >= ticks
            {
                return Ok(());
            }
            ensure!(
                start.elapsed() < timeout,
                "the run did not reach {ticks} ticks within {timeout:?}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Whether process `pid` exists (and is not a zombie).
pub fn process_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| {
        s.rfind(')')
            .and_then(|i| s[i + 1..].split_whitespace().next())
            != Some("Z")
    })
}

/// A coordinator run that exited 0.
#[derive(Debug, Clone)]
pub struct FinishedRun {
    /// The run directory.
    pub out: PathBuf,
    /// What it printed on stdout (the table).
    pub stdout: String,
    /// What it printed on stderr.
    pub stderr: String,
}

/// Robot `robot` is logged `dead` at every tick from `from` on (a dead robot never revives).
pub fn ensure_dead_from(log: &RunLog, robot: usize, from: u64) -> Result<()> {
    for t in log.ticks.iter().filter(|t| t.tick >= from) {
        let status = t.agents[robot].status;
        ensure!(
            status == AgentStatus::Dead,
            "tick {}: robot {robot} is {status:?}, not dead",
            t.tick
        );
    }
    Ok(())
}

/// What holds of every run's summary, checked wherever a test reads one: the continuous-time
/// minimum distance covers every instant, the tick samples included, so it is never above
/// the sampled minimum (beyond roundoff), and it never sees fewer colliding pairs.
pub fn check_summary(s: &Summary) -> Result<()> {
    let Some(c) = &s.continuous else {
        return Ok(());
    };
    if c.min_distance.is_finite() && s.min_distance.is_finite() {
        ensure!(
            c.min_distance <= s.min_distance + 1e-9,
            "continuous-time minimum {} m above the sampled minimum {} m",
            c.min_distance,
            s.min_distance
        );
    }
    ensure!(
        c.collisions >= s.collisions,
        "{} colliding pairs in continuous time, {} at the samples",
        c.collisions,
        s.collisions
    );
    Ok(())
}

impl FinishedRun {
    /// `summary.json`, checked for what must hold of every run (see [`check_summary`]).
    pub fn summary(&self) -> Result<Summary> {
        let text = std::fs::read_to_string(self.out.join(runlog::SUMMARY_FILE))
            .context("reading summary.json")?;
        let summary: Summary = serde_json::from_str(&text).context("parsing summary.json")?;
        check_summary(&summary).with_context(|| self.out.display().to_string())?;
        Ok(summary)
    }

    /// The bytes of `log.bin`.
    pub fn log_bytes(&self) -> Result<Vec<u8>> {
        std::fs::read(self.out.join(runlog::LOG_FILE)).context("reading log.bin")
    }

    /// Checks that nothing of the run is left: no iceoryx2 file with the run's prefix (in
    /// `/dev/shm` or under the iceoryx2 root path) and no process with the run id.
    pub fn assert_no_leftovers(&self) -> Result<()> {
        let run = messages::RunId::new(&self.summary()?.run_id)?;
        let prefix = messages::iceoryx_prefix(&run);
        let cfg = messages::iceoryx_config(&run)?;
        let files =
            coordinator::cleanup::leftovers(&prefix, &coordinator::cleanup::root_path(&cfg));
        ensure!(
            files.is_empty(),
            "iceoryx2 files of run {run} left behind: {files:?}"
        );
        let procs = processes_with_arg(run.as_str());
        ensure!(
            procs.is_empty(),
            "processes of run {run} still alive: {procs:?}"
        );
        Ok(())
    }
}

/// Writes a copy of a shipped scenario with some changes (for shorter test runs) and returns
/// its path.
pub fn scenario_variant(
    name: &str,
    dir: &Path,
    change: impl FnOnce(&mut scenario::Scenario),
) -> Result<PathBuf> {
    let src = workspace_root().join("scenarios").join(name);
    let mut s = scenario::Scenario::load(&src)?;
    change(&mut s);
    s.validate(&src)?;
    let path = dir.join(name);
    std::fs::write(&path, s.to_toml()?)?;
    Ok(path)
}

/// `scenarios/grid3x3.toml` with horizon 10 (fast solves) and, if given, `max_ticks` ticks.
pub fn short_grid3x3(dir: &Path, max_ticks: Option<u64>) -> Result<PathBuf> {
    scenario_variant("grid3x3.toml", dir, |s| {
        s.planning.horizon = 10;
        if let Some(t) = max_ticks {
            s.sim.max_ticks = t;
        }
    })
}

/// A 3x3 run that never ends by itself (goal tolerances no robot can meet).
pub fn endless(dir: &Path) -> Result<PathBuf> {
    scenario_variant("grid3x3.toml", dir, |s| {
        s.planning.horizon = 10;
        s.sim.goal_tolerance = 1e-12;
        s.sim.speed_tolerance = 1e-12;
        s.sim.max_ticks = 1_000_000;
    })
}

/// Waits until none of `pids` is alive; returns how long that took.
pub fn wait_dead(pids: &[u32], timeout: Duration) -> Result<Duration> {
    let start = Instant::now();
    while pids.iter().any(|&p| process_alive(p)) {
        ensure!(
            start.elapsed() < timeout,
            "processes still alive after {timeout:?}: {:?}",
            pids.iter()
                .filter(|&&p| process_alive(p))
                .collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(start.elapsed())
}
