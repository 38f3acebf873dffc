//! `coordinator sweep`: the paper's experiments, every (method, p, seed) as a full run.
//!
//! `coordinator sweep scenarios/grid5x5.toml --methods nn,ce,bf,cbf --players 1..4 --runs 20`
//! plans one run per method, `p` and seed (seeds `1..=runs`; `--full-game` adds method `full`
//! with `p = N - 1` once per seed) and executes each as a child process
//! `coordinator run <sweep>/scenario.toml --method M --players P --seed S --quiet
//! --out <sweep>/runs/M-pP-sS`, so that every run is a complete multi-process run, isolated
//! from the others (its own iceoryx2 prefix), and a crash of one run cannot take the sweep down.
//! At most `--jobs` runs (default: the number of cores) run at once.
//!
//! The sweep directory:
//! - `scenario.toml`: the swept scenario file, copied verbatim (a restart with another
//!   scenario into the same directory is refused),
//! - `sweep.json`: the parameters and the counts of the last invocation ([`SweepRecord`]),
//! - `runs/<method>-p<p>-s<seed>/`: one run directory each (`summary.json`, `log.bin`, ...,
//!   plus `stdout.txt`/`stderr.txt` of the child, and `failed.json` when it failed),
//! - `results.csv` (one row per run), `summary.csv` (mean and standard deviation per method
//!   and `p`), `summary.md` (the headline table),
//! - `figures/`: the plots ([`crate::plot`]).
//!
//! **Resume.** A run is complete when its `summary.json` parses and does not say
//! `interrupted` (the coordinator writes the summary last). A restarted sweep skips complete
//! runs and retries the others (failed or interrupted ones). A failed run is recorded in
//! `failed.json` (exit code and the last lines of its stderr) and appears in `results.csv` with
//! status `failed`; the sweep goes on. The tables are rebuilt from every run directory under
//! `runs/`, so sweeps of more methods or seeds into the same directory accumulate.

use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use clap::Parser;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use scenario::{PlanMethod, Scenario};
use serde::{Deserialize, Serialize};

use crate::log::EndReason;
use crate::metrics::Summary;
use crate::run::SUMMARY_FILE;

/// Directory of the run directories inside a sweep directory.
pub const RUNS_DIR: &str = "runs";
/// The swept scenario, copied into the sweep directory.
pub const SWEEP_SCENARIO: &str = "scenario.toml";
/// Parameters and counts of the last invocation.
pub const SWEEP_FILE: &str = "sweep.json";
/// One row per run.
pub const RESULTS_CSV: &str = "results.csv";
/// Mean and standard deviation per method and `p`.
pub const SUMMARY_CSV: &str = "summary.csv";
/// The headline table (mean ± std of min distance / R) in Markdown.
pub const SUMMARY_MD: &str = "summary.md";
/// Written into a run directory when the run failed.
pub const FAILED_FILE: &str = "failed.json";
/// The six player selection schemes of the paper, in the order of its figures; `all`.
pub const ALL_SCHEMES: [&str; 6] = ["nn", "ce", "jacobian", "hessian", "bf", "cbf"];
/// Order of methods in tables and figures.
pub const METHOD_ORDER: [&str; 8] = [
    "nn", "ce", "jacobian", "hessian", "bf", "cbf", "full", "none",
];
/// Columns of `results.csv`.
pub const RESULTS_COLUMNS: [&str; 20] = [
    "scenario",
    "method",
    "players",
    "seed",
    "status",
    "min_distance",
    "min_distance_normalized",
    "collisions",
    "goals_reached",
    "robots",
    "all_reached",
    "time_to_goal_s",
    "ticks",
    "end_reason",
    "latency_median_ms",
    "latency_p99_ms",
    "non_converged",
    "fallbacks",
    "wall_time_s",
    "reason",
];
/// Columns of `summary.csv`.
pub const SUMMARY_COLUMNS: [&str; 20] = [
    "scenario",
    "method",
    "players",
    "runs",
    "failed",
    "min_distance_normalized_mean",
    "min_distance_normalized_std",
    "min_distance_mean",
    "min_distance_std",
    "collisions_mean",
    "collisions_std",
    "goals_reached_mean",
    "goals_reached_std",
    "all_reached_fraction",
    "time_to_goal_s_mean",
    "time_to_goal_s_std",
    "latency_median_ms_mean",
    "latency_p99_ms_mean",
    "non_converged_mean",
    "non_converged_std",
];

