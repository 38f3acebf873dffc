//! `Run.to_pandas`: the records of `coordinator export` (one per tick and robot, the same
//! columns in the same order) as a `pandas.DataFrame`, built column by column from NumPy
//! arrays.

use numpy::PyArray1;
use planner::RobotModel;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use runlog::RunLog;

use crate::errors::scenario as scenario_err;

/// The export's columns of `log`, as a DataFrame.
pub fn data_frame<'py>(py: Python<'py>, log: &RunLog) -> PyResult<Bound<'py, PyAny>> {
    let sc = log.header.scenario().map_err(scenario_err)?;
    let model = sc.dynamics.model.model(log.header.dt);
    let (n, m, robots) = (
        log.header.state_dim,
        log.header.control_dim,
        log.header.n_robots,
    );
    let rows = log.ticks.len() * robots;
    let per_row = |f: &dyn Fn(&runlog::TickRecord, usize) -> f64| -> Vec<f64> {
        let mut v = Vec::with_capacity(rows);
        for t in &log.ticks {
            v.extend((0..robots).map(|r| f(t, r)));
        }
        v
    };
    let agents = || log.ticks.iter().flat_map(|t| t.agents.iter());
    let cols = PyDict::new(py);
    let mut order: Vec<&str> = vec!["tick", "time", "robot"];
    let ticks: Vec<u64> = log
        .ticks
        .iter()
        .flat_map(|t| std::iter::repeat_n(t.tick, robots))
        .collect();
    cols.set_item("tick", PyArray1::from_vec(py, ticks))?;
    cols.set_item(
        "time",
        PyArray1::from_vec(py, per_row(&|t, _| t.tick as f64 * log.header.dt)),
    )?;
    let ids: Vec<u64> = (0..rows).map(|i| (i % robots.max(1)) as u64).collect();
    cols.set_item("robot", PyArray1::from_vec(py, ids))?;
    for (c, name) in model.state_names().iter().enumerate() {
        cols.set_item(
            *name,
            PyArray1::from_vec(py, per_row(&|t, r| t.states[r * n + c])),
        )?;
        order.push(name);
    }
    for (c, name) in model.control_names().iter().enumerate() {
        cols.set_item(
            *name,
            PyArray1::from_vec(py, per_row(&|t, r| t.controls[r * m + c])),
        )?;
        order.push(name);
    }
    let status: Vec<&str> = agents().map(|a| a.status.name()).collect();
    let iterations: Vec<u32> = agents().map(|a| a.iterations).collect();
    let residual: Vec<f64> = agents().map(|a| a.residual).collect();
    let selected: Vec<Vec<u32>> = agents().map(|a| a.selected.clone()).collect();
    let filter: Vec<&str> = agents().map(|a| a.filter.name()).collect();
    let change: Vec<f64> = agents().map(|a| a.filter.change()).collect();
    let clipped: Vec<bool> = agents().map(|a| a.clipped).collect();
    cols.set_item("status", status)?;
    cols.set_item("iterations", PyArray1::from_vec(py, iterations))?;
    cols.set_item("residual", PyArray1::from_vec(py, residual))?;
    cols.set_item("selected", selected)?;
    cols.set_item("filter", filter)?;
    cols.set_item("filter_change", PyArray1::from_vec(py, change))?;
    cols.set_item("clipped", PyArray1::from_vec(py, clipped))?;
    order.extend([
        "status",
        "iterations",
        "residual",
        "selected",
        "filter",
        "filter_change",
        "clipped",
    ]);
    let kwargs = PyDict::new(py);
    kwargs.set_item("columns", order)?;
    py.import("pandas")?
        .getattr("DataFrame")?
        .call((cols,), Some(&kwargs))
}
