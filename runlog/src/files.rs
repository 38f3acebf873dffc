//! The names of everything in a run directory: the one list of them.
//!
//! The coordinator writes a run's files, `lab` adds its analysis next to them (`--profile`,
//! `coordinator export`, `coordinator plot`), and `run --force` removes exactly these files
//! before a new run, so a stale file never sits next to a new log and a foreign file is never
//! lost. A writer names its file with a constant of this module, and [`is_run_file`] knows
//! every one of them; the integration test `tests/tests/outdir.rs` walks a run directory
//! after every writer has run and checks that nothing in it is unknown here.

use std::path::Path;

/// The deterministic log.
pub const LOG_FILE: &str = "log.bin";
/// The timing log (wall-clock data).
pub const TIMINGS_FILE: &str = "timings.bin";
/// The run's [`crate::Summary`].
pub const SUMMARY_FILE: &str = "summary.json";
/// The copy of the resolved scenario the agents read.
pub const SCENARIO_FILE: &str = "scenario.toml";
/// The lock file a run holds for its whole life.
pub const LOCK_FILE: &str = ".lock";
/// One agent command line per robot (`--remote-agents`).
pub const COMMANDS_FILE: &str = "agent-commands.txt";
/// The machine-readable launch description of a `--remote-agents` run.
pub const LAUNCH_FILE: &str = "agent-launch.json";
/// `--profile`'s per-(tick, agent) latency table.
pub const LATENCY_CSV: &str = "latency.csv";
/// `--profile`'s machine-readable profile.
pub const PROFILE_JSON: &str = "profile.json";
/// Stem of `--profile`'s latency histogram (drawn as every [`FIGURE_EXTENSIONS`]).
pub const HIST_FIGURE: &str = "latency_hist";
/// Stem of `--profile`'s solve time against the number of players.
pub const SOLVE_VS_P_FIGURE: &str = "solve_vs_p";
/// The extensions every profile figure is drawn in.
pub const FIGURE_EXTENSIONS: &[&str] = &["svg", "png"];
/// Stem of `coordinator export`'s default output (one extension per format).
pub const EXPORT_STEM: &str = "trajectories";
/// The extensions of `coordinator export`'s formats.
pub const EXPORT_EXTENSIONS: &[&str] = &["csv", "jsonl", "mcap"];

/// The owner-only sub-directory of a `--remote-agents` run's per-robot credentials
/// ([`credentials_file`]): robot `j`'s key and TLS identity, for `agent --secret-file`.
pub const CREDENTIALS_DIR: &str = "credentials";
/// The sub-directory of the agents' stderr logs ([`agent_log`], [`copy_log`]).
pub const AGENT_LOG_DIR: &str = "agents";
/// The figure directory (`coordinator plot`'s default, of a run and of a sweep).
pub const FIGURES_DIR: &str = "figures";
/// Suffix of a run's snapshot figures (`<run>-snapshots.svg`, `.png`).
pub const SNAPSHOTS_SUFFIX: &str = "-snapshots";
/// Suffix of a run's animation (`<run>-animation.gif`, and the same frames as APNG `.png`).
pub const ANIMATION_SUFFIX: &str = "-animation";

/// Files directly in a run directory that a run or its analysis writes.
pub const RUN_FILES: &[&str] = &[
    LOCK_FILE,
    LOG_FILE,
    TIMINGS_FILE,
    SUMMARY_FILE,
    SCENARIO_FILE,
    LATENCY_CSV,
    PROFILE_JSON,
    "latency_hist.svg",
    "latency_hist.png",
    "solve_vs_p.svg",
    "solve_vs_p.png",
    "trajectories.csv",
    "trajectories.jsonl",
    "trajectories.mcap",
    COMMANDS_FILE,
    LAUNCH_FILE,
];

/// Suffixes of the figures `coordinator plot` draws of a run into `DIR/figures/`.
pub const RUN_FIGURE_SUFFIXES: &[&str] = &[
    "-snapshots.svg",
    "-snapshots.png",
    "-animation.gif",
    "-animation.png",
];

/// Files a sweep writes into each of its run directories around the run (the child's
/// output, the failure record). They are not [`RUN_FILES`]: the run (`--force`) must keep
/// them, because the sweep writes `stdout.txt` and `stderr.txt` while the run is going.
pub const SWEEP_RUN_FILES: &[&str] = &[STDOUT_FILE, STDERR_FILE, FAILED_FILE];
/// The standard output of a sweep's run.
pub const STDOUT_FILE: &str = "stdout.txt";
/// The standard error of a sweep's run.
pub const STDERR_FILE: &str = "stderr.txt";
/// Why a sweep's run failed (`lab::tables::FailedRun`).
pub const FAILED_FILE: &str = "failed.json";

