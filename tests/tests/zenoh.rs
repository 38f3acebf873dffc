//! The Zenoh transport (issue 14) with the real binaries, over loopback TCP on a free port:
//! a 3x3 run whose log is byte-identical to the shared-memory run of the same seed; agents
//! started apart from the coordinator (`--remote-agents`, as on other hosts) of which one
//! "host" vanishes and is handled like dead agents; a startup deadline that names the missing
//! robots; an agent that never sees a coordinator and gives up with a clear error; and the
//! coordinator and its agents in two network namespaces joined by a veth pair (addresses only
//! inside the namespaces the test creates and removes; the agents with a private, empty
//! `/dev/shm`), whose log is byte-identical to shared memory (skipped, with a message, where
//! namespaces cannot be created).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use localgames_tests::remote::{
    agent_commands, endpoint, free_port, start_agent, start_remote_run,
};
use localgames_tests::{
    ProcessGuard, binary, exclusive, short_grid3x3, start_run, temp_dir, wait_dead,
};
use runlog::faults::FaultKind;
use runlog::{AgentStatus, EndReason, RunLog};

const TIMEOUT: Duration = Duration::from_secs(120);

fn listen() -> Result<String> {
    endpoint("tls")
}

#[test]
fn zenoh_run_is_byte_identical_to_the_shared_memory_run() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-identical")?;
    let scenario = short_grid3x3(&dir, None)?;
    let shm = start_run(&scenario, &dir.join("shm"), &["--seed", "2"])?.finish(TIMEOUT)?;
    let ep = listen()?;
    let zen = start_run(
        &scenario,
        &dir.join("zenoh"),
        &["--seed", "2", "--transport", "zenoh", "--listen", &ep],
    )?
    .finish(TIMEOUT)?;
    let summary = zen.summary()?;
    ensure!(
        summary.end_reason == EndReason::AllReached && summary.goals_reached == 9,
        "{summary:?}"
    );
    ensure!(
        !summary.statuses.contains_key(&AgentStatus::Missed)
            && summary.discarded_messages == 0
            && summary.rejected_messages.is_empty(),
        "{summary:?}"
    );
    let (a, b) = (shm.log_bytes()?, zen.log_bytes()?);
    ensure!(
        a.len() > 10_000,
        "log suspiciously small: {} bytes",
        a.len()
    );
    ensure!(
        a == b,
        "shared memory and Zenoh logs differ ({} vs {} bytes)",
        a.len(),
        b.len()
    );
    // The agents really went over Zenoh: each says so in its log.
    let agent0 = std::fs::read_to_string(zen.out.join("agents").join("agent-000.log"))?;
    ensure!(agent0.contains("transport=\"zenoh\""), "{agent0}");
    zen.assert_no_leftovers()?;
    shm.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

fn start_host(
    lines: &[Vec<String>],
    robots: std::ops::Range<usize>,
    dir: &Path,
) -> Result<Vec<ProcessGuard>> {
    robots
        .map(|r| start_agent(&lines[r], &dir.join(format!("remote-{r}.log"))))
        .collect()
}

