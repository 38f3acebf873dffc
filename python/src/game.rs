//! `Game` and `Solution`: the local Nash game of `planner::Solver` with a reusable
//! workspace, solved in place for a receding-horizon loop.

use numpy::{PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use planner::solver::{Problem, shift_controls};
use planner::{Dynamics, GameParams, Model, PlayerCost, Settings, SolveReport, Solver};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use scenario::{LimitsConfig, ModelKind};

use crate::convert::{Floats, Floats1, matrix, shaped, vector};
use crate::errors::{invalid, planner_field};

/// The dynamics model named `name` with step `dt`.
pub fn model_named(name: &str, dt: f64) -> PyResult<Model> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(invalid("dt", format!("must be finite and > 0, got {dt}")));
    }
    let names: Vec<&str> = ModelKind::ALL.iter().map(|m| m.name()).collect();
    ModelKind::ALL
        .into_iter()
        .find(|m| m.name() == name)
        .map(|m| m.model(dt))
        .ok_or_else(|| {
            invalid(
                "model",
                format!("unknown model {name:?}; valid: {}", names.join(", ")),
            )
        })
}

/// A Python value (dict of numbers and lists, NumPy arrays allowed) as JSON text, for the
/// serde structs of the planner and the scenario (which name unknown fields in errors).
pub fn to_json(obj: &Bound<'_, PyAny>) -> PyResult<String> {
    let py = obj.py();
    let json = py.import("json")?;
    let tolist = py
        .import("operator")?
        .getattr("methodcaller")?
        .call1(("tolist",))?;
    let kwargs = PyDict::new(py);
    kwargs.set_item("default", tolist)?;
    json.getattr("dumps")?
        .call((obj,), Some(&kwargs))?
        .extract()
}

/// Parses `obj` (a dict, or `None` for the defaults) as the serde struct `T`; errors name
/// `field` and the serde message (which names the offending key).
pub fn from_dict<T: serde::de::DeserializeOwned + Default>(
    obj: Option<&Bound<'_, PyAny>>,
    field: &str,
) -> PyResult<T> {
    match obj {
        None => Ok(T::default()),
        Some(o) if o.is_none() => Ok(T::default()),
        Some(o) => serde_json::from_str(&to_json(o)?).map_err(|e| invalid(field, e)),
    }
}

/// The game's shared parameters: `mu`, `radius` and the `[limits]`-style dict.
fn game_params(mu: f64, radius: f64, limits: Option<&Bound<'_, PyAny>>) -> PyResult<GameParams> {
    let mut g = GameParams::new(mu, radius);
    let Some(l) = limits.filter(|l| !l.is_none()) else {
        return Ok(g);
    };
    let l: LimitsConfig = serde_json::from_str(&to_json(l)?).map_err(|e| invalid("limits", e))?;
    g.control_bounds = match (l.control_min, l.control_max) {
        (Some(lo), Some(hi)) => Some((lo, hi)),
        (None, None) => None,
        _ => {
            return Err(invalid(
                "limits.control_min",
                "control_min and control_max go together",
            ));
        }
    };
    g.speed_limit = l.speed_max.filter(|_| l.game_speed_limit);
    g.min_separation = l.min_separation;
    Ok(g)
}