/// The stderr log of robot `robot`'s agent, inside [`AGENT_LOG_DIR`].
pub fn agent_log(robot: u32) -> String {
    format!("agent-{robot:03}.log")
}

/// Robot `robot`'s credentials file, inside [`CREDENTIALS_DIR`] (owner-only).
pub fn credentials_file(robot: u32) -> String {
    format!("robot-{robot:03}.txt")
}

/// The log of `coordinator launch`'s scenario copy to `host`, inside [`AGENT_LOG_DIR`].
pub fn copy_log(host: &str) -> String {
    format!("copy-{host}.log")
}

/// Whether `rel` (a path relative to the run directory) is a file a run writes.
pub fn is_run_file(rel: &Path) -> bool {
    let parts: Vec<&str> = rel.iter().filter_map(|c| c.to_str()).collect();
    match parts.as_slice() {
        [name] => RUN_FILES.contains(name),
        [dir, name] if *dir == AGENT_LOG_DIR => is_agent_log(name) || is_copy_log(name),
        [dir, name] if *dir == CREDENTIALS_DIR => is_credentials_file(name),
        [dir, name] if *dir == FIGURES_DIR => RUN_FIGURE_SUFFIXES
            .iter()
            .any(|s| name.ends_with(s) && name.len() > s.len()),
        _ => false,
    }
}

/// `robot-NNN.txt` (three or more digits).
fn is_credentials_file(name: &str) -> bool {
    name.strip_prefix("robot-")
        .and_then(|s| s.strip_suffix(".txt"))
        .is_some_and(|d| d.len() >= 3 && d.bytes().all(|b| b.is_ascii_digit()))
}

/// `agent-NNN.log` (three or more digits).
fn is_agent_log(name: &str) -> bool {
    name.strip_prefix("agent-")
        .and_then(|s| s.strip_suffix(".log"))
        .is_some_and(|d| d.len() >= 3 && d.bytes().all(|b| b.is_ascii_digit()))
}

/// `copy-HOST.log`: `coordinator launch`'s scenario copy to a host.
fn is_copy_log(name: &str) -> bool {
    name.strip_prefix("copy-")
        .and_then(|s| s.strip_suffix(".log"))
        .is_some_and(|h| !h.is_empty())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_file_is_a_run_file() {
        let mut names: Vec<String> = [
            LOG_FILE,
            TIMINGS_FILE,
            SUMMARY_FILE,
            SCENARIO_FILE,
            LOCK_FILE,
            COMMANDS_FILE,
            LAUNCH_FILE,
            LATENCY_CSV,
            PROFILE_JSON,
        ]
        .map(str::to_owned)
        .into();
        for stem in [HIST_FIGURE, SOLVE_VS_P_FIGURE] {
            names.extend(FIGURE_EXTENSIONS.iter().map(|e| format!("{stem}.{e}")));
        }
        names.extend(
            EXPORT_EXTENSIONS
                .iter()
                .map(|e| format!("{EXPORT_STEM}.{e}")),
        );
        names.push(format!("{AGENT_LOG_DIR}/{}", agent_log(7)));
        names.push(format!("{AGENT_LOG_DIR}/{}", agent_log(1234)));
        names.push(format!("{AGENT_LOG_DIR}/{}", copy_log("host-a")));
        names.push(format!("{CREDENTIALS_DIR}/{}", credentials_file(3)));
        for suffix in [SNAPSHOTS_SUFFIX, ANIMATION_SUFFIX] {
            for ext in ["svg", "png", "gif"] {
                let name = format!("{FIGURES_DIR}/grid3x3-cbf-p2-s1{suffix}.{ext}");
                // An SVG animation and a GIF snapshot are not drawn.
                let drawn = RUN_FIGURE_SUFFIXES.iter().any(|s| name.ends_with(s));
                assert_eq!(is_run_file(Path::new(&name)), drawn, "{name}");
            }
        }
        for n in &names {
            assert!(is_run_file(Path::new(n)), "{n}");
        }
        // Nothing in RUN_FILES is unnamed: the list is exactly the names above.
        let top: Vec<&String> = names.iter().filter(|n| !n.contains('/')).collect();
        assert_eq!(top.len(), RUN_FILES.len());
        for f in RUN_FILES {
            assert!(top.iter().any(|n| n == f), "{f} in RUN_FILES but not named");
        }
    }

    #[test]
    fn sweep_files_and_others_are_not_run_files() {
        for f in SWEEP_RUN_FILES.iter().copied().chain([
            "notes.txt",
            "agents/notes.log",
            "agents/agent-1.log",
            "agents/copy-.log",
            "credentials/robot-1.txt",
            "credentials/agent-001.log",
            "figures/mine.png",
            "figures/-snapshots.png",
            "sub/log.bin",
        ]) {
            assert!(!is_run_file(Path::new(f)), "{f}");
        }
    }
}
