//! `Scenario`: a scenario file (`scenario::Scenario`), validated as the CLI validates it.

use std::path::{Path, PathBuf};

use numpy::{PyArray2, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use scenario::{Overrides, PlanMethod};

use crate::errors::{invalid, scenario as scenario_err};
use crate::game::Game;

/// A scenario: the file's content, validated (as `coordinator run` validates it).
#[pyclass(module = "localgames", frozen)]
pub struct Scenario {
    pub(crate) inner: scenario::Scenario,
    pub(crate) path: Option<PathBuf>,
}

/// The command-line overrides `method`, `players`, `seed`, `max_ticks` (the field is named
/// in an error: `method`).
pub fn overrides(
    method: Option<&str>,
    players: Option<usize>,
    seed: Option<u64>,
    max_ticks: Option<u64>,
) -> PyResult<Overrides> {
    let method = method
        .map(|m| m.parse::<PlanMethod>().map_err(|e| invalid("method", e)))
        .transpose()?;
    Ok(Overrides {
        method,
        players,
        seed,
        max_ticks,
        ..Overrides::default()
    })
}

impl Scenario {
    /// The scenario with `o` applied (validated; an error names the field).
    pub fn with(&self, o: &Overrides) -> PyResult<scenario::Scenario> {
        let mut s = self.inner.clone();
        s.apply(o).map_err(scenario_err)?;
        Ok(s)
    }

    /// Reads and validates `path`.
    pub fn open(path: &Path) -> PyResult<Self> {
        Ok(Self {
            inner: scenario::Scenario::load(path).map_err(scenario_err)?,
            path: Some(path.to_path_buf()),
        })
    }

    fn positions<'py>(&self, py: Python<'py>, goals: bool) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let s = self.inner.clone().resolve();
        let rows: Vec<Vec<f64>> = (0..s.n_robots())
            .map(|i| {
                if goals {
                    s.goal_state(i)
                } else {
                    s.start_state(i)
                }
            })
            .collect();
        let n = s.state_dim();
        let flat: Vec<f64> = rows.into_iter().flatten().collect();
        numpy::PyArray1::from_vec(py, flat).reshape([s.n_robots(), n])
    }
}

#[pymethods]
impl Scenario {
    /// Reads and validates a scenario file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Self::open(&path)
    }

    /// Parses and validates scenario TOML text (`source` names it in errors).
    #[staticmethod]
    #[pyo3(signature = (text, source="<string>"))]
    fn parse(text: &str, source: &str) -> PyResult<Self> {
        Ok(Self {
            inner: scenario::Scenario::parse(text, Path::new(source)).map_err(scenario_err)?,
            path: None,
        })
    }

    /// The same scenario with command-line overrides applied and validated.
    #[pyo3(signature = (*, method=None, players=None, seed=None, max_ticks=None))]
    fn with_overrides(
        &self,
        method: Option<&str>,
        players: Option<usize>,
        seed: Option<u64>,
        max_ticks: Option<u64>,
    ) -> PyResult<Self> {
        let o = overrides(method, players, seed, max_ticks)?;
        Ok(Self {
            inner: self.with(&o)?,
            path: None,
        })
    }

    /// The file it was loaded from (`None` for parsed or overridden scenarios).
    #[getter]
    fn path(&self) -> Option<PathBuf> {
        self.path.clone()
    }
    /// The scenario's name.
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }
    /// Seed of the goal permutation.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }
    /// Number of robots.
    #[getter]
    fn n_robots(&self) -> usize {
        self.inner.n_robots()
    }
    /// The model's name.
    #[getter]
    fn model(&self) -> &'static str {
        self.inner.dynamics.model.name()
    }
    /// Tick length, seconds.
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dynamics.dt
    }
    /// Planning method name.
    #[getter]
    fn method(&self) -> &'static str {
        self.inner.planning.method.name()
    }
    /// `p`, the other players of each local game.
    #[getter]
    fn players(&self) -> usize {
        self.inner.planning.players
    }
    /// Horizon `T`.
    #[getter]
    fn horizon(&self) -> usize {
        self.inner.planning.horizon
    }
    /// Tick limit.
    #[getter]
    fn max_ticks(&self) -> u64 {
        self.inner.sim.max_ticks
    }
    /// State dimension `n`.
    #[getter]
    fn state_dim(&self) -> usize {
        self.inner.state_dim()
    }
    /// Control dimension `m`.
    #[getter]
    fn control_dim(&self) -> usize {
        self.inner.control_dim()
    }
    /// `[cost]` as a dict (`q`, `qf`, `r`, `mu`, `radius`).
    #[getter]
    fn cost<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = &self.inner.cost;
        let d = PyDict::new(py);
        d.set_item("q", c.q.clone())?;
        d.set_item("qf", c.qf.clone())?;
        d.set_item("r", c.r.clone())?;
        d.set_item("mu", c.mu)?;
        d.set_item("radius", c.radius)?;
        Ok(d)
    }

    /// Start states `(N, n)` (the grid's goals drawn from the seed, as a run resolves them).
    fn starts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.positions(py, false)
    }
    /// Goal states `(N, n)`.
    fn goals<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.positions(py, true)
    }

    /// The scenario as TOML (resolved: explicit robots).
    fn to_toml(&self) -> PyResult<String> {
        self.inner.clone().resolve().to_toml().map_err(scenario_err)
    }

    /// The agent's game of `players + 1` robots (default: the scenario's `p`): its model,
    /// horizon, weights, collision cost, `[limits]` and `[solver]` settings.
    #[pyo3(signature = (players=None))]
    fn game(&self, players: Option<usize>) -> PyResult<Game> {
        let s = &self.inner;
        let np = 1 + players.unwrap_or(s.planning.players);
        let costs = vec![s.player_cost(0); np];
        Game::from_parts(
            s.model(),
            s.planning.horizon,
            costs,
            s.game_params(),
            s.solver_settings(),
        )
    }

    fn __repr__(&self) -> String {
        format!(
            "Scenario(name={:?}, robots={}, model={:?}, method={:?}, p={})",
            self.inner.name,
            self.inner.n_robots(),
            self.model(),
            self.method(),
            self.players()
        )
    }
}
