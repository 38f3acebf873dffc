//! Hostile processes (issue 11 item 7), with the real binaries: a foreign iceoryx2 client
//! (`localgames_tests::foreign`, built against `messages`, without the run's secret) injecting
//! forged controls, garbage, a protocol-version-999 message and forged plans, and
//! grabbing ports during startup; hand-started agents claiming a live and a dead robot;
//! concurrent runs of the same scenario and seed; a FIFO with an endless writer and a huge
//! sparse file as the scenario; a second, unprivileged user opening the run's segments.
//!
//! Lockstep runs of one scenario and seed are byte-identical, so "nothing foreign was
//! applied" is checked by comparing `log.bin` with a clean run of the same seed. Each test
//! also checks that the summary counts what was rejected and that nothing is left behind.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use localgames_tests::foreign::{ForeignClient, Garbage, run_id_of};
use localgames_tests::{
    FinishedRun, ProcessGuard, binary, ensure_dead_from, exclusive, scenario_variant, start_run,
    temp_dir,
};
use runlog::{AgentStatus, RejectKind, RunLog};

const TIMEOUT: Duration = Duration::from_secs(120);

/// grid3x3 (horizon 10) that runs exactly `ticks` ticks (no robot can meet the tolerances).
fn fixed_ticks(dir: &Path, ticks: u64) -> Result<PathBuf> {
    scenario_variant("grid3x3.toml", dir, |s| {
        s.planning.horizon = 10;
        s.sim.goal_tolerance = 1e-12;
        s.sim.speed_tolerance = 1e-12;
        s.sim.max_ticks = ticks;
    })
}

/// A clean run of `scenario` with `extra` options: the reference `log.bin`.
fn clean_run(scenario: &Path, out: &Path, extra: &[&str]) -> Result<FinishedRun> {
    start_run(scenario, out, extra)?.finish(TIMEOUT)
}

fn same_log(a: &FinishedRun, b: &FinishedRun) -> Result<()> {
    ensure!(
        a.log_bytes()? == b.log_bytes()?,
        "log.bin of {} differs from the clean run {}: something foreign was applied",
        a.out.display(),
        b.out.display()
    );
    Ok(())
}

/// Waits until the run has logged `ticks` ticks and its agents exist; returns its run id.
fn attach(run: &localgames_tests::CoordinatorRun, ticks: usize) -> Result<messages::RunId> {
    run.wait_for_ticks(ticks, TIMEOUT)?;
    run_id_of(run.guard.pid())
}

/// Tick records compared as they are written (bit for bit; `==` would call the NaN residual
/// of a dead robot's record different from itself).
fn same_ticks(a: &[runlog::TickRecord], b: &[runlog::TickRecord]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| format!("{x:?}") == format!("{y:?}"))
}

fn rejected(s: &runlog::Summary, k: RejectKind) -> u64 {
    s.rejected_messages.get(&k).copied().unwrap_or(0)
}

