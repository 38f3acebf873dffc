//! `bench-wake run` with real processes: every wake-up and plan-read variant measures what it
//! claims. Here, in the `bench` package, so that cargo builds the `bench-wake` binary for it
//! (`CARGO_BIN_EXE_bench-wake`; `cargo test` builds a package's binaries only for its own
//! integration tests).

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use bench::{Plans, RunResult, Wake};

const TIMEOUT: Duration = Duration::from_secs(60);

/// Runs `bench-wake` with `args`; fails unless it exits 0 within [`TIMEOUT`] (killed then).
fn bench_wake(args: &[&str]) -> Result<()> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_bench-wake"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting bench-wake")?;
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait()? {
            ensure!(status.success(), "bench-wake: {status}");
            return Ok(());
        }
        if start.elapsed() > TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            bail!("bench-wake did not finish within {TIMEOUT:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn bench_wake_measures_every_variant() -> Result<()> {
    let dir = std::env::temp_dir().join(format!("lg-bench-wake-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let out = dir.join("results.jsonl");
    let out_arg = out.to_string_lossy().into_owned();
    let result = bench_wake(&[
        "run",
        "--robots",
        "4",
        "--ticks",
        "30",
        "--repeats",
        "1",
        "--wake",
        "listener,waitset,tree",
        "--plans",
        "blackboard,services",
        "--out",
        &out_arg,
    ])
    .and_then(|()| Ok(std::fs::read_to_string(&out)?));
    std::fs::remove_dir_all(&dir)?;
    let text = result?;
    let runs: Vec<RunResult> = text
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()?;
    ensure!(runs.len() == 6, "{text}");
    for r in &runs {
        // 30 ticks less the 10 of the warm-up, every agent read one plan per tick.
        ensure!(r.robots == 4 && r.ticks == 20, "{r:?}");
        ensure!(r.round_trip.count == 20 && r.last_wake.count == 20, "{r:?}");
        ensure!(
            r.last_wake.median_us > 0.0 && r.round_trip.median_us >= r.last_wake.median_us,
            "{r:?}"
        );
        ensure!(r.reads == 80 && r.wake_cpu.count == 80, "{r:?}");
        match r.plans {
            // Every entry exists from the start: a read never misses.
            Plans::Blackboard => ensure!(r.missed_reads == 0 && r.open.count == 0, "{r:?}"),
            // Every agent opened at least the service of its first neighbour.
            Plans::Services => ensure!(r.open.count >= 4 && r.open.median_us > 0.0, "{r:?}"),
        }
    }
    for w in [Wake::Listener, Wake::Waitset, Wake::Tree] {
        ensure!(runs.iter().filter(|r| r.wake == w).count() == 2, "{w:?}");
    }
    Ok(())
}
