//! The tables of a sweep directory, rebuilt from its run directories: `results.csv` (one
//! row per run), `summary.csv` (mean and standard deviation per method and `p`) and
//! `summary.md` (the headline table). Shared by `coordinator sweep` and `coordinator plot`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use runlog::files::FAILED_FILE;
use runlog::{EndReason, SUMMARY_FILE, Summary};
use scenario::{PlanMethod, Scenario};
use serde::{Deserialize, Serialize};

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
/// The everyone-game reference.
pub const FULL: PlanMethod = PlanMethod::Game(planner::Method::FullGame);

/// Columns of `results.csv` (`fallbacks` counts the agent-ticks with a fallback control as
/// `runlog::status` defines it; `non_converged` every status but converged and no game).
/// `min_distance*` and `collisions` are at the tick samples, `ct_*` in continuous time
/// (between the samples); `filter_changed` is the fraction of agent-ticks whose control the
/// safety filter changed (empty without a filter), `filter_infeasible` the infeasible QPs (braking fallbacks).
pub const RESULTS_COLUMNS: [&str; 27] = [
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
    "ct_min_distance",
    "ct_min_distance_normalized",
    "ct_collisions",
    "filter_changed",
    "filter_infeasible",
    "clipped_controls",
    "compute_cpu_median_ms",
    "reason",
];
/// Columns of `summary.csv`.
pub const SUMMARY_COLUMNS: [&str; 25] = [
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
    "ct_min_distance_normalized_mean",
    "ct_min_distance_normalized_std",
    "ct_collisions_mean",
    "ct_collisions_std",
    "filter_changed_mean",
];

/// One planned run.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct RunSpec {
    /// The method.
    pub method: PlanMethod,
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

