//! Static obstacles (issue 27) with the real binaries: the shipped corridor (two groups of
//! ten swapping through one 2 m gap) ends with every robot home, no pair and no obstacle
//! touched in continuous time and nobody stuck for long, and `summary.json` reports the
//! obstacles apart from the pairs, and its MCAP export draws them in every scene update; a
//! scene without obstacles reports none.

use std::time::Duration;

use anyhow::{Context, Result, ensure};
use foxglove::Decode;
use foxglove::messages::SceneUpdate;
use localgames_tests::{exclusive, run_coordinator, start_run, temp_dir, workspace_root};

/// Every `/scene` message of the run's MCAP export carries the `obstacles` entity with one
/// box or column per obstacle at least (a wall adds its two round ends).
fn check_mcap_obstacles(dir: &std::path::Path, run: &std::path::Path, n: usize) -> Result<()> {
    let run_s = run.to_str().context("path")?;
    let args = ["export", run_s, "--format", "mcap"];
    let (code, _, stderr) = run_coordinator(dir, "export", &args, Duration::from_secs(120))?;
    ensure!(code == Some(0), "export: {stderr}");
    let bytes = std::fs::read(run.join("trajectories.mcap"))?;
    let mut scenes = 0;
    for msg in mcap::MessageStream::new(&bytes)? {
        let msg = msg?;
        if msg.channel.topic != lab::viz::SCENE_TOPIC {
            continue;
        }
        let scene = SceneUpdate::decode(&msg.data[..])?;
        if scene.entities.is_empty() {
            continue; // the opening update that clears the view
        }
        let o = scene
            .entities
            .iter()
            .find(|e| e.id == "obstacles")
            .context("a scene update without the obstacles")?;
        ensure!(
            o.cubes.len() + o.cylinders.len() + o.spheres.len() >= n,
            "{} cubes, {} cylinders for {n} obstacles",
            o.cubes.len(),
            o.cylinders.len()
        );
        scenes += 1;
    }
    ensure!(scenes > 10, "only {scenes} scene updates");
    Ok(())
}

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
    check_mcap_obstacles(&dir, &dir.join("corridor"), 6)?;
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
