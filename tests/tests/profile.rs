//! Latency profiling and realtime mode, with the real binaries: `coordinator run --profile`
//! writes latency.csv and the figures, `--realtime` records its outcome in summary.json, and
//! `coordinator bench-transport` measures the tick round trip with the trivial planner
//! (`bench-wake` is tested in its own package, `bench/tests/wake.rs`).

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use lab::profile::{CSV_COLUMNS, Profile};
use localgames_tests::{ProcessGuard, binary, exclusive, short_grid3x3, start_run, temp_dir};
use runlog::files::{HIST_FIGURE, LATENCY_CSV, PROFILE_JSON, SOLVE_VS_P_FIGURE};

const TIMEOUT: Duration = Duration::from_secs(60);

fn non_empty(path: &Path) -> Result<()> {
    let len = std::fs::metadata(path)
        .with_context(|| format!("{} missing", path.display()))?
        .len();
    ensure!(len > 1000, "{} has only {len} bytes", path.display());
    Ok(())
}

/// Runs `<command[0]> <command[1..]> --out <out>` (stdout and stderr piped) and fails, naming
/// `what`, unless it exits 0 within [`TIMEOUT`].
fn run_bench(what: &str, command: &[&str], out: &Path) -> Result<()> {
    let (bin, args) = command.split_first().context("empty command")?;
    let child = Command::new(binary(bin)?)
        .args(args)
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    let mut guard = ProcessGuard::new(child);
    let status = guard.wait_timeout(TIMEOUT)?;
    ensure!(status.success(), "{what}: {status}");
    Ok(())
}

#[test]
fn profile_writes_latency_csv_and_figures() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("profile")?;
    let scenario = short_grid3x3(&dir, Some(30))?;
    let done = start_run(&scenario, &dir.join("run"), &["--profile"])?.finish(TIMEOUT)?;
    let summary = done.summary()?;
    ensure!(
        summary.kept_realtime.is_none(),
        "lockstep run has a realtime outcome"
    );
    for word in [
        "profile grid3x3",
        "solve_cpu",
        "transport (rt - slowest)",
        "collection",
    ] {
        ensure!(
            done.stdout.contains(word),
            "no {word:?} in:\n{}",
            done.stdout
        );
    }

    // latency.csv: the documented header, one row per (tick, agent), phases filled in.
    let csv = std::fs::read_to_string(done.out.join(LATENCY_CSV))?;
    let mut lines = csv.lines();
    ensure!(
        lines.next() == Some(CSV_COLUMNS.join(",").as_str()),
        "header: {:?}",
        csv.lines().next()
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    ensure!(
        rows.len() as u64 == summary.ticks * 9,
        "{} rows for {} ticks",
        rows.len(),
        summary.ticks
    );
    let col = |name: &str| CSV_COLUMNS.iter().position(|c| *c == name);
    let (solve, cpu, players) = (
        col("solve_ns").context("solve_ns")?,
        col("solve_cpu_ns").context("solve_cpu_ns")?,
        col("players").context("players")?,
    );
    let (compute_cpu, tick_cpu) = (
        col("compute_cpu_ns").context("compute_cpu_ns")?,
        col("tick_cpu_ns").context("tick_cpu_ns")?,
    );
    for (k, r) in rows.iter().enumerate() {
        ensure!(r.len() == CSV_COLUMNS.len(), "row {k}: {r:?}");
        ensure!(
            r[0] == (k / 9).to_string() && r[1] == (k % 9).to_string(),
            "row {k}: {r:?}"
        );
        ensure!(r[players] == "2", "row {k}: {r:?}");
        let s: u64 = r[solve].parse()?;
        let c: u64 = r[cpu].parse()?;
        ensure!(s > 0 && c > 0, "row {k}: solve {s} ns, cpu {c} ns");
        // The whole tick's CPU contains the compute's.
        let (cc, tc): (u64, u64) = (r[compute_cpu].parse()?, r[tick_cpu].parse()?);
        ensure!(
            cc > 0 && tc >= cc,
            "row {k}: compute_cpu {cc} ns, tick_cpu {tc} ns"
        );
    }

    // profile.json and the figures.
    let profile: Profile =
        serde_json::from_str(&std::fs::read_to_string(done.out.join(PROFILE_JSON))?)?;
    ensure!(
        profile.robots == 9 && profile.agents.len() == 9,
        "{profile:?}"
    );
    let q = profile.phase("solve").context("solve phase")?;
    ensure!(q.count == summary.ticks * 9 && q.median_us > 0.0, "{q:?}");
    ensure!(
        profile.transport.round_trip.count == summary.ticks,
        "{:?}",
        profile.transport
    );
    for ext in ["svg", "png"] {
        non_empty(&done.out.join(format!("{HIST_FIGURE}.{ext}")))?;
        // Every agent-tick had p = 2 players: no solve-vs-p figure of a single point.
        let svp = done.out.join(format!("{SOLVE_VS_P_FIGURE}.{ext}"));
        ensure!(!svp.exists(), "{} drawn for a single p", svp.display());
    }
    done.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn realtime_run_records_whether_it_kept_real_time() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("realtime")?;
    let scenario = short_grid3x3(&dir, Some(15))?;
    let start = std::time::Instant::now();
    let done = start_run(&scenario, &dir.join("run"), &["--realtime"])?.finish(TIMEOUT)?;
    let summary = done.summary()?;
    let rt = summary.realtime.as_ref().context("no realtime section")?;
    ensure!(
        summary.kept_realtime == Some(rt.kept_realtime),
        "{:?} vs {rt:?}",
        summary.kept_realtime
    );
    ensure!(rt.ticks == summary.ticks && summary.ticks == 15, "{rt:?}");
    ensure!(
        (rt.period_ms - 100.0).abs() < 1e-9 && (rt.deadline_ms - 100.0).abs() < 1e-9,
        "{rt:?}"
    );
    ensure!(
        rt.kept_realtime == (rt.missed_controls == 0 && rt.overruns == 0),
        "{rt:?}"
    );
    // Paced by the wall clock: 15 ticks of 0.1 s take at least 1.4 s.
    ensure!(
        start.elapsed() >= Duration::from_millis(1400),
        "{:?}",
        start.elapsed()
    );
    let missed = summary
        .statuses
        .get(&runlog::AgentStatus::Missed)
        .copied()
        .unwrap_or(0);
    ensure!(missed == rt.missed_controls, "{missed} vs {rt:?}");
    ensure!(done.stdout.contains("realtime "), "table:\n{}", done.stdout);
    done.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn bench_transport_measures_the_round_trip() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("bench-transport")?;
    let out = dir.join("bench");
    run_bench(
        "bench-transport",
        &[
            "coordinator",
            "bench-transport",
            "--robots",
            "4,6",
            "--ticks",
            "40",
            "--transports",
            "shm,zenoh",
            "--quiet",
        ],
        &out,
    )?;
    let csv = std::fs::read_to_string(out.join("transport.csv"))?;
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    ensure!(rows.len() == 4, "{csv}");
    let expected = [("4", "shm"), ("4", "zenoh"), ("6", "shm"), ("6", "zenoh")];
    for (r, (n, link)) in rows.iter().zip(expected) {
        ensure!(r[0] == n && r[1] == link && r[2] == "40", "{r:?}");
        let median: f64 = r[3].parse()?;
        ensure!(median > 0.0, "{r:?}");
        // The share of a 100 ms tick is the transport median over 100 ms.
        let (transport, share): (f64, f64) = (r[5].parse()?, r[7].parse()?);
        ensure!((share - transport / 1000.0).abs() < 0.01, "{r:?}");
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
