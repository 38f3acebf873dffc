//! `coordinator sweep` and `coordinator plot` end to end: a small sweep (2 methods, p = 1..2,
//! 2 runs, a short 3x3 scenario), its CSV files, resuming, a failed run, and the figures.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, SystemTime};

use anyhow::{Context, Result, ensure};
use lab::tables::{RESULTS_COLUMNS, SUMMARY_COLUMNS};
use localgames_tests::{ProcessGuard, binary, exclusive, run_coordinator, short_grid3x3, temp_dir};

const TIMEOUT: Duration = Duration::from_secs(120);

/// Runs `coordinator <args>`; returns (exit code, stdout, stderr).
fn coordinator(dir: &Path, tag: &str, args: &[&str]) -> Result<(Option<i32>, String, String)> {
    run_coordinator(dir, tag, args, TIMEOUT)
}

/// The rows of a CSV file (no quoted commas in the columns checked here).
fn csv(path: &Path) -> Result<(Vec<String>, Vec<Vec<String>>)> {
    let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
    let mut lines = text.lines();
    let header = lines
        .next()
        .context("empty csv")?
        .split(',')
        .map(str::to_string)
        .collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    Ok((header, rows))
}

fn non_empty(path: &Path) -> Result<()> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("{} missing", path.display()))?
        .len();
    ensure!(
        len > 100,
        "{} is nearly empty ({len} bytes)",
        path.display()
    );
    Ok(())
}

fn mtime(path: &Path) -> Result<SystemTime> {
    Ok(std::fs::metadata(path)?.modified()?)
}

