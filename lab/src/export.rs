//! `coordinator export`: a run's (or a whole sweep's) trajectories in formats other tools
//! read: CSV (pandas, spreadsheets), JSON lines, and MCAP (Foxglove and other MCAP readers).
//!
//! One record per (tick, robot) of `log.bin`: the tick, the simulated time `tick * dt`, the
//! robot id, the true state at the start of the tick with one named column per state
//! ([`state_names`]), the control applied over the tick ([`control_names`]), the solver
//! status name ([`runlog::AgentStatus::name`]), Newton iterations, residual, the selected
//! players (most significant first; `;`-separated in CSV, an array in JSON), the safety
//! filter's outcome and change, whether the control was clipped to `[limits]`, and the robot's
//! goal position (`goal_x`, `goal_y`, and `goal_z` in 3-D). After the last tick one more
//! record per robot holds the final state (`EndRecord::final_states`, tick = the number of
//! ticks run, status `end`, no control: empty fields in CSV, `null` in JSON; 0 iterations,
//! residual NaN, filter `off`), so that a
//! trajectory ends where the robot stopped. JSON lines also carry `plan`, the agent's planned
//! control trajectory of the tick (`[]` when none was logged). A sweep export prefixes each
//! record with the run's `method`, `p` and `seed`.
//!
//! MCAP: written by the Foxglove SDK with Foxglove's own message types ([`crate::viz`]):
//! `/scene` (`foxglove.SceneUpdate`: bodies, repulsion discs, ids, goals, trails, plans,
//! selected players), `/tf` (`foxglove.FrameTransforms`), `/robot<i>/status` (plottable
//! status, residual, iterations, filter activity) and `/log` (`foxglove.Log`); message times
//! are the simulated time in nanoseconds. A sweep's runs follow one another in time on the
//! same topics ([`crate::viz::mcap`]).
//!
//! Nothing here changes a run directory except the one output file, written to a temporary
//! name first and renamed into place.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use clap::{Parser, ValueEnum};
use planner::{Dynamics, RobotModel};
use runlog::{RunLog, TrajectoryRow};
use scenario::ModelKind;
use serde_json::{Map, Value, json};

use crate::tables;

/// `coordinator export` options.
#[derive(Debug, Clone, Parser)]
pub struct ExportArgs {
    /// A run directory (with log.bin) or a sweep directory (with runs/).
    pub dir: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Csv)]
    pub format: Format,
    /// Output file [default: DIR/trajectories.<csv|jsonl|mcap>].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Export formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Comma-separated values, one header line.
    Csv,
    /// One JSON object per line.
    Jsonl,
    /// MCAP with Foxglove's message types (scene, transforms, status, log).
    Mcap,
}

impl Format {
    /// The file extension (one of [`runlog::files::EXPORT_EXTENSIONS`]).
    pub fn extension(self) -> &'static str {
        match self {
            Format::Csv => "csv",
            Format::Jsonl => "jsonl",
            Format::Mcap => "mcap",
        }
    }
}

/// The names of a model's state components (`planner::RobotModel::state_names`; the
/// quadrotor's are its position, ZYX Euler angles roll/pitch/yaw, world velocity, body
/// rates).
pub fn state_names(model: ModelKind) -> &'static [&'static str] {
    model.model(NAMES_DT).state_names()
}

/// The names of a model's control components (`planner::RobotModel::control_names`).
pub fn control_names(model: ModelKind) -> &'static [&'static str] {
    model.model(NAMES_DT).control_names()
}

/// Any time step: a model's names and pose do not depend on it.
const NAMES_DT: f64 = 0.1;

/// The run-identifying columns of a sweep export.
pub const RUN_COLUMNS: [&str; 3] = ["method", "p", "seed"];

/// The columns of an export of `model` (with the run columns first for a sweep).
pub fn columns(model: ModelKind, sweep: bool) -> Vec<&'static str> {
    let mut c: Vec<&str> = Vec::new();
    if sweep {
        c.extend(RUN_COLUMNS);
    }
    c.extend(["tick", "time", "robot"]);
    c.extend(state_names(model));
    c.extend(control_names(model));
    c.extend(["status", "iterations", "residual", "selected"]);
    c.extend(["filter", "filter_change", "clipped"]);
    c.extend(goal_names(model));
    c
}

