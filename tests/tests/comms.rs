//! `[comms] mode = "broadcast"` with the real binaries: a lossless broadcast plans exactly
//! like global mode, and a lossy one is reproducible byte for byte from its seed.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Result, ensure};
use localgames_tests::{FinishedRun, exclusive, scenario_variant, start_run, temp_dir};
use runlog::RunLog;
use scenario::{CommsConfig, CommsMode};

const TIMEOUT: Duration = Duration::from_secs(120);

fn run(scenario: &Path, out: &Path) -> Result<FinishedRun> {
    start_run(scenario, out, &[])?.finish(TIMEOUT)
}

/// grid3x3 with cost evolution (which also uses the previous states), horizon 10, 25 ticks,
/// and the given `[comms]`.
fn variant(dir: &Path, tag: &str, comms: Option<CommsConfig>) -> Result<PathBuf> {
    let sub = dir.join(tag);
    std::fs::create_dir_all(&sub)?;
    scenario_variant("grid3x3.toml", &sub, |s| {
        s.planning.horizon = 10;
        s.planning.method = "ce".parse().unwrap_or(s.planning.method);
        s.sim.max_ticks = 25;
        s.comms = comms;
    })
}

fn broadcast(drop: f64) -> Option<CommsConfig> {
    Some(CommsConfig {
        mode: CommsMode::Broadcast,
        delay_ticks: 0,
        drop,
        predict: false,
    })
}

#[test]
fn lossless_broadcast_equals_global_and_lossy_runs_repeat_exactly() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("comms")?;
    let global = run(&variant(&dir, "global", None)?, &dir.join("run-global"))?;
    let lossless = run(&variant(&dir, "b0", broadcast(0.0))?, &dir.join("run-b0"))?;
    let g = RunLog::read(&global.out)?;
    let b = RunLog::read(&lossless.out)?;
    ensure!(g.ticks.len() == 25, "{} ticks", g.ticks.len());
    // drop 0, delay 0, unlimited radius: every broadcast is heard the tick it is sent, so
    // the knowledge is the true state (and the plans are read as in global mode): the same
    // selections, controls and states, tick by tick.
    ensure!(
        g.ticks == b.ticks,
        "lossless broadcast differs from global mode"
    );

    let lossy = variant(&dir, "b30", broadcast(0.3))?;
    let first = run(&lossy, &dir.join("run-b30-a"))?;
    let second = run(&lossy, &dir.join("run-b30-b"))?;
    ensure!(
        first.log_bytes()? == second.log_bytes()?,
        "two runs with drop 0.3 and the same seed logged different bytes"
    );
    // And the channel is really in the loop: losing 30 % of the broadcasts changes what the
    // agents select (fewer candidates at some agent-tick).
    let l = RunLog::read(&first.out)?;
    let fewer = l.ticks.iter().zip(&g.ticks).any(|(a, b)| {
        a.agents
            .iter()
            .zip(&b.agents)
            .any(|(x, y)| x.candidates < y.candidates)
    });
    ensure!(fewer, "no agent-tick with fewer candidates at drop 0.3");
    ensure!(l.ticks != g.ticks, "drop 0.3 changed nothing");
    // summary.json: no comms record in global mode; the realized drop rate of the lossy run
    // within 5 binomial standard deviations of 0.3 (N = 9 robots: 72 ordered pairs a tick).
    ensure!(global.summary()?.comms.is_none());
    let c0 = lossless
        .summary()?
        .comms
        .ok_or_else(|| anyhow::anyhow!("no comms summary"))?;
    ensure!(
        c0.dropped == 0 && c0.links == 72 * 25 && c0.out_of_range == 0,
        "{c0:?}"
    );
    let c = first
        .summary()?
        .comms
        .ok_or_else(|| anyhow::anyhow!("no comms summary"))?;
    let n = c.links as f64;
    let z = (c.dropped as f64 - 0.3 * n) / (n * 0.3 * 0.7).sqrt();
    ensure!(c.links == 72 * 25 && z.abs() < 5.0, "{c:?}: z = {z:.2}");
    first.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
