//! `Run.to_pandas`: the records of `coordinator export` (`runlog::RunLog::trajectory`: one
//! per tick and robot, then one per robot with its final state, status `end`; the same
//! columns in the same order, goals last) as a `pandas.DataFrame`, built column by column
//! from NumPy arrays.

use numpy::PyArray1;
use planner::{Dynamics, RobotModel};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use runlog::{RunLog, TrajectoryRow};

use crate::errors::scenario as scenario_err;

/// The export's columns of `log`, as a DataFrame.
pub fn data_frame<'py>(py: Python<'py>, log: &RunLog) -> PyResult<Bound<'py, PyAny>> {
    let sc = log.header.scenario().map_err(scenario_err)?;
    let model = sc.dynamics.model.model(log.header.dt);
    let rows: Vec<TrajectoryRow<'_>> = log.trajectory().collect();
    let f64s = |f: &dyn Fn(&TrajectoryRow<'_>) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    let cols = PyDict::new(py);
    let mut order: Vec<&str> = vec!["tick", "time", "robot"];
    let ticks: Vec<u64> = rows.iter().map(|r| r.tick).collect();
    cols.set_item("tick", PyArray1::from_vec(py, ticks))?;
    let time = f64s(&|r| r.tick as f64 * log.header.dt);
    cols.set_item("time", PyArray1::from_vec(py, time))?;
    let ids: Vec<u64> = rows.iter().map(|r| r.robot as u64).collect();
    cols.set_item("robot", PyArray1::from_vec(py, ids))?;
    for (c, name) in model.state_names().iter().enumerate() {
        cols.set_item(*name, PyArray1::from_vec(py, f64s(&|r| r.state[c])))?;
        order.push(name);
    }
    for (c, name) in model.control_names().iter().enumerate() {
        let v = f64s(&|r| r.control.map_or(f64::NAN, |u| u[c]));
        cols.set_item(*name, PyArray1::from_vec(py, v))?;
        order.push(name);
    }
    let status: Vec<&str> = rows.iter().map(TrajectoryRow::status_name).collect();
    let iterations: Vec<u32> = rows.iter().map(|r| r.agent.iterations).collect();
    let selected: Vec<Vec<u32>> = rows.iter().map(|r| r.agent.selected.clone()).collect();
    let filter: Vec<&str> = rows.iter().map(|r| r.agent.filter.name()).collect();
    let clipped: Vec<bool> = rows.iter().map(|r| r.agent.clipped).collect();
    cols.set_item("status", status)?;
    cols.set_item("iterations", PyArray1::from_vec(py, iterations))?;
    let residual = f64s(&|r| r.agent.residual);
    cols.set_item("residual", PyArray1::from_vec(py, residual))?;
    cols.set_item("selected", selected)?;
    cols.set_item("filter", filter)?;
    let change = f64s(&|r| r.agent.filter.change());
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
    // The goal position (the export's goal_x, goal_y[, goal_z]).
    let goals: Vec<Vec<f64>> = (0..log.header.n_robots).map(|i| sc.goal_state(i)).collect();
    for (c, name) in ["goal_x", "goal_y", "goal_z"]
        .iter()
        .take(model.pos_dim())
        .enumerate()
    {
        let v = f64s(&|r| goals[r.robot][c]);
        cols.set_item(*name, PyArray1::from_vec(py, v))?;
        order.push(name);
    }
    let kwargs = PyDict::new(py);
    kwargs.set_item("columns", order)?;
    py.import("pandas")?
        .getattr("DataFrame")?
        .call((cols,), Some(&kwargs))
}
