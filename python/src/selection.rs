//! `select` and `scores`: `planner::selection` on a snapshot of all robots, with the agent's
//! candidate rule (every other robot within the communication radius).

use std::borrow::Cow;

use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use planner::selection::{Observation, Ranked, score};
use planner::{Dynamics, Method, Model, SelectionParams};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{Floats, matrix};
use crate::errors::{invalid, planner_field};
use crate::game::model_named;
use crate::scenario::Scenario;

/// The parameters of a selection: explicit arguments first, then the scenario's, then the
/// defaults of the shipped scenarios.
struct Setup {
    method: Method,
    model: Model,
    params: SelectionParams,
    comm_radius: Option<f64>,
}

/// Optional overrides of the scenario's (or the default) selection parameters.
#[derive(Default)]
struct Knobs {
    model: Option<String>,
    dt: Option<f64>,
    mu: Option<f64>,
    radius: Option<f64>,
    kappa: Option<f64>,
    comm_radius: Option<f64>,
}

impl Setup {
    fn new(method: &str, k: Knobs, sc: Option<&Scenario>) -> PyResult<Self> {
        let method: Method = method.parse().map_err(|e| invalid("method", e))?;
        let s = sc.map(|s| &s.inner);
        let dt = k.dt.or(s.map(|s| s.dynamics.dt)).unwrap_or(0.1);
        let model = match (&k.model, s) {
            (Some(name), _) => model_named(name, dt)?,
            (None, Some(s)) => s.dynamics.model.model(dt),
            (None, None) => model_named("double_integrator", dt)?,
        };
        let params = SelectionParams {
            mu: k.mu.or(s.map(|s| s.cost.mu)).unwrap_or(1000.0),
            radius: k.radius.or(s.map(|s| s.cost.radius)).unwrap_or(0.6),
            kappa: k.kappa.or(s.map(|s| s.planning.kappa)).unwrap_or(5.0),
        };
        params.validate().map_err(|e| planner_field("", e))?;
        let comm_radius = k.comm_radius.or(s.and_then(|s| s.planning.comm_radius));
        if let Some(r) = comm_radius.filter(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(invalid(
                "comm_radius",
                format!("must be finite and > 0, got {r}"),
            ));
        }
        Ok(Self {
            method,
            model,
            params,
            comm_radius,
        })
    }
}

/// The robots' snapshot: states, last controls and previous states, all `N` robots.
struct Snapshot<'a> {
    n_robots: usize,
    n: usize,
    m: usize,
    ego: usize,
    states: Cow<'a, [f64]>,
    controls: Cow<'a, [f64]>,
    prev: Option<Cow<'a, [f64]>>,
}

impl<'a> Snapshot<'a> {
    fn new(
        model: &Model,
        states: &'a Floats<'_>,
        ego: usize,
        controls: Option<&'a Floats<'_>>,
        prev: Option<&'a Floats<'_>>,
    ) -> PyResult<Self> {
        let (n, m) = (model.state_dim(), model.control_dim());
        let n_robots = match states.shape() {
            [r, _] => *r,
            [len] => len / n.max(1),
            _ => 0,
        };
        let states = matrix(states, "states", n_robots, n)?;
        if ego >= n_robots {
            return Err(invalid(
                "ego",
                format!("robot {ego} of {n_robots} (ids are 0..{n_robots})"),
            ));
        }
        let controls = match controls {
            Some(c) => matrix(c, "controls", n_robots, m)?,
            None => Cow::Owned(vec![0.0; n_robots * m]),
        };
        let prev = prev
            .map(|p| matrix(p, "prev_states", n_robots, n))
            .transpose()?;
        Ok(Self {
            n_robots,
            n,
            m,
            ego,
            states,
            controls,
            prev,
        })
    }

    fn obs(&self, j: usize) -> Observation<'_> {
        let (n, m) = (self.n, self.m);
        Observation {
            id: j as u32,
            state: &self.states[j * n..(j + 1) * n],
            prev_state: self.prev.as_ref().map(|p| &p[j * n..(j + 1) * n]),
            control: &self.controls[j * m..(j + 1) * m],
        }
    }

    /// The candidates of the agent's rule: every other robot within `comm_radius`.
    fn candidates(&self, pd: usize, comm_radius: Option<f64>) -> Vec<usize> {
        let n = self.n;
        let me = &self.states[self.ego * n..self.ego * n + pd];
        (0..self.n_robots)
            .filter(|&j| j != self.ego)
            .filter(|&j| {
                comm_radius.is_none_or(|r| {
                    let o = &self.states[j * n..j * n + pd];
                    let d2: f64 = me.iter().zip(o).map(|(a, b)| (a - b).powi(2)).sum();
                    d2.sqrt() <= r
                })
            })
            .collect()
    }
}