/// `goal_` and each position coordinate's name (`goal_x`, `goal_y`[, `goal_z`]).
pub fn goal_names(model: ModelKind) -> &'static [&'static str] {
    const PLANAR: [&str; 2] = ["goal_x", "goal_y"];
    const SPATIAL: [&str; 3] = ["goal_x", "goal_y", "goal_z"];
    if model.model(NAMES_DT).pos_dim() == 3 {
        &SPATIAL
    } else {
        &PLANAR
    }
}

/// `coordinator export`'s `main`.
pub fn main_export(args: &ExportArgs) -> Result<()> {
    let (path, rows) = export(args)?;
    println!("exported  {rows} records to {}", path.display());
    Ok(())
}

/// One run to export.
struct Source {
    /// Directory (for messages).
    dir: PathBuf,
    /// The run's name in the MCAP's `/log` (its directory name).
    name: String,
    /// `(method, p, seed)` in a sweep export.
    run: Option<(String, usize, u64)>,
}

/// Writes the export; returns the file written and the number of (tick, robot) records.
pub fn export(args: &ExportArgs) -> Result<(PathBuf, u64)> {
    let dir = &args.dir;
    let sources = if dir.join(runlog::LOG_FILE).is_file() {
        vec![Source {
            dir: dir.clone(),
            name: dir.file_name().map_or_else(
                || dir.display().to_string(),
                |n| n.to_string_lossy().into_owned(),
            ),
            run: None,
        }]
    } else if tables::is_sweep_dir(dir) {
        sweep_sources(dir)?
    } else {
        bail!(
            "{} is neither a run directory (log.bin) nor a sweep directory (runs/, sweep.json)",
            dir.display()
        )
    };
    // `-` is stdout by convention; an export is written under a temporary name and renamed
    // into place (MCAP also needs to seek), so it always goes to a file.
    if args.out.as_deref() == Some(Path::new("-")) {
        bail!(
            "--out -: export writes a file, not stdout (it is renamed into place when complete); \
             give a path, e.g. --out trajectories.{}",
            args.format.extension()
        );
    }
    let out = args.out.clone().unwrap_or_else(|| {
        dir.join(format!(
            "{}.{}",
            runlog::files::EXPORT_STEM,
            args.format.extension()
        ))
    });
    // Checked now for a clear error before the work; the rename checks again.
    runlog::output::check_regular_or_missing(&out)
        .with_context(|| format!("--out {}", out.display()))?;
    let tmp = tmp_path(&out);
    let result = write_all(&sources, args.format, &tmp)
        .with_context(|| format!("cannot write {}", out.display()))
        .and_then(|rows| {
            runlog::output::replace_regular(&tmp, &out).with_context(|| {
                format!("cannot write {}: renaming {}", out.display(), tmp.display())
            })?;
            Ok(rows)
        });
    if result.is_err() {
        // Nothing temporary is left behind (the temporary is never a foreign file: it was
        // created by create_regular, which refuses to open anything else).
        let _ = std::fs::remove_file(&tmp);
    }
    result.map(|rows| (out, rows))
}

fn tmp_path(out: &Path) -> PathBuf {
    let mut name = out
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_else(|| "export".into());
    name.push(format!(".tmp-{}", std::process::id()));
    out.with_file_name(name)
}

/// The runs of a sweep directory with a log, ordered by method, p, seed.
fn sweep_sources(dir: &Path) -> Result<Vec<Source>> {
    let runs = dir.join(tables::RUNS_DIR);
    let entries =
        std::fs::read_dir(&runs).with_context(|| format!("cannot read {}", runs.display()))?;
    let mut found = Vec::new();
    for e in entries {
        let e = e.with_context(|| format!("cannot read {}", runs.display()))?;
        let path = e.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()).map(str::to_owned) else {
            continue;
        };
        let Some(spec) = tables::parse_id(&name) else {
            continue;
        };
        if !path.join(runlog::LOG_FILE).is_file() {
            continue;
        }
        found.push((spec, name, path));
    }
    found.sort();
    ensure!(
        !found.is_empty(),
        "{}: no run with a {} to export",
        runs.display(),
        runlog::LOG_FILE
    );
    Ok(found
        .into_iter()
        .map(|(spec, name, path)| Source {
            dir: path,
            name,
            run: Some((spec.method.to_string(), spec.players, spec.seed)),
        })
        .collect())
}

/// A run log with the model it was recorded with and each robot's goal position.
struct Loaded {
    log: RunLog,
    model: ModelKind,
    goals: Vec<Vec<f64>>,
}