/// `coordinator sweep` options.
#[derive(Debug, Clone, Parser)]
pub struct SweepArgs {
    /// Scenario file (TOML), e.g. scenarios/grid5x5.toml.
    pub scenario: PathBuf,
    /// Comma-separated selection methods: nn, ce, jacobian, hessian, bf, cbf, `all` (the six
    /// schemes), `full` (same as --full-game), none (PD baseline, once per seed).
    #[arg(long, default_value = "nn,ce,bf,cbf")]
    pub methods: String,
    /// Values of p: a range `1..4` (inclusive), a list `1,2,4`, or one number.
    #[arg(long, default_value = "1..4")]
    pub players: String,
    /// Runs per (method, p): seeds 1..=RUNS.
    #[arg(long, default_value_t = 20)]
    pub runs: u64,
    /// Also run the everyone-game reference (method full, p = N - 1) once per seed.
    #[arg(long)]
    pub full_game: bool,
    /// Runs at once [default: the number of cores].
    #[arg(long, short)]
    pub jobs: Option<usize>,
    /// Sweep directory [default: sweeps/<scenario name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
    /// Agent executable passed to every run.
    #[arg(long)]
    pub agent_bin: Option<PathBuf>,
    /// Tick limit of every run (overrides sim.max_ticks).
    #[arg(long)]
    pub max_ticks: Option<u64>,
    /// Per-tick deadline of every run, ms (overrides sim.deadline_ms).
    #[arg(long)]
    pub deadline_ms: Option<u64>,
    /// A run taking longer than this many seconds is killed and recorded as failed.
    #[arg(long, default_value_t = 1800)]
    pub run_timeout_s: u64,
    /// Do not draw the figures at the end (`coordinator plot DIR` draws them later).
    #[arg(long)]
    pub no_plot: bool,
}

/// One planned run.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct RunSpec {
    /// Canonical method name.
    pub method: String,
    /// `p`.
    pub players: usize,
    /// Seed.
    pub seed: u64,
}

impl RunSpec {
    /// The run directory name `<method>-p<p>-s<seed>`.
    pub fn id(&self) -> String {
        format!("{}-p{}-s{}", self.method, self.players, self.seed)
    }
}

/// `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRecord {
    /// The scenario file the sweep was started with.
    pub scenario_file: PathBuf,
    /// Scenario name.
    pub scenario: String,
    /// Methods (canonical names, without `full`).
    pub methods: Vec<String>,
    /// Values of p.
    pub players: Vec<usize>,
    /// Seeds 1..=runs.
    pub runs: u64,
    /// Whether the full game was added.
    pub full_game: bool,
    /// Tick limit override.
    pub max_ticks: Option<u64>,
    /// Deadline override.
    pub deadline_ms: Option<u64>,
    /// Concurrent runs.
    pub jobs: usize,
    /// Runs planned by the last invocation.
    pub planned: usize,
    /// Runs executed by the last invocation.
    pub ran: usize,
    /// Runs skipped because they were complete.
    pub skipped: usize,
    /// Runs of the last invocation that failed.
    pub failed: usize,
    /// Wall time of the last invocation, seconds.
    pub wall_time_s: f64,
}

/// `failed.json` of a run directory.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailedRun {
    /// The run.
    pub spec: RunSpec,
    /// Exit code of the child (`None`: killed by a signal or never started).
    pub exit_code: Option<i32>,
    /// Why: the last lines of its stderr, or the timeout.
    pub reason: String,
    /// Wall time until the failure, seconds.
    pub wall_time_s: f64,
}

/// What a sweep did.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepOutcome {
    /// The sweep directory.
    pub dir: PathBuf,
    /// `sweep.json` as written.
    pub record: SweepRecord,
    /// Every run found in the directory (the rows of `results.csv`).
    pub rows: Vec<ResultRow>,
    /// Figures written.
    pub figures: Vec<PathBuf>,
}

