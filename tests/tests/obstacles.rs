//! Static obstacles (issue 27) with the real binaries: the shipped corridor (two groups of
//! ten swapping through one 2 m gap) ends with every robot home, no pair and no obstacle
//! touched in continuous time and nobody stuck for long, and `summary.json` reports the
//! obstacles apart from the pairs; a scene without obstacles reports none.

use std::time::Duration;

use anyhow::{Context, Result, ensure};
use localgames_tests::{exclusive, start_run, temp_dir, workspace_root};

#[test]
fn the_shipped_corridor_is_crossed_safely_by_everyone() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("obstacles")?;
    let scenario = workspace_root().join("scenarios/corridor.toml");
    let done =
        start_run(&scenario, &dir.join("corridor"), &[])?.finish(Duration::from_secs(600))?;
    let s = done.summary()?;
    let o = s.obstacles.context("no obstacles in summary.json")?;
    ensure!(o.obstacles == 6, "{o:?}");
    ensure!(
        o.contacts == 0 && o.min_clearance >= o.contact_distance,
        "{o:?}"
    );
    // The robots went close to the walls (or the check would not test them): the corridor
    // is 2 m wide for two lanes.
    ensure!(o.min_clearance < 0.5, "{o:?}");
    let c = s.continuous.context("no continuous metric")?;
    ensure!(c.collisions == 0, "{c:?}");
    ensure!(s.all_reached, "{} of {} at goal", s.goals_reached, s.robots);
    let stuck = s.stuck.context("no stuck counts")?;
    ensure!(stuck.longest_s <= 10.0, "{stuck:?}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn a_scene_without_obstacles_reports_none_but_counts_stuck_robots() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("no-obstacles")?;
    let scenario = workspace_root().join("scenarios/grid3x3.toml");
    let done = start_run(&scenario, &dir.join("g3"), &["--max-ticks", "40"])?
        .finish(Duration::from_secs(120))?;
    let s = done.summary()?;
    ensure!(s.obstacles.is_none(), "{:?}", s.obstacles);
    let stuck = s.stuck.context("no stuck counts")?;
    ensure!(
        stuck.window_s == 2.0 && stuck.distance_m == 0.1,
        "{stuck:?}"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
