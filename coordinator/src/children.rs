//! The agent processes: spawning, liveness polling, and a guard that kills and reaps every
//! child on every exit path (including errors and panics).

use std::ffi::OsString;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};

struct Proc {
    robot: u32,
    child: Child,
    status: Option<ExitStatus>,
    stderr: PathBuf,
}

/// The spawned agents. Dropping it kills (SIGKILL) and reaps every child still running.
#[derive(Default)]
pub struct Agents {
    procs: Vec<Proc>,
}

impl std::fmt::Debug for Agents {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Agents")
            .field("count", &self.procs.len())
            .finish()
    }
}

impl Agents {
    /// No agents yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Spawns `bin args...` for `robot`, stdout null, stderr into `stderr`, in its own
    /// process group (a terminal's Ctrl-C reaches the coordinator only, which then stops the
    /// agents in order). `stdin_data` (the run secret) is written into a pipe that becomes
    /// the child's stdin (then closed): only the child can read it; without it stdin is null.
    pub fn spawn(
        &mut self,
        robot: u32,
        bin: &Path,
        args: &[OsString],
        stderr: &Path,
        stdin_data: Option<&[u8]>,
    ) -> Result<()> {
        let err = runlog::output::create_regular(stderr)
            .with_context(|| format!("creating {}", stderr.display()))?;
        let stdin = match stdin_data {
            Some(data) => {
                let (reader, mut writer) = std::io::pipe().context("creating the secret pipe")?;
                // A few bytes: far below the pipe's capacity, so this never blocks.
                std::io::Write::write_all(&mut writer, data).context("writing the secret pipe")?;
                drop(writer);
                Stdio::from(reader)
            }
            None => Stdio::null(),
        };
        let child = Command::new(bin)
            .args(args)
            .stdin(stdin)
            .stdout(Stdio::null())
            .stderr(err)
            .process_group(0)
            .spawn()
            .with_context(|| format!("spawning agent {robot} ({})", bin.display()))?;
        self.procs.push(Proc {
            robot,
            child,
            status: None,
            stderr: stderr.to_path_buf(),
        });
        Ok(())
    }

    /// Number of spawned agents.
    pub fn len(&self) -> usize {
        self.procs.len()
    }

    /// Whether none were spawned.
    pub fn is_empty(&self) -> bool {
        self.procs.is_empty()
    }

    /// The pids of the spawned agents (by robot id order of spawning).
    pub fn pids(&self) -> Vec<u32> {
        self.procs.iter().map(|p| p.child.id()).collect()
    }

    /// Reaps exited children; returns those that exited since the last call.
    pub fn poll(&mut self) -> Vec<(u32, ExitStatus)> {
        let mut out = Vec::new();
        for p in &mut self.procs {
            if p.status.is_none()
                && let Ok(Some(s)) = p.child.try_wait()
            {
                p.status = Some(s);
                out.push((p.robot, s));
            }
        }
        out
    }

    /// Whether every child has exited (and was reaped).
    pub fn all_exited(&mut self) -> bool {
        self.poll();
        self.procs.iter().all(|p| p.status.is_some())
    }

    /// Waits up to `grace` for every child to exit, then kills and reaps the rest.
    /// Returns the robots that had to be killed.
    pub fn shutdown(&mut self, grace: Duration) -> Vec<u32> {
        let until = Instant::now() + grace;
        while !self.all_exited() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        self.kill_all()
    }

    /// Sends SIGKILL to robot `robot`'s agent without reaping it (fault injection: the
    /// death is then noticed like any other, by [`Agents::poll`]). Returns whether a running
    /// child was signalled.
    pub fn kill_robot(&mut self, robot: u32) -> bool {
        self.procs
            .iter_mut()
            .find(|p| p.robot == robot && p.status.is_none())
            .is_some_and(|p| p.child.kill().is_ok())
    }

    /// SIGKILLs and reaps every child still running; returns their robot ids.
    pub fn kill_all(&mut self) -> Vec<u32> {
        let mut killed = Vec::new();
        for p in &mut self.procs {
            if p.status.is_none() {
                let _ = p.child.kill();
                if let Ok(s) = p.child.wait() {
                    p.status = Some(s);
                }
                killed.push(p.robot);
            }
        }
        killed
    }

    /// The last `max_lines` lines of robot `robot`'s stderr file.
    pub fn stderr_tail(&self, robot: u32, max_lines: usize) -> String {
        let Some(p) = self.procs.iter().find(|p| p.robot == robot) else {
            return String::new();
        };
        let text = std::fs::read_to_string(&p.stderr).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(max_lines)..].join("\n")
    }

    /// Path of robot `robot`'s stderr file.
    pub fn stderr_path(&self, robot: u32) -> Option<&Path> {
        self.procs
            .iter()
            .find(|p| p.robot == robot)
            .map(|p| p.stderr.as_path())
    }
}

impl Drop for Agents {
    fn drop(&mut self) {
        self.kill_all();
    }
}
