//! Multi-process integration tests: the real `coordinator` spawning real `agent` processes
//! over iceoryx2 shared memory, on the 3x3 double-integrator grid with a short horizon.

use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use coordinator::metrics::pair_distance;
use localgames_tests::{FinishedRun, exclusive, short_grid3x3, start_run, temp_dir};
use runlog::{AgentStatus, EndReason, RunLog};

/// Upper bound for one run in these tests (a run takes well under a second in release).
const TIMEOUT: Duration = Duration::from_secs(60);

/// scenarios/grid3x3.toml with horizon 10 (what the tests run).
fn run(scenario: &Path, out: &Path, extra: &[&str]) -> Result<FinishedRun> {
    start_run(scenario, out, extra)?.finish(TIMEOUT)
}

#[test]
fn grid3x3_all_agents_reach_their_goals_without_collision() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("grid3x3")?;
    let scenario = short_grid3x3(&dir, None)?;
    let done = run(&scenario, &dir.join("run"), &["--seed", "2"])?;
    let summary = done.summary()?;

    // All nine agent processes started (each logs "agent ready" into its own file).
    for robot in 0..9 {
        let path = done
            .out
            .join("agents")
            .join(format!("agent-{robot:03}.log"));
        let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
        ensure!(
            text.contains("agent ready"),
            "agent {robot} did not start: {text}"
        );
    }

    // Every robot reached its goal, no collision, every control arrived and converged.
    ensure!(
        summary.robots == 9 && summary.method.name() == "cbf" && summary.players == 2,
        "{summary:?}"
    );
    ensure!(
        summary.end_reason == EndReason::AllReached,
        "end: {:?}",
        summary.end_reason
    );
    ensure!(
        summary.goals_reached == 9 && summary.all_reached,
        "goals: {}",
        summary.goals_reached
    );
    ensure!(
        summary.collisions == 0,
        "collisions: {:?}",
        summary.collision_pairs
    );
    ensure!(
        summary.discarded_messages == 0,
        "discarded: {}",
        summary.discarded_messages
    );
    ensure!(
        !summary.statuses.contains_key(&AgentStatus::Missed),
        "missed controls: {:?}",
        summary.statuses
    );
    ensure!(
        !summary.statuses.contains_key(&AgentStatus::Fallback),
        "fallbacks: {:?}",
        summary.statuses
    );
    ensure!(
        summary.min_distance_normalized > 1.0 / 3.0,
        "min d/R {}",
        summary.min_distance_normalized
    );
    ensure!(
        done.stdout.contains("goals reached             9/9"),
        "table:\n{}",
        done.stdout
    );

    // The log exists, is complete, and agrees with the summary.
    let log = RunLog::read(&done.out)?;
    ensure!(!log.truncated, "log truncated");
    let h = &log.header;
    ensure!(
        h.n_robots == 9 && h.state_dim == 4 && h.control_dim == 2 && h.pos_dim == 2,
        "{h:?}"
    );
    let resolved = scenario::Scenario::load(&done.out.join("scenario.toml"))?;
    ensure!(
        h.scenario()? == resolved,
        "log header and scenario.toml differ"
    );
    ensure!(
        resolved.planning.horizon == 10,
        "horizon {}",
        resolved.planning.horizon
    );
    ensure!(
        log.ticks.len() as u64 == summary.ticks,
        "{} tick records, summary says {}",
        log.ticks.len(),
        summary.ticks
    );
    ensure!(
        log.timings.len() == log.ticks.len(),
        "{} timing records",
        log.timings.len()
    );
    let end = log.end.as_ref().context("no end record")?;
    ensure!(
        end.ticks == summary.ticks && end.reason == EndReason::AllReached,
        "{end:?}"
    );
    ensure!(
        end.reached.iter().all(|&r| r),
        "end record: {:?}",
        end.reached
    );
    for (i, a) in summary.agents.iter().enumerate() {
        ensure!(
            a.reached && end.first_reached[i] == a.first_reached_tick,
            "agent {i}: {a:?}"
        );
    }

    // Minimum pairwise distance recomputed from the logged trajectory.
    let mut min = f64::INFINITY;
    let mut collisions = 0;
    let states = log
        .ticks
        .iter()
        .map(|t| &t.states)
        .chain(std::iter::once(&end.final_states));
    for (k, s) in states.enumerate() {
        ensure!(s.len() == 36, "state record {k} has {} values", s.len());
        for i in 0..9 {
            for j in i + 1..9 {
                let d = pair_distance(s, 4, 2, i, j);
                min = min.min(d);
                collisions += usize::from(d < resolved.sim.collision_radius);
            }
        }
    }
    ensure!(
        (min - summary.min_distance).abs() < 1e-12,
        "log min {min}, summary {}",
        summary.min_distance
    );
    ensure!(collisions == 0, "log shows {collisions} collision samples");
    ensure!(
        (summary.min_distance_normalized - min / resolved.cost.radius).abs() < 1e-12,
        "normalized {}",
        summary.min_distance_normalized
    );

    // Per tick: p = 2 players selected by every agent, warm-started from the neighbours'
    // broadcasts of the previous tick (all of them, from tick 1 on), controls finite.
    for t in &log.ticks {
        ensure!(
            t.controls.len() == 18 && t.controls.iter().all(|u| u.is_finite()),
            "tick {}",
            t.tick
        );
        for (i, a) in t.agents.iter().enumerate() {
            ensure!(
                a.status == AgentStatus::Converged || a.status == AgentStatus::MaxIterations,
                "tick {} agent {i}: {:?}",
                t.tick,
                a.status
            );
            ensure!(
                a.selected.len() == 2 && !a.selected.contains(&(i as u32)),
                "tick {} agent {i}: {:?}",
                t.tick,
                a.selected
            );
            ensure!(
                a.candidates == 8,
                "tick {} agent {i}: {} candidates",
                t.tick,
                a.candidates
            );
            let want = if t.tick == 0 { 0 } else { 2 };
            ensure!(
                a.warm_started == want,
                "tick {} agent {i}: warm-started {}",
                t.tick,
                a.warm_started
            );
        }
    }
    for t in &log.timings {
        ensure!(
            t.agents
                .iter()
                .all(|a| a.is_some_and(|a| a.phases.solve_ns > 0)),
            "tick {} timings",
            t.tick
        );
    }

    done.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn same_seed_gives_byte_identical_logs() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("determinism")?;
    let scenario = short_grid3x3(&dir, None)?;
    let a = run(&scenario, &dir.join("a"), &["--seed", "3"])?;
    let b = run(&scenario, &dir.join("b"), &["--seed", "3"])?;
    let other = run(&scenario, &dir.join("c"), &["--seed", "4"])?;
    let (la, lb) = (a.log_bytes()?, b.log_bytes()?);
    ensure!(
        la.len() > 10_000,
        "log suspiciously small: {} bytes",
        la.len()
    );
    ensure!(
        la == lb,
        "same seed, different logs ({} vs {} bytes)",
        la.len(),
        lb.len()
    );
    ensure!(
        la != other.log_bytes()?,
        "another seed gave the same log: the comparison proves nothing"
    );
    let (sa, sb) = (a.summary()?, b.summary()?);
    ensure!(sa.run_id != sb.run_id, "run ids must differ");
    ensure!(
        sa.ticks == sb.ticks && sa.min_distance == sb.min_distance && sa.statuses == sb.statuses,
        "summaries differ"
    );
    for run in [&a, &b, &other] {
        run.assert_no_leftovers()?;
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn concurrent_runs_do_not_interfere() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("concurrent")?;
    let scenario = short_grid3x3(&dir, None)?;
    // A run with a different robot count: any cross-talk would be a protocol error.
    let small = {
        let d = dir.join("small");
        std::fs::create_dir_all(&d)?;
        localgames_tests::scenario_variant("grid3x3.toml", &d, |s| {
            s.grid = s.grid.take().map(|mut g| {
                g.size = vec![2, 2];
                g
            });
            s.planning.horizon = 10;
        })?
    };
    // Start all three before waiting for any.
    let a = start_run(&scenario, &dir.join("a"), &["--seed", "5"])?;
    let b = start_run(&scenario, &dir.join("b"), &["--seed", "5"])?;
    let c = start_run(&small, &dir.join("c"), &["--seed", "5"])?;
    let (a, b, c) = (a.finish(TIMEOUT)?, b.finish(TIMEOUT)?, c.finish(TIMEOUT)?);
    let (sa, sb, sc) = (a.summary()?, b.summary()?, c.summary()?);
    ensure!(
        sa.run_id != sb.run_id && sb.run_id != sc.run_id,
        "run ids must differ"
    );
    for s in [&sa, &sb, &sc] {
        ensure!(
            s.discarded_messages == 0,
            "run {} discarded {} foreign/late messages",
            s.run_id,
            s.discarded_messages
        );
        ensure!(
            !s.statuses.contains_key(&AgentStatus::Missed),
            "run {} missed controls",
            s.run_id
        );
        ensure!(s.all_reached, "run {} did not finish", s.run_id);
    }
    ensure!(
        sa.robots == 9 && sc.robots == 4,
        "robots {} / {}",
        sa.robots,
        sc.robots
    );
    // Same seed, concurrent: still byte-identical.
    ensure!(
        a.log_bytes()? == b.log_bytes()?,
        "concurrent runs with the same seed logged differently"
    );
    for run in [&a, &b, &c] {
        run.assert_no_leftovers()?;
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn progress_is_printed_when_stderr_is_not_a_terminal() -> Result<()> {
    // A script or CI captures stderr to a file: the terminal bar would draw nothing there, so
    // plain progress lines are printed instead (start, at most every 5 s, end).
    let _lock = exclusive();
    let dir = temp_dir("progress")?;
    let scenario = short_grid3x3(&dir, None)?;
    let out = dir.join("run");
    let status = std::process::Command::new(localgames_tests::binary("coordinator")?)
        .arg("run")
        .arg(&scenario)
        .args(["--max-ticks", "12", "--out"])
        .arg(&out)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(dir.join("stderr"))?)
        .status()?;
    ensure!(status.success(), "run failed: {status}");
    let err = std::fs::read_to_string(dir.join("stderr"))?;
    ensure!(
        err.contains(" 0/12 ticks, starting agents [elapsed "),
        "no start line in {err}"
    );
    ensure!(err.contains(" 12/12 ticks, "), "no end line in {err}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn collisions_warn_and_fail_on_request() -> Result<()> {
    // The `none` baseline (a PD law per robot, no game) drives robots 3 and 5 of the 3x3 swap
    // through each other: a WARNING either way, exit 3 only with --fail-on-collision.
    let _lock = exclusive();
    let dir = temp_dir("collide")?;
    let scenario = localgames_tests::workspace_root().join("scenarios/grid3x3.toml");
    for (flag, code) in [(None, 0), (Some("--fail-on-collision"), 3)] {
        let out = dir.join(format!("run{code}"));
        let mut cmd = std::process::Command::new(localgames_tests::binary("coordinator")?);
        cmd.arg("run")
            .arg(&scenario)
            .args(["--method", "none", "--quiet", "--out"])
            .arg(&out)
            .args(flag)
            .stdin(std::process::Stdio::null());
        let output = cmd.output()?;
        let err = String::from_utf8_lossy(&output.stderr);
        ensure!(
            output.status.code() == Some(code),
            "exit {:?}, expected {code}: {err}",
            output.status.code()
        );
        ensure!(
            err.contains(
                "WARNING: the run ended with 1 robot pair(s) closer than the collision radius 0.2 m"
            ),
            "no collision warning in {err}"
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