/// Parses `--players`: `1..4` (inclusive), `1..=4`, `1,2,4` or `3`.
pub fn parse_players(s: &str) -> Result<Vec<usize>> {
    let s = s.trim();
    let mut out = Vec::new();
    if let Some((a, b)) = s.split_once("..") {
        let b = b.strip_prefix('=').unwrap_or(b);
        let (a, b): (usize, usize) = (
            a.trim().parse().with_context(|| format!("--players {s}"))?,
            b.trim().parse().with_context(|| format!("--players {s}"))?,
        );
        ensure!(a <= b, "--players {s}: empty range");
        out.extend(a..=b);
    } else {
        for part in s.split(',').filter(|p| !p.trim().is_empty()) {
            out.push(
                part.trim()
                    .parse()
                    .with_context(|| format!("--players {s}: `{part}` is not a number"))?,
            );
        }
    }
    ensure!(!out.is_empty(), "--players {s}: no value");
    ensure!(
        out.iter().all(|&p| p >= 1),
        "--players {s}: p must be at least 1"
    );
    out.sort_unstable();
    out.dedup();
    Ok(out)
}

/// Parses `--methods`: comma-separated names, `all` for the six schemes. Returns the methods
/// (canonical names, `full` excluded) and whether `full` was named.
pub fn parse_methods(s: &str) -> Result<(Vec<String>, bool)> {
    let mut out: Vec<String> = Vec::new();
    let mut full = false;
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if part.eq_ignore_ascii_case("all") {
            out.extend(ALL_SCHEMES.iter().map(|m| m.to_string()));
            continue;
        }
        let m: PlanMethod = part
            .parse()
            .map_err(|e: String| anyhow::anyhow!("--methods: `{part}`: {e}"))?;
        let name = m.name().to_string();
        if name == "full" {
            full = true;
        } else {
            out.push(name);
        }
    }
    let mut seen = std::collections::HashSet::new();
    out.retain(|m| seen.insert(m.clone()));
    out.sort_by_key(|m| method_rank(m));
    ensure!(!out.is_empty() || full, "--methods {s}: no method");
    Ok((out, full))
}

/// Position of a method in [`METHOD_ORDER`] (unknown names last).
pub fn method_rank(m: &str) -> usize {
    METHOD_ORDER
        .iter()
        .position(|&x| x == m)
        .unwrap_or(METHOD_ORDER.len())
}

/// The runs of a sweep in execution order (seed-major, so that an interrupted sweep has a
/// balanced sample of every method).
pub fn plan(
    methods: &[String],
    players: &[usize],
    runs: u64,
    full_game: bool,
    n_robots: usize,
) -> Vec<RunSpec> {
    let mut out = Vec::new();
    for seed in 1..=runs {
        for m in methods {
            if m == "none" {
                out.push(RunSpec {
                    method: m.clone(),
                    players: 1,
                    seed,
                });
                continue;
            }
            for &p in players {
                out.push(RunSpec {
                    method: m.clone(),
                    players: p,
                    seed,
                });
            }
        }
        if full_game {
            out.push(RunSpec {
                method: "full".into(),
                players: n_robots.saturating_sub(1).max(1),
                seed,
            });
        }
    }
    out
}

/// The summary of a complete run directory (parses, and the run was not interrupted).
pub fn completed(run_dir: &Path) -> Option<Summary> {
    let text = std::fs::read_to_string(run_dir.join(SUMMARY_FILE)).ok()?;
    let s: Summary = serde_json::from_str(&text).ok()?;
    (s.end_reason != EndReason::Interrupted).then_some(s)
}