/// scenarios/grid3x3.toml with horizon 10 and at most 80 ticks.
#[test]
fn sweep_tables_resume_and_figures() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sweep")?;
    let scenario = short_grid3x3(&dir, Some(80))?;
    let sweep = dir.join("sweep");
    let sc = scenario.to_str().context("path")?;
    let out = sweep.to_str().context("path")?;
    let base = [
        "sweep",
        sc,
        "--methods",
        "nn,cbf",
        "--players",
        "1..2",
        "--jobs",
        "2",
        "--quiet",
        "--out",
        out,
    ];

    // First sweep: 2 methods x 2 p x 2 seeds.
    let args: Vec<&str> = base.iter().copied().chain(["--runs", "2"]).collect();
    let (code, stdout, stderr) = coordinator(&dir, "first", &args)?;
    ensure!(code == Some(0), "sweep failed: {stdout}\n{stderr}");
    ensure!(
        stdout.contains("8 runs planned, 8 ran, 0 skipped (already complete), 0 failed"),
        "{stdout}"
    );
    let (header, rows) = csv(&sweep.join("results.csv"))?;
    ensure!(header == RESULTS_COLUMNS, "results.csv columns: {header:?}");
    ensure!(rows.len() == 8, "{} rows in results.csv", rows.len());
    let col = |name: &str| header.iter().position(|h| h == name).unwrap_or(usize::MAX);
    for r in &rows {
        ensure!(r.len() == header.len(), "row {r:?}");
        ensure!(r[col("status")] == "ok", "row {r:?}");
        ensure!(r[col("scenario")] == "grid3x3", "row {r:?}");
        let d: f64 = r[col("min_distance_normalized")].parse()?;
        let raw: f64 = r[col("min_distance")].parse()?;
        ensure!(d > 0.0 && (d * 0.6 - raw).abs() < 1e-5, "row {r:?}");
        ensure!(r[col("robots")] == "9", "row {r:?}");
        let lat: f64 = r[col("latency_median_ms")].parse()?;
        ensure!(lat > 0.0, "row {r:?}");
    }
    let mut seen: Vec<(String, String, String)> = rows
        .iter()
        .map(|r| {
            (
                r[col("method")].clone(),
                r[col("players")].clone(),
                r[col("seed")].clone(),
            )
        })
        .collect();
    seen.sort();
    seen.dedup();
    ensure!(seen.len() == 8, "duplicate rows: {seen:?}");
    let (sheader, srows) = csv(&sweep.join("summary.csv"))?;
    ensure!(
        sheader == SUMMARY_COLUMNS,
        "summary.csv columns: {sheader:?}"
    );
    ensure!(srows.len() == 4, "{} rows in summary.csv", srows.len());
    for r in &srows {
        ensure!(r[3] == "2" && r[4] == "0", "summary row {r:?}");
    }
    let fig_svg = sweep.join("figures/grid3x3-min-distance.svg");
    let fig_png = sweep.join("figures/grid3x3-min-distance.png");
    non_empty(&fig_svg)?;
    non_empty(&fig_png)?;

    // Resume: with one more seed and one run "interrupted" (no summary), only the 4 new
    // runs and the interrupted one run; the complete ones are not touched.
    let kept = sweep.join("runs/nn-p1-s1/summary.json");
    let kept_time = mtime(&kept)?;
    std::fs::remove_file(sweep.join("runs/cbf-p2-s2/summary.json"))?;
    std::thread::sleep(Duration::from_millis(20));
    let args: Vec<&str> = base.iter().copied().chain(["--runs", "3"]).collect();
    let (code, stdout, stderr) = coordinator(&dir, "resume", &args)?;
    ensure!(code == Some(0), "resumed sweep failed: {stdout}\n{stderr}");
    ensure!(
        stdout.contains("12 runs planned, 5 ran, 7 skipped (already complete), 0 failed"),
        "{stdout}"
    );
    ensure!(mtime(&kept)? == kept_time, "a complete run was rerun");
    ensure!(sweep.join("runs/cbf-p2-s2/summary.json").is_file());
    let (_, rows) = csv(&sweep.join("results.csv"))?;
    ensure!(rows.len() == 12, "{} rows after resuming", rows.len());

    let results_time = mtime(&sweep.join("results.csv"))?;
    std::thread::sleep(Duration::from_millis(20));
    // `plot` regenerates the sweep figure, and draws one run (snapshots with an ego, GIF).
    let figs = dir.join("figs");
    let figs_s = figs.to_str().context("path")?;
    let (code, stdout, stderr) = coordinator(&dir, "plot-sweep", &["plot", out, "--out", figs_s])?;
    ensure!(code == Some(0), "plot failed: {stdout}\n{stderr}");
    // With --out, the tables go there too and the sweep directory is left alone.
    for t in ["results.csv", "summary.csv", "summary.md"] {
        non_empty(&figs.join(t))?;
    }
    ensure!(
        mtime(&sweep.join("results.csv"))? == results_time,
        "plot --out rewrote the sweep's results.csv"
    );
    non_empty(&figs.join("grid3x3-min-distance.svg"))?;
    non_empty(&figs.join("grid3x3-min-distance.png"))?;
    let run = sweep.join("runs/cbf-p2-s1");
    let run_s = run.to_str().context("path")?;
    let (code, stdout, stderr) = coordinator(
        &dir,
        "plot-run",
        &["plot", run_s, "--ego", "4", "--out", figs_s],
    )?;
    ensure!(code == Some(0), "plot failed: {stdout}\n{stderr}");
    for f in [
        "grid3x3-cbf-p2-s1-ego4-snapshots.svg",
        "grid3x3-cbf-p2-s1-ego4-snapshots.png",
        "grid3x3-cbf-p2-s1-ego4-animation.gif",
    ] {
        non_empty(&figs.join(f))?;
    }
    let gif = std::fs::read(figs.join("grid3x3-cbf-p2-s1-ego4-animation.gif"))?;
    ensure!(gif.starts_with(b"GIF89a"), "not a GIF");
    let apng = std::fs::read(figs.join("grid3x3-cbf-p2-s1-ego4-animation.png"))?;
    ensure!(
        apng.starts_with(b"\x89PNG") && apng.windows(4).any(|w| w == b"acTL"),
        "not an animated PNG"
    );

    // `export SWEEP`: every run's trajectories in one file, with the run's method, p, seed.
    let (code, stdout, stderr) = coordinator(&dir, "export-sweep", &["export", out])?;
    ensure!(code == Some(0), "export failed: {stdout}\n{stderr}");
    let (header, rows) = csv(&sweep.join("trajectories.csv"))?;
    ensure!(
        header[..6] == ["method", "p", "seed", "tick", "time", "robot"],
        "{header:?}"
    );
    let mut expected = 0;
    let mut runs = std::collections::BTreeSet::new();
    for e in std::fs::read_dir(sweep.join("runs"))? {
        let log = runlog::RunLog::read(&e?.path())?;
        // A record per (tick, robot), and each robot's final state.
        let end = usize::from(log.end.is_some());
        expected += (log.ticks.len() + end) * log.header.n_robots;
    }
    for r in &rows {
        runs.insert((r[0].clone(), r[1].clone(), r[2].clone()));
    }
    ensure!(
        rows.len() == expected,
        "{} rows, expected {expected}",
        rows.len()
    );
    ensure!(runs.len() == 12, "{runs:?}");
    ensure!(
        runs.contains(&("cbf".into(), "2".into(), "3".into())),
        "{runs:?}"
    );
    // ... and as one MCAP file: the runs one after another on the same topics, each
    // starting with a scene update that clears the previous run, at least a second after its
    // end (so they never play on top of each other).
    let (code, stdout, stderr) = coordinator(
        &dir,
        "export-sweep-mcap",
        &["export", out, "--format", "mcap"],
    )?;
    ensure!(code == Some(0), "export failed: {stdout}\n{stderr}");
    let bytes = std::fs::read(sweep.join("trajectories.mcap"))?;
    let mut topics = std::collections::BTreeSet::new();
    let (mut clears, mut scenes, mut last_t) = (Vec::new(), 0usize, None::<u64>);
    for m in mcap::MessageStream::new(&bytes)? {
        let m = m?;
        topics.insert(m.channel.topic.clone());
        if m.channel.topic != lab::viz::SCENE_TOPIC {
            continue;
        }
        let scene = <foxglove::messages::SceneUpdate as foxglove::Decode>::decode(&m.data[..])?;
        if !scene.deletions.is_empty() {
            if let Some(t) = last_t {
                ensure!(
                    m.log_time >= t + 1_000_000_000,
                    "a run starts {} ns after the previous",
                    m.log_time - t
                );
            }
            clears.push(m.log_time);
        } else {
            ensure!(
                scene.entities.len() == 9,
                "{} entities",
                scene.entities.len()
            );
        }
        ensure!(
            last_t.is_none_or(|t| m.log_time >= t),
            "time goes back at {}",
            m.log_time
        );
        last_t = Some(m.log_time);
        scenes += 1;
    }
    ensure!(clears.len() == 12 && clears[0] == 0, "{clears:?}");
    // Per run: the clear, one update per tick and the final state (expected counts
    // (tick, robot) records of 9 robots, the final state included).
    ensure!(
        scenes == 12 + expected / 9,
        "{scenes} scene updates, expected {}",
        12 + expected / 9
    );
    ensure!(topics.len() == 3 + 9, "{topics:?}");
    ensure!(topics.contains("/robot8/status"), "{topics:?}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn failed_runs_are_recorded_and_the_sweep_goes_on() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sweep-fail")?;
    let scenario = short_grid3x3(&dir, Some(80))?;
    let sweep = dir.join("sweep");
    let missing = dir.join("no-such-agent");
    let args = [
        "sweep",
        scenario.to_str().context("path")?,
        "--methods",
        "nn",
        "--players",
        "1",
        "--runs",
        "2",
        "--quiet",
        "--out",
        sweep.to_str().context("path")?,
        "--agent-bin",
        missing.to_str().context("path")?,
    ];
    let (code, stdout, stderr) = coordinator(&dir, "fail", &args)?;
    ensure!(code == Some(0), "sweep failed: {stdout}\n{stderr}");
    ensure!(
        stdout.contains("2 runs planned, 2 ran, 0 skipped (already complete), 2 failed"),
        "{stdout}"
    );
    let (header, rows) = csv(&sweep.join("results.csv"))?;
    ensure!(rows.len() == 2, "{} rows", rows.len());
    let text = std::fs::read_to_string(sweep.join("results.csv"))?;
    let status = header
        .iter()
        .position(|h| h == "status")
        .context("status")?;
    for r in &rows {
        ensure!(r[status] == "failed", "row {r:?}");
    }
    ensure!(
        text.contains("exit code 1") && text.contains("agent executable not found"),
        "{text}"
    );
    let failed = std::fs::read_to_string(sweep.join("runs/nn-p1-s1/failed.json"))?;
    ensure!(failed.contains("\"exit_code\": 1"), "{failed}");
    let (_, srows) = csv(&sweep.join("summary.csv"))?;
    ensure!(
        srows.len() == 1 && srows[0][3] == "0" && srows[0][4] == "2",
        "{srows:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn sigint_stops_the_sweep_and_its_runs_which_are_recorded_as_interrupted() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sweep-sigint")?;
    let scenario = localgames_tests::endless(&dir)?;
    let sweep = dir.join("sweep");
    let options = "--methods nn --players 1 --runs 3 --jobs 2 --no-plot --quiet --out";
    let mut args = vec!["sweep", scenario.to_str().context("path")?];
    args.extend(options.split(' '));
    args.push(sweep.to_str().context("path")?);
    let child = Command::new(binary("coordinator")?)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let mut guard = ProcessGuard::new(child);
    // Wait until both runs in flight are ticking (their logs have grown past the header).
    let ticking = |id: &str| {
        std::fs::metadata(sweep.join("runs").join(id).join("log.bin")).is_ok_and(|m| m.len() > 2000)
    };
    let start = std::time::Instant::now();
    while !(ticking("nn-p1-s1") && ticking("nn-p1-s2")) {
        ensure!(start.elapsed() < TIMEOUT, "the runs did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
    let runs = localgames_tests::children_of(guard.pid());
    ensure!(runs.len() == 2, "runs in flight: {runs:?}");
    localgames_tests::send_signal(guard.pid(), libc::SIGINT);
    let status = guard.wait_timeout(Duration::from_secs(30))?;
    ensure!(status.code() == Some(130), "sweep exit: {status}");
    localgames_tests::wait_dead(&runs, Duration::from_secs(10))?;
    // The two interrupted runs are recorded as failed; the third never started.
    let (_, rows) = csv(&sweep.join("results.csv"))?;
    ensure!(rows.len() == 2, "rows: {rows:?}");
    for r in &rows {
        ensure!(
            r[4] == "failed" && r.last().is_some_and(|x| x.starts_with("interrupted")),
            "{r:?}"
        );
    }
    ensure!(!sweep.join("runs").join("nn-p1-s3").exists());
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn resuming_with_other_run_options_is_refused_in_plain_words() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sweep-options")?;
    let scenario = short_grid3x3(&dir, None)?;
    let s = scenario.to_string_lossy().to_string();
    let out = dir.join("sweep").to_string_lossy().to_string();
    let base = [
        "sweep",
        &s,
        "--methods",
        "nn",
        "--players",
        "1",
        "--runs",
        "1",
        "--quiet",
        "--no-plot",
        "--out",
        &out,
    ];
    let (code, _, err) = coordinator(&dir, "first", &[&base[..], &["--max-ticks", "5"]].concat())?;
    ensure!(code == Some(0), "first sweep failed: {err}");
    let (code, _, err) = coordinator(&dir, "second", &[&base[..], &["--max-ticks", "6"]].concat())?;
    ensure!(
        code == Some(1),
        "a sweep with other options must be refused: {code:?} {err}"
    );
    ensure!(
        err.contains("--max-ticks 5 --deadline-ms (scenario's); this sweep has --max-ticks 6")
            && !err.contains("Some("),
        "{err}"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// `--seeds` picks exactly the seeds named, `--paper` drops the shipped safe scene's limits
/// and filter in every run, and both are recorded in sweep.json; resuming without
/// `--paper` is refused.
#[test]
fn a_sweep_over_listed_seeds_in_the_paper_configuration() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sweep-seeds-paper")?;
    let sweep = dir.join("sweep");
    let safe = localgames_tests::workspace_root().join("scenarios/grid5x5_safe.toml");
    let args = [
        "sweep",
        safe.to_str().context("path")?,
        "--methods",
        "cbf",
        "--players",
        "2",
        "--seeds",
        "9,4",
        "--max-ticks",
        "3",
        "--no-plot",
        "--quiet",
        "--out",
        sweep.to_str().context("path")?,
    ];
    let (code, _, stderr) = coordinator(&dir, "paper", &[&args[..], &["--paper"]].concat())?;
    ensure!(code == Some(0), "exit {code:?}: {stderr}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(sweep.join("sweep.json"))?)?;
    ensure!(
        record["seeds"] == serde_json::json!([4, 9]) && record["paper"] == true,
        "{record}"
    );
    for seed in [4, 9] {
        let log = runlog::RunLog::read(&sweep.join(format!("runs/cbf-p2-s{seed}")))?;
        let sc = log.header.scenario()?;
        ensure!(sc.seed == seed && sc.limits.is_none() && sc.safety.is_none());
        let filtered = log.ticks.iter().flat_map(|t| &t.agents);
        ensure!(
            filtered
                .clone()
                .all(|a| a.filter == runlog::FilterRecord::Off)
        );
    }
    let (code, _, stderr) = coordinator(&dir, "resume", &args)?;
    ensure!(
        code == Some(1) && stderr.contains("--paper"),
        "exit {code:?}: {stderr}"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