#[test]
fn agents_of_a_vanished_host_are_handled_like_dead_agents() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-host")?;
    let scenario = short_grid3x3(&dir, Some(40))?;
    let run = start_remote_run(&scenario, &dir.join("run"), &[])?;
    let lines = agent_commands(&run.out)?;
    ensure!(lines.len() == 9, "{lines:?}");
    // The credentials are owner-only: the directory and each robot's file.
    let creds = run.out.join("credentials");
    let mode = |p: &Path| -> Result<u32> {
        Ok(std::os::unix::fs::PermissionsExt::mode(
            &std::fs::symlink_metadata(p)?.permissions(),
        ))
    };
    ensure!(
        mode(&creds)? & 0o077 == 0,
        "credentials/ mode {:o}",
        mode(&creds)?
    );
    for r in 0..9 {
        let f = creds.join(format!("robot-{r:03}.txt"));
        ensure!(
            mode(&f)? & 0o077 == 0,
            "{} mode {:o}",
            f.display(),
            mode(&f)?
        );
    }
    // Two "hosts": robots 0..5 and 5..9, started apart from the coordinator.
    let mut host_a = start_host(&lines, 0..5, &dir)?;
    let mut host_b = start_host(&lines, 5..9, &dir)?;
    run.wait_for_ticks(5, TIMEOUT)?;
    let b_pids: Vec<u32> = host_b.iter().map(ProcessGuard::pid).collect();
    for g in &mut host_b {
        g.kill();
    }
    wait_dead(&b_pids, TIMEOUT)?;
    let done = run.finish(TIMEOUT)?;
    for g in &mut host_a {
        let status = g.wait_timeout(TIMEOUT)?;
        ensure!(status.success(), "a surviving agent exited with {status}");
    }
    let summary = done.summary()?;
    ensure!(summary.ticks == 40, "ticks {}", summary.ticks);
    let exits: Vec<_> = summary
        .faults
        .iter()
        .filter(|f| f.kind == FaultKind::AgentExited)
        .collect();
    let mut robots: Vec<u32> = exits.iter().map(|f| f.robot).collect();
    robots.sort_unstable();
    ensure!(robots == [5, 6, 7, 8], "faults: {:?}", summary.faults);
    ensure!(
        exits.iter().all(|f| f.detail.contains("liveliness")),
        "{exits:?}"
    );
    // From the tick the loss was noticed on, the host's robots are dead, the others not.
    let log = RunLog::read(&done.out)?;
    let last = log.ticks.last().context("no ticks")?;
    for r in 0..9 {
        let dead = last.agents[r].status == AgentStatus::Dead;
        ensure!(dead == (r >= 5), "robot {r}: {:?}", last.agents[r].status);
    }
    done.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn startup_deadline_names_the_missing_robots_and_the_started_agents_exit() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-missing")?;
    let scenario = short_grid3x3(&dir, Some(20))?;
    let run = start_remote_run(&scenario, &dir.join("run"), &["--startup-timeout", "3"])?;
    let lines = agent_commands(&run.out)?;
    // Robots 4 and 8 never start.
    let mut agents = start_host(&lines, 0..4, &dir)?;
    agents.extend(start_host(&lines, 5..8, &dir)?);
    let done = run.finish_with(TIMEOUT, Some(1))?;
    ensure!(
        done.stderr.contains("missing robots: 4, 8"),
        "stderr:\n{}",
        done.stderr
    );
    // The failed coordinator still stopped the agents it had.
    for g in &mut agents {
        let status = g.wait_timeout(Duration::from_secs(30))?;
        ensure!(status.success(), "a stopped agent exited with {status}");
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn agents_exit_when_their_coordinator_vanishes() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-coordinator-gone")?;
    let scenario = localgames_tests::endless(&dir)?;
    let mut run = start_remote_run(&scenario, &dir.join("run"), &[])?;
    let lines = agent_commands(&run.out)?;
    let mut agents = start_host(&lines, 0..9, &dir)?;
    run.wait_for_ticks(3, TIMEOUT)?;
    // SIGKILL: no stop command, only the coordinator's session (and token) going away.
    run.guard.kill();
    for g in &mut agents {
        let status = g.wait_timeout(Duration::from_secs(30))?;
        ensure!(!status.success(), "an orphaned agent exited with {status}");
    }
    let log0 = std::fs::read_to_string(dir.join("remote-0.log"))?;
    ensure!(log0.contains("the coordinator is gone"), "{log0}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn an_agent_without_a_coordinator_gives_up_with_a_clear_error() -> Result<()> {
    let dir = temp_dir("zenoh-nocoord")?;
    let scenario: PathBuf = short_grid3x3(&dir, None)?;
    let port = free_port()?;
    let start = Instant::now();
    let out = Command::new(binary("agent")?)
        .args(["--transport", "zenoh", "--connect"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--insecure")
        .args(["--run", "nobody-here", "--robot", "0", "--protocol"])
        .arg(messages::PROTOCOL_VERSION.to_string())
        .arg("--scenario")
        .arg(&scenario)
        .args(["--connect-timeout", "1.5"])
        .stdin(Stdio::null())
        .output()?;
    let took = start.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    ensure!(!out.status.success(), "exit {}: {stderr}", out.status);
    ensure!(
        stderr.contains(&format!(
            "no coordinator reachable at tcp/127.0.0.1:{port} within 1.5 s"
        )),
        "stderr: {stderr}"
    );
    // It kept trying for the whole timeout before giving up.
    ensure!(
        took >= Duration::from_millis(1500),
        "gave up after {took:?}"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Runs `ip ARGS...`; the error names the command.
fn ip(args: &[&str]) -> Result<()> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .with_context(|| format!("running ip {}", args.join(" ")))?;
    ensure!(
        out.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    Ok(())
}

/// Two network namespaces joined by a veth pair, with addresses that exist only inside them;
/// removed (with the pair) on drop.
struct NetnsPair {
    a: String,
    b: String,
}

impl NetnsPair {
    const ADDR_A: &'static str = "10.214.7.1";
    const ADDR_B: &'static str = "10.214.7.2";

    fn create() -> Result<Self> {
        let tag = std::process::id() % 100_000;
        let pair = Self {
            a: format!("lg14a-{tag}"),
            b: format!("lg14b-{tag}"),
        };
        ip(&["netns", "add", &pair.a])?;
        ip(&["netns", "add", &pair.b])?;
        let (va, vb) = (format!("lgva{tag}"), format!("lgvb{tag}"));
        // Created inside namespace a, so the pair never exists in the test's own namespace.
        ip(&[
            "-n", &pair.a, "link", "add", &va, "type", "veth", "peer", "name", &vb, "netns",
            &pair.b,
        ])?;
        ip(&[
            "-n",
            &pair.a,
            "addr",
            "add",
            &format!("{}/30", Self::ADDR_A),
            "dev",
            &va,
        ])?;
        ip(&[
            "-n",
            &pair.b,
            "addr",
            "add",
            &format!("{}/30", Self::ADDR_B),
            "dev",
            &vb,
        ])?;
        for (ns, dev) in [(&pair.a, &va), (&pair.b, &vb)] {
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(pair)
    }
}

impl Drop for NetnsPair {
    fn drop(&mut self) {
        // Deleting a namespace deletes the veth end in it, and with it the pair.
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

#[test]
fn agents_in_another_network_namespace_with_a_private_dev_shm() -> Result<()> {
    let _lock = exclusive();
    let pair = match NetnsPair::create() {
        Ok(p) => p,
        Err(e) => {
            return localgames_tests::skip_unless_ci(
                "agents_in_another_network_namespace_with_a_private_dev_shm",
                &format!(
                    "cannot create network namespaces and a veth pair here ({e:#}); needs root or CAP_NET_ADMIN and the ip tool"
                ),
            );
        }
    };
    let dir = temp_dir("zenoh-netns")?;
    let scenario = short_grid3x3(&dir, None)?;
    // The reference: the same seed over shared memory, in the test's own namespace.
    let shm = start_run(&scenario, &dir.join("shm"), &["--seed", "2"])?.finish(TIMEOUT)?;

    let out = dir.join("run");
    std::fs::create_dir_all(&out)?;
    let coordinator = Command::new("ip")
        .args(["netns", "exec", &pair.a])
        .arg(binary("coordinator")?)
        .arg("run")
        .arg(&scenario)
        .args([
            "--quiet",
            "--seed",
            "2",
            "--transport",
            "zenoh",
            "--remote-agents",
        ])
        .arg("--listen")
        .arg(format!("tls/{}:7447", NetnsPair::ADDR_A))
        .arg("--out")
        .arg(&out)
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(out.with_extension("stdout"))?)
        .stderr(std::fs::File::create(out.with_extension("stderr"))?)
        .spawn()?;
    let mut coordinator = ProcessGuard::new(coordinator);
    let lines = agent_commands(&out)?;
    ensure!(
        lines
            .iter()
            .all(|l| l.contains(&format!("tls/{}:7447", NetnsPair::ADDR_A))),
        "{lines:?}"
    );
    // All nine agents in namespace b, in a mount namespace of their own whose /dev/shm is an
    // empty tmpfs: nothing the coordinator's side has in /dev/shm is visible to them.
    let agent = binary("agent")?;
    let mut script = String::from("mount -t tmpfs tmpfs /dev/shm || exit 97; ");
    script.push_str("[ -z \"$(ls -A /dev/shm)\" ] || exit 98; ");
    for (r, l) in lines.iter().enumerate() {
        script.push_str(&format!(
            "{} {} 2> {} & ",
            agent.display(),
            l[1..].join(" "),
            dir.join(format!("ns-agent-{r}.log")).display()
        ));
    }
    script.push_str("fail=0; for j in $(jobs -p); do wait $j || fail=1; done; exit $fail");
    let agents = Command::new("ip")
        .args([
            "netns",
            "exec",
            &pair.b,
            "unshare",
            "--mount",
            "--propagation",
            "private",
        ])
        .args(["sh", "-c", &script])
        .stdin(Stdio::null())
        .spawn()?;
    let mut agents = ProcessGuard::new(agents);
    let status = coordinator.wait_timeout(TIMEOUT)?;
    let stderr = std::fs::read_to_string(out.with_extension("stderr")).unwrap_or_default();
    ensure!(status.success(), "coordinator: {status}\n{stderr}");
    let agents_status = agents.wait_timeout(TIMEOUT)?;
    ensure!(
        agents_status.success(),
        "agents in namespace b: {agents_status}"
    );
    let log = std::fs::read(out.join(runlog::LOG_FILE))?;
    ensure!(
        log == shm.log_bytes()?,
        "the log over the veth pair differs from the shared-memory log"
    );
    let text = std::fs::read_to_string(out.join("summary.json"))?;
    let summary: runlog::Summary = serde_json::from_str(&text)?;
    ensure!(summary.all_reached, "{summary:?}");
    drop(pair);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn a_secret_file_others_can_read_is_refused_and_zenoh_options_need_zenoh() -> Result<()> {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = temp_dir("zenoh-bad-input")?;
    let scenario = short_grid3x3(&dir, None)?;
    let secret = dir.join("robot-000.txt");
    std::fs::write(&secret, format!("{}\n", "ab".repeat(16)))?;
    std::fs::set_permissions(&secret, std::fs::Permissions::from_mode(0o644))?;
    let out = Command::new(binary("agent")?)
        .args(["--transport", "zenoh", "--connect", "tls/127.0.0.1:9"])
        .args(["--run", "r", "--robot", "0", "--protocol"])
        .arg(messages::PROTOCOL_VERSION.to_string())
        .arg("--scenario")
        .arg(&scenario)
        .arg("--secret-file")
        .arg(&secret)
        .stdin(Stdio::null())
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    ensure!(
        !out.status.success() && stderr.contains("is readable by others (mode 644)"),
        "{}: {stderr}",
        out.status
    );
    let out = Command::new(binary("coordinator")?)
        .arg("run")
        .arg(&scenario)
        .args(["--quiet", "--remote-agents", "--out"])
        .arg(dir.join("run"))
        .stdin(Stdio::null())
        .output()?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    ensure!(
        out.status.code() == Some(1)
            && stderr.contains("--listen, --remote-agents and --insecure need --transport zenoh"),
        "{}: {stderr}",
        out.status
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn launch_starts_the_agents_of_a_remote_run_on_the_hosts_of_a_hosts_file() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-launch")?;
    let scenario = short_grid3x3(&dir, None)?;
    let run = start_remote_run(&scenario, &dir.join("run"), &[])?;
    // Two "hosts": this machine without a shell, and one reached through an exec prefix
    // (`sh -c`, as `ssh host` would be), which gets its own copy of the scenario.
    let remote = dir.join("host b");
    let hosts = dir.join("hosts.toml");
    std::fs::write(
        &hosts,
        format!(
            "[[host]]\nname = \"a\"\nrobots = [\"0-4\"]\n\n[[host]]\nname = \"b\"\nexec = [\"sh\", \"-c\"]\nagent = {:?}\nworkdir = {:?}\nrobots = [5, \"6-8\"]\n",
            binary("agent")?.display().to_string(),
            remote.display().to_string()
        ),
    )?;
    let run_dir = run.out.clone();
    let launch = |extra: &[&str]| -> Result<std::process::Output> {
        Ok(Command::new(binary("coordinator")?)
            .arg("launch")
            .arg("--hosts")
            .arg(&hosts)
            .arg(&run_dir)
            .args(extra)
            .stdin(Stdio::null())
            .output()?)
    };
    let dry = launch(&["--dry-run"])?;
    let text = String::from_utf8_lossy(&dry.stdout);
    ensure!(dry.status.success(), "{}: {text}", dry.status);
    // Each agent reads its own credentials file on its stdin; no key is on a command line.
    let creds = std::fs::read_to_string(run.out.join("credentials").join("robot-004.txt"))?;
    let key = creds
        .split_whitespace()
        .next()
        .context("empty credentials")?;
    ensure!(
        text.matches("--secret-stdin").count() == 9
            && !text.contains(key)
            && text.contains("credentials/robot-004.txt"),
        "dry run: {text}"
    );
    ensure!(!remote.exists(), "a dry run copied the scenario");
    let done = launch(&[])?;
    ensure!(
        done.status.success(),
        "launch: {}: {}",
        done.status,
        String::from_utf8_lossy(&done.stderr)
    );
    let finished = run.finish(TIMEOUT)?;
    let summary = finished.summary()?;
    ensure!(
        summary.end_reason == EndReason::AllReached && summary.goals_reached == 9,
        "{summary:?}"
    );
    ensure!(
        std::fs::read(remote.join("scenario.toml"))?
            == std::fs::read(finished.out.join("scenario.toml"))?,
        "the exec host's scenario copy differs"
    );
    let agent7 = std::fs::read_to_string(finished.out.join("agents").join("agent-007.log"))?;
    ensure!(agent7.contains("transport=\"zenoh\""), "{agent7}");
    // A hosts file that leaves a robot out is refused before anything starts.
    std::fs::write(&hosts, "[[host]]\nname = \"a\"\nrobots = [\"0-7\"]\n")?;
    let bad = launch(&["--wait", "0"])?;
    let stderr = String::from_utf8_lossy(&bad.stderr);
    ensure!(
        bad.status.code() == Some(1)
            && stderr.contains("hosts.toml")
            && stderr.contains("robots 8 of the run's 9 are on no host"),
        "{}: {stderr}",
        bad.status
    );
    finished.assert_no_leftovers()?;
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// A run whose Zenoh port is taken fails before it claims its run directory, so the same
/// `--out` works at once on a free port (issue 23: the failed run's directory blocked it).
#[test]
fn a_port_in_use_leaves_no_run_directory_behind() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-port-in-use")?;
    let scenario = short_grid3x3(&dir, Some(3))?;
    let taken = std::net::TcpListener::bind("127.0.0.1:0")?;
    let ep = format!("tls/127.0.0.1:{}", taken.local_addr()?.port());
    let out = dir.join("run");
    let out_s = out.to_str().context("path")?;
    let scenario_s = scenario.to_str().context("path")?;
    let args = ["run", scenario_s, "--quiet", "--transport", "zenoh"];
    let (code, _, stderr) = localgames_tests::run_coordinator(
        &dir,
        "taken",
        &[&args[..], &["--listen", &ep, "--out", out_s]].concat(),
        TIMEOUT,
    )?;
    ensure!(code == Some(1), "exit {code:?}: {stderr}");
    ensure!(stderr.contains("in use"), "{stderr}");
    ensure!(!out.exists(), "the failed run left {}", out.display());
    drop(taken);
    let free = listen()?;
    let (code, _, stderr) = localgames_tests::run_coordinator(
        &dir,
        "free",
        &[&args[..], &["--listen", &free, "--out", out_s]].concat(),
        TIMEOUT,
    )?;
    ensure!(code == Some(0), "exit {code:?}: {stderr}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Without `--listen` a Zenoh run listens on a port of its own: held connections to Zenoh's
/// well-known port 7447 (issue 22: 600 of them aborted every default run) do not concern it.
#[test]
fn a_default_zenoh_run_has_its_own_port() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("zenoh-own-port")?;
    let scenario = short_grid3x3(&dir, Some(3))?;
    // Whoever holds 7447 (this test, if it is free) does not block the run.
    let _held = std::net::TcpListener::bind("127.0.0.1:7447");
    let run = start_run(
        &scenario,
        &dir.join("run"),
        &["--transport", "zenoh", "--remote-agents"],
    )?;
    let lines = agent_commands(&dir.join("run"))?;
    let connect = lines[0]
        .iter()
        .skip_while(|a| *a != "--connect")
        .nth(1)
        .context("no --connect")?
        .clone();
    ensure!(
        connect.starts_with("tls/127.0.0.1:") && !connect.ends_with(":7447"),
        "{connect}"
    );
    let guards: Vec<ProcessGuard> = lines
        .iter()
        .enumerate()
        .map(|(i, l)| start_agent(l, &dir.join(format!("agent-{i}.log"))))
        .collect::<Result<_>>()?;
    let done = run.finish(TIMEOUT)?;
    ensure!(done.summary()?.ticks == 3);
    drop(guards);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