fn last_lines(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Runs one planned run as a child process; `Ok(())` when it completed, the failure otherwise.
fn execute(
    exe: &Path,
    scenario: &Path,
    run_dir: &Path,
    spec: &RunSpec,
    args: &SweepArgs,
) -> Result<(), FailedRun> {
    let start = Instant::now();
    let fail = |code: Option<i32>, reason: String| FailedRun {
        spec: spec.clone(),
        exit_code: code,
        reason,
        wall_time_s: start.elapsed().as_secs_f64(),
    };
    for f in [SUMMARY_FILE, FAILED_FILE] {
        let _ = std::fs::remove_file(run_dir.join(f));
    }
    std::fs::create_dir_all(run_dir)
        .map_err(|e| fail(None, format!("creating {}: {e}", run_dir.display())))?;
    let open = |name: &str| {
        std::fs::File::create(run_dir.join(name))
            .map_err(|e| fail(None, format!("creating {name}: {e}")))
    };
    let (stdout, stderr) = (open("stdout.txt")?, open("stderr.txt")?);
    let mut cmd = Command::new(exe);
    cmd.arg("run")
        .arg(scenario)
        .args(["--method", &spec.method])
        .args(["--players", &spec.players.to_string()])
        .args(["--seed", &spec.seed.to_string()])
        .arg("--quiet")
        .arg("--out")
        .arg(run_dir);
    if let Some(a) = &args.agent_bin {
        cmd.arg("--agent-bin").arg(a);
    }
    if let Some(t) = args.max_ticks {
        cmd.args(["--max-ticks", &t.to_string()]);
    }
    if let Some(d) = args.deadline_ms {
        cmd.args(["--deadline-ms", &d.to_string()]);
    }
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(stderr)
        .spawn()
        .map_err(|e| fail(None, format!("spawning {}: {e}", exe.display())))?;
    let timeout = Duration::from_secs(args.run_timeout_s.max(1));
    let status = loop {
        match child.try_wait() {
            Ok(Some(status)) => break status,
            Ok(None) => {}
            Err(e) => return Err(fail(None, format!("waiting for the run: {e}"))),
        }
        if start.elapsed() > timeout {
            // The agents watch their parent and exit when it is gone.
            let _ = child.kill();
            let _ = child.wait();
            return Err(fail(
                None,
                format!("timed out after {} s (killed)", timeout.as_secs()),
            ));
        }
        std::thread::sleep(Duration::from_millis(25));
    };
    let tail = || last_lines(&run_dir.join("stderr.txt"), 8);
    if !status.success() {
        let what = match status.code() {
            Some(130) => "interrupted".to_string(),
            Some(c) => format!("exit code {c}"),
            None => format!("{status}"),
        };
        return Err(fail(status.code(), format!("{what}: {}", tail())));
    }
    if completed(run_dir).is_none() {
        return Err(fail(
            status.code(),
            format!("exited 0 without a complete summary.json: {}", tail()),
        ));
    }
    Ok(())
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let json = serde_json::to_string_pretty(value)?;
    std::fs::write(path, json + "\n").with_context(|| format!("writing {}", path.display()))
}

/// Runs a sweep (see the module documentation).
pub fn sweep(args: &SweepArgs) -> Result<SweepOutcome> {
    let wall = Instant::now();
    let (methods, full_named) = parse_methods(&args.methods)?;
    let full_game = args.full_game || full_named;
    let players = parse_players(&args.players)?;
    ensure!(args.runs >= 1, "--runs must be at least 1");
    let text = std::fs::read_to_string(&args.scenario)
        .with_context(|| format!("reading {}", args.scenario.display()))?;
    let sc = Scenario::parse(&text, &args.scenario)?;
    sc.validate(&args.scenario)?;
    let n = sc.n_robots();
    if let Some(&pmax) = players.iter().max() {
        ensure!(
            pmax < n || methods.iter().all(|m| m == "none"),
            "--players up to {pmax}, but the scenario has only {n} robots"
        );
    }
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("sweeps").join(&sc.name));
    std::fs::create_dir_all(dir.join(RUNS_DIR))
        .with_context(|| format!("creating {}", dir.display()))?;
    let dir = std::path::absolute(&dir).context("absolute sweep directory")?;

    // The scenario copy pins the sweep: a restart must sweep the same scenario and overrides.
    let copy = dir.join(SWEEP_SCENARIO);
    if let Ok(old) = std::fs::read_to_string(&copy) {
        ensure!(
            old == text,
            "{} holds a sweep of a different scenario than {} (use another --out, or delete it)",
            dir.display(),
            args.scenario.display()
        );
    } else {
        std::fs::write(&copy, &text).with_context(|| format!("writing {}", copy.display()))?;
    }
    if let Ok(old) = std::fs::read_to_string(dir.join(SWEEP_FILE))
        && let Ok(old) = serde_json::from_str::<SweepRecord>(&old)
    {
        ensure!(
            old.max_ticks == args.max_ticks && old.deadline_ms == args.deadline_ms,
            "{} was swept with --max-ticks {:?} --deadline-ms {:?}; this sweep has {:?} {:?}",
            dir.display(),
            old.max_ticks,
            old.deadline_ms,
            args.max_ticks,
            args.deadline_ms
        );
    }

    let specs = plan(&methods, &players, args.runs, full_game, n);
    let runs_dir = dir.join(RUNS_DIR);
    let (todo, done): (Vec<RunSpec>, Vec<RunSpec>) = specs
        .iter()
        .cloned()
        .partition(|s| completed(&runs_dir.join(s.id())).is_none());
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, todo.len().max(1));
    let exe = std::env::current_exe().context("locating the coordinator executable")?;

    let progress = if args.quiet || todo.is_empty() {
        ProgressBar::hidden()
    } else {
        let bar =
            ProgressBar::with_draw_target(Some(todo.len() as u64), ProgressDrawTarget::stderr());
        if let Ok(style) = ProgressStyle::with_template(
            "{prefix} [{bar:25}] {pos}/{len} runs [{elapsed_precise}, ETA {eta_precise}] {msg}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_prefix(format!("sweep {}", sc.name));
        bar.set_message(format!("{} complete runs skipped", done.len()));
        bar
    };
    let queue = Mutex::new(todo.iter().cloned().collect::<VecDeque<_>>());
    let failed = Mutex::new(0usize);
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                loop {
                    let next = queue.lock().map(|mut q| q.pop_front()).ok().flatten();
                    let Some(spec) = next else { break };
                    let run_dir = runs_dir.join(spec.id());
                    if let Err(f) = execute(&exe, &copy, &run_dir, &spec, args) {
                        if let Err(e) = write_json(&run_dir.join(FAILED_FILE), &f) {
                            tracing::warn!(error = %e, "cannot record a failed run");
                        }
                        if let Ok(mut c) = failed.lock() {
                            *c += 1;
                        }
                        progress.println(format!(
                            "run {} failed: {}",
                            spec.id(),
                            f.reason.lines().next().unwrap_or("")
                        ));
                    }
                    progress.set_message(format!(
                        "last {}; {} skipped, {} failed",
                        spec.id(),
                        done.len(),
                        failed.lock().map_or(0, |c| *c)
                    ));
                    progress.inc(1);
                }
            });
        }
    });
    progress.finish_and_clear();
    let failed = failed.into_inner().unwrap_or(0);

    let record = SweepRecord {
        scenario_file: args.scenario.clone(),
        scenario: sc.name.clone(),
        methods,
        players,
        runs: args.runs,
        full_game,
        max_ticks: args.max_ticks,
        deadline_ms: args.deadline_ms,
        jobs,
        planned: specs.len(),
        ran: todo.len(),
        skipped: done.len(),
        failed,
        wall_time_s: wall.elapsed().as_secs_f64(),
    };
    write_json(&dir.join(SWEEP_FILE), &record)?;
    let rows = collect(&dir)?;
    write_tables(&dir, &rows)?;
    let figures = if args.no_plot || rows.iter().all(|r| r.summary.is_none()) {
        Vec::new()
    } else {
        crate::plot::plot_sweep(&dir, &dir.join(crate::plot::FIGURES_DIR), &rows)?
    };
    Ok(SweepOutcome {
        dir,
        record,
        rows,
        figures,
    })
}

