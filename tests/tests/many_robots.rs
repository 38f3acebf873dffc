//! More than 128 robots (the cap of protocol v5's fixed-size payloads) with the real
//! binaries: 150 agent processes, over shared memory and over Zenoh. Protocol v6 sizes each
//! run's tick and control payloads for its N (iceoryx2 slices with a header), so robot ids,
//! tick entries and plan-blackboard keys beyond 128 (keys beyond 256) must all work end to end.

use std::time::Duration;

use anyhow::{Context, Result, ensure};
use localgames_tests::{exclusive, scenario_variant, start_run, temp_dir};
use runlog::{AgentStatus, RunLog};

/// 150 agents start on 2 cores in a few seconds; a tick of 150 small games takes well
/// under a second.
const TIMEOUT: Duration = Duration::from_secs(240);
const N: usize = 150;
const TICKS: usize = 4;

/// Checks one run of the 150-robot scenario: every robot of every tick got its own control
/// (none missed), selected two players (ids beyond 128 among them) and, after tick 0,
/// warm-started them from their plans (which come through blackboard keys up to 2N).
fn check(log: &RunLog, what: &str) -> Result<()> {
    ensure!(
        log.ticks.len() == TICKS,
        "{what}: {} ticks",
        log.ticks.len()
    );
    for t in &log.ticks {
        ensure!(t.agents.len() == N && t.states.len() == 4 * N, "{what}");
        for (i, a) in t.agents.iter().enumerate() {
            ensure!(
                !matches!(
                    a.status,
                    AgentStatus::Missed | AgentStatus::Dead | AgentStatus::Fallback
                ),
                "{what}: robot {i} at tick {}: {:?}",
                t.tick,
                a.status
            );
            ensure!(
                a.selected.len() == 2 && !a.selected.contains(&(i as u32)),
                "{what}: robot {i} selected {:?}",
                a.selected
            );
            ensure!(
                a.selected.iter().all(|&j| (j as usize) < N),
                "{what}: {:?}",
                a.selected
            );
        }
        let beyond = t
            .agents
            .iter()
            .filter(|a| a.selected.iter().any(|&j| j >= 128))
            .count();
        ensure!(beyond > 0, "{what}: nobody selected a robot >= 128");
    }
    // From tick 1 on every selected player's plan of the previous tick is in the
    // blackboard (all controls were accepted), robots >= 128 included.
    let last = log.ticks.last().context("no ticks")?;
    let warm: u32 = last.agents[128..].iter().map(|a| a.warm_started).sum();
    ensure!(
        warm as usize == 2 * (N - 128),
        "{what}: robots 128.. warm-started {warm} of {} players",
        2 * (N - 128)
    );
    Ok(())
}

#[test]
fn a_run_of_150_robots_works_over_shared_memory_and_zenoh() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("many-robots")?;
    let scenario = scenario_variant("grid10x10.toml", &dir, |s| {
        if let Some(g) = s.grid.as_mut() {
            g.size = vec![15, 10];
        }
        s.planning.horizon = 5;
        s.sim.max_ticks = TICKS as u64;
    })?;
    let args = ["--method", "nn", "--players", "2"];
    let shm = start_run(&scenario, &dir.join("shm"), &args)?.finish(TIMEOUT)?;
    let summary = shm.summary()?;
    ensure!(summary.robots == N, "{summary:?}");
    ensure!(
        summary.discarded_messages == 0 && summary.rejected_messages.is_empty(),
        "{summary:?}"
    );
    check(&RunLog::read(&shm.out)?, "shared memory")?;
    shm.assert_no_leftovers()?;

    let ep = localgames_tests::remote::endpoint("tls")?;
    let mut zargs = args.to_vec();
    zargs.extend(["--transport", "zenoh", "--listen", &ep]);
    let zen = start_run(&scenario, &dir.join("zenoh"), &zargs)?.finish(TIMEOUT)?;
    check(&RunLog::read(&zen.out)?, "zenoh")?;
    ensure!(
        shm.log_bytes()? == zen.log_bytes()?,
        "the 150-robot logs of shared memory and Zenoh differ"
    );
    zen.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
