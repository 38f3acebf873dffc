//! Faults during a run (issue 5), with the real binaries (bad input is `bad_input.rs`): an agent killed with `kill -9` and with `--kill-agent`, a slow
//!   agent missing the deadline (`--slow-agent`), a solver returning NaN (`--nan-agent`),
//!   the coordinator stopped with SIGTERM and killed with SIGKILL.
//!
//! Each run test checks the documented outcome, the summary's fault records, that the log is
//! readable to its last tick, and that no process and no iceoryx2 file of the run is left. The
//! measured detection times are printed (`cargo test ... -- --nocapture` shows them).

use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, ensure};
use localgames_tests::{
    FinishedRun, children_of, endless, exclusive, scenario_variant, send_signal, short_grid3x3,
    start_run, temp_dir, wait_dead,
};
use planner::Dynamics;
use runlog::Summary;
use runlog::faults::{FaultKind, FaultRecord, unix_ms};
use runlog::{AgentStatus, EndReason, RunLog};

/// Upper bound for one run (generous: the machine may be loaded).
const TIMEOUT: Duration = Duration::from_secs(120);

// ---------------------------------------------------------------------------------------------
// Helpers.

/// The pid of robot `robot`'s agent among the children of `coordinator`.
fn agent_pid(coordinator: u32, robot: u32) -> Result<u32> {
    let want = robot.to_string();
    children_of(coordinator)
        .into_iter()
        .find(|pid| {
            let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
            let args: Vec<&[u8]> = cmd.split(|&b| b == 0).collect();
            args.windows(2)
                .any(|w| w[0] == b"--robot" && w[1] == want.as_bytes())
        })
        .ok_or_else(|| anyhow!("no agent process for robot {robot}"))
}

fn faults_of(summary: &Summary, kind: FaultKind) -> Vec<&FaultRecord> {
    summary.faults.iter().filter(|f| f.kind == kind).collect()
}

/// The checks every completed fault run must pass: the log is readable and closed, its
/// ticks match the summary, nothing of the run is left behind.
fn check_run(done: &FinishedRun) -> Result<(Summary, RunLog)> {
    let summary = done.summary()?;
    let log = RunLog::read(&done.out)?;
    ensure!(!log.truncated, "log truncated");
    let end = log
        .end
        .as_ref()
        .ok_or_else(|| anyhow!("log has no end record"))?;
    ensure!(
        end.ticks == summary.ticks && log.ticks.len() as u64 == summary.ticks,
        "log has {} ticks, end {}, summary {}",
        log.ticks.len(),
        end.ticks,
        summary.ticks
    );
    done.assert_no_leftovers()?;
    Ok((summary, log))
}

fn status_of(log: &RunLog, tick: u64, robot: usize) -> Option<AgentStatus> {
    log.ticks
        .iter()
        .find(|t| t.tick == tick)
        .map(|t| t.agents[robot].status)
}

/// Robot `robot`'s speed at the start of tick `tick` (double integrator: state [p, v]).
fn speed_at(log: &RunLog, tick: u64, robot: usize) -> Option<f64> {
    let t = log.ticks.iter().find(|t| t.tick == tick)?;
    let x = &t.states[robot * 4..robot * 4 + 4];
    Some(x[2].hypot(x[3]))
}

/// After an agent died at `death_tick`, the robot brakes: status `dead` from then on, and at
/// rest one tick later (the double integrator's fallback stops it in one step); the other
/// robots keep planning (no missed controls).
fn check_dead_robot(log: &RunLog, robot: usize, death_tick: u64) -> Result<()> {
    for t in log.ticks.iter().filter(|t| t.tick > death_tick) {
        ensure!(
            t.agents[robot].status == AgentStatus::Dead,
            "tick {}: robot {robot} status {:?}",
            t.tick,
            t.agents[robot].status
        );
        for (i, a) in t.agents.iter().enumerate() {
            ensure!(
                i == robot || a.status != AgentStatus::Missed && a.status != AgentStatus::Dead,
                "tick {}: robot {i} status {:?} (only robot {robot} is faulty)",
                t.tick,
                a.status
            );
        }
    }
    let last = log.ticks.last().map_or(0, |t| t.tick);
    ensure!(
        last >= death_tick + 3,
        "the run did not go on after the death"
    );
    let v = speed_at(log, death_tick + 2, robot).unwrap_or(f64::NAN);
    ensure!(v < 1e-9, "robot {robot} still moving at {v} m/s");
    Ok(())
}

