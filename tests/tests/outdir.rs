//! Run directories with the real binaries: two concurrent runs of the same scenario and seed
//! into the default directory both succeed in directories of their own; a non-empty `--out`
//! is refused unless `--force`, which replaces only the run's own files; a directory in use
//! is refused even with `--force`.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use localgames_tests::{
    ProcessGuard, binary, endless, exclusive, send_signal, short_grid3x3, start_run, temp_dir,
};

const TIMEOUT: Duration = Duration::from_secs(120);

/// Starts `coordinator run <scenario> --quiet <extra...>` in `cwd`, output into `cwd/<tag>.*`.
fn spawn(cwd: &Path, tag: &str, scenario: &Path, extra: &[&str]) -> Result<ProcessGuard> {
    let child = Command::new(binary("coordinator")?)
        .arg("run")
        .arg(scenario)
        .arg("--quiet")
        .args(extra)
        .current_dir(cwd)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(cwd.join(format!("{tag}.stdout")))?)
        .stderr(std::fs::File::create(cwd.join(format!("{tag}.stderr")))?)
        .spawn()
        .context("spawning the coordinator")?;
    Ok(ProcessGuard::new(child))
}

fn stderr(cwd: &Path, tag: &str) -> String {
    std::fs::read_to_string(cwd.join(format!("{tag}.stderr"))).unwrap_or_default()
}

