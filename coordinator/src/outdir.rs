//! The run directory: claimed for one run at a time, never stale, never a foreign file lost.
//!
//! - The **default** directory `runs/<name>-<method>-p<p>-s<seed>` is unique per run: it is
//!   created with `mkdir` (atomic), and when it already exists the run takes the first free
//!   `...-2`, `...-3`, ... So concurrent runs of the same scenario and seed never share a
//!   directory, and a rerun never mixes its files with an earlier run's.
//! - An explicit **`--out DIR`** that exists and is not empty is refused, unless `--force`;
//!   with `--force` the run first removes the files a run and its analysis write there
//!   ([`runlog::files::is_run_file`]: `log.bin`, `timings.bin`, `summary.json`, `scenario.toml`,
//!   `agents/agent-NNN.log` (and `agents/copy-HOST.log` of `coordinator launch`), the `--profile` outputs, the exports and the run figures of
//!   `coordinator plot`) and nothing else: any other file stays as it is.
//! - Every run holds an exclusive lock (`flock`) on `DIR/.lock` for its whole life; a second
//!   run into a directory in use is refused, `--force` or not. The lock goes with the
//!   process (also when it is killed); the empty `.lock` file stays and counts as the run's.

use std::fs::{File, TryLockError};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use runlog::files::{AGENT_LOG_DIR, CREDENTIALS_DIR, FIGURES_DIR, LOCK_FILE, is_run_file};

/// How many numbered alternatives of the default directory are tried.
const MAX_SUFFIX: u32 = 10_000;

/// A claimed run directory; the lock is held until this is dropped.
#[derive(Debug)]
pub struct OutDir {
    /// The absolute directory.
    pub path: PathBuf,
    _lock: File,
}

/// Claims the run directory: `explicit` (`--out`, refused when not empty unless `force`) or
/// a fresh directory named after `default`.
pub fn claim(explicit: Option<&Path>, default: &Path, force: bool) -> Result<OutDir> {
    match explicit {
        Some(dir) => claim_explicit(dir, force),
        None => claim_fresh(default),
    }
}

fn lock(dir: &Path) -> Result<File> {
    let path = dir.join(LOCK_FILE);
    let file = runlog::output::create_regular(&path)
        .with_context(|| format!("cannot create {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(TryLockError::WouldBlock) => bail!(
            "run directory {} is in use by another run (it holds the lock on {}); choose another --out",
            dir.display(),
            path.display()
        ),
        Err(TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("cannot lock {}", path.display()))
        }
    }
}

fn absolute(dir: &Path) -> Result<PathBuf> {
    std::path::absolute(dir).with_context(|| format!("run directory {}", dir.display()))
}

