//! Executing the runs of a sweep: each run is a child process `coordinator run ...`, at most
//! `jobs` at once, supervised on a single-threaded tokio runtime. A child is awaited together
//! with its timeout (no polling loop) and killed when it exceeds it. SIGINT/SIGTERM (Ctrl-C)
//! stops starting new runs and is passed on to the runs in progress, which close their logs
//! and end as `interrupted`; they are recorded as failed, so that a restart retries them.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use coordinator::cli::{RunArgs, RunFlags};
use coordinator::progress::Progress;
use runlog::SUMMARY_FILE;
use tokio::process::Command;
use tokio::signal::unix::{SignalKind, signal};
use tokio::task::JoinSet;

use super::write_json;
use crate::tables::{FailedRun, RunSpec, completed};
use runlog::files::{FAILED_FILE, STDERR_FILE, STDOUT_FILE};

/// What every run of a sweep shares.
#[derive(Debug, Clone)]
pub struct Batch {
    /// The coordinator executable.
    pub exe: PathBuf,
    /// The swept scenario (the copy in the sweep directory).
    pub scenario: PathBuf,
    /// `<sweep>/runs`.
    pub runs_dir: PathBuf,
    /// Options of every run.
    pub flags: RunFlags,
    /// A run taking longer is killed and recorded as failed.
    pub timeout: Duration,
}

impl Batch {
    /// The `coordinator run` arguments of one run.
    pub fn args(&self, spec: &RunSpec) -> RunArgs {
        let mut a = RunArgs::new(self.scenario.clone());
        a.method = Some(spec.method);
        a.players = Some(spec.players);
        a.seed = Some(spec.seed);
        a.out = Some(self.runs_dir.join(spec.id()));
        // The sweep owns its run directories (and writes stdout.txt/stderr.txt into them
        // first); an incomplete run is rerun in place, replacing only the run's own files.
        a.force = true;
        a.flags = RunFlags {
            quiet: true,
            ..self.flags.clone()
        };
        a
    }
}

fn last_lines(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The pids of the runs in progress (to pass an interrupt on).
type Running = Arc<Mutex<BTreeSet<u32>>>;

/// Sends SIGINT to `pids` with kill(1) (the workspace has no unsafe code for `libc::kill`).
fn interrupt(pids: &Running) {
    let pids: Vec<String> = pids
        .lock()
        .map(|p| p.iter().map(u32::to_string).collect())
        .unwrap_or_default();
    if !pids.is_empty()
        && let Err(e) = std::process::Command::new("kill")
            .arg("-INT")
            .args(&pids)
            .status()
    {
        tracing::warn!(error = %e, "cannot pass the interrupt on to the runs");
    }
}

/// Runs one planned run as a child process; `Ok(())` when it completed, the failure otherwise.
async fn execute(batch: &Batch, spec: &RunSpec, running: &Running) -> Result<(), FailedRun> {
    let start = Instant::now();
    let run_dir = batch.runs_dir.join(spec.id());
    let fail = |code: Option<i32>, reason: String| FailedRun {
        spec: spec.clone(),
        exit_code: code,
        reason,
        wall_time_s: start.elapsed().as_secs_f64(),
    };
    for f in [SUMMARY_FILE, FAILED_FILE] {
        let _ = std::fs::remove_file(run_dir.join(f));
    }
    std::fs::create_dir_all(&run_dir)
        .map_err(|e| fail(None, format!("creating {}: {e}", run_dir.display())))?;
    let open = |name: &str| {
        std::fs::File::create(run_dir.join(name))
            .map_err(|e| fail(None, format!("creating {name}: {e}")))
    };
    let (stdout, stderr) = (open(STDOUT_FILE)?, open(STDERR_FILE)?);
    let mut child = Command::new(&batch.exe)
        .args(batch.args(spec).to_argv())
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .kill_on_drop(true)
        .spawn()
        .map_err(|e| fail(None, format!("spawning {}: {e}", batch.exe.display())))?;
    let pid = child.id();
    if let (Some(pid), Ok(mut r)) = (pid, running.lock()) {
        r.insert(pid);
    }
    let waited = tokio::time::timeout(batch.timeout, child.wait()).await;
    if let (Some(pid), Ok(mut r)) = (pid, running.lock()) {
        r.remove(&pid);
    }
    let status = match waited {
        Ok(Ok(status)) => status,
        Ok(Err(e)) => return Err(fail(None, format!("waiting for the run: {e}"))),
        Err(_) => {
            // The agents watch their parent and exit when it is gone.
            let _ = child.kill().await;
            return Err(fail(
                None,
                format!("timed out after {} s (killed)", batch.timeout.as_secs()),
            ));
        }
    };
    let tail = || last_lines(&run_dir.join(STDERR_FILE), 8);
    if !status.success() {
        let what = match status.code() {
            Some(130) => "interrupted".to_string(),
            Some(c) => format!("exit code {c}"),
            None => format!("{status}"),
        };
        return Err(fail(status.code(), format!("{what}: {}", tail())));
    }
    if completed(&run_dir).is_none() {
        return Err(fail(
            status.code(),
            format!("exited 0 without a complete summary.json: {}", tail()),
        ));
    }
    Ok(())
}

/// What [`run_all`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Executed {
    /// Runs that failed.
    pub failed: usize,
    /// Whether SIGINT/SIGTERM stopped the sweep.
    pub interrupted: bool,
}

/// Runs `todo` with at most `jobs` children at once.
pub fn run_all(
    batch: Batch,
    todo: Vec<RunSpec>,
    jobs: usize,
    skipped: usize,
    progress: &Progress,
) -> anyhow::Result<Executed> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(async {
        let batch = Arc::new(batch);
        let pids = Running::default();
        let mut queue = todo.into_iter();
        let mut running = JoinSet::new();
        let mut failed = 0usize;
        let mut interrupted = false;
        let mut sigint = signal(SignalKind::interrupt())?;
        let mut sigterm = signal(SignalKind::terminate())?;
        loop {
            while !interrupted && running.len() < jobs {
                let Some(spec) = queue.next() else { break };
                let (batch, pids) = (batch.clone(), pids.clone());
                running.spawn(async move {
                    let r = execute(&batch, &spec, &pids).await;
                    (spec, r)
                });
            }
            let joined = tokio::select! {
                j = running.join_next() => j,
                _ = sigint.recv(), if !interrupted => {
                    interrupted = true;
                    None
                }
                _ = sigterm.recv(), if !interrupted => {
                    interrupted = true;
                    None
                }
            };
            let Some(joined) = joined else {
                if interrupted && !running.is_empty() {
                    progress.println("interrupted: stopping the runs in progress");
                    interrupt(&pids);
                    continue;
                }
                break;
            };
            let (spec, result) = joined?;
            if let Err(f) = result {
                let run_dir = batch.runs_dir.join(spec.id());
                if let Err(e) = write_json(&run_dir.join(FAILED_FILE), &f) {
                    tracing::warn!(error = %e, "cannot record a failed run");
                }
                failed += 1;
                progress.println(format!(
                    "run {} failed: {}",
                    spec.id(),
                    f.reason.lines().next().unwrap_or("")
                ));
            }
            progress.inc(format!(
                "last {}; {skipped} skipped, {failed} failed",
                spec.id()
            ));
        }
        Ok(Executed {
            failed,
            interrupted,
        })
    })
}
