//! `coordinator sweep`: the paper's experiments, every (method, p, seed) as a full run.
//!
//! `coordinator sweep scenarios/grid5x5.toml --methods nn,ce,bf,cbf --players 1..4 --runs 20`
//! plans one run per method, `p` and seed (seeds `first_seed..first_seed + runs`, by default
//! `1..=runs`; `--full-game` adds method `full`
//! with `p = N - 1` once per seed) and executes each as a child process
//! `coordinator run <sweep>/scenario.toml --method M --players P --seed S --quiet
//! --out <sweep>/runs/M-pP-sS` (the argv of [`coordinator::cli::RunArgs::to_argv`]), so that every run is a complete multi-process run, isolated
//! from the others (its own iceoryx2 prefix), and a crash of one run cannot take the sweep down.
//! At most `--jobs` runs (default: the number of cores) run at once, supervised by a tokio
//! runtime ([`exec`]: each child awaited with its timeout; Ctrl-C stops starting new runs).
//!
//! The sweep directory:
//! - `scenario.toml`: the swept scenario file, copied verbatim (a restart with another
//!   scenario into the same directory is refused),
//! - `sweep.json`: the parameters and the counts of the last invocation ([`SweepRecord`]),
//! - `runs/<method>-p<p>-s<seed>/`: one run directory each (`summary.json`, `log.bin`, ...,
//!   plus `stdout.txt`/`stderr.txt` of the child, and `failed.json` when it failed),
//! - `results.csv` (one row per run), `summary.csv` (mean and standard deviation per method
//!   and `p`), `summary.md` (the headline table),
//! - `figures/`: the plots ([`crate::plot`]); the tables are [`crate::tables`].
//!
//! **Resume.** A run is complete when its `summary.json` parses and does not say
//! `interrupted` (the coordinator writes the summary last). A restarted sweep skips complete
//! runs and retries the others (failed or interrupted ones). A failed run is recorded in
//! `failed.json` (exit code and the last lines of its stderr) and appears in `results.csv` with
//! status `failed`; the sweep goes on. The tables are rebuilt from every run directory under
//! `runs/`, so sweeps of more methods or seeds into the same directory accumulate.

pub mod exec;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use clap::Parser;
use coordinator::cli::{MAX_LIST_VALUES, PlayerList, RunFlags, SeedList};
use coordinator::progress::Progress;
use scenario::{PlanMethod, Scenario};
use serde::{Deserialize, Serialize};

use crate::tables::{
    FULL, RESULTS_CSV, RUNS_DIR, ResultRow, RunSpec, SUMMARY_CSV, SWEEP_FILE, SWEEP_SCENARIO,
    aggregate, collect, completed, summary_markdown, write_tables,
};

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
    pub players: PlayerList,
    /// Runs per (method, p): seeds FIRST_SEED..FIRST_SEED + RUNS - 1.
    #[arg(long, default_value_t = 20)]
    pub runs: u64,
    /// The first seed (e.g. 101 for a study on seeds the scenes were never tuned on).
    #[arg(long, default_value_t = 1)]
    pub first_seed: u64,
    /// The seeds, in the syntax of --players (`101..120`, `1,5,9`, `7`); instead of --runs
    /// and --first-seed.
    #[arg(long, conflicts_with_all = ["runs", "first_seed"])]
    pub seeds: Option<SeedList>,
    /// Also run the everyone-game reference (method full, p = N - 1) once per seed.
    #[arg(long)]
    pub full_game: bool,
    /// Runs at once [default: the number of cores].
    #[arg(long, short)]
    pub jobs: Option<usize>,
    /// Sweep directory [default: sweeps/<scenario name>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Options of every run (`--quiet` also hides the sweep's progress bar).
    #[command(flatten)]
    pub run: RunFlags,
    /// A run taking longer than this many seconds is killed and recorded as failed.
    #[arg(long, default_value_t = 1800)]
    pub run_timeout_s: u64,
    /// Do not draw the figures at the end (`coordinator plot DIR` draws them later).
    #[arg(long)]
    pub no_plot: bool,
}

