//! Player selection (Sec. IV): rank the other robots by interaction significance and keep
//! the `p` most significant. TO BE IMPLEMENTED (helper): bodies marked todo.

use crate::dynamics::Dynamics;
use crate::error::PlannerError;

/// A player-selection scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Method {
    /// Euclidean nearest neighbours.
    NearestNeighbor,
    /// Cost evolution `f_CE` (eq. `costevo`).
    CostEvolution,
    /// Jacobian norm of the collision-cost proxy (eq. `colcos`).
    Jacobian,
    /// Hessian Frobenius norm of the collision-cost proxy.
    Hessian,
    /// Barrier function `f_BF = hdot + kappa h`.
    BarrierFunction,
    /// Control barrier function `f_CBF = hddot + 2 kappa hdot + kappa^2 h`.
    ControlBarrierFunction,
    /// Everyone: the full game.
    FullGame,
}

/// Parameters of the ranking schemes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectionParams {
    /// Collision weight `mu` of eqs. `colcos`/`costevo`.
    pub mu: f64,
    /// Repulsion radius `R` (in `h = ||dp||^2 - R^2`).
    pub radius: f64,
    /// Class-K gain `kappa` of BF/CBF (paper: 5).
    pub kappa: f64,
}

/// What the ego knows about one robot (itself or another).
#[derive(Debug, Clone, Copy)]
pub struct Observation<'a> {
    /// Robot id.
    pub id: u32,
    /// Latest state (length `n`).
    pub state: &'a [f64],
    /// State one step earlier, if known (cost evolution needs it).
    pub prev_state: Option<&'a [f64]>,
    /// Last applied control (length `m`).
    pub control: &'a [f64],
}

/// One ranked robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ranked {
    /// Robot id.
    pub id: u32,
    /// The scheme's score for it.
    pub score: f64,
}

/// Ranks `others` for `ego` with `method` and writes the `p` most significant into `out`
/// (cleared first), most significant first. `FullGame` returns all of them.
pub fn select<D: Dynamics>(
    _method: Method,
    _dynamics: &D,
    _params: &SelectionParams,
    _ego: &Observation<'_>,
    _others: &[Observation<'_>],
    _p: usize,
    _out: &mut Vec<Ranked>,
) -> Result<(), PlannerError> {
    todo!()
}