fn load(src: &Source) -> Result<Loaded> {
    let path = src.dir.join(runlog::LOG_FILE);
    let log = RunLog::read(&src.dir).with_context(|| format!("cannot read {}", path.display()))?;
    let scenario = log
        .header
        .scenario()
        .with_context(|| format!("cannot read {}: the scenario in its header", path.display()))?;
    let model = scenario.dynamics.model;
    let pd = goal_names(model).len();
    let goals = (0..log.header.n_robots)
        .map(|i| scenario.goal_state(i).into_iter().take(pd).collect())
        .collect();
    let (n, m) = (state_names(model).len(), control_names(model).len());
    ensure!(
        log.header.state_dim == n && log.header.control_dim == m,
        "cannot read {}: the header says state/control dimensions {}/{}, the {} model has {n}/{m}",
        path.display(),
        log.header.state_dim,
        log.header.control_dim,
        model.name()
    );
    Ok(Loaded { log, model, goals })
}

fn write_all(sources: &[Source], format: Format, tmp: &Path) -> Result<u64> {
    let file = runlog::output::create_regular(tmp)
        .with_context(|| format!("creating the temporary {}", tmp.display()))?;
    let w = BufWriter::new(file);
    let ctx = || format!("writing the temporary {}", tmp.display());
    let sweep = sources.iter().any(|s| s.run.is_some());
    let mut count = 0u64;
    match format {
        Format::Csv | Format::Jsonl => {
            let mut w = w;
            let mut model_of_file: Option<ModelKind> = None;
            for src in sources {
                let l = load(src)?;
                if let Some(m0) = model_of_file {
                    ensure!(
                        m0 == l.model,
                        "{}: model {} differs from the earlier runs' {}; one file holds one model",
                        src.dir.display(),
                        l.model.name(),
                        m0.name()
                    );
                } else {
                    model_of_file = Some(l.model);
                    if format == Format::Csv {
                        writeln!(w, "{}", columns(l.model, sweep).join(",")).with_context(ctx)?;
                    }
                }
                for rec in records(&l, src) {
                    match format {
                        Format::Csv => writeln!(w, "{}", rec.csv()).with_context(ctx)?,
                        _ => writeln!(w, "{}", Value::Object(rec.json())).with_context(ctx)?,
                    }
                    count += 1;
                }
            }
            w.flush().with_context(ctx)?;
        }
        Format::Mcap => {
            count = write_mcap(sources, w).with_context(ctx)?;
        }
    }
    Ok(count)
}

/// One exported record: a [`runlog::TrajectoryRow`] of a run (a sweep's `run`), with the
/// robot's goal.
struct Record<'a> {
    model: ModelKind,
    run: Option<&'a (String, usize, u64)>,
    row: TrajectoryRow<'a>,
    goal: &'a [f64],
    dt: f64,
}

fn records<'a>(l: &'a Loaded, src: &'a Source) -> impl Iterator<Item = Record<'a>> + 'a {
    l.log.trajectory().map(move |row| Record {
        model: l.model,
        run: src.run.as_ref(),
        row,
        goal: l.goals[row.robot].as_slice(),
        dt: l.log.header.dt,
    })
}

