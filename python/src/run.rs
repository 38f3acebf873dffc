//! `run` (the real processes: the `coordinator` binary as a child process) and `Run` (a run
//! directory read through `runlog::RunLog`).

use std::path::{Path, PathBuf};
use std::process::Command;

use numpy::{PyArray1, PyArray3, PyArrayMethods};
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use runlog::RunLog;

use crate::errors::{RunError, invalid, log as log_err, scenario as scenario_err};
use crate::scenario::{Scenario, overrides};

/// Where the binaries are looked for when neither `bin_dir` nor `LOCALGAMES_BIN_DIR` is
/// given: the release build of the repository this module was built from.
const BUILD_BIN_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../target/release");

/// The environment variable naming the directory of `coordinator` and `agent`.
const BIN_DIR_VAR: &str = "LOCALGAMES_BIN_DIR";

/// The `coordinator` executable: in `bin_dir`, else `$LOCALGAMES_BIN_DIR`, else the release
/// build beside this module's sources, else on `PATH`.
fn coordinator_bin(bin_dir: Option<PathBuf>) -> PyResult<PathBuf> {
    let chosen = bin_dir.or_else(|| std::env::var_os(BIN_DIR_VAR).map(PathBuf::from));
    let dirs: Vec<PathBuf> = match chosen {
        Some(d) => vec![d],
        None => {
            let mut d = vec![PathBuf::from(BUILD_BIN_DIR)];
            if let Some(path) = std::env::var_os("PATH") {
                d.extend(std::env::split_paths(&path));
            }
            d
        }
    };
    dirs.iter()
        .map(|d| d.join("coordinator"))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            PyOSError::new_err(format!(
                "no coordinator executable in {} (build it with `cargo build --release`, or \
                 pass bin_dir= or set {BIN_DIR_VAR})",
                dirs.first()
                    .map_or("PATH".into(), |d| d.display().to_string())
            ))
        })
}

/// The scenario file of `scenario` (a `Scenario` loaded from a file, or a path).
fn scenario_file(scenario: &Bound<'_, PyAny>) -> PyResult<(PathBuf, Py<Scenario>)> {
    if let Ok(s) = scenario.cast::<Scenario>() {
        let path = s.get().path.clone().ok_or_else(|| {
            invalid(
                "scenario",
                "this Scenario has no file (it was parsed or overridden): pass the path and \
                 the overrides to run()",
            )
        })?;
        return Ok((path, s.clone().unbind()));
    }
    let path: PathBuf = scenario
        .extract()
        .map_err(|_| invalid("scenario", "expected a Scenario or a path"))?;
    let s = Py::new(scenario.py(), Scenario::open(&path)?)?;
    Ok((path, s))
}

/// The run directory the CLI printed (`  output   DIR`).
fn printed_out_dir(stdout: &str) -> Option<PathBuf> {
    stdout.lines().rev().find_map(|l| {
        l.trim_start()
            .strip_prefix("output ")
            .map(|d| PathBuf::from(d.trim()))
    })
}

/// Runs `scenario` with the real processes (`coordinator run`); see `localgames.pyi`.
#[pyfunction]
#[pyo3(signature = (scenario, *, method=None, players=None, seed=None, out=None, max_ticks=None, force=false, bin_dir=None, args=None))]
#[allow(clippy::too_many_arguments)]
pub fn run(
    py: Python<'_>,
    scenario: &Bound<'_, PyAny>,
    method: Option<&str>,
    players: Option<usize>,
    seed: Option<u64>,
    out: Option<PathBuf>,
    max_ticks: Option<u64>,
    force: bool,
    bin_dir: Option<PathBuf>,
    args: Option<Vec<String>>,
) -> PyResult<Run> {
    let (file, sc) = scenario_file(scenario)?;
    // Validated here first, so that a bad override is a ValueError naming its field before
    // any process starts.
    sc.get()
        .with(&overrides(method, players, seed, max_ticks)?)?;
    let bin = coordinator_bin(bin_dir)?;
    let mut cmd = Command::new(&bin);
    cmd.arg("run").arg(&file).arg("--quiet");
    let opts = [
        ("--method", method.map(str::to_owned)),
        ("--players", players.map(|v| v.to_string())),
        ("--seed", seed.map(|v| v.to_string())),
        ("--max-ticks", max_ticks.map(|v| v.to_string())),
    ];
    for (flag, v) in opts {
        if let Some(v) = v {
            cmd.arg(flag).arg(v);
        }
    }
    if let Some(o) = &out {
        cmd.arg("--out").arg(o);
    }
    if force {
        cmd.arg("--force");
    }
    cmd.args(args.unwrap_or_default());
    let output = py
        .detach(|| cmd.output())
        .map_err(|e| PyOSError::new_err(format!("cannot start {}: {e}", bin.display())))?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    if !output.status.success() {
        let code = output.status.code();
        let msg = stderr.trim().to_owned();
        let err = if code == Some(2) || msg.contains("field `") {
            PyValueError::new_err(msg)
        } else {
            let e = RunError::new_err(msg);
            e.value(py).setattr("exit_code", code)?;
            e
        };
        return Err(err);
    }
    let dir = out.or_else(|| printed_out_dir(&stdout)).ok_or_else(|| {
        RunError::new_err(format!(
            "the coordinator printed no output directory:\n{stdout}"
        ))
    })?;
    Run::read(&dir)
}