#[test]
fn agent_killed_with_kill_9_gets_the_fallback_and_the_run_finishes() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("kill9")?;
    let run = start_run(&short_grid3x3(&dir, Some(300))?, &dir.join("run"), &[])?;
    run.wait_for_ticks(5, TIMEOUT)?;
    let pid = agent_pid(run.guard.pid(), 4)?;
    let killed_at = unix_ms();
    send_signal(pid, libc::SIGKILL);
    let done = run.finish(TIMEOUT)?;
    let (summary, log) = check_run(&done)?;
    let exits = faults_of(&summary, FaultKind::AgentExited);
    ensure!(
        exits.len() == 1 && exits[0].robot == 4,
        "faults: {:?}",
        summary.faults
    );
    let detection_ms = exits[0].detected_unix_ms.saturating_sub(killed_at);
    println!(
        "kill -9 of agent 4: noticed at tick {} after {detection_ms} ms (wall clock), run ended by {:?} after {} ticks",
        exits[0].tick, summary.end_reason, summary.ticks
    );
    ensure!(detection_ms < 5_000, "detection took {detection_ms} ms");
    // Robot 4 cannot reach its goal any more (unless it already rests there): the run goes
    // on to the tick limit.
    ensure!(
        summary.end_reason == EndReason::MaxTicks && summary.ticks == 300
            || summary.end_reason == EndReason::AllReached,
        "{:?} {}",
        summary.end_reason,
        summary.ticks
    );
    check_dead_robot(&log, 4, exits[0].tick)?;
    ensure!(
        summary.fault_counts.get(&FaultKind::AgentExited) == Some(&1),
        "{:?}",
        summary.fault_counts
    );
    ensure!(
        done.stdout.contains("agent_exited"),
        "table:\n{}",
        done.stdout
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn injected_kill_at_a_tick_is_noticed_within_one_tick() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("kill-agent")?;
    let run = start_run(
        &short_grid3x3(&dir, Some(30))?,
        &dir.join("run"),
        &["--kill-agent", "7", "--at-tick", "5"],
    )?;
    let done = run.finish(TIMEOUT)?;
    let (summary, log) = check_run(&done)?;
    let exits = faults_of(&summary, FaultKind::AgentExited);
    ensure!(
        exits.len() == 1 && exits[0].robot == 7 && exits[0].tick == 5,
        "faults: {:?}",
        summary.faults
    );
    let ms = exits[0]
        .detection_ms
        .ok_or_else(|| anyhow!("no detection latency"))?;
    println!("--kill-agent 7 --at-tick 5: noticed during tick 5 after {ms:.1} ms");
    ensure!(ms < 5_000.0, "detection took {ms} ms");
    ensure!(
        status_of(&log, 5, 7) == Some(AgentStatus::Dead),
        "tick 5: {:?}",
        status_of(&log, 5, 7)
    );
    ensure!(
        status_of(&log, 4, 7) != Some(AgentStatus::Dead),
        "dead too early"
    );
    check_dead_robot(&log, 7, 5)?;
    ensure!(summary.ticks == 30, "ticks {}", summary.ticks);
    ensure!(
        done.stdout.contains("noticed after"),
        "table:\n{}",
        done.stdout
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn killed_robot_is_marked_inert_and_the_live_robots_reach_their_goals() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("kill-inert")?;
    // Robot 0 dies mid-route (its goal is far, no robot's goal is where it stops): the tick
    // state marks it inert from the next tick on, and the other eight, planning around it as
    // a static obstacle, all reach their goals (by tick 57 on this machine).
    let run = start_run(
        &short_grid3x3(&dir, Some(80))?,
        &dir.join("run"),
        &["--kill-agent", "0", "--at-tick", "15"],
    )?;
    let done = run.finish(TIMEOUT)?;
    let (summary, log) = check_run(&done)?;
    ensure!(
        status_of(&log, 15, 0) == Some(AgentStatus::Dead),
        "not dead"
    );
    for t in &log.ticks {
        let marked: Vec<usize> = (0..9).filter(|&j| t.inert[j]).collect();
        let want: Vec<usize> = if t.tick > 15 { vec![0] } else { vec![] };
        ensure!(marked == want, "tick {}: marked {marked:?}", t.tick);
    }
    let missed: Vec<u32> = summary
        .agents
        .iter()
        .filter(|a| a.robot != 0 && !a.reached)
        .map(|a| a.robot)
        .collect();
    ensure!(
        missed.is_empty(),
        "live robots short of their goals: {missed:?}"
    );
    ensure!(
        summary.collisions == 0,
        "collisions {:?}",
        summary.collision_pairs
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn killed_quadrotor_agent_brakes_and_the_others_go_on() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("kill-quad")?;
    // Four quadrotors (a 2x2x1 grid), short horizon: the brake fallback with real processes.
    let scenario = scenario_variant("grid3x3x3_safe.toml", &dir, |s| {
        if let Some(g) = s.grid.as_mut() {
            g.size = vec![2, 2, 1];
        }
        s.planning.horizon = 10;
        s.sim.max_ticks = 12;
    })?;
    let run = start_run(
        &scenario,
        &dir.join("run"),
        &["--kill-agent", "1", "--at-tick", "3"],
    )?;
    let done = run.finish(TIMEOUT)?;
    let (summary, log) = check_run(&done)?;
    let exits = faults_of(&summary, FaultKind::AgentExited);
    ensure!(
        exits.len() == 1 && exits[0].robot == 1 && exits[0].tick == 3,
        "faults: {:?}",
        summary.faults
    );
    let (n, m) = (12, 4);
    let sc = scenario::Scenario::load(&scenario)?;
    let model = sc.model();
    let (lo, hi) = sc.control_bounds().context("grid3x3x3 has a motor box")?;
    for t in log.ticks.iter().filter(|t| t.tick >= 3) {
        ensure!(
            t.agents[1].status == AgentStatus::Dead,
            "tick {}: robot 1 status {:?}",
            t.tick,
            t.agents[1].status
        );
        // The brake (the quadrotor's fallback), scaled into the motor box as for any fallback.
        let u = &t.controls[m..2 * m];
        let mut want = [0.0; 4];
        model.fallback_control(&t.states[n..2 * n], &mut want);
        planner::filter::scale_into_box(&mut want, &lo, &hi);
        ensure!(
            u == want,
            "tick {}: robot 1 control {u:?}, brake {want:?}",
            t.tick
        );
        for i in [0, 2, 3] {
            ensure!(
                t.agents[i].status != AgentStatus::Dead
                    && t.agents[i].status != AgentStatus::Missed,
                "tick {}: robot {i} status {:?}",
                t.tick,
                t.agents[i].status
            );
        }
    }
    ensure!(summary.ticks == 12, "ticks {}", summary.ticks);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn slow_agent_misses_the_deadline_and_its_late_control_is_discarded() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("slow")?;
    // Deadline 1.5 s, the slow agent sleeps 2.5 s at tick 4: tick 4 is missed; its late
    // control arrives during tick 5 (and is discarded); tick 5's control follows ~1 s after
    // tick 5 was published, within the deadline.
    let run = start_run(
        &short_grid3x3(&dir, Some(20))?,
        &dir.join("run"),
        &[
            "--deadline-ms",
            "1500",
            "--slow-agent",
            "2",
            "--slow-ms",
            "2500",
            "--at-tick",
            "4",
        ],
    )?;
    let done = run.finish(TIMEOUT)?;
    let (summary, log) = check_run(&done)?;
    let misses = faults_of(&summary, FaultKind::DeadlineMissed);
    ensure!(
        misses.iter().any(|f| f.robot == 2 && f.tick == 4),
        "faults: {:?}",
        summary.faults
    );
    ensure!(
        status_of(&log, 4, 2) == Some(AgentStatus::Missed),
        "tick 4: {:?}",
        status_of(&log, 4, 2)
    );
    // The fallback (brake) was applied for tick 4: u = -v / dt.
    let t4 = log
        .ticks
        .iter()
        .find(|t| t.tick == 4)
        .ok_or_else(|| anyhow!("no tick 4"))?;
    let (v, u) = (&t4.states[2 * 4 + 2..2 * 4 + 4], &t4.controls[4..6]);
    ensure!(
        (u[0] + v[0] / 0.1).abs() < 1e-9 && (u[1] + v[1] / 0.1).abs() < 1e-9,
        "tick 4 control {u:?} is not the brake for v = {v:?}"
    );
    ensure!(
        summary.discarded_messages >= 1,
        "the late control was not discarded"
    );
    // The agent recovers: later ticks are planned again.
    ensure!(
        log.ticks
            .iter()
            .filter(|t| t.tick > 5)
            .all(|t| !matches!(t.agents[2].status, AgentStatus::Missed | AgentStatus::Dead)),
        "robot 2 did not recover"
    );
    ensure!(
        summary
            .statuses
            .get(&AgentStatus::Missed)
            .copied()
            .unwrap_or(0)
            <= 2,
        "{:?}",
        summary.statuses
    );
    let ms = misses[0].detection_ms.unwrap_or(f64::NAN);
    println!(
        "slow agent 2 at tick 4: {} missed control(s), noticed at the deadline ({ms:.0} ms after publishing), {} late message(s) discarded",
        misses.len(),
        summary.discarded_messages
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn non_finite_solver_output_falls_back_to_the_shifted_plan() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("nan")?;
    let run = start_run(
        &short_grid3x3(&dir, Some(200))?,
        &dir.join("run"),
        &[
            "--seed",
            "2",
            "--nan-agent",
            "3",
            "--at-tick",
            "4",
            "--fault-ticks",
            "3",
        ],
    )?;
    let done = run.finish(TIMEOUT)?;
    let (summary, log) = check_run(&done)?;
    for tick in 4..7 {
        ensure!(
            status_of(&log, tick, 3) == Some(AgentStatus::ShiftedPlan),
            "tick {tick}: {:?}",
            status_of(&log, tick, 3)
        );
    }
    ensure!(
        summary
            .faults
            .iter()
            .filter(|f| f.kind == FaultKind::SolverFallback && f.robot == 3)
            .count()
            == 3,
        "faults: {:?}",
        summary.faults
    );
    ensure!(
        summary.statuses.get(&AgentStatus::ShiftedPlan) == Some(&3),
        "{:?}",
        summary.statuses
    );
    ensure!(
        !summary.statuses.contains_key(&AgentStatus::Missed),
        "{:?}",
        summary.statuses
    );
    ensure!(
        log.ticks
            .iter()
            .all(|t| t.controls.iter().all(|u| u.is_finite())),
        "non-finite control applied"
    );
    println!(
        "NaN solver output of agent 3 at ticks 4-6: shifted plan applied 3 times, run ended by {:?} after {} ticks, {} collisions",
        summary.end_reason, summary.ticks, summary.collisions
    );
    ensure!(
        summary.end_reason == EndReason::AllReached,
        "{:?}",
        summary.end_reason
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn sigterm_stops_the_run_cleanly_with_the_interrupted_code() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("sigterm")?;
    let run = start_run(&endless(&dir)?, &dir.join("run"), &[])?;
    run.wait_for_ticks(5, TIMEOUT)?;
    let agents = run.agent_pids();
    ensure!(agents.len() == 9, "agents: {agents:?}");
    let sent = Instant::now();
    send_signal(run.guard.pid(), libc::SIGTERM);
    let done = run.finish_with(TIMEOUT, Some(i32::from(coordinator::EXIT_INTERRUPTED)))?;
    let stopped = sent.elapsed();
    wait_dead(&agents, Duration::from_secs(5))?;
    let (summary, _log) = check_run(&done)?;
    ensure!(
        summary.end_reason == EndReason::Interrupted,
        "{:?}",
        summary.end_reason
    );
    println!(
        "SIGTERM: coordinator and its 9 agents gone {} ms after the signal, {} ticks logged",
        stopped.as_millis(),
        summary.ticks
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn after_sigkill_of_the_coordinator_the_agents_exit_within_seconds() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("coord-sigkill")?;
    let mut run = start_run(&endless(&dir)?, &dir.join("run"), &[])?;
    run.wait_for_ticks(5, TIMEOUT)?;
    let agents = run.agent_pids();
    ensure!(agents.len() == 9, "agents: {agents:?}");
    let coordinator_pid = run.guard.pid();
    send_signal(coordinator_pid, libc::SIGKILL);
    let killed = Instant::now();
    run.guard.wait_timeout(TIMEOUT)?;
    wait_dead(&agents, Duration::from_secs(10))?;
    let gone = killed.elapsed();
    println!(
        "SIGKILL of the coordinator: all 9 agents exited {} ms later",
        gone.as_millis()
    );
    let log = RunLog::read(&dir.join("run"))?;
    ensure!(
        log.ticks.len() >= 5 && log.end.is_none(),
        "{} ticks",
        log.ticks.len()
    );
    // The next run removes the killed run's files before it starts.
    let marker = format!("lg_{coordinator_pid:x}-");
    let next =
        start_run(&short_grid3x3(&dir, Some(3))?, &dir.join("next"), &[])?.finish(TIMEOUT)?;
    let stale = std::fs::read_dir("/dev/shm")?
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&marker))
        .count();
    ensure!(stale == 0, "{stale} files of the killed run left");
    next.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