/// `sweep.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SweepRecord {
    /// The scenario file the sweep was started with.
    pub scenario_file: PathBuf,
    /// Scenario name.
    pub scenario: String,
    /// Methods (without `full`).
    pub methods: Vec<PlanMethod>,
    /// Values of p.
    pub players: Vec<usize>,
    /// Seeds `first_seed..first_seed + runs`.
    pub runs: u64,
    /// The first seed (1 in sweeps written before it existed).
    #[serde(default = "one")]
    pub first_seed: u64,
    /// Every seed (`first_seed..first_seed + runs` in sweeps written before `--seeds`).
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Whether the full game was added.
    pub full_game: bool,
    /// Tick limit override.
    pub max_ticks: Option<u64>,
    /// Deadline override.
    pub deadline_ms: Option<u64>,
    /// `--paper`: the scenario's `[limits]` and `[safety]` were dropped (false in sweeps
    /// written before it existed).
    #[serde(default)]
    pub paper: bool,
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
    /// Whether SIGINT/SIGTERM stopped the sweep (the interrupted runs are retried on restart).
    pub interrupted: bool,
}

/// Parses `--methods`: comma-separated names, `all` for the six schemes. Returns the methods
/// (canonical names, `full` excluded) and whether `full` was named.
pub fn parse_methods(s: &str) -> Result<(Vec<PlanMethod>, bool)> {
    let mut out: Vec<PlanMethod> = Vec::new();
    let mut full = false;
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if part.eq_ignore_ascii_case("all") {
            out.extend(PlanMethod::schemes());
            continue;
        }
        let m: PlanMethod = part
            .parse()
            .map_err(|e: String| anyhow::anyhow!("--methods: `{part}`: {e}"))?;
        if m == FULL {
            full = true;
        } else {
            out.push(m);
        }
    }
    out.sort_unstable();
    out.dedup();
    ensure!(!out.is_empty() || full, "--methods {s}: no method");
    Ok((out, full))
}

/// The runs of a sweep in execution order (seed-major, so that an interrupted sweep has a
/// balanced sample of every method).
pub fn plan(
    methods: &[PlanMethod],
    players: &[usize],
    seeds: &[u64],
    full_game: bool,
    n_robots: usize,
) -> Vec<RunSpec> {
    let mut out = Vec::new();
    for &seed in seeds {
        for &method in methods {
            if method == PlanMethod::None {
                out.push(RunSpec {
                    method,
                    players: 1,
                    seed,
                });
                continue;
            }
            for &p in players {
                out.push(RunSpec {
                    method,
                    players: p,
                    seed,
                });
            }
        }
        if full_game {
            out.push(RunSpec {
                method: FULL,
                players: n_robots.saturating_sub(1).max(1),
                seed,
            });
        }
    }
    out
}

/// The seeds of a sweep: `--seeds`, or `--runs` seeds from `--first-seed`.
fn seeds_of(args: &SweepArgs) -> Result<Vec<u64>> {
    if let Some(s) = &args.seeds {
        return Ok(s.0.clone());
    }
    ensure!(args.runs >= 1, "--runs must be at least 1");
    ensure!(
        args.runs <= MAX_LIST_VALUES,
        "--runs {}: at most {} seeds",
        args.runs,
        MAX_LIST_VALUES
    );
    let last = args
        .first_seed
        .checked_add(args.runs - 1)
        .context("--first-seed + --runs overflows the seeds (u64)")?;
    Ok((args.first_seed..=last).collect())
}

/// The serde default of [`SweepRecord::first_seed`].
fn one() -> u64 {
    1
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let json = serde_json::to_string_pretty(value)?;
    std::fs::write(path, json + "\n").with_context(|| format!("writing {}", path.display()))
}

