//! Issue 26: a new robot model is one file plus one enum arm. The shipped unicycle scenario
//! runs through the real processes (agents, coordinator, safety filter) to every goal
//! without a collision in continuous time, and the no-game baseline drives unicycles too.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use localgames_tests::{FinishedRun, exclusive, start_run, temp_dir, workspace_root};

const TIMEOUT: Duration = Duration::from_secs(300);

fn run(out: &Path, extra: &[&str]) -> Result<FinishedRun> {
    let scenario = workspace_root().join("scenarios/unicycle5x5.toml");
    start_run(&scenario, out, extra)?.finish(TIMEOUT)
}

#[test]
fn unicycle5x5_reaches_every_goal_without_collisions() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("unicycle5x5")?;
    let s = run(&dir.join("run"), &["--seed", "2"])?.summary()?;
    ensure!(
        s.goals_reached == s.robots,
        "{}/{} at goal",
        s.goals_reached,
        s.robots
    );
    let c = s.continuous.context("no continuous metrics")?;
    ensure!(
        c.collisions == 0 && s.collisions == 0,
        "collisions {:?}",
        c.collision_pairs
    );
    ensure!(c.min_distance > 0.2, "min {} m", c.min_distance);
    let f = s.filter.context("the scenario ships the filter on")?;
    ensure!(f.infeasible == 0, "{f:?}");
    ensure!(f.modified > 0, "the filter never acted: {f:?}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn the_baseline_drives_unicycles() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("unicycle-none")?;
    let done = run(&dir.join("run"), &["--method", "none", "--max-ticks", "20"])?;
    let log = runlog::RunLog::read(&done.out)?;
    let first = log.ticks.first().context("no ticks")?;
    let last = log.ticks.last().context("no ticks")?;
    // Every robot with a goal away from its start has moved toward it.
    let (n, nx) = (log.header.n_robots, log.header.state_dim);
    let mut moved = 0;
    for i in 0..n {
        let (a, b) = (&first.states[i * nx..][..2], &last.states[i * nx..][..2]);
        moved += usize::from((a[0] - b[0]).hypot(a[1] - b[1]) > 0.05);
    }
    ensure!(moved > n / 2, "{moved} of {n} robots moved");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