/// One row of `results.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultRow {
    /// Scenario name.
    pub scenario: String,
    /// The run.
    pub spec: RunSpec,
    /// The summary of a complete run; `None` for a failed one.
    pub summary: Option<Summary>,
    /// The failure.
    pub failure: Option<FailedRun>,
}

impl ResultRow {
    /// `ok` or `failed`.
    pub fn status(&self) -> &'static str {
        if self.summary.is_some() {
            "ok"
        } else {
            "failed"
        }
    }
}

/// Agent-ticks whose local game did not converge (iteration cap, time budget, stalled line
/// search, solver fallback, missed deadline).
pub fn non_converged(s: &Summary) -> u64 {
    s.statuses
        .iter()
        .filter(|(k, _)| !matches!(k.as_str(), "converged" | "no_game"))
        .map(|(_, v)| v)
        .sum()
}

/// Agent-ticks that applied a fallback control (solver fallback or missed deadline).
pub fn fallbacks(s: &Summary) -> u64 {
    s.statuses
        .iter()
        .filter(|(k, _)| matches!(k.as_str(), "fallback" | "missed"))
        .map(|(_, v)| v)
        .sum()
}

/// Time until every robot was at its goal, seconds (`None` if not all arrived).
pub fn time_to_goal(s: &Summary) -> Option<f64> {
    s.all_reached.then_some(s.simulated_time_s)
}