/// The setup and the snapshot of a call: `method`, the arrays, and the keyword `options`
/// (`scenario`, `model`, `dt`, `mu`, `radius`, `kappa`, `comm_radius`).
fn prepare<'a>(
    method: &str,
    states: &'a Floats<'_>,
    ego: usize,
    controls: &'a Option<Floats<'_>>,
    prev_states: &'a Option<Floats<'_>>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<(Setup, Snapshot<'a>)> {
    let mut k = Knobs::default();
    let mut sc: Option<PyRef<'_, Scenario>> = None;
    for (key, v) in options.into_iter().flat_map(|o| o.iter()) {
        let key: String = key.extract()?;
        let num = |v: &Bound<'_, PyAny>| -> PyResult<Option<f64>> {
            v.extract().map_err(|e| invalid(&key, e))
        };
        match key.as_str() {
            "scenario" if v.is_none() => sc = None,
            "scenario" => sc = Some(v.extract().map_err(|e| invalid(&key, e))?),
            "model" => k.model = v.extract().map_err(|e| invalid(&key, e))?,
            "dt" => k.dt = num(&v)?,
            "mu" => k.mu = num(&v)?,
            "radius" => k.radius = num(&v)?,
            "kappa" => k.kappa = num(&v)?,
            "comm_radius" => k.comm_radius = num(&v)?,
            _ => {
                return Err(PyTypeError::new_err(format!(
                    "unexpected keyword argument '{key}'"
                )));
            }
        }
    }
    let setup = Setup::new(method, k, sc.as_deref())?;
    let snap = Snapshot::new(
        &setup.model,
        states,
        ego,
        controls.as_ref(),
        prev_states.as_ref(),
    )?;
    Ok((setup, snap))
}

/// The `p` most significant robots for `ego`: `(ids, scores, candidates)`.
#[pyfunction]
#[pyo3(signature = (method, states, ego, p, *, controls=None, prev_states=None, **options))]
#[allow(clippy::too_many_arguments)]
#[allow(clippy::type_complexity)]
pub fn select<'py>(
    py: Python<'py>,
    method: &str,
    states: Floats<'py>,
    ego: usize,
    p: usize,
    controls: Option<Floats<'py>>,
    prev_states: Option<Floats<'py>>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyArray1<u32>>, Bound<'py, PyArray1<f64>>, usize)> {
    let (setup, snap) = prepare(method, &states, ego, &controls, &prev_states, options)?;
    if p == 0 && setup.method != Method::FullGame {
        return Err(invalid("p", "must be >= 1"));
    }
    let cands = snap.candidates(setup.model.pos_dim(), setup.comm_radius);
    let others: Vec<Observation<'_>> = cands.iter().map(|&j| snap.obs(j)).collect();
    let keep = if setup.method == Method::FullGame {
        others.len()
    } else {
        p.min(others.len())
    };
    let mut ranked: Vec<Ranked> = Vec::new();
    if keep > 0 {
        planner::selection::select(
            setup.method,
            &setup.model,
            &setup.params,
            &snap.obs(ego),
            &others,
            keep,
            &mut ranked,
        )
        .map_err(|e| planner_field("", e))?;
    }
    ranked.truncate(keep);
    let ids: Vec<u32> = ranked.iter().map(|r| r.id).collect();
    let scores: Vec<f64> = ranked.iter().map(|r| r.score).collect();
    Ok((
        PyArray1::from_vec(py, ids),
        PyArray1::from_vec(py, scores),
        others.len(),
    ))
}

/// Every robot's score for `ego` (NaN for the ego and robots outside `comm_radius`).
#[pyfunction]
#[pyo3(signature = (method, states, ego, *, controls=None, prev_states=None, **options))]
pub fn scores<'py>(
    py: Python<'py>,
    method: &str,
    states: Floats<'py>,
    ego: usize,
    controls: Option<Floats<'py>>,
    prev_states: Option<Floats<'py>>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (setup, snap) = prepare(method, &states, ego, &controls, &prev_states, options)?;
    let out = PyArray1::from_vec(py, vec![f64::NAN; snap.n_robots]);
    {
        let mut rw = out.readwrite();
        let v = rw.as_slice_mut().map_err(|e| invalid("scores", e))?;
        let me = snap.obs(ego);
        for j in snap.candidates(setup.model.pos_dim(), setup.comm_radius) {
            v[j] = score(setup.method, &setup.model, &setup.params, &me, &snap.obs(j))
                .map_err(|e| planner_field("", e))?;
        }
    }
    Ok(out)
}