#[test]
fn concurrent_same_seed_runs_get_directories_of_their_own() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("outdir-concurrent")?;
    let scenario = short_grid3x3(&dir, Some(25))?;
    let mut a = spawn(&dir, "a", &scenario, &[])?;
    let mut b = spawn(&dir, "b", &scenario, &[])?;
    let (sa, sb) = (a.wait_timeout(TIMEOUT)?, b.wait_timeout(TIMEOUT)?);
    ensure!(sa.success(), "run a: {sa}\n{}", stderr(&dir, "a"));
    ensure!(sb.success(), "run b: {sb}\n{}", stderr(&dir, "b"));
    let first = dir.join("runs/grid3x3-cbf-p2-s1");
    let second = dir.join("runs/grid3x3-cbf-p2-s1-2");
    let mut ids = Vec::new();
    for d in [&first, &second] {
        let log = runlog::RunLog::read(d).with_context(|| d.display().to_string())?;
        ensure!(
            !log.truncated && log.end.is_some(),
            "{} incomplete",
            d.display()
        );
        ensure!(
            log.timings.len() == log.ticks.len(),
            "{}: timings",
            d.display()
        );
        let s: runlog::Summary =
            serde_json::from_str(&std::fs::read_to_string(d.join("summary.json"))?)?;
        ids.push(s.run_id);
        ensure!(std::fs::read_dir(d.join("agents"))?.count() == 9);
    }
    ensure!(ids[0] != ids[1], "both summaries are of one run");
    // Same scenario and seed: the same deterministic log, in two directories.
    ensure!(std::fs::read(first.join("log.bin"))? == std::fs::read(second.join("log.bin"))?);
    // Each run's stdout names its own directory.
    let outs: Vec<String> = ["a", "b"]
        .iter()
        .map(|t| std::fs::read_to_string(dir.join(format!("{t}.stdout"))).unwrap_or_default())
        .collect();
    ensure!(
        outs.iter().any(|o| o.contains("grid3x3-cbf-p2-s1-2")),
        "{outs:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn a_non_empty_out_is_refused_and_force_keeps_foreign_files() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("outdir-force")?;
    let scenario = short_grid3x3(&dir, Some(10))?;
    let out = dir.join("run");
    std::fs::create_dir_all(out.join("agents"))?;
    std::fs::create_dir_all(out.join("figures"))?;
    for (f, text) in [
        ("notes.txt", "mine"),
        ("agents/mine.txt", "mine"),
        ("figures/mine.png", "mine"),
        ("latency.csv", "stale"),
        ("profile.json", "stale"),
        ("figures/old-snapshots.png", "stale"),
        ("agents/agent-042.log", "stale"),
    ] {
        std::fs::write(out.join(f), text)?;
    }
    let out_s = out.to_str().context("path")?;
    let mut refused = spawn(&dir, "refused", &scenario, &["--out", out_s])?;
    let status = refused.wait_timeout(TIMEOUT)?;
    let err = stderr(&dir, "refused");
    ensure!(status.code() == Some(1), "{status}: {err}");
    ensure!(
        err.contains(&format!("--out {out_s}: the directory is not empty"))
            && err.contains("--force"),
        "{err}"
    );
    ensure!(!out.join("log.bin").exists(), "a refused run wrote its log");
    ensure!(
        out.join("latency.csv").is_file(),
        "a refused run deleted a file"
    );

    let done = start_run(&scenario, &out, &["--force"])?.finish(TIMEOUT)?;
    done.summary()?;
    for f in ["notes.txt", "agents/mine.txt", "figures/mine.png"] {
        ensure!(
            std::fs::read_to_string(out.join(f))? == "mine",
            "{f} was touched"
        );
    }
    for f in [
        "latency.csv",
        "profile.json",
        "figures/old-snapshots.png",
        "agents/agent-042.log",
    ] {
        ensure!(!out.join(f).exists(), "stale {f} left next to the new log");
    }
    ensure!(out.join("agents/agent-008.log").is_file());
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn a_directory_in_use_is_refused_even_with_force() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("outdir-in-use")?;
    let scenario = endless(&dir)?;
    let out = dir.join("run");
    let first = start_run(&scenario, &out, &[])?;
    first.wait_for_ticks(2, TIMEOUT)?;
    let out_s = out.to_str().context("path")?;
    let mut second = spawn(&dir, "second", &scenario, &["--out", out_s, "--force"])?;
    let status = second.wait_timeout(TIMEOUT)?;
    let err = stderr(&dir, "second");
    ensure!(status.code() == Some(1), "{status}: {err}");
    ensure!(err.contains("is in use by another run"), "{err}");
    send_signal(first.guard.pid(), libc::SIGINT);
    let done = first.finish_with(TIMEOUT, Some(130))?;
    let log = runlog::RunLog::read(&done.out)?;
    ensure!(
        !log.truncated && log.end.is_some(),
        "the first run's log was disturbed"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// Every file under `root`, relative to it.
fn files_under(root: &Path, rel: &Path, out: &mut Vec<std::path::PathBuf>) -> Result<()> {
    for e in std::fs::read_dir(root.join(rel))? {
        let e = e?;
        let r = rel.join(e.file_name());
        if e.file_type()?.is_dir() {
            files_under(root, &r, out)?;
        } else {
            out.push(r);
        }
    }
    Ok(())
}

/// The list of run files (`runlog::files`) is complete: after a run with `--profile` (with
/// a communication radius, so that the number of players varies and the solve-vs-p figure
/// is drawn), an export in every format and the run's figures, every file in the run
/// directory is one `run --force` knows; and `--force` then leaves none of them stale.
#[test]
fn every_file_a_run_and_its_analysis_write_is_a_run_file() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("outdir-run-files")?;
    let scenario = localgames_tests::scenario_variant("grid3x3.toml", &dir, |s| {
        s.planning.horizon = 10;
        s.planning.comm_radius = Some(1.0);
        s.sim.max_ticks = 12;
    })?;
    let out = dir.join("run");
    start_run(&scenario, &out, &["--profile"])?.finish(TIMEOUT)?;
    let out_s = out.to_str().context("path")?;
    let analyses: Vec<Vec<&str>> = runlog::files::EXPORT_EXTENSIONS
        .iter()
        .map(|f| vec!["export", out_s, "--format", f])
        .chain([vec!["plot", out_s]])
        .collect();
    for (i, args) in analyses.iter().enumerate() {
        let tag = format!("analysis-{i}");
        let child = Command::new(binary("coordinator")?)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join(format!("{tag}.stderr")))?)
            .spawn()
            .context("spawning the coordinator")?;
        let status = ProcessGuard::new(child).wait_timeout(TIMEOUT)?;
        ensure!(
            status.success(),
            "{args:?}: {status}\n{}",
            stderr(&dir, &tag)
        );
    }
    let mut found = Vec::new();
    files_under(&out, Path::new(""), &mut found)?;
    let unknown: Vec<_> = found
        .iter()
        .filter(|f| !runlog::files::is_run_file(f))
        .collect();
    ensure!(unknown.is_empty(), "not in runlog::files: {unknown:?}");
    // Every kind of writer ran (a silent no-op would make the check above vacuous).
    for f in [
        runlog::files::LOG_FILE,
        runlog::files::LATENCY_CSV,
        "solve_vs_p.png",
        "trajectories.mcap",
        "agents/agent-008.log",
        "figures/grid3x3-cbf-p2-s1-snapshots.svg",
        "figures/grid3x3-cbf-p2-s1-animation.gif",
    ] {
        ensure!(
            found.iter().any(|p| p == Path::new(f)),
            "{f} not written: {found:?}"
        );
    }
    // --force replaces every one of them.
    let mut left = Vec::new();
    {
        let _claimed = coordinator::outdir::claim(Some(&out), Path::new("unused"), true)?;
        files_under(&out, Path::new(""), &mut left)?;
    }
    left.retain(|f| f != Path::new(runlog::files::LOCK_FILE));
    ensure!(left.is_empty(), "--force left {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
