//! `coordinator launch --hosts HOSTS.toml RUN_DIR`: starts the agents of a `--remote-agents`
//! run (Zenoh transport) on the hosts a small TOML file names, or prints the commands.
//!
//! The coordinator of such a run writes `agent-launch.json` ([`RemoteLaunch`]) into its run
//! directory and waits for `N` agents. This launcher reads that file and the hosts file, checks
//! that every robot `0..N` is on exactly one host, copies the scenario to each remote host and
//! runs one agent per robot there, the run's secret on the agent's stdin (`--secret-stdin`),
//! so the secret never appears on a command line or in a file on the remote host. It waits
//! until every agent exited and fails if one did not exit cleanly.
//!
//! How a command reaches a host is the host's business: `ssh = "user@host"` (run with
//! `ssh -o BatchMode=yes`, so a missing key fails instead of prompting), or `exec = [...]`, any
//! argv prefix to which the shell command line is appended (`["sh", "-c"]`, `["docker", "exec",
//! "robot1", "sh", "-c"]`), or neither: this machine, no shell at all.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use coordinator::session::RemoteLaunch;
use runlog::files::{self, LAUNCH_FILE};
use serde::Deserialize;

/// `coordinator launch`.
#[derive(Debug, Clone, clap::Args)]
pub struct LaunchArgs {
    /// The hosts file (see `scenarios/hosts/example.toml`): which robots run where, and how
    /// commands reach each host.
    #[arg(long)]
    pub hosts: PathBuf,
    /// Run directory of a `coordinator run ... --transport zenoh --remote-agents` run (the
    /// launcher waits for its `agent-launch.json`).
    pub run_dir: PathBuf,
    /// Print the commands (as shell lines) instead of running them.
    #[arg(long)]
    pub dry_run: bool,
    /// Seconds to wait for the run's `agent-launch.json` to appear.
    #[arg(long, default_value_t = 60.0)]
    pub wait: f64,
}

/// The hosts file.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HostsFile {
    /// One entry per machine that runs agents.
    pub host: Vec<Host>,
}

/// One machine that runs agents.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Host {
    /// A name for messages and log files (`[A-Za-z0-9_.-]`, unique).
    pub name: String,
    /// Robot ids and inclusive ranges (`[0, 1, "4-8"]`).
    pub robots: Vec<RobotSpec>,
    /// `user@host` for ssh.
    #[serde(default)]
    pub ssh: Option<String>,
    /// Argv prefix the command line is appended to.
    #[serde(default)]
    pub exec: Option<Vec<String>>,
    /// The agent binary on that host. Default: the `agent` next to this `coordinator` binary on
    /// this machine, `agent` (from `PATH`) on a remote one.
    #[serde(default)]
    pub agent: Option<String>,
    /// The coordinator's Zenoh endpoint as this host reaches it. Default: the run's endpoint,
    /// which for a remote host is only right if the coordinator listens on an address the host
    /// can reach (not loopback).
    #[serde(default)]
    pub connect: Option<String>,
    /// Directory on a remote host the scenario is copied into. Default `/tmp/localgames-RUN`.
    #[serde(default)]
    pub workdir: Option<String>,
}

/// A robot id or an inclusive range `"a-b"`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum RobotSpec {
    /// One robot.
    Id(u32),
    /// `"a-b"`, `a <= b`.
    Range(String),
}

/// How commands reach a host.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Reach {
    /// This machine, no shell.
    Local,
    /// An argv prefix; the shell command line is its last argument.
    Prefix(Vec<String>),
}

/// One host's part of the launch, checked.
#[derive(Debug, Clone, PartialEq, Eq)]
struct HostPlan {
    name: String,
    reach: Reach,
    agent: String,
    connect: String,
    workdir: String,
    robots: Vec<u32>,
}

impl HostsFile {
    /// Reads and parses a hosts file (errors name the file).
    pub fn load(path: &Path) -> Result<Self> {
        let text = scenario::read_text_file(path, "hosts file")
            .with_context(|| format!("reading the hosts file {}", path.display()))?;
        toml::from_str(&text).with_context(|| format!("{}: invalid hosts file", path.display()))
    }
}