fn parse_id(name: &str) -> Option<RunSpec> {
    let (rest, seed) = name.rsplit_once("-s")?;
    let (method, p) = rest.rsplit_once("-p")?;
    Some(RunSpec {
        method: method.to_string(),
        players: p.parse().ok()?,
        seed: seed.parse().ok()?,
    })
}

/// Every run found under `<dir>/runs/`: complete ones and recorded failures (runs in progress
/// or interrupted are left out), ordered by method, p, seed.
pub fn collect(dir: &Path) -> Result<Vec<ResultRow>> {
    let runs = dir.join(RUNS_DIR);
    let scenario_name = std::fs::read_to_string(dir.join(SWEEP_SCENARIO))
        .ok()
        .and_then(|t| Scenario::parse(&t, Path::new(SWEEP_SCENARIO)).ok())
        .map(|s| s.name)
        .unwrap_or_default();
    let mut rows = Vec::new();
    let entries =
        std::fs::read_dir(&runs).with_context(|| format!("reading {}", runs.display()))?;
    for e in entries.flatten() {
        let path = e.path();
        let Some(spec) = path.file_name().and_then(|n| n.to_str()).and_then(parse_id) else {
            continue;
        };
        if let Some(s) = completed(&path) {
            rows.push(ResultRow {
                scenario: s.scenario.clone(),
                spec,
                summary: Some(s),
                failure: None,
            });
        } else if let Ok(text) = std::fs::read_to_string(path.join(FAILED_FILE))
            && let Ok(f) = serde_json::from_str::<FailedRun>(&text)
        {
            rows.push(ResultRow {
                scenario: scenario_name.clone(),
                spec,
                summary: None,
                failure: Some(f),
            });
        }
    }
    rows.sort_by(|a, b| {
        (method_rank(&a.spec.method), &a.spec).cmp(&(method_rank(&b.spec.method), &b.spec))
    });
    Ok(rows)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6}")
    } else {
        String::new()
    }
}

/// `results.csv` as text.
pub fn results_csv(rows: &[ResultRow]) -> String {
    let mut t = RESULTS_COLUMNS.join(",") + "\n";
    for r in rows {
        let mut f: Vec<String> = vec![
            csv_field(&r.scenario),
            csv_field(&r.spec.method),
            r.spec.players.to_string(),
            r.spec.seed.to_string(),
            r.status().into(),
        ];
        match (&r.summary, &r.failure) {
            (Some(s), _) => f.extend([
                num(s.min_distance),
                num(s.min_distance_normalized),
                s.collisions.to_string(),
                s.goals_reached.to_string(),
                s.robots.to_string(),
                s.all_reached.to_string(),
                time_to_goal(s).map(num).unwrap_or_default(),
                s.ticks.to_string(),
                serde_json::to_value(s.end_reason)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                num(s.latency.median_ms),
                num(s.latency.p99_ms),
                non_converged(s).to_string(),
                fallbacks(s).to_string(),
                num(s.wall_time_s),
                String::new(),
            ]),
            (None, failure) => {
                f.extend(std::iter::repeat_n(String::new(), 13));
                f.push(
                    failure
                        .as_ref()
                        .map(|x| num(x.wall_time_s))
                        .unwrap_or_default(),
                );
                f.push(csv_field(
                    &failure
                        .as_ref()
                        .map(|x| x.reason.clone())
                        .unwrap_or_default(),
                ));
            }
        }
        t += &f.join(",");
        t.push('\n');
    }
    t
}

/// Mean and sample standard deviation (0 for one value; NaN for none).
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    if v.len() == 1 {
        return (mean, 0.0);
    }
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// One line of `summary.csv`: the complete runs of one (method, p).
#[derive(Debug, Clone, PartialEq)]
pub struct SummaryRow {
    /// Scenario name.
    pub scenario: String,
    /// Method.
    pub method: String,
    /// `p`.
    pub players: usize,
    /// Complete runs.
    pub runs: usize,
    /// Failed runs.
    pub failed: usize,
    /// Mean and std of min distance / R.
    pub min_distance_normalized: (f64, f64),
    /// Mean and std of the min distance, m.
    pub min_distance: (f64, f64),
    /// Mean and std of the colliding pairs.
    pub collisions: (f64, f64),
    /// Mean and std of the robots at their goals.
    pub goals_reached: (f64, f64),
    /// Fraction of runs in which every robot arrived.
    pub all_reached_fraction: f64,
    /// Mean and std of the time to goal over the runs in which every robot arrived.
    pub time_to_goal_s: (f64, f64),
    /// Mean of the median planning latency, ms.
    pub latency_median_ms: f64,
    /// Mean of the p99 planning latency, ms.
    pub latency_p99_ms: f64,
    /// Mean and std of the non-converged agent-ticks.
    pub non_converged: (f64, f64),
}