/// Shortest round-trip text of a number (scientific notation for very small and very large
/// magnitudes); pandas reads the `NaN` and `inf` it gives for non-finite values.
fn float(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e15).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn json_float(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

impl Record<'_> {
    fn time(&self) -> f64 {
        self.row.tick as f64 * self.dt
    }

    fn csv(&self) -> String {
        let mut f: Vec<String> = Vec::new();
        if let Some((method, p, seed)) = self.run {
            f.extend([method.clone(), p.to_string(), seed.to_string()]);
        }
        f.extend([
            self.row.tick.to_string(),
            float(self.time()),
            self.row.robot.to_string(),
        ]);
        f.extend(self.row.state.iter().map(|&v| float(v)));
        match self.row.control {
            Some(u) => f.extend(u.iter().map(|&v| float(v))),
            None => f.extend(control_names(self.model).iter().map(|_| String::new())),
        }
        let a = self.row.agent;
        f.extend([
            self.row.status_name().to_string(),
            a.iterations.to_string(),
            float(a.residual),
            a.selected
                .iter()
                .map(u32::to_string)
                .collect::<Vec<_>>()
                .join(";"),
            a.filter.name().to_string(),
            float(a.filter.change()),
            a.clipped.to_string(),
        ]);
        f.extend(self.goal.iter().map(|&v| float(v)));
        f.join(",")
    }

    fn json(&self) -> Map<String, Value> {
        let mut o = Map::new();
        if let Some((method, p, seed)) = self.run {
            o.insert("method".into(), json!(method));
            o.insert("p".into(), json!(p));
            o.insert("seed".into(), json!(seed));
        }
        o.insert("tick".into(), json!(self.row.tick));
        o.insert("time".into(), json_float(self.time()));
        o.insert("robot".into(), json!(self.row.robot));
        for (name, &v) in state_names(self.model).iter().zip(self.row.state) {
            o.insert((*name).into(), json_float(v));
        }
        for (k, name) in control_names(self.model).iter().enumerate() {
            let v = self.row.control.map_or(Value::Null, |u| json_float(u[k]));
            o.insert((*name).into(), v);
        }
        let a = self.row.agent;
        o.insert("status".into(), json!(self.row.status_name()));
        o.insert("iterations".into(), json!(a.iterations));
        o.insert("residual".into(), json_float(a.residual));
        o.insert("selected".into(), json!(a.selected));
        o.insert("filter".into(), json!(a.filter.name()));
        o.insert("filter_change".into(), json_float(a.filter.change()));
        o.insert("clipped".into(), json!(a.clipped));
        for (name, &v) in goal_names(self.model).iter().zip(self.goal) {
            o.insert((*name).into(), json_float(v));
        }
        let plan: Vec<Value> = a.plan.iter().map(|&v| json_float(v)).collect();
        o.insert("plan".into(), Value::Array(plan));
        o
    }
}

/// The MCAP of `sources` ([`crate::viz::mcap`]): one run, or a sweep's runs one after
/// another; returns the number of (tick, robot) records.
fn write_mcap<W: Write + std::io::Seek + Send + 'static>(sources: &[Source], w: W) -> Result<u64> {
    let mut mcap = crate::viz::mcap::McapExport::create(w)?;
    let mut count = 0u64;
    for src in sources {
        let l = load(src)?;
        count += mcap
            .add_run(&src.name, &l.log)
            .with_context(|| format!("{}", src.dir.display()))?;
    }
    mcap.finish()?;
    Ok(count)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_format_writes_a_run_file() {
        // `run --force` must know the default output of every format.
        for f in Format::value_variants() {
            assert!(
                runlog::files::EXPORT_EXTENSIONS.contains(&f.extension()),
                "{f:?}"
            );
        }
        assert_eq!(
            Format::value_variants().len(),
            runlog::files::EXPORT_EXTENSIONS.len()
        );
    }

    #[test]
    fn names_match_the_model_dimensions() {
        for kind in ModelKind::ALL {
            let m = kind.model(0.1);
            use planner::Dynamics;
            assert_eq!(state_names(kind).len(), m.state_dim(), "{}", kind.name());
            assert_eq!(
                control_names(kind).len(),
                m.control_dim(),
                "{}",
                kind.name()
            );
        }
    }

    #[test]
    fn quaternion_of_pure_rotations() {
        let q = planner::dynamics::quaternion_zyx(0.0, 0.0, 0.0);
        assert_eq!(q, [0.0, 0.0, 0.0, 1.0]);
        // Yaw by 90 degrees: rotation about z.
        let q = planner::dynamics::quaternion_zyx(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        for (a, b) in q.iter().zip([0.0, 0.0, h, h]) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
        // Roll about x.
        let q = planner::dynamics::quaternion_zyx(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        for (a, b) in q.iter().zip([h, 0.0, 0.0, h]) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
        // Unit norm for a general rotation.
        let q = planner::dynamics::quaternion_zyx(0.3, -0.2, 1.1);
        let norm: f64 = q.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-12);
    }

    #[test]
    fn numbers_round_trip_as_text() {
        for v in [
            0.0,
            1.5,
            -0.25,
            2.2945062294610352e-8,
            1e300,
            -3.0e-12,
            123456.789,
        ] {
            let t = float(v);
            assert_eq!(t.parse::<f64>().ok(), Some(v), "{t}");
        }
        assert_eq!(float(2.5e-8), "2.5e-8");
        assert_eq!(float(f64::NAN), "NaN");
    }

    #[test]
    fn time_in_nanoseconds() {
        use crate::viz::mcap::time_ns;
        assert_eq!(time_ns(0.1 * 3.0), 300_000_000);
        assert_eq!(time_ns(f64::NAN), 0);
        assert_eq!(time_ns(-1.0), 0);
    }
}