/// Checks a hosts file against a run: names, reach, and every robot `0..N` on exactly one
/// host. Errors name the file, the host and the field.
fn plan_hosts(
    file: &HostsFile,
    path: &Path,
    launch: &RemoteLaunch,
    local_agent: &Path,
) -> Result<Vec<HostPlan>> {
    let p = path.display();
    ensure!(!file.host.is_empty(), "{p}: no [[host]] entries");
    let mut owner: BTreeMap<u32, String> = BTreeMap::new();
    let mut plans = Vec::with_capacity(file.host.len());
    for (i, h) in file.host.iter().enumerate() {
        let at = format!("{p}: host[{i}] ({:?})", h.name);
        ensure!(
            !h.name.is_empty()
                && h.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_.-".contains(c)),
            "{at}, field name: must be non-empty and of [A-Za-z0-9_.-] (it names log files)"
        );
        ensure!(
            !file.host[..i].iter().any(|o| o.name == h.name),
            "{at}, field name: another host has the same name"
        );
        let reach = match (&h.ssh, &h.exec) {
            (Some(_), Some(_)) => bail!("{at}: give ssh or exec, not both"),
            (Some(dest), None) => {
                ensure!(
                    !dest.is_empty() && !dest.starts_with('-'),
                    "{at}, field ssh: {dest:?} is not a destination such as user@host"
                );
                Reach::Prefix(vec![
                    "ssh".into(),
                    "-o".into(),
                    "BatchMode=yes".into(),
                    dest.clone(),
                ])
            }
            (None, Some(prefix)) => {
                ensure!(
                    prefix.first().is_some_and(|c| !c.is_empty()),
                    "{at}, field exec: must name a program, e.g. [\"sh\", \"-c\"]"
                );
                Reach::Prefix(prefix.clone())
            }
            (None, None) => Reach::Local,
        };
        let agent = match (&h.agent, &reach) {
            (Some(a), _) => a.clone(),
            (None, Reach::Local) => local_agent.display().to_string(),
            (None, Reach::Prefix(_)) => "agent".into(),
        };
        let mut robots = Vec::new();
        for spec in &h.robots {
            let (a, b) = match spec {
                RobotSpec::Id(r) => (*r, *r),
                RobotSpec::Range(s) => {
                    parse_range(s).with_context(|| format!("{at}, field robots"))?
                }
            };
            for r in a..=b {
                ensure!(
                    r < launch.robots,
                    "{at}, field robots: robot {r} does not exist (the run has robots 0..{})",
                    launch.robots
                );
                if let Some(other) = owner.insert(r, h.name.clone()) {
                    bail!("{at}, field robots: robot {r} is also on host {other:?}");
                }
                robots.push(r);
            }
        }
        ensure!(!robots.is_empty(), "{at}, field robots: no robots");
        plans.push(HostPlan {
            name: h.name.clone(),
            reach,
            agent,
            connect: h.connect.clone().unwrap_or_else(|| launch.connect.clone()),
            workdir: h
                .workdir
                .clone()
                .unwrap_or_else(|| format!("/tmp/localgames-{}", launch.run)),
            robots,
        });
    }
    let missing: Vec<u32> = (0..launch.robots)
        .filter(|r| !owner.contains_key(r))
        .collect();
    ensure!(
        missing.is_empty(),
        "{p}: robots {} of the run's {} are on no host",
        ranges(&missing),
        launch.robots
    );
    Ok(plans)
}

/// `"a-b"` (inclusive, `a <= b`) or `"a"`.
fn parse_range(s: &str) -> Result<(u32, u32)> {
    let num = |t: &str| {
        t.trim()
            .parse::<u32>()
            .with_context(|| format!("{s:?}: {t:?} is not a robot id"))
    };
    let (a, b) = match s.split_once('-') {
        Some((a, b)) => (num(a)?, num(b)?),
        None => {
            let a = num(s)?;
            (a, a)
        }
    };
    ensure!(a <= b, "{s:?}: the range is empty (write a-b with a <= b)");
    Ok((a, b))
}