#[test]
fn a_foreign_publisher_injecting_controls_and_garbage_changes_nothing() -> Result<()> {
    let _x = exclusive();
    let dir = temp_dir("hostile-inject")?;
    // The attacked run goes on until SIGINT after the attack (opening the foreign ports may
    // take a while on a loaded machine); the clean run then runs as many ticks.
    let scenario = fixed_ticks(&dir, 1_000_000)?;
    let run = start_run(&scenario, &dir.join("attacked"), &[])?;
    let id = attach(&run, 3)?;
    let mut intruder = ForeignClient::open(&id)?;
    let mut rng = Garbage(11);
    let start = Instant::now();
    let mut seen_ticks = 0usize;
    let mut seen_plans = 0usize;
    // About half a second of attack while the run ticks on.
    while start.elapsed() < Duration::from_millis(500) {
        let now = runlog::RunLog::read(&run.out).map_or(0, |l| l.ticks.len() as u64);
        for t in now..now + 3 {
            // The attack: u = [50, 50] for a live robot, every tick.
            intruder.forge_control(4, t, 50.0)?;
            intruder.garbage(&mut rng, 9, t)?;
            intruder.forge_plan(2, t, 50.0)?;
        }
        intruder.other_protocol(999, 4, now)?;
        intruder.forge_ready(0)?;
        seen_ticks += intruder.read_ticks()?.len();
        seen_plans += usize::from(intruder.read_plan_tick(2, now.saturating_sub(1))? > 0);
        std::thread::sleep(Duration::from_millis(5));
    }
    let sent = intruder.sent;
    let refused = intruder.plan_writes_refused;
    drop(intruder);
    // The plan blackboard has one writer, the coordinator's: every forged plan was refused
    // at the port, none was written.
    ensure!(
        sent[3] == 0 && refused > 0,
        "forged plans: {} written, {refused} refused",
        sent[3]
    );
    let after = RunLog::read(&run.out)?.ticks.len();
    run.wait_for_ticks(after + 3, TIMEOUT)?;
    localgames_tests::send_signal(run.guard.pid(), libc::SIGINT);
    let done = run.finish_with(TIMEOUT, Some(i32::from(coordinator::EXIT_INTERRUPTED)))?;
    let attacked = RunLog::read(&done.out)?;
    let ticks = attacked.ticks.len().to_string();
    let clean = clean_run(&scenario, &dir.join("clean"), &["--max-ticks", &ticks])?;
    ensure!(
        same_ticks(&attacked.ticks, &RunLog::read(&clean.out)?.ticks),
        "the attacked run's {ticks} ticks differ from the clean run's: something foreign was applied"
    );
    let s = done.summary()?;
    // Forged controls and ready messages have no secret; the garbage has a random one. (Not
    // every message sent is received: a publisher's queue to the coordinator holds 4, and
    // the oldest are dropped while the coordinator integrates; none is ever applied.)
    let bad_secret = rejected(&s, RejectKind::BadSecret);
    ensure!(
        bad_secret > 0 && bad_secret <= sent[0] + sent[1],
        "bad_secret {bad_secret} for {} forged + {} garbage: {:?}",
        sent[0],
        sent[1],
        s.rejected_messages
    );
    // Of another protocol: the v999 messages and the malformed garbage (a selection that
    // disagrees with its length field is not a control of this protocol).
    let v999 = rejected(&s, RejectKind::WrongProtocol);
    ensure!(
        v999 > 0 && v999 <= sent[2] + sent[4],
        "wrong_protocol {v999} for {} v999 + {} malformed: {:?}",
        sent[2],
        sent[4],
        s.rejected_messages
    );
    // Nothing forged reached the agents (the tick service has one publisher, the plans one
    // writer): they discarded nothing.
    ensure!(
        rejected(&s, RejectKind::ByAgents) == 0,
        "by_agents: {:?}",
        s.rejected_messages
    );
    ensure!(s.fault_counts.is_empty(), "faults: {:?}", s.fault_counts);
    done.assert_no_leftovers()?;
    println!(
        "foreign publisher: {} forged controls/readies, {} garbage, {} malformed, {} v999, {refused} plan writes refused, {seen_ticks} tick states and {seen_plans} plans read; all {ticks} ticks identical to a clean run; rejected {:?}",
        sent[0], sent[1], sent[4], sent[2], s.rejected_messages
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn foreign_ports_grabbed_during_startup_do_not_abort_the_run() -> Result<()> {
    let _x = exclusive();
    let dir = temp_dir("hostile-startup")?;
    let scenario = fixed_ticks(&dir, 20)?;
    let clean = clean_run(&scenario, &dir.join("clean"), &[])?;
    // Robot 0's agent starts 3 s late (an `--agent-bin` wrapper), so that the startup is
    // still going on when the foreign ports are grabbed.
    let wrapper = dir.join("slow-agent.sh");
    std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\ncase \" $* \" in *\" --robot 0 \"*) sleep 3 ;; esac\nexec '{}' \"$@\"\n",
            binary("agent")?.display()
        ),
    )?;
    std::fs::set_permissions(
        &wrapper,
        std::os::unix::fs::PermissionsExt::from_mode(0o755),
    )?;
    let wrapper = wrapper.display().to_string();
    let run = start_run(&scenario, &dir.join("attacked"), &["--agent-bin", &wrapper])?;
    // As soon as the first agent exists (the services do then), grab ports: a publisher, a
    // notifier, a plan reader and a tick subscriber per foreign client.
    let start = Instant::now();
    let id = loop {
        if let Ok(id) = run_id_of(run.guard.pid()) {
            break id;
        }
        ensure!(start.elapsed() < TIMEOUT, "no agent appeared");
        std::thread::sleep(Duration::from_millis(1));
    };
    let mut clients = Vec::new();
    for _ in 0..4 {
        clients.push(ForeignClient::open(&id)?);
    }
    let ready_before = RunLog::read(&run.out).map_or(0, |l| l.ticks.len());
    let agents_then = localgames_tests::children_of(run.guard.pid()).len();
    ensure!(
        ready_before == 0,
        "the ports were grabbed only after startup ({ready_before} ticks logged)"
    );
    run.wait_for_ticks(2, TIMEOUT)?;
    drop(clients);
    let done = run.finish(TIMEOUT)?;
    same_log(&done, &clean)?;
    done.assert_no_leftovers()?;
    println!(
        "4 foreign clients (16 ports) opened during startup ({agents_then} of 9 agents spawned then, robot 0 not yet started): the run finished, log identical"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Starts `agent --run-id RUN --robot ROBOT --scenario FILE --protocol P [--secret-stdin]`
/// by hand, with `stdin` as its stdin.
fn hand_started_agent(
    run: &messages::RunId,
    robot: u32,
    scenario: &Path,
    secret: Option<&str>,
    log: &Path,
) -> Result<ProcessGuard> {
    let mut cmd = Command::new(binary("agent")?);
    cmd.args(["--run-id", run.as_str(), "--robot", &robot.to_string()])
        .arg("--scenario")
        .arg(scenario)
        .args(["--protocol", &messages::PROTOCOL_VERSION.to_string()])
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log)?);
    if secret.is_some() {
        cmd.arg("--secret-stdin").stdin(Stdio::piped());
    } else {
        cmd.stdin(Stdio::null());
    }
    let mut child = cmd.spawn().context("spawning a hand-started agent")?;
    if let (Some(s), Some(mut stdin)) = (secret, child.stdin.take()) {
        std::io::Write::write_all(&mut stdin, format!("{s}\n").as_bytes())?;
    }
    Ok(ProcessGuard::new(child))
}