/// The player costs from `weights`: one dict `{q, qf, r}` for every player, or a list of
/// `n_players` such dicts. Goals start at zero (each solve sets them).
fn player_costs(
    weights: &Bound<'_, PyAny>,
    n_players: usize,
    n: usize,
    m: usize,
) -> PyResult<Vec<PlayerCost>> {
    let one = |w: &Bound<'_, PyAny>, field: &str| -> PyResult<PlayerCost> {
        let w = w
            .cast::<PyDict>()
            .map_err(|_| invalid(field, "expected a dict with keys q, qf, r"))?;
        if let Some(k) = w.keys().iter().find(|k| {
            !k.extract::<String>()
                .is_ok_and(|k| ["q", "qf", "r"].contains(&k.as_str()))
        }) {
            return Err(invalid(
                field,
                format!("unknown key {k}; expected q, qf, r"),
            ));
        }
        let get = |key: &str, len: usize| -> PyResult<Vec<f64>> {
            let f = format!("{field}.{key}");
            let v = w.get_item(key)?.ok_or_else(|| invalid(&f, "missing"))?;
            let a: Floats1<'_> = v.extract().map_err(|e| invalid(&f, e))?;
            vector(&a, &f, len)
        };
        let cost = PlayerCost {
            goal: vec![0.0; n],
            q: get("q", n)?,
            qf: get("qf", n)?,
            r: get("r", m)?,
        };
        cost.validate(n, m).map_err(|e| planner_field(field, e))?;
        Ok(cost)
    };
    if let Ok(list) = weights.cast::<PyList>() {
        if list.len() != n_players {
            return Err(invalid(
                "weights",
                format!(
                    "expected {n_players} dicts (one per player), got {}",
                    list.len()
                ),
            ));
        }
        list.iter()
            .enumerate()
            .map(|(i, w)| one(&w, &format!("weights[{i}]")))
            .collect()
    } else {
        let c = one(weights, "weights")?;
        Ok(vec![c; n_players])
    }
}

/// A local Nash game of `n_players` robots of one model over `horizon` steps, with a solver
/// workspace allocated once and reused by every [`Game::solve`].
#[pyclass(module = "localgames")]
pub struct Game {
    solver: Solver<Model>,
    costs: Vec<PlayerCost>,
    params: GameParams,
    model: &'static str,
    /// The joint initial state of the current solve.
    x0: Vec<f64>,
}

#[pymethods]
impl Game {
    /// See `localgames.pyi`.
    #[new]
    #[pyo3(signature = (model, n_players, horizon, dt, weights, mu, radius, limits=None, settings=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        model: &str,
        n_players: usize,
        horizon: usize,
        dt: f64,
        weights: &Bound<'_, PyAny>,
        mu: f64,
        radius: f64,
        limits: Option<&Bound<'_, PyAny>>,
        settings: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let dynamics = model_named(model, dt)?;
        let settings: Settings = from_dict(settings, "settings")?;
        if n_players == 0 {
            return Err(invalid("n_players", "must be >= 1"));
        }
        let (n, m) = (dynamics.state_dim(), dynamics.control_dim());
        let costs = player_costs(weights, n_players, n, m)?;
        let params = game_params(mu, radius, limits)?;
        Self::from_parts(dynamics, horizon, costs, params, settings)
    }

    /// The model's name.
    #[getter]
    fn model(&self) -> &'static str {
        self.model
    }
    /// Number of players.
    #[getter]
    fn n_players(&self) -> usize {
        self.solver.n_players()
    }
    /// Horizon `T` in steps.
    #[getter]
    fn horizon(&self) -> usize {
        self.solver.horizon()
    }
    /// Time step, seconds.
    #[getter]
    fn dt(&self) -> f64 {
        self.solver.dynamics().dt()
    }
    /// State dimension `n`.
    #[getter]
    fn state_dim(&self) -> usize {
        self.solver.dynamics().state_dim()
    }
    /// Control dimension `m`.
    #[getter]
    fn control_dim(&self) -> usize {
        self.solver.dynamics().control_dim()
    }

    /// Solves the game from the joint initial state `x0` toward `goals`, warm-started from
    /// `warm` (see `localgames.pyi`).
    #[pyo3(signature = (x0, goals, warm=None))]
    fn solve<'py>(
        &mut self,
        py: Python<'py>,
        x0: Floats<'py>,
        goals: Floats<'py>,
        warm: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, Solution>> {
        let (np, n) = (self.n_players(), self.state_dim());
        // Copied into the game's buffer and released, so that `x0` and `goals` may be views
        // of the solution that is overwritten (`sol.states[:, 1]`).
        let x = matrix(&x0, "x0", np, n)?;
        self.x0.clear();
        self.x0.extend_from_slice(&x);
        drop(x);
        drop(x0);
        self.set_goals(&goals)?;
        drop(goals);
        let sol = self.warm_solution(py, warm)?;
        {
            let mut s = sol.borrow_mut();
            let report = self.solve_into(py, &s.controls.bind(py).clone())?;
            let mut states = s.states.bind(py).readwrite();
            states
                .as_slice_mut()
                .map_err(|e| invalid("warm", e))?
                .copy_from_slice(self.solver.states());
            drop(states);
            s.set_report(&report);
        }
        Ok(sol)
    }

    /// One step of the model's dynamics for one robot: `f(x, u)`.
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: Floats1<'py>,
        u: Floats1<'py>,
    ) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
        let d = self.solver.dynamics();
        let x = vector(&x, "x", d.state_dim())?;
        let u = vector(&u, "u", d.control_dim())?;
        let mut next = vec![0.0; x.len()];
        d.step(&x, &u, &mut next);
        Ok(numpy::PyArray1::from_vec(py, next))
    }

    fn __repr__(&self) -> String {
        format!(
            "Game(model={:?}, n_players={}, horizon={}, dt={})",
            self.model,
            self.n_players(),
            self.horizon(),
            self.dt()
        )
    }
}