/// `0-4, 7, 9-10`.
fn ranges(ids: &[u32]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < ids.len() {
        let mut j = i;
        while j + 1 < ids.len() && ids[j + 1] == ids[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            ids[i].to_string()
        } else {
            format!("{}-{}", ids[i], ids[j])
        });
        i = j + 1;
    }
    out.join(", ")
}

/// A word for a POSIX shell: as is when it has no special characters, single-quoted otherwise.
fn quote(word: &str) -> String {
    let plain = !word.is_empty()
        && word
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./:=@%+,-".contains(c));
    if plain {
        word.to_owned()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

fn shell_line(argv: &[String]) -> String {
    argv.iter().map(|w| quote(w)).collect::<Vec<_>>().join(" ")
}

/// One process to start: its argv and what goes on its stdin.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Step {
    argv: Vec<String>,
    stdin: PathBuf,
    /// `Some(robot)` for an agent, `None` for the scenario copy.
    robot: Option<u32>,
}

/// The processes of one host: the scenario copy (remote hosts), then one agent per robot.
fn host_steps(h: &HostPlan, launch: &RemoteLaunch) -> Vec<Step> {
    let (scenario, mut steps) = match &h.reach {
        Reach::Local => (launch.scenario.display().to_string(), Vec::new()),
        Reach::Prefix(prefix) => {
            let remote = format!("{}/scenario.toml", h.workdir);
            let copy = format!("mkdir -p {} && cat > {}", quote(&h.workdir), quote(&remote));
            let argv = prefix.iter().cloned().chain([copy]).collect();
            (
                remote,
                vec![Step {
                    argv,
                    stdin: launch.scenario.clone(),
                    robot: None,
                }],
            )
        }
    };
    for &robot in &h.robots {
        let agent: Vec<String> = [
            h.agent.as_str(),
            "--transport",
            "zenoh",
            "--connect",
            &h.connect,
            "--run",
            &launch.run,
            "--robot",
            &robot.to_string(),
            "--protocol",
            &launch.protocol.to_string(),
            "--scenario",
            &scenario,
            "--secret-stdin",
        ]
        .iter()
        .map(|s| (*s).to_owned())
        .chain(launch.insecure.then(|| "--insecure".to_owned()))
        .collect();
        let argv = match &h.reach {
            Reach::Local => agent,
            Reach::Prefix(prefix) => prefix.iter().cloned().chain([shell_line(&agent)]).collect(),
        };
        steps.push(Step {
            argv,
            stdin: launch.credentials_of(robot),
            robot: Some(robot),
        });
    }
    steps
}

/// Waits for the run's `agent-launch.json`.
fn wait_for_launch_file(run_dir: &Path, wait: Duration) -> Result<RemoteLaunch> {
    let path = run_dir.join(LAUNCH_FILE);
    let start = Instant::now();
    loop {
        match std::fs::read_to_string(&path) {
            Ok(text) => {
                return serde_json::from_str(&text)
                    .with_context(|| format!("{}: not a launch file", path.display()));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound && start.elapsed() < wait => {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => bail!(
                "{}: {e} (is `coordinator run ... --transport zenoh --remote-agents` running with this run directory?)",
                path.display()
            ),
        }
    }
}

fn spawn(step: &Step, log: &Path) -> Result<Child> {
    let (program, args) = step.argv.split_first().context("empty command")?;
    let stderr =
        std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let mut child = Command::new(program)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(stderr)
        .spawn()
        .with_context(|| format!("starting {}", shell_line(&step.argv)))?;
    let input =
        std::fs::read(&step.stdin).with_context(|| format!("reading {}", step.stdin.display()))?;
    if let Some(mut stdin) = child.stdin.take() {
        // A process that exits at once closes its stdin: its exit status tells why.
        let _ = stdin.write_all(&input);
    }
    Ok(child)
}

/// `coordinator launch`: prints or runs the commands; `Ok` when every agent exited cleanly.
pub fn main_launch(args: &LaunchArgs) -> Result<()> {
    ensure!(
        args.wait.is_finite() && args.wait >= 0.0,
        "--wait {}: must be a non-negative number of seconds",
        args.wait
    );
    let hosts = HostsFile::load(&args.hosts)?;
    let launch = wait_for_launch_file(&args.run_dir, Duration::from_secs_f64(args.wait))?;
    let local_agent = std::env::current_exe()
        .context("locating this executable")?
        .with_file_name("agent");
    let plans = plan_hosts(&hosts, &args.hosts, &launch, &local_agent)?;
    if args.dry_run {
        for h in &plans {
            println!("# host {}: robots {}", h.name, ranges(&h.robots));
            for s in host_steps(h, &launch) {
                println!(
                    "{} < {}",
                    shell_line(&s.argv),
                    quote(&s.stdin.display().to_string())
                );
            }
        }
        return Ok(());
    }
    // The run's own agent log directory: the same names as agents the coordinator spawns
    // (`agents/agent-NNN.log`), so `--force` and `coordinator plot` treat them alike.
    let logs = args.run_dir.join(files::AGENT_LOG_DIR);
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    // The scenario copies first (all hosts at once), then every agent.
    let mut agents: Vec<(String, u32, Child)> = Vec::new();
    let all: Vec<(&HostPlan, Vec<Step>)> =
        plans.iter().map(|h| (h, host_steps(h, &launch))).collect();
    let mut copies = Vec::new();
    for (h, steps) in &all {
        for s in steps.iter().filter(|s| s.robot.is_none()) {
            let log = logs.join(files::copy_log(&h.name));
            copies.push((h.name.as_str(), log.clone(), spawn(s, &log)?));
        }
    }
    for (name, log, mut child) in copies {
        let status = child.wait().context("waiting for a scenario copy")?;
        ensure!(
            status.success(),
            "copying the scenario to host {name:?} failed ({status}); see {}",
            log.display()
        );
    }
    for (h, steps) in &all {
        for s in steps {
            if let Some(robot) = s.robot {
                let log = logs.join(files::agent_log(robot));
                agents.push((h.name.clone(), robot, spawn(s, &log)?));
            }
        }
    }
    eprintln!(
        "launched {} agents on {} hosts ({}); waiting for them to exit (logs in {})",
        agents.len(),
        plans.len(),
        plans
            .iter()
            .map(|h| format!("{}: {}", h.name, ranges(&h.robots)))
            .collect::<Vec<_>>()
            .join("; "),
        logs.display()
    );
    let mut failed: Vec<(String, u32, ExitStatus)> = Vec::new();
    for (host, robot, mut child) in agents {
        let status = child.wait().context("waiting for an agent")?;
        if !status.success() {
            failed.push((host, robot, status));
        }
    }
    if failed.is_empty() {
        eprintln!("all agents exited cleanly");
        return Ok(());
    }
    bail!(
        "{} agents did not exit cleanly: {} (logs in {})",
        failed.len(),
        failed
            .iter()
            .take(20)
            .map(|(h, r, s)| format!("robot {r} on {h} ({s})"))
            .collect::<Vec<_>>()
            .join(", "),
        logs.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn launch(n: u32) -> RemoteLaunch {
        RemoteLaunch {
            run: "r1".into(),
            robots: n,
            protocol: 5,
            connect: "tls/127.0.0.1:7447".into(),
            insecure: false,
            scenario: "/runs/x/scenario.toml".into(),
            credentials: "/runs/x/credentials".into(),
        }
    }

    fn plan(text: &str, n: u32) -> Result<Vec<HostPlan>> {
        let file: HostsFile = toml::from_str(text)?;
        plan_hosts(
            &file,
            Path::new("hosts.toml"),
            &launch(n),
            Path::new("/bin/agent"),
        )
    }

    #[test]
    fn robots_must_be_covered_exactly_once() {
        let ok = plan(
            "[[host]]\nname = \"a\"\nrobots = [\"0-2\", 5]\n[[host]]\nname = \"b\"\nssh = \"u@h\"\nrobots = [3, \"4-4\"]\n",
            6,
        )
        .expect("valid");
        assert_eq!(ok[0].robots, [0, 1, 2, 5]);
        assert_eq!(ok[1].robots, [3, 4]);
        assert_eq!(ok[0].reach, Reach::Local);
        assert_eq!(ok[0].agent, "/bin/agent");
        assert_eq!(ok[1].agent, "agent");
        let err = |t: &str| format!("{:#}", plan(t, 6).expect_err(t));
        let twice = err(
            "[[host]]\nname = \"a\"\nrobots = [\"0-5\"]\n[[host]]\nname = \"b\"\nrobots = [3]\n",
        );
        assert!(
            twice.contains("hosts.toml") && twice.contains("robot 3 is also on host \"a\""),
            "{twice}"
        );
        let missing = err("[[host]]\nname = \"a\"\nrobots = [\"0-1\", 3]\n");
        assert!(
            missing.contains("robots 2, 4-5 of the run's 6 are on no host"),
            "{missing}"
        );
        let big = err("[[host]]\nname = \"a\"\nrobots = [\"0-6\"]\n");
        assert!(big.contains("robot 6 does not exist"), "{big}");
        let empty = err("[[host]]\nname = \"a\"\nrobots = [\"3-1\"]\n");
        assert!(
            empty.contains("field robots") && empty.contains("range is empty"),
            "{empty}"
        );
        let both =
            err("[[host]]\nname = \"a\"\nssh = \"h\"\nexec = [\"sh\"]\nrobots = [\"0-5\"]\n");
        assert!(both.contains("ssh or exec, not both"), "{both}");
        let name = err("[[host]]\nname = \"a b\"\nrobots = [\"0-5\"]\n");
        assert!(name.contains("field name"), "{name}");
        let unknown: Result<HostsFile, _> =
            toml::from_str("[[host]]\nname = \"a\"\nrobots = [0]\nport = 1\n");
        assert!(unknown.is_err());
    }

    #[test]
    fn commands_quote_for_the_remote_shell_and_keep_the_secret_off_the_command_line() {
        let plans = plan(
            "[[host]]\nname = \"b\"\nssh = \"u@h\"\nworkdir = \"/tmp/my dir\"\nconnect = \"tls/10.0.0.1:7447\"\nrobots = [0, 1]\n",
            2,
        )
        .expect("valid");
        let steps = host_steps(&plans[0], &launch(2));
        assert_eq!(steps.len(), 3);
        assert_eq!(
            steps[0].argv,
            [
                "ssh",
                "-o",
                "BatchMode=yes",
                "u@h",
                "mkdir -p '/tmp/my dir' && cat > '/tmp/my dir/scenario.toml'"
            ]
        );
        assert_eq!(steps[0].stdin, PathBuf::from("/runs/x/scenario.toml"));
        let last = steps[2].argv.last().expect("command");
        assert_eq!(
            last,
            "agent --transport zenoh --connect tls/10.0.0.1:7447 --run r1 --robot 1 --protocol 5 --scenario '/tmp/my dir/scenario.toml' --secret-stdin"
        );
        // Each robot gets its own credentials, never another's.
        assert_eq!(
            steps[2].stdin,
            PathBuf::from("/runs/x/credentials/robot-001.txt")
        );
        assert_eq!(
            steps[1].stdin,
            PathBuf::from("/runs/x/credentials/robot-000.txt")
        );
        let mut plain = launch(2);
        plain.insecure = true;
        let steps = host_steps(&plans[0], &plain);
        let last = steps[2].argv.last().expect("command");
        assert!(last.ends_with("--secret-stdin --insecure"), "{last}");
        assert_eq!(quote("it's"), r"'it'\''s'");
    }
}