/// A run directory: its `log.bin` (read at open), `summary.json` and scenario.
#[pyclass(module = "localgames", frozen)]
pub struct Run {
    dir: PathBuf,
    log: RunLog,
    n: usize,
    m: usize,
}

impl Run {
    /// Reads `dir/log.bin`.
    pub fn read(dir: &Path) -> PyResult<Self> {
        let log = RunLog::read(dir).map_err(log_err)?;
        // RunLog::read checked every record against the header's robots.
        let (n, m) = (log.header.state_dim, log.header.control_dim);
        Ok(Self {
            dir: dir.to_path_buf(),
            log,
            n,
            m,
        })
    }

    /// `(ticks, N, width)` from a per-tick flat field.
    fn stacked<'py>(
        &self,
        py: Python<'py>,
        width: usize,
        field: impl Fn(&runlog::TickRecord) -> &[f64],
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let flat: Vec<f64> = self
            .log
            .ticks
            .iter()
            .flat_map(|t| field(t).iter().copied())
            .collect();
        PyArray1::from_vec(py, flat).reshape([
            self.log.ticks.len(),
            self.log.header.n_robots,
            width,
        ])
    }

    fn agent_record(&self, tick: usize, robot: usize) -> PyResult<&runlog::AgentRecord> {
        let t = self.log.ticks.get(tick).ok_or_else(|| {
            invalid(
                "tick",
                format!("the log has {} ticks", self.log.ticks.len()),
            )
        })?;
        t.agents
            .get(robot)
            .ok_or_else(|| invalid("robot", format!("the run has {} robots", t.agents.len())))
    }
}

#[pymethods]
impl Run {
    /// Reads a run directory (its `log.bin`).
    #[staticmethod]
    fn open(dir: PathBuf) -> PyResult<Self> {
        Self::read(&dir)
    }

    /// The run directory.
    #[getter]
    fn dir(&self) -> PathBuf {
        self.dir.clone()
    }
    /// Number of robots.
    #[getter]
    fn n_robots(&self) -> usize {
        self.log.header.n_robots
    }
    /// Number of logged ticks.
    #[getter]
    fn n_ticks(&self) -> usize {
        self.log.ticks.len()
    }
    /// Tick length, seconds.
    #[getter]
    fn dt(&self) -> f64 {
        self.log.header.dt
    }
    /// Whether the log ends without its end record (a crashed run).
    #[getter]
    fn truncated(&self) -> bool {
        self.log.truncated
    }

    /// `summary.json` as a dict.
    #[getter]
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let path = self.dir.join(runlog::SUMMARY_FILE);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| PyOSError::new_err(format!("{}: {e}", path.display())))?;
        py.import("json")?.getattr("loads")?.call1((text,))
    }

    /// The resolved scenario of the run (from the log's header).
    #[getter]
    fn scenario(&self) -> PyResult<Scenario> {
        Ok(Scenario {
            inner: self.log.header.scenario().map_err(scenario_err)?,
            path: Some(self.dir.join(runlog::files::SCENARIO_FILE)),
        })
    }

    /// True states at the start of every tick, `(ticks, N, n)`.
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        self.stacked(py, self.n, |t| &t.states)
    }
    /// Controls applied over every tick, `(ticks, N, m)`.
    #[getter]
    fn controls<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        self.stacked(py, self.m, |t| &t.controls)
    }

    /// Every agent's planned controls of every tick, `(ticks, N, T, m)`: `u_k..u_{k+T-1}` of its
    /// equilibrium, NaN where none was logged (a fallback, or a run with `--no-plans`).
    #[getter]
    fn plans<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray4<f64>>> {
        let t = self
            .log
            .header
            .scenario()
            .map_err(scenario_err)?
            .planning
            .horizon;
        let (n, m) = (self.log.header.n_robots, self.m);
        let mut flat = vec![f64::NAN; self.log.ticks.len() * n * t * m];
        for (k, tick) in self.log.ticks.iter().enumerate() {
            for (r, a) in tick.agents.iter().enumerate() {
                if a.plan.len() == t * m {
                    let at = (k * n + r) * t * m;
                    flat[at..at + t * m].copy_from_slice(&a.plan);
                }
            }
        }
        PyArray1::from_vec(py, flat).reshape([self.log.ticks.len(), n, t, m])
    }

    /// What robot `robot`'s agent logged at tick index `tick` (see `localgames.pyi`).
    fn agent<'py>(
        &self,
        py: Python<'py>,
        tick: usize,
        robot: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let a = self.agent_record(tick, robot)?;
        let d = PyDict::new(py);
        d.set_item("status", a.status.name())?;
        d.set_item("iterations", a.iterations)?;
        d.set_item("residual", a.residual)?;
        d.set_item("selected", a.selected.clone())?;
        d.set_item("scores", a.scores.clone())?;
        d.set_item("candidates", a.candidates)?;
        d.set_item("warm_started", a.warm_started)?;
        d.set_item("filter", a.filter.name())?;
        d.set_item("filter_change", a.filter.change())?;
        d.set_item("clipped", a.clipped)?;
        d.set_item("plan", a.plan.clone())?;
        Ok(d)
    }

    /// The export's records as a `pandas.DataFrame` (see `localgames.pyi`).
    fn to_pandas<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::table::data_frame(py, &self.log)
    }

    fn __repr__(&self) -> String {
        format!(
            "Run(dir={:?}, robots={}, ticks={})",
            self.dir.display().to_string(),
            self.n_robots(),
            self.n_ticks()
        )
    }
}