/// Runs a sweep (see the module documentation).
pub fn run_sweep(args: &SweepArgs) -> Result<SweepOutcome> {
    let wall = Instant::now();
    let (methods, full_named) = parse_methods(&args.methods)?;
    let full_game = args.full_game || full_named;
    let players = args.players.0.clone();
    let seeds = seeds_of(args)?;
    let (text, sc) = read_scenario(&args.scenario)?;
    let n = sc.n_robots();
    if let Some(&pmax) = players.iter().max() {
        ensure!(
            pmax < n || methods.iter().all(|&m| m == PlanMethod::None),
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
    let copy = pin_scenario(&dir, &text, args)?;

    let specs = plan(&methods, &players, &seeds, full_game, n);
    let runs_dir = dir.join(RUNS_DIR);
    let (todo, done): (Vec<RunSpec>, Vec<RunSpec>) = specs
        .iter()
        .cloned()
        .partition(|s| completed(&runs_dir.join(s.id())).is_none());
    let jobs = args
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
        .clamp(1, todo.len().max(1));
    let executed = execute(args, &sc.name, copy, runs_dir, &todo, done.len(), jobs)?;

    let record = SweepRecord {
        scenario_file: args.scenario.clone(),
        scenario: sc.name.clone(),
        methods,
        players,
        runs: seeds.len() as u64,
        first_seed: seeds.first().copied().unwrap_or(args.first_seed),
        seeds,
        full_game,
        max_ticks: args.run.max_ticks,
        deadline_ms: args.run.deadline_ms,
        paper: args.run.paper,
        jobs,
        planned: specs.len(),
        ran: todo.len(),
        skipped: done.len(),
        failed: executed.failed,
        wall_time_s: wall.elapsed().as_secs_f64(),
    };
    finish(args, dir, record, executed.interrupted)
}

/// The scenario file's text and the validated scenario.
fn read_scenario(path: &Path) -> Result<(String, Scenario)> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let sc = Scenario::parse(&text, path)?;
    sc.validate(path)?;
    Ok((text, sc))
}

/// Copies the scenario into the sweep directory, or checks that a restart sweeps the same
/// scenario with the same overrides as before (the copy pins the sweep); returns the copy.
fn pin_scenario(dir: &Path, text: &str, args: &SweepArgs) -> Result<PathBuf> {
    let copy = dir.join(SWEEP_SCENARIO);
    if let Ok(old) = std::fs::read_to_string(&copy) {
        ensure!(
            old == text,
            "{} holds a sweep of a different scenario than {} (use another --out, or delete it)",
            dir.display(),
            args.scenario.display()
        );
    } else {
        std::fs::write(&copy, text).with_context(|| format!("writing {}", copy.display()))?;
    }
    if let Ok(old) = std::fs::read_to_string(dir.join(SWEEP_FILE))
        && let Ok(old) = serde_json::from_str::<SweepRecord>(&old)
    {
        let shown =
            |v: Option<u64>| v.map_or_else(|| "(scenario's)".to_string(), |v| v.to_string());
        ensure!(
            old.max_ticks == args.run.max_ticks && old.deadline_ms == args.run.deadline_ms,
            "{} was swept with --max-ticks {} --deadline-ms {}; this sweep has --max-ticks {} \
             --deadline-ms {} (use the same options to resume, or another --out)",
            dir.display(),
            shown(old.max_ticks),
            shown(old.deadline_ms),
            shown(args.run.max_ticks),
            shown(args.run.deadline_ms)
        );
        ensure!(
            old.paper == args.run.paper,
            "{} was swept {} --paper; use the same configuration to resume, or another --out",
            dir.display(),
            if old.paper { "with" } else { "without" }
        );
    }
    Ok(copy)
}

/// Executes the runs still to do, `jobs` at once, with the sweep's progress bar.
fn execute(
    args: &SweepArgs,
    name: &str,
    scenario: PathBuf,
    runs_dir: PathBuf,
    todo: &[RunSpec],
    skipped: usize,
    jobs: usize,
) -> Result<exec::Executed> {
    let exe = std::env::current_exe().context("locating the coordinator executable")?;
    let progress = Progress::new(
        args.run.quiet || todo.is_empty(),
        todo.len() as u64,
        "runs",
        format!("sweep {name}"),
        "{prefix} [{bar:25}] {pos}/{len} runs [{elapsed_precise}, ETA {eta_precise}] {msg}",
    );
    progress.update(0, format!("{skipped} complete runs skipped"));
    let batch = exec::Batch {
        exe,
        scenario,
        runs_dir,
        flags: args.run.clone(),
        timeout: Duration::from_secs(args.run_timeout_s.max(1)),
    };
    let executed = exec::run_all(batch, todo.to_vec(), jobs, skipped, &progress)?;
    progress.finish();
    Ok(executed)
}

/// Writes `sweep.json` and the tables, and draws the figures.
fn finish(
    args: &SweepArgs,
    dir: PathBuf,
    record: SweepRecord,
    interrupted: bool,
) -> Result<SweepOutcome> {
    write_json(&dir.join(SWEEP_FILE), &record)?;
    let rows = collect(&dir)?;
    write_tables(&dir, &rows)?;
    let figures = if args.no_plot || rows.iter().all(|r| r.summary.is_none()) {
        Vec::new()
    } else {
        crate::plot::plot_sweep(&dir, &dir.join(runlog::files::FIGURES_DIR), &rows)?
    };
    Ok(SweepOutcome {
        dir,
        record,
        rows,
        figures,
        interrupted,
    })
}

/// `coordinator sweep`'s `main`: runs the sweep and prints what it did; `Ok(true)` when
/// SIGINT/SIGTERM stopped it.
pub fn main_sweep(args: &SweepArgs) -> Result<bool> {
    let out = run_sweep(args)?;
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
    if out.interrupted {
        eprintln!("coordinator: sweep interrupted; run the same command again to resume");
    }
    Ok(out.interrupted)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn methods_parse_typed_and_ordered() -> Result<()> {
        let (m, full) = parse_methods("cbf,nn,full,nn")?;
        assert_eq!(
            m,
            vec![
                "nn".parse().map_err(anyhow::Error::msg)?,
                "cbf".parse().map_err(anyhow::Error::msg)?
            ]
        );
        assert!(full);
        let (m, full) = parse_methods("all")?;
        assert_eq!(m.len(), 6);
        assert!(!full);
        assert!(parse_methods("foo").is_err());
        Ok(())
    }

    #[test]
    fn plan_is_seed_major_with_the_full_game() {
        let nn = PlanMethod::Game(planner::Method::NearestNeighbor);
        let p = plan(&[nn, PlanMethod::None], &[1, 2], &[1, 2, 3], true, 9);
        assert_eq!(p.len(), 3 * (2 + 1 + 1));
        assert!(p.iter().any(|s| s.method == FULL && s.players == 8));
        assert!(
            p.iter()
                .filter(|s| s.method == PlanMethod::None)
                .all(|s| s.players == 1)
        );
        assert_eq!(p[0].seed, 1);
        assert_eq!(p[p.len() - 1].seed, 3);
    }

    #[test]
    fn a_sweep_on_unseen_seeds_plans_exactly_them() {
        let cbf = PlanMethod::Game(planner::Method::ControlBarrierFunction);
        let seeds: Vec<u64> = (101..=120).collect();
        let p = plan(&[cbf], &[2], &seeds, false, 9);
        assert_eq!(p.iter().map(|s| s.seed).collect::<Vec<_>>(), seeds);
        // --seeds, and --runs from --first-seed, give the same seeds; --seeds with either
        // of the others is a usage error.
        let parse = |extra: &[&str]| {
            let argv = ["sweep", "s.toml"].iter().chain(extra);
            SweepArgs::try_parse_from(argv)
        };
        let by_list = parse(&["--seeds", "101..120"]).map(|a| seeds_of(&a).ok());
        let by_runs = parse(&["--runs", "20", "--first-seed", "101"]).map(|a| seeds_of(&a).ok());
        assert_eq!(by_list.ok().flatten(), Some(seeds.clone()));
        assert_eq!(by_runs.ok().flatten(), Some(seeds));
        assert!(parse(&["--seeds", "1,5", "--runs", "3"]).is_err());
        assert!(parse(&["--seeds", "1,5", "--first-seed", "3"]).is_err());
        let odd = parse(&["--seeds", "9,3,5"]).map(|a| seeds_of(&a).ok());
        assert_eq!(odd.ok().flatten(), Some(vec![3, 5, 9]));
    }

    #[test]
    fn child_argv_parses_back() -> Result<()> {
        let batch = exec::Batch {
            exe: "coordinator".into(),
            scenario: "s.toml".into(),
            runs_dir: "runs".into(),
            flags: RunFlags {
                max_ticks: Some(9),
                ..RunFlags::default()
            },
            timeout: Duration::from_secs(1),
        };
        let spec = RunSpec {
            method: FULL,
            players: 8,
            seed: 2,
        };
        let a = batch.args(&spec);
        let argv: Vec<String> = a
            .to_argv()
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect();
        assert_eq!(argv[..2], ["run", "s.toml"]);
        for want in [
            "--method",
            "full",
            "--players",
            "8",
            "--seed",
            "2",
            "--quiet",
            "--max-ticks",
            "9",
        ] {
            assert!(argv.iter().any(|x| x == want), "{argv:?}");
        }
        assert!(argv.iter().any(|x| x.ends_with("full-p8-s2")), "{argv:?}");
        Ok(())
    }
}