impl Game {
    /// A game of `costs.len()` players (also `Scenario.game`, with the agent's parameters).
    pub fn from_parts(
        dynamics: Model,
        horizon: usize,
        costs: Vec<PlayerCost>,
        params: GameParams,
        settings: Settings,
    ) -> PyResult<Self> {
        if horizon == 0 {
            return Err(invalid("horizon", "must be >= 1"));
        }
        let (dynamics_n, m) = (dynamics.state_dim(), dynamics.control_dim());
        params.validate(m).map_err(|e| planner_field("", e))?;
        let model = match &dynamics {
            Model::DoubleIntegrator(_) => ModelKind::DoubleIntegrator.name(),
            Model::Quadrotor(_) => ModelKind::Quadrotor.name(),
            Model::Unicycle(_) => ModelKind::Unicycle.name(),
        };
        let solver = Solver::new(dynamics, costs.len(), horizon, settings)
            .map_err(|e| planner_field("", e))?;
        Ok(Self {
            x0: Vec::with_capacity(costs.len() * dynamics_n),
            solver,
            costs,
            params,
            model,
        })
    }

    /// Writes the goals (`(n_players, n)` states, or `(n_players, pos_dim)` positions at
    /// rest) into the player costs.
    fn set_goals(&mut self, goals: &Floats<'_>) -> PyResult<()> {
        let d = self.solver.dynamics();
        let (np, n, pd) = (self.n_players(), d.state_dim(), d.pos_dim());
        let width = match goals.shape() {
            [r, c] if *r == np && (*c == n || *c == pd) => *c,
            _ => n,
        };
        let g = matrix(goals, "goals", np, width)?;
        for (i, cost) in self.costs.iter_mut().enumerate() {
            cost.goal[..width].copy_from_slice(&g[i * width..(i + 1) * width]);
            cost.goal[width..].fill(0.0);
        }
        Ok(())
    }

    /// The solution to update: `warm` itself (a `Solution`), a new one holding a copy of the
    /// controls `warm` (an array), or a new one at zero controls.
    fn warm_solution<'py>(
        &self,
        py: Python<'py>,
        warm: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, Solution>> {
        let (np, t, n, m) = (
            self.n_players(),
            self.horizon(),
            self.state_dim(),
            self.control_dim(),
        );
        if let Some(w) = warm.filter(|w| !w.is_none()) {
            if let Ok(sol) = w.cast::<Solution>() {
                let s = sol.borrow();
                let (cs, ss) = (s.controls.bind(py).shape(), s.states.bind(py).shape());
                if cs != [np, t, m] || ss != [np, t + 1, n] {
                    return Err(invalid(
                        "warm",
                        format!("a solution of shape {cs:?}, this game's is [{np}, {t}, {m}]"),
                    ));
                }
                return Ok(sol.clone());
            }
            let a: Floats<'py> = w.extract().map_err(|e| invalid("warm", e))?;
            let u = shaped(&a, "warm", &[np, t, m])?;
            let sol = Solution::zeros(py, np, t, n, m)?;
            sol.borrow()
                .controls
                .bind(py)
                .readwrite()
                .as_slice_mut()
                .map_err(|e| invalid("warm", e))?
                .copy_from_slice(&u);
            return Ok(sol);
        }
        Solution::zeros(py, np, t, n, m)
    }

