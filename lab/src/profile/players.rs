//! `coordinator profile`: the same scenario for p = 1..4 (and the full game), lockstep, and
//! the solve time versus p (`solve_vs_p.csv`, `solve_vs_p.svg`, `profile_sweep.json`) with the
//! ratio of local-game to full-game solve time.
//! The figure is `solve_vs_p.{svg,png}`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use coordinator::cli::RunFlags;
use coordinator::{RunOptions, run};
use scenario::{Overrides, PlanMethod};
use serde::{Deserialize, Serialize};

use super::figures::{SolvePoint, solve_vs_players};
use super::{Profile, Quantiles, fmt_us};
use crate::tables::FULL;

/// Options of `coordinator profile`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlayersOptions {
    /// The scenario file.
    pub scenario: PathBuf,
    /// The values of p to run.
    pub players: Vec<usize>,
    /// Also run the full game (every other robot a player).
    pub full: bool,
    /// Selection method of the local games (default: the scenario's).
    pub method: Option<PlanMethod>,
    /// Seed.
    pub seed: Option<u64>,
    /// Output directory; one run directory per configuration inside it.
    pub out: PathBuf,
    /// Options of every run.
    pub run: RunFlags,
}

/// One configuration (one value of `p`, or the full game).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlayersRow {
    /// `p = 2` or `full`.
    pub label: String,
    /// Selection method.
    pub method: PlanMethod,
    /// Other players in each game (`N - 1` for the full game).
    pub players: usize,
    /// Robots.
    pub robots: usize,
    /// Ticks run.
    pub ticks: u64,
    /// Simulated time, s.
    pub simulated_time_s: f64,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// Whether every robot reached its goal.
    pub all_reached: bool,
    /// Minimum distance / R.
    pub min_distance_normalized: f64,
    /// Solve, wall clock, per agent and tick.
    pub solve: Quantiles,
    /// Solve, thread CPU time.
    pub solve_cpu: Quantiles,
    /// Agent latency (tick state read → control ready).
    pub latency: Quantiles,
    /// Tick round trip.
    pub round_trip: Quantiles,
    /// Median solve time of this row divided by that of the full game (if run).
    pub ratio_to_full: Option<f64>,
    /// The run directory.
    pub run_dir: PathBuf,
}

/// Runs the scenario once per configuration, writes the files into `opts.out` and returns
/// the rows.
pub fn profile_players(opts: &PlayersOptions) -> Result<Vec<PlayersRow>> {
    ensure!(
        !opts.players.is_empty() || opts.full,
        "nothing to run: give --players or --full"
    );
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let mut configs: Vec<(String, Option<PlanMethod>, Option<usize>)> = opts
        .players
        .iter()
        .map(|&p| (format!("p{p}"), opts.method, Some(p)))
        .collect();
    if opts.full {
        configs.push(("full".to_owned(), Some(FULL), None));
    }
    let mut rows = Vec::new();
    for (label, method, players) in configs {
        let dir = opts.out.join(&label);
        let ro = RunOptions {
            scenario: opts.scenario.clone(),
            overrides: Overrides {
                method,
                players,
                seed: opts.seed,
                max_ticks: opts.run.max_ticks,
                deadline_ms: opts.run.deadline_ms,
                log_plans: opts.run.no_plans.then_some(false),
                paper: opts.run.paper,
            },
            out: Some(dir.clone()),
            quiet: opts.run.quiet,
            agent_bin: opts.run.agent_bin.clone(),
            // A sub-directory of this command's own output directory.
            force: true,
            ..Default::default()
        };
        let outcome = run(&ro).with_context(|| format!("run {label}"))?;
        let (profile, _) = Profile::from_dir(&outcome.out_dir)?;
        let s = &outcome.summary;
        let q = |name| profile.phase(name).unwrap_or_default();
        let full = s.method == FULL;
        rows.push(PlayersRow {
            label: if full {
                "full".to_owned()
            } else {
                format!("p = {}", s.players)
            },
            method: s.method,
            players: if full { s.robots - 1 } else { s.players },
            robots: s.robots,
            ticks: s.ticks,
            simulated_time_s: s.simulated_time_s,
            wall_time_s: s.wall_time_s,
            all_reached: s.all_reached,
            min_distance_normalized: s.min_distance_normalized,
            solve: q("solve"),
            solve_cpu: q("solve_cpu"),
            latency: q("latency"),
            round_trip: profile.transport.round_trip,
            ratio_to_full: None,
            run_dir: outcome.out_dir.clone(),
        });
    }
    if let Some(full) = rows
        .iter()
        .find(|r| r.method == FULL)
        .map(|r| r.solve.median_us)
        && full > 0.0
    {
        for r in &mut rows {
            r.ratio_to_full = Some(r.solve.median_us / full);
        }
    }
    write_files(&rows, &opts.out)?;
    Ok(rows)
}