/// The summary of a complete run directory (parses, and the run was not interrupted).
pub fn completed(run_dir: &Path) -> Option<Summary> {
    let text = std::fs::read_to_string(run_dir.join(SUMMARY_FILE)).ok()?;
    let s: Summary = serde_json::from_str(&text).ok()?;
    (s.end_reason != EndReason::Interrupted).then_some(s)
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

/// Time until every robot was at its goal, seconds (`None` if not all arrived).
pub fn time_to_goal(s: &Summary) -> Option<f64> {
    s.all_reached.then_some(s.simulated_time_s)
}

/// The run of a run directory name `<method>-p<p>-s<seed>` (`None` for other names).
pub fn parse_id(name: &str) -> Option<RunSpec> {
    let (rest, seed) = name.rsplit_once("-s")?;
    let (method, p) = rest.rsplit_once("-p")?;
    Some(RunSpec {
        method: method.parse().ok()?,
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
    rows.sort_by(|a, b| a.spec.cmp(&b.spec));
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
            csv_field(r.spec.method.name()),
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
                s.non_converged().to_string(),
                s.fallbacks().to_string(),
                num(s.wall_time_s),
                s.continuous
                    .as_ref()
                    .map(|c| num(c.min_distance))
                    .unwrap_or_default(),
                s.continuous
                    .as_ref()
                    .map(|c| num(c.min_distance_normalized))
                    .unwrap_or_default(),
                s.continuous
                    .as_ref()
                    .map(|c| c.collisions.to_string())
                    .unwrap_or_default(),
                filter_changed(s).map(num).unwrap_or_default(),
                s.filter
                    .map(|f| f.infeasible.to_string())
                    .unwrap_or_default(),
                s.clipped_controls.to_string(),
                num(s.compute_cpu.median_ms),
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
                f.extend(std::iter::repeat_n(String::new(), 7));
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

/// The fraction of agent-ticks whose control the safety filter changed (`None` without a
/// filter).
pub fn filter_changed(s: &Summary) -> Option<f64> {
    let f = s.filter?;
    (f.total() > 0).then(|| (f.modified + f.infeasible) as f64 / f.total() as f64)
}

/// Continuous-time min distance / R, falling back to the sampled one for summaries written
/// before it was measured.
fn ct_min_normalized(s: &Summary) -> f64 {
    s.continuous
        .as_ref()
        .map_or(s.min_distance_normalized, |c| c.min_distance_normalized)
}

/// Continuous-time collisions (sampled ones for older summaries).
fn ct_collisions(s: &Summary) -> usize {
    s.continuous.as_ref().map_or(s.collisions, |c| c.collisions)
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
    pub method: PlanMethod,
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
    /// Mean and std of the continuous-time min distance / R.
    pub ct_min_distance_normalized: (f64, f64),
    /// Mean and std of the continuous-time colliding pairs.
    pub ct_collisions: (f64, f64),
    /// Mean fraction of controls the safety filter changed (NaN without a filter).
    pub filter_changed: f64,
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
    let mut groups: BTreeMap<(PlanMethod, usize), Vec<&ResultRow>> = BTreeMap::new();
    for r in rows {
        groups
            .entry((r.spec.method, r.spec.players))
            .or_default()
            .push(r);
    }
    groups
        .into_iter()
        .map(|((method, players), rs)| {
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
                ct_min_distance_normalized: mean_std(&col(&ct_min_normalized)),
                ct_collisions: mean_std(&col(&|s| ct_collisions(s) as f64)),
                filter_changed: mean_std(
                    &ok.iter()
                        .filter_map(|s| filter_changed(s))
                        .collect::<Vec<_>>(),
                )
                .0,
                goals_reached: mean_std(&col(&|s| s.goals_reached as f64)),
                all_reached_fraction: if ok.is_empty() {
                    f64::NAN
                } else {
                    ttg.len() as f64 / ok.len() as f64
                },
                time_to_goal_s: mean_std(&ttg),
                latency_median_ms: mean_std(&col(&|s| s.latency.median_ms)).0,
                latency_p99_ms: mean_std(&col(&|s| s.latency.p99_ms)).0,
                non_converged: mean_std(&col(&|s| s.non_converged() as f64)),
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
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            csv_field(&r.scenario),
            csv_field(r.method.name()),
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
            ms(r.ct_min_distance_normalized),
            ms(r.ct_collisions),
            num(r.filter_changed),
        );
    }
    t
}

/// The headline table: mean ± std of min distance / R, methods as rows, p as columns (the
/// full game in its own column), then collisions per run.
pub fn summary_markdown(rows: &[SummaryRow]) -> String {
    let grid = MarkdownGrid::new(rows);
    let runs = rows.iter().map(|r| r.runs).max().unwrap_or(0);
    let mut t = String::new();
    let _ = writeln!(
        t,
        "min distance / R, mean ± std over {runs} runs (collisions per run in brackets)\n"
    );
    let sampled = |r: &SummaryRow| {
        format!(
            " {:.3} ± {:.3} ({:.2})",
            r.min_distance_normalized.0, r.min_distance_normalized.1, r.collisions.0
        )
    };
    let failed = |r: &SummaryRow| {
        if r.failed > 0 {
            format!(", {} failed", r.failed)
        } else {
            String::new()
        }
    };
    grid.write(
        &mut t,
        |r| sampled(r) + &failed(r) + " |",
        |r| sampled(r) + " |",
    );
    // The same in continuous time (between the tick samples), and the filter's activity.
    let _ = writeln!(
        t,
        "\nin continuous time: min distance / R, mean ± std (collisions per run in brackets; \
         share of controls the safety filter changed after the slash, where it ran)\n"
    );
    let cell = |r: &SummaryRow| {
        let mut c = format!(
            " {:.3} ± {:.3} ({:.2})",
            r.ct_min_distance_normalized.0, r.ct_min_distance_normalized.1, r.ct_collisions.0
        );
        if r.filter_changed.is_finite() {
            let _ = write!(c, " / {:.0} %", 100.0 * r.filter_changed);
        }
        c + " |"
    };
    grid.write(&mut t, cell, cell);
    t
}

/// The layout of the tables of `summary.md`: a row per method, a column per p, then a row
/// per full game (its value in the first column).
struct MarkdownGrid<'a> {
    rows: &'a [SummaryRow],
    ps: Vec<usize>,
    methods: Vec<PlanMethod>,
    full: Vec<&'a SummaryRow>,
}

impl<'a> MarkdownGrid<'a> {
    fn new(rows: &'a [SummaryRow]) -> Self {
        let mut ps: Vec<usize> = rows
            .iter()
            .filter(|r| r.method != FULL)
            .map(|r| r.players)
            .collect();
        ps.sort_unstable();
        ps.dedup();
        let mut methods: Vec<PlanMethod> = Vec::new();
        for r in rows {
            if r.method != FULL && !methods.contains(&r.method) {
                methods.push(r.method);
            }
        }
        MarkdownGrid {
            rows,
            ps,
            methods,
            full: rows.iter().filter(|r| r.method == FULL).collect(),
        }
    }

    /// Appends the table: `cell` of a method's row (ending in `" |"`), `full_cell` of a full
    /// game's.
    fn write(
        &self,
        t: &mut String,
        cell: impl Fn(&SummaryRow) -> String,
        full_cell: impl Fn(&SummaryRow) -> String,
    ) {
        t.push_str("| method |");
        for p in &self.ps {
            let _ = write!(t, " p = {p} |");
        }
        t.push('\n');
        t.push_str("|---|");
        t.push_str(&"---|".repeat(self.ps.len()));
        t.push('\n');
        for m in &self.methods {
            let _ = write!(t, "| {m} |");
            for p in &self.ps {
                match self.rows.iter().find(|r| r.method == *m && r.players == *p) {
                    Some(r) => t.push_str(&cell(r)),
                    None => t.push_str(" |"),
                }
            }
            t.push('\n');
        }
        for r in &self.full {
            let _ = writeln!(
                t,
                "| full game (p = {}) |{}{}",
                r.players,
                full_cell(r),
                " |".repeat(self.ps.len().saturating_sub(1))
            );
        }
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_parse_back_and_statistics() {
        for m in PlanMethod::all() {
            let s = RunSpec {
                method: m,
                players: 2,
                seed: 11,
            };
            assert_eq!(parse_id(&s.id()).as_ref(), Some(&s));
        }
        assert_eq!(parse_id("magic-p1-s1"), None);
        assert_eq!(mean_std(&[1.0, 3.0]), (2.0, 2f64.sqrt()));
        assert_eq!(mean_std(&[1.0]), (1.0, 0.0));
        assert_eq!(csv_field("a,b\"c"), "\"a,b\"\"c\"");
    }
}