fn claim_fresh(default: &Path) -> Result<OutDir> {
    if let Some(parent) = default.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let name = default
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    for i in 1..=MAX_SUFFIX {
        let candidate = if i == 1 {
            default.to_path_buf()
        } else {
            default.with_file_name(format!("{name}-{i}"))
        };
        match std::fs::create_dir(&candidate) {
            Ok(()) => {
                let lock = lock(&candidate)?;
                return Ok(OutDir {
                    path: absolute(&candidate)?,
                    _lock: lock,
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(e).with_context(|| format!("cannot create {}", candidate.display()));
            }
        }
    }
    bail!(
        "{} and {MAX_SUFFIX} numbered alternatives exist already; pass --out",
        default.display()
    )
}

fn claim_explicit(dir: &Path, force: bool) -> Result<OutDir> {
    if dir.exists() && !dir.is_dir() {
        bail!("--out {}: exists and is not a directory", dir.display());
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let lock = lock(dir)?;
    let mut found = Vec::new();
    walk(dir, Path::new(""), &mut found)
        .with_context(|| format!("cannot read {}", dir.display()))?;
    found.retain(|(rel, _)| rel != Path::new(LOCK_FILE));
    // Top-level entries first in the message, then by name.
    found.sort_by(|a, b| (a.0.components().count(), &a.0).cmp(&(b.0.components().count(), &b.0)));
    if !found.is_empty() && !force {
        let mut names: Vec<String> = found
            .iter()
            .take(4)
            .map(|(rel, _)| rel.display().to_string())
            .collect();
        if found.len() > 4 {
            names.push(format!("and {} more", found.len() - 4));
        }
        bail!(
            "--out {}: the directory is not empty ({}); pass --force to replace the files a run \
             writes there (other files are kept), or choose another directory",
            dir.display(),
            names.join(", ")
        );
    }
    for (rel, is_dir) in &found {
        if !*is_dir && is_run_file(rel) {
            let path = dir.join(rel);
            std::fs::remove_file(&path)
                .with_context(|| format!("--force: cannot remove {}", path.display()))?;
        }
    }
    Ok(OutDir {
        path: absolute(dir)?,
        _lock: lock,
    })
}

/// Entries of `dir` (files, and the files of its sub-directories `agents/`, `figures/` and `credentials/`
/// one level down; other sub-directories as entries of their own), relative paths.
fn walk(root: &Path, rel: &Path, out: &mut Vec<(PathBuf, bool)>) -> std::io::Result<()> {
    for e in std::fs::read_dir(root.join(rel))? {
        let e = e?;
        let r = rel.join(e.file_name());
        let is_dir = e.file_type()?.is_dir();
        let known_dir = rel.as_os_str().is_empty()
            && [AGENT_LOG_DIR, FIGURES_DIR, CREDENTIALS_DIR]
                .iter()
                .any(|d| r == Path::new(d));
        if is_dir && known_dir {
            let before = out.len();
            walk(root, &r, out)?;
            if out.len() == before {
                // An empty agents/, figures/ or credentials/ directory is ours to keep.
                continue;
            }
        } else {
            out.push((r, is_dir));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!(
            "lg-outdir-{name}-{}-{:?}",
            std::process::id(),
            std::time::SystemTime::now()
        ));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_non_empty_out_is_refused_and_force_keeps_foreign_files() -> Result<()> {
        let d = tmp("force");
        std::fs::create_dir_all(d.join("agents"))?;
        std::fs::write(d.join("log.bin"), b"old")?;
        std::fs::write(d.join("latency.csv"), b"old")?;
        std::fs::write(d.join("notes.txt"), b"mine")?;
        std::fs::write(d.join("agents/agent-000.log"), b"old")?;
        std::fs::write(d.join("agents/mine.txt"), b"mine")?;
        let e = claim(Some(&d), Path::new("unused"), false).map(|_| ());
        let msg = format!("{:#}", e.err().context("not refused")?);
        assert!(
            msg.contains("not empty") && msg.contains("--force"),
            "{msg}"
        );
        assert!(d.join("log.bin").is_file(), "refusal deleted a file");
        let out = claim(Some(&d), Path::new("unused"), true)?;
        assert!(!d.join("log.bin").exists() && !d.join("latency.csv").exists());
        assert!(!d.join("agents/agent-000.log").exists());
        assert!(d.join("notes.txt").is_file() && d.join("agents/mine.txt").is_file());
        // In use: refused even with --force.
        let e = claim(Some(&d), Path::new("unused"), true).map(|_| ());
        let msg = format!("{:#}", e.err().context("second claim not refused")?);
        assert!(msg.contains("in use"), "{msg}");
        drop(out);
        claim(Some(&d), Path::new("unused"), true)?;
        let _ = std::fs::remove_dir_all(&d);
        Ok(())
    }

    #[test]
    fn an_empty_out_is_used_and_default_directories_are_fresh() -> Result<()> {
        let d = tmp("fresh");
        std::fs::create_dir_all(&d)?;
        let a = claim(Some(&d.join("empty")), Path::new("unused"), false)?;
        let base = d.join("runs/x-cbf-p2-s1");
        let b = claim(None, &base, false)?;
        let c = claim(None, &base, false)?;
        assert_eq!(b.path, std::path::absolute(&base)?);
        assert_eq!(c.path, std::path::absolute(d.join("runs/x-cbf-p2-s1-2"))?);
        drop((a, b, c));
        let _ = std::fs::remove_dir_all(&d);
        Ok(())
    }
}
