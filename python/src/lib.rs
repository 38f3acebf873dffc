//! # localgames-python — localgames from Python
//!
//! The Python module `localgames` (PyO3, one abi3 wheel for every Python >= 3.9, built by
//! maturin: `pip install ./python`). It calls the workspace's crates in process and changes
//! none of them:
//!
//! - [`game`]: `Game`, the local Nash game of `planner::Solver` with its workspace allocated
//!   once, and `Solution`; a solution passed back as the warm start is solved in place
//!   (the agent's receding-horizon loop).
//! - [`selection`]: `select` and `scores`, `planner::selection` with the agent's candidate
//!   rule.
//! - [`scenario`]: `Scenario`, a validated scenario file (`scenario::Scenario`).
//! - [`run`]: `run`, which runs the real processes (the `coordinator` binary as a child
//!   process), and `Run`, a run directory read through `runlog::RunLog`; [`table`] is its
//!   `to_pandas` (the columns of `coordinator export`).
//! - [`errors`]: invalid input is a `ValueError` naming the field, a failed run a
//!   `RunError` with the coordinator's message.
//!
//! NumPy arrays come in without a copy when they are C-contiguous `float64` ([`convert`]),
//! and go out as arrays owned by Python. The stubs are `localgames.pyi` beside this crate's
//! manifest; the tests are `python/tests/` (pytest, run by `.ci/run`).

use pyo3::prelude::*;

pub mod convert;
pub mod errors;
pub mod game;
pub mod run;
pub mod scenario;
pub mod selection;
pub mod table;

/// The module `localgames`.
#[pymodule]
fn localgames(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<game::Game>()?;
    m.add_class::<game::Solution>()?;
    m.add_class::<scenario::Scenario>()?;
    m.add_class::<run::Run>()?;
    m.add_function(wrap_pyfunction!(selection::select, m)?)?;
    m.add_function(wrap_pyfunction!(selection::scores, m)?)?;
    m.add_function(wrap_pyfunction!(run::run, m)?)?;
    m.add("RunError", m.py().get_type::<errors::RunError>())?;
    m.add("METHODS", planner::Method::ALL.map(|x| x.name()).to_vec())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