#[test]
fn hand_started_agents_for_a_live_and_a_dead_robot_are_ignored() -> Result<()> {
    let _x = exclusive();
    let dir = temp_dir("hostile-agents")?;
    // Goes on until SIGINT; the clean run then runs as many ticks.
    let scenario = fixed_ticks(&dir, 1_000_000)?;
    let kill = ["--kill-agent", "4", "--at-tick", "3"];
    let run = start_run(&scenario, &dir.join("attacked"), &kill)?;
    let id = attach(&run, 6)?;
    let resolved = run.out.join("scenario.toml");
    // Robot 4 is dead (killed at tick 3); robot 2 is alive. One intruder guesses a secret,
    // the other has none.
    let guess = "0123456789abcdef0123456789abcdef";
    let mut dead = hand_started_agent(&id, 4, &resolved, Some(guess), &dir.join("fake-4.log"))?;
    let mut live = hand_started_agent(&id, 2, &resolved, None, &dir.join("fake-2.log"))?;
    // Until both intruders have sent their ready message and seen (and discarded) tick
    // states, at most 20 s.
    let fake_log = dir.join("fake-2.log");
    let discarded = |p: &Path| {
        std::fs::read_to_string(p)
            .unwrap_or_default()
            .contains("discarded a tick state")
    };
    let start = Instant::now();
    while !(discarded(&fake_log) && discarded(&dir.join("fake-4.log")))
        && start.elapsed() < Duration::from_secs(20)
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    dead.kill();
    live.kill();
    let after = RunLog::read(&run.out)?.ticks.len();
    run.wait_for_ticks(after + 3, TIMEOUT)?;
    localgames_tests::send_signal(run.guard.pid(), libc::SIGINT);
    let done = run.finish_with(TIMEOUT, Some(i32::from(coordinator::EXIT_INTERRUPTED)))?;
    let s = done.summary()?;
    let log = RunLog::read(&done.out)?;
    let ticks = log.ticks.len().to_string();
    let mut clean_args = kill.to_vec();
    clean_args.extend(["--max-ticks", ticks.as_str()]);
    let clean = clean_run(&scenario, &dir.join("clean"), &clean_args)?;
    ensure!(
        same_ticks(&log.ticks, &RunLog::read(&clean.out)?.ticks),
        "the attacked run's {ticks} ticks differ from the clean run's"
    );
    ensure_dead_from(&log, 4, 3)?;
    ensure!(
        log.ticks
            .iter()
            .all(|t| t.agents.iter().all(|a| a.status != AgentStatus::Missed)),
        "a healthy robot was marked missed"
    );
    // Each intruder sent at least its ready message, without the run's secret.
    ensure!(
        rejected(&s, RejectKind::BadSecret) >= 2,
        "rejected: {:?}",
        s.rejected_messages
    );
    let fake_log = std::fs::read_to_string(&fake_log)?;
    ensure!(
        fake_log.contains("discarded a tick state"),
        "the intruder agent did not see (and discard) the run's tick states: {fake_log}"
    );
    done.assert_no_leftovers()?;
    println!(
        "hand-started agents for dead robot 4 (guessed secret) and live robot 2 (none): ignored, robot 4 stayed dead, all {ticks} ticks identical to a clean run; rejected {:?}",
        s.rejected_messages
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn concurrent_runs_of_the_same_seed_do_not_interfere() -> Result<()> {
    let _x = exclusive();
    let dir = temp_dir("hostile-concurrent")?;
    let scenario = fixed_ticks(&dir, 40)?;
    let runs: Vec<_> = (0..3)
        .map(|k| start_run(&scenario, &dir.join(format!("run-{k}")), &[]))
        .collect::<Result<_>>()?;
    let done: Vec<FinishedRun> = runs
        .into_iter()
        .map(|r| r.finish(TIMEOUT))
        .collect::<Result<_>>()?;
    for d in &done[1..] {
        same_log(d, &done[0])?;
        d.assert_no_leftovers()?;
    }
    done[0].assert_no_leftovers()?;
    let ids: std::collections::BTreeSet<String> = done
        .iter()
        .map(|d| d.summary().map(|s| s.run_id))
        .collect::<Result<_>>()?;
    ensure!(ids.len() == 3, "run ids not distinct: {ids:?}");
    println!("3 concurrent runs of one seed: all finished, logs identical, run ids {ids:?}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn a_fifo_with_an_endless_writer_and_a_huge_sparse_file_are_refused_at_once() -> Result<()> {
    let dir = temp_dir("hostile-files")?;
    let fifo = dir.join("endless.toml");
    ensure!(Command::new("mkfifo").arg(&fifo).status()?.success());
    // An endless writer on the FIFO (`yes` until killed).
    let writer = Command::new("sh")
        .arg("-c")
        .arg(format!("exec yes 'x = 1' > '{}'", fifo.display()))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let mut writer = ProcessGuard::new(writer);
    let sparse = dir.join("sparse.toml");
    std::fs::File::create(&sparse)?.set_len(4 << 30)?;
    for (path, want) in [(&fifo, "a FIFO"), (&sparse, "at most 1048576 bytes")] {
        let start = Instant::now();
        let out = Command::new(binary("coordinator")?)
            .arg("run")
            .arg(path)
            .args(["--quiet", "--out"])
            .arg(dir.join("out"))
            .output()?;
        let err = String::from_utf8_lossy(&out.stderr);
        ensure!(out.status.code() == Some(1), "{}: {err}", path.display());
        ensure!(
            err.contains(&path.display().to_string()) && err.contains(want),
            "{err}"
        );
        ensure!(
            start.elapsed() < Duration::from_secs(5),
            "{} took {:?}",
            path.display(),
            start.elapsed()
        );
        println!(
            "{}: refused in {:?}: {}",
            path.display(),
            start.elapsed(),
            err.trim()
        );
    }
    writer.kill();
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// How to run a command as `nobody`, if this machine allows it (root and `setpriv`).
fn as_nobody() -> Option<Command> {
    let root = std::fs::read_to_string("/proc/self/status")
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("Uid:"))
        .and_then(|v| v.split_whitespace().next().map(|u| u == "0"))?;
    let ok = root
        && Command::new("setpriv")
            .args(["--reuid=65534", "--regid=65534", "--clear-groups", "true"])
            .status()
            .is_ok_and(|s| s.success());
    ok.then(|| {
        let mut c = Command::new("setpriv");
        c.args(["--reuid=65534", "--regid=65534", "--clear-groups"]);
        c
    })
}

#[test]
fn a_second_user_cannot_open_the_run_s_shared_memory() -> Result<()> {
    let _x = exclusive();
    let Some(_) = as_nobody() else {
        return localgames_tests::skip_unless_ci(
            "a_second_user_cannot_open_the_run_s_shared_memory",
            "needs root and setpriv to act as the unprivileged user nobody (uid 65534)",
        );
    };
    let dir = temp_dir("hostile-nobody")?;
    let clean = clean_run(&fixed_ticks(&dir, 300)?, &dir.join("clean"), &[])?;
    // The attacked run goes on until SIGINT, after the attempts.
    let run = start_run(&fixed_ticks(&dir, 1_000_000)?, &dir.join("attacked"), &[])?;
    let id = attach(&run, 3)?;
    let prefix = messages::iceoryx_prefix(&id);
    let files: Vec<PathBuf> = std::fs::read_dir("/dev/shm")?
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path())
        .collect();
    ensure!(
        files.len() >= 5,
        "shared-memory files of the run: {files:?}"
    );
    let mut modes = Vec::new();
    for f in &files {
        let mode = std::os::unix::fs::PermissionsExt::mode(&std::fs::metadata(f)?.permissions());
        ensure!(
            mode & 0o077 == 0,
            "{} is open to others: {mode:o}",
            f.display()
        );
        modes.push(mode & 0o777);
        // The attack: nobody writes 16 bytes into each segment (the global_mgmt one
        // included); every open must fail.
        let out = as_nobody()
            .context("setpriv")?
            .args(["sh", "-c", "printf 0123456789abcdef > \"$1\"", "sh"])
            .arg(f)
            .output()?;
        ensure!(
            !out.status.success(),
            "nobody could write into {}",
            f.display()
        );
        let read = as_nobody()
            .context("setpriv")?
            .arg("cat")
            .arg(f)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()?;
        ensure!(!read.success(), "nobody could read {}", f.display());
    }
    let before = RunLog::read(&run.out)?.ticks.len();
    run.wait_for_ticks(before + 3, TIMEOUT)?;
    localgames_tests::send_signal(run.guard.pid(), libc::SIGINT);
    let done = run.finish_with(TIMEOUT, Some(i32::from(coordinator::EXIT_INTERRUPTED)))?;
    // The ticks both runs have are identical (the tick limit does not enter a tick record).
    let (a, b) = (RunLog::read(&done.out)?, RunLog::read(&clean.out)?);
    let k = a.ticks.len().min(b.ticks.len());
    ensure!(
        a.ticks.len() > before,
        "the run did not go on after the attempts"
    );
    ensure!(
        same_ticks(&a.ticks[..k], &b.ticks[..k]),
        "ticks differ from the clean run"
    );
    done.assert_no_leftovers()?;
    modes.sort_unstable();
    modes.dedup();
    let modes: Vec<String> = modes.iter().map(|m| format!("{m:o}")).collect();
    println!(
        "nobody tried to write and read {} shared-memory files of a root run (modes {modes:?}): all refused, the run finished, log identical",
        files.len()
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
