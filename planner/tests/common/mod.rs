//! Helpers shared by the planner's test binaries (and the solve benchmark).

use planner::solver::Problem;
use planner::{FilterOutcome, GameParams, PlannerError, PlayerCost, SafetyFilter};

/// A small deterministic generator in [-1, 1].
#[allow(dead_code)] // each test binary compiles this module; only the filter tests use it
pub struct Lcg(pub u64);
#[allow(dead_code)] // as for the struct: only the filter tests use it
impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// The two promises of a closed-loop filter run: the filter acted (more than 20 changed
/// controls) and every pair kept the guaranteed clearance.
#[allow(dead_code)] // each test binary compiles this module; the planar filter's does not use it
pub fn assert_acted_and_safe(seed: u64, modified: usize, min: f64, clearance: f64) {
    assert!(
        modified > 20,
        "seed {seed}: the filter should act ({modified})"
    );
    assert!(
        min >= clearance,
        "seed {seed}: min {min} < clearance {clearance}"
    );
}

/// The game in which every player optimizes (no player's controls held fixed).
#[allow(dead_code)] // each test binary compiles this module; the filter tests do not use it
pub fn problem<'a>(x0: &'a [f64], costs: &'a [PlayerCost], params: &'a GameParams) -> Problem<'a> {
    Problem {
        x0,
        costs,
        params,
        fixed: None,
    }
}

/// Filters robot `i`'s desired control `want` into `out` at tick `tick`, which the filter must
/// find feasible; 1 if it changed the control, else 0 (a count of changed controls).
#[allow(dead_code)] // each test binary compiles this module; only the filter tests use it
pub fn feasible(
    filter: &mut SafetyFilter,
    i: usize,
    tick: usize,
    states: &[f64],
    inert: &[bool],
    want: &[f64],
    out: &mut [f64],
) -> Result<usize, PlannerError> {
    let r = filter.filter(i, states, inert, want, out)?;
    assert_ne!(
        r.outcome,
        FilterOutcome::Infeasible,
        "tick {tick} robot {i}"
    );
    Ok(usize::from(r.outcome != FilterOutcome::Unchanged))
}

/// The quadrotor state weights `(q, qf)` of `scenarios/grid3x3x3.toml`: q = 1 on positions,
/// .1 on angles and velocities, .01 on rates; qf = 5 / 1 / .1.
#[allow(dead_code)] // each binary compiles this module; only certificate and the bench use it
pub fn grid3x3x3_weights() -> (Vec<f64>, Vec<f64>) {
    let mut q = vec![0.1; 12];
    q[..3].fill(1.0);
    q[9..].fill(0.01);
    let mut qf = vec![1.0; 12];
    qf[..3].fill(5.0);
    qf[9..].fill(0.1);
    (q, qf)
}

/// A double-integrator cost toward `goal` (at rest): q = 1 on positions and .1 on
/// velocities, terminal qf = `qf` on positions and 1 on velocities, r = `r` per axis.
#[allow(dead_code)] // each test binary compiles this module; only solver and certificate use it
pub fn di_cost(goal: [f64; 2], qf: f64, r: f64) -> PlayerCost {
    PlayerCost {
        goal: vec![goal[0], goal[1], 0.0, 0.0],
        q: vec![1.0, 1.0, 0.1, 0.1],
        qf: vec![qf, qf, 1.0, 1.0],
        r: vec![r, r],
    }
}