fn write_files(rows: &[PlayersRow], out: &Path) -> Result<()> {
    let mut csv = String::from(
        "label,method,players,robots,ticks,simulated_time_s,wall_time_s,solve_median_us,solve_p90_us,solve_p99_us,solve_max_us,solve_cpu_median_us,solve_cpu_p99_us,latency_median_us,latency_p99_us,round_trip_median_us,round_trip_p99_us,ratio_to_full\n",
    );
    for r in rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{:.3},{:.3},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{:.1},{}",
            r.label,
            r.method,
            r.players,
            r.robots,
            r.ticks,
            r.simulated_time_s,
            r.wall_time_s,
            r.solve.median_us,
            r.solve.p90_us,
            r.solve.p99_us,
            r.solve.max_us,
            r.solve_cpu.median_us,
            r.solve_cpu.p99_us,
            r.latency.median_us,
            r.latency.p99_us,
            r.round_trip.median_us,
            r.round_trip.p99_us,
            r.ratio_to_full
                .map(|v| format!("{v:.4}"))
                .unwrap_or_default()
        );
    }
    std::fs::write(out.join("solve_vs_p.csv"), csv).context("writing solve_vs_p.csv")?;
    std::fs::write(
        out.join("profile_sweep.json"),
        serde_json::to_string_pretty(rows)? + "\n",
    )
    .context("writing profile_sweep.json")?;
    let points: Vec<SolvePoint> = rows
        .iter()
        .map(|r| SolvePoint {
            label: if r.method == FULL {
                format!("full ({})", r.players)
            } else {
                r.players.to_string()
            },
            players: r.players as f64,
            solve: r.solve,
            solve_cpu: r.solve_cpu,
        })
        .collect();
    let title = rows.first().map_or_else(String::new, |r| {
        format!("solve time vs p ({} robots, {})", r.robots, r.method)
    });
    if points.len() < 2 {
        // One value of p: a figure of one point says nothing (the table has the numbers).
        return Ok(());
    }
    solve_vs_players(&points, &title, &out.join(runlog::files::SOLVE_VS_P_FIGURE)).map(|_| ())
}

/// The table printed by `coordinator profile`.
pub fn table(rows: &[PlayersRow]) -> String {
    let mut t = String::new();
    let _ = writeln!(
        t,
        "  {:<8}{:>7}{:>6}{:>10}{:>10}{:>10}{:>10}{:>11}{:>8}{:>9}{:>9}{:>9}",
        "config",
        "method",
        "N",
        "solve med",
        "solve p99",
        "cpu med",
        "cpu p99",
        "tick med",
        "ticks",
        "sim [s]",
        "wall [s]",
        "/ full"
    );
    for r in rows {
        let _ = writeln!(
            t,
            "  {:<8}{:>7}{:>6}{:>10}{:>10}{:>10}{:>10}{:>11}{:>8}{:>9.1}{:>9.1}{:>9}",
            r.label,
            r.method,
            r.robots,
            fmt_us(r.solve.median_us),
            fmt_us(r.solve.p99_us),
            fmt_us(r.solve_cpu.median_us),
            fmt_us(r.solve_cpu.p99_us),
            fmt_us(r.round_trip.median_us),
            r.ticks,
            r.simulated_time_s,
            r.wall_time_s,
            r.ratio_to_full
                .map(|v| format!("{v:.3}"))
                .unwrap_or_else(|| "-".into())
        );
    }
    t
}