/// Groups the rows by (method, p).
pub fn aggregate(rows: &[ResultRow]) -> Vec<SummaryRow> {
    let mut groups: BTreeMap<(usize, String, usize), Vec<&ResultRow>> = BTreeMap::new();
    for r in rows {
        groups
            .entry((
                method_rank(&r.spec.method),
                r.spec.method.clone(),
                r.spec.players,
            ))
            .or_default()
            .push(r);
    }
    groups
        .into_iter()
        .map(|((_, method, players), rs)| {
            let ok: Vec<&Summary> = rs.iter().filter_map(|r| r.summary.as_ref()).collect();
            let col =
                |f: &dyn Fn(&Summary) -> f64| -> Vec<f64> { ok.iter().map(|s| f(s)).collect() };
            let ttg: Vec<f64> = ok.iter().filter_map(|s| time_to_goal(s)).collect();
            SummaryRow {
                scenario: rs.first().map(|r| r.scenario.clone()).unwrap_or_default(),
                method,
                players,
                runs: ok.len(),
                failed: rs.len() - ok.len(),
                min_distance_normalized: mean_std(&col(&|s| s.min_distance_normalized)),
                min_distance: mean_std(&col(&|s| s.min_distance)),
                collisions: mean_std(&col(&|s| s.collisions as f64)),
                goals_reached: mean_std(&col(&|s| s.goals_reached as f64)),
                all_reached_fraction: if ok.is_empty() {
                    f64::NAN
                } else {
                    ttg.len() as f64 / ok.len() as f64
                },
                time_to_goal_s: mean_std(&ttg),
                latency_median_ms: mean_std(&col(&|s| s.latency.median_ms)).0,
                latency_p99_ms: mean_std(&col(&|s| s.latency.p99_ms)).0,
                non_converged: mean_std(&col(&|s| non_converged(s) as f64)),
            }
        })
        .collect()
}

/// `summary.csv` as text.
pub fn summary_csv(rows: &[SummaryRow]) -> String {
    let mut t = SUMMARY_COLUMNS.join(",") + "\n";
    for r in rows {
        let ms = |(m, s): (f64, f64)| format!("{},{}", num(m), num(s));
        let _ = writeln!(
            t,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            csv_field(&r.scenario),
            csv_field(&r.method),
            r.players,
            r.runs,
            r.failed,
            ms(r.min_distance_normalized),
            ms(r.min_distance),
            ms(r.collisions),
            ms(r.goals_reached),
            num(r.all_reached_fraction),
            ms(r.time_to_goal_s),
            num(r.latency_median_ms),
            num(r.latency_p99_ms),
            ms(r.non_converged),
        );
    }
    t
}

/// The headline table: mean ± std of min distance / R, methods as rows, p as columns (the
/// full game in its own column), then collisions per run.
pub fn summary_markdown(rows: &[SummaryRow]) -> String {
    let mut ps: Vec<usize> = rows
        .iter()
        .filter(|r| r.method != "full")
        .map(|r| r.players)
        .collect();
    ps.sort_unstable();
    ps.dedup();
    let mut methods: Vec<&str> = Vec::new();
    for r in rows {
        if r.method != "full" && !methods.contains(&r.method.as_str()) {
            methods.push(&r.method);
        }
    }
    let full: Vec<&SummaryRow> = rows.iter().filter(|r| r.method == "full").collect();
    let runs = rows.iter().map(|r| r.runs).max().unwrap_or(0);
    let mut t = String::new();
    let _ = writeln!(
        t,
        "min distance / R, mean ± std over {runs} runs (collisions per run in brackets)\n"
    );
    let mut head = "| method |".to_string();
    let mut sep = "|---|".to_string();
    for p in &ps {
        let _ = write!(head, " p = {p} |");
        sep += "---|";
    }
    t += &head;
    t += "\n";
    t += &sep;
    t += "\n";
    for m in &methods {
        let _ = write!(t, "| {m} |");
        for p in &ps {
            match rows.iter().find(|r| r.method == *m && r.players == *p) {
                Some(r) => {
                    let _ = write!(
                        t,
                        " {:.3} ± {:.3} ({:.2}){} |",
                        r.min_distance_normalized.0,
                        r.min_distance_normalized.1,
                        r.collisions.0,
                        if r.failed > 0 {
                            format!(", {} failed", r.failed)
                        } else {
                            String::new()
                        }
                    );
                }
                None => t += " |",
            }
        }
        t.push('\n');
    }
    for r in full {
        let _ = writeln!(
            t,
            "| full game (p = {}) | {:.3} ± {:.3} ({:.2}) |{}",
            r.players,
            r.min_distance_normalized.0,
            r.min_distance_normalized.1,
            r.collisions.0,
            " |".repeat(ps.len().saturating_sub(1))
        );
    }
    t
}