    /// Solves in place into the controls array `controls`, without the GIL.
    fn solve_into(
        &mut self,
        py: Python<'_>,
        controls: &Bound<'_, PyArray3<f64>>,
    ) -> PyResult<SolveReport> {
        let mut rw = controls.try_readwrite().map_err(|e| invalid("warm", e))?;
        let u = rw.as_slice_mut().map_err(|e| invalid("warm", e))?;
        let (solver, costs, params) = (&mut self.solver, &self.costs, &self.params);
        let problem = Problem {
            x0: &self.x0,
            costs,
            params,
            fixed: None,
        };
        py.detach(|| solver.solve(&problem, u))
            .map_err(|e| planner_field("", e))
    }
}

/// The result of [`Game::solve`]: trajectories as NumPy arrays and the solver's report.
#[pyclass(module = "localgames")]
pub struct Solution {
    /// States `(n_players, T + 1, n)`, `states[:, 0]` the initial state.
    #[pyo3(get)]
    states: Py<PyArray3<f64>>,
    /// Controls `(n_players, T, m)`.
    #[pyo3(get)]
    controls: Py<PyArray3<f64>>,
    /// Solver status name (`converged`, `max_iterations`, ...).
    #[pyo3(get)]
    status: &'static str,
    /// Newton iterations.
    #[pyo3(get)]
    iterations: usize,
    /// Infinity norm of the first-order conditions at the returned point.
    #[pyo3(get)]
    residual: f64,
    /// The same norm at the warm start.
    #[pyo3(get)]
    initial_residual: f64,
    /// Whether the point is a certified local Nash equilibrium (status `converged`).
    #[pyo3(get)]
    certified: bool,
    /// Wall-clock time of the solve, seconds.
    #[pyo3(get)]
    elapsed: f64,
}

impl Solution {
    fn zeros(
        py: Python<'_>,
        np: usize,
        t: usize,
        n: usize,
        m: usize,
    ) -> PyResult<Bound<'_, Solution>> {
        Bound::new(
            py,
            Solution {
                states: PyArray3::zeros(py, [np, t + 1, n], false).unbind(),
                controls: PyArray3::zeros(py, [np, t, m], false).unbind(),
                status: "unsolved",
                iterations: 0,
                residual: f64::NAN,
                initial_residual: f64::NAN,
                certified: false,
                elapsed: 0.0,
            },
        )
    }

    fn set_report(&mut self, r: &SolveReport) {
        self.status = r.status.name();
        self.iterations = r.iterations;
        self.residual = r.residual;
        self.initial_residual = r.initial_residual;
        self.certified = r.status.is_converged();
        self.elapsed = r.elapsed.as_secs_f64();
    }
}

#[pymethods]
impl Solution {
    /// Shifts the controls one step in place (`u_k <- u_{k+1}`, the last step repeated): the
    /// receding horizon's warm start for the next tick.
    fn shift(&self, py: Python<'_>) -> PyResult<()> {
        let c = self.controls.bind(py);
        let [np, t, m] =
            <[usize; 3]>::try_from(c.shape()).map_err(|_| invalid("controls", "not 3-D"))?;
        let mut rw = c.try_readwrite().map_err(|e| invalid("controls", e))?;
        let u = rw.as_slice_mut().map_err(|e| invalid("controls", e))?;
        shift_controls(u, np, t, m);
        Ok(())
    }

    fn __repr__(&self) -> String {
        format!(
            "Solution(status={:?}, iterations={}, residual={:.3e}, certified={})",
            self.status,
            self.iterations,
            self.residual,
            if self.certified { "True" } else { "False" }
        )
    }
}
