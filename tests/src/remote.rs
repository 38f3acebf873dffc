//! Runs whose agents the test starts itself (`--remote-agents`, as on other hosts), over
//! Zenoh on a free loopback port.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};

use crate::{CoordinatorRun, ProcessGuard, binary, start_run};

/// How long a remote run's files may take to appear.
const APPEAR: Duration = Duration::from_secs(120);

/// A TCP port on loopback that was free a moment ago.
pub fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

/// A free loopback endpoint of link protocol `scheme` (`tls`, or `tcp` for `--insecure`).
pub fn endpoint(scheme: &str) -> Result<String> {
    Ok(format!("{scheme}/127.0.0.1:{}", free_port()?))
}

/// Starts a `--remote-agents` run of `scenario` over Zenoh on a free loopback TLS port, with
/// `extra` options after those (with `--insecure` among them, on a TCP port).
pub fn start_remote_run(scenario: &Path, out: &Path, extra: &[&str]) -> Result<CoordinatorRun> {
    let scheme = if extra.contains(&"--insecure") {
        "tcp"
    } else {
        "tls"
    };
    let ep = endpoint(scheme)?;
    let mut args = vec!["--transport", "zenoh", "--listen", &ep, "--remote-agents"];
    args.extend_from_slice(extra);
    start_run(scenario, out, &args)
}

/// Waits for `agent-commands.txt` of a `--remote-agents` run and returns its lines, split
/// into words.
pub fn agent_commands(out: &Path) -> Result<Vec<Vec<String>>> {
    let path = out.join("agent-commands.txt");
    let start = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(&path)
            && text.ends_with('\n')
        {
            return Ok(text
                .lines()
                .map(|l| l.split_whitespace().map(str::to_owned).collect())
                .collect());
        }
        ensure!(
            start.elapsed() < APPEAR,
            "{} did not appear",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Starts the agent of one line of `agent-commands.txt` (its first word is `agent`), stderr
/// into `log`.
pub fn start_agent(line: &[String], log: &Path) -> Result<ProcessGuard> {
    let child = Command::new(binary("agent")?)
        .args(&line[1..])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log)?)
        .spawn()
        .context("spawning an agent")?;
    Ok(ProcessGuard::new(child))
}

/// The value after `--name` in a command line.
pub fn option<'a>(line: &'a [String], name: &str) -> Option<&'a str> {
    line.iter()
        .position(|w| w == name)
        .and_then(|i| line.get(i + 1))
        .map(String::as_str)
}