/// Writes `results.csv`, `summary.csv` and `summary.md` into the sweep directory.
pub fn write_tables(dir: &Path, rows: &[ResultRow]) -> Result<()> {
    let summary = aggregate(rows);
    for (name, text) in [
        (RESULTS_CSV, results_csv(rows)),
        (SUMMARY_CSV, summary_csv(&summary)),
        (SUMMARY_MD, summary_markdown(&summary)),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Whether `dir` is a sweep directory.
pub fn is_sweep_dir(dir: &Path) -> bool {
    dir.join(RUNS_DIR).is_dir()
        && (dir.join(SWEEP_FILE).is_file() || dir.join(SWEEP_SCENARIO).is_file())
}

/// `coordinator sweep`'s `main`: runs the sweep and prints what it did.
pub fn main_sweep(args: &SweepArgs) -> Result<()> {
    let out = sweep(args)?;
    let r = &out.record;
    println!(
        "sweep {}: {} runs planned, {} ran, {} skipped (already complete), {} failed; {:.1} s",
        r.scenario, r.planned, r.ran, r.skipped, r.failed, r.wall_time_s
    );
    let failed: Vec<&ResultRow> = out.rows.iter().filter(|r| r.summary.is_none()).collect();
    for f in &failed {
        let reason = f
            .failure
            .as_ref()
            .map(|x| x.reason.lines().next().unwrap_or("").to_string())
            .unwrap_or_default();
        println!("  failed {}: {reason}", f.spec.id());
    }
    print!("{}", summary_markdown(&aggregate(&out.rows)));
    println!("results   {}", out.dir.join(RESULTS_CSV).display());
    println!("summary   {}", out.dir.join(SUMMARY_CSV).display());
    for f in &out.figures {
        println!("figure    {}", f.display());
    }
    if r.planned == 0 {
        bail!("nothing to run");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn players_and_methods() -> Result<()> {
        assert_eq!(parse_players("1..4")?, vec![1, 2, 3, 4]);
        assert_eq!(parse_players("1..=2")?, vec![1, 2]);
        assert_eq!(parse_players("4,2,2")?, vec![2, 4]);
        assert_eq!(parse_players("3")?, vec![3]);
        assert!(parse_players("0..2").is_err());
        assert!(parse_players("x").is_err());
        let (m, full) = parse_methods("cbf,nn,full")?;
        assert_eq!((m, full), (vec!["nn".to_string(), "cbf".to_string()], true));
        let (m, full) = parse_methods("all")?;
        assert_eq!(m.len(), 6);
        assert!(!full);
        assert!(parse_methods("foo").is_err());
        Ok(())
    }

    #[test]
    fn plan_and_ids() {
        let p = plan(&["nn".into(), "cbf".into()], &[1, 2], 3, true, 9);
        assert_eq!(p.len(), 3 * (2 * 2 + 1));
        assert!(p.iter().any(|s| s.method == "full" && s.players == 8));
        for s in &p {
            assert_eq!(parse_id(&s.id()).as_ref(), Some(s));
        }
        assert_eq!(mean_std(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
        assert_eq!(mean_std(&[1.0]), (1.0, 0.0));
        assert_eq!(csv_field("a,b\"c"), "\"a,b\"\"c\"");
    }
}
