//! Solver benchmark: warm-started receding-horizon solves and cold solves for games of
//! 2, 3, 5 and 9 double-integrator players and 2, 3, 5 quadrotor players (T = 20, dt = 0.1).
//!
//! Run with `cargo bench -p planner --bench solve`. Robots start on a circle and swap to the
//! antipodal point, so every game is coupled through the collision term. Weights are those of
//! the shipped scenarios (`scenarios/grid5x5.toml`, `scenarios/grid3x3x3.toml`): `mu = 1000`,
//! `R = 0.6`. Quadrotor games are run with each [`Curvature`] mode side by side. The warm-started case
//! is the agent's hot path: apply the first control, shift the plan by one step, re-solve.
//! The true motion is disturbed every tick (deterministic pseudo-random, 2 cm / 5 cm/s), as
//! in the real system, where each robot's local game and the true motion differ from what the
//! last joint plan predicted; without it a warm start would already be the equilibrium.
//! Prints median, p99 and max per size, with iteration counts and the share of converged solves.

use planner::solver::{Problem, shift_controls};
use planner::{
    Curvature, DoubleIntegrator, Dynamics, GameParams, PlayerCost, Quadrotor, Settings,
    SolveStatus, Solver,
};
use std::time::Duration;

const T: usize = 20;
const DT: f64 = 0.1;

fn costs_for(n: usize, pd: usize, goals: &[[f64; 3]]) -> Vec<PlayerCost> {
    goals
        .iter()
        .map(|g| {
            let mut goal = vec![0.0; n];
            goal[..pd].copy_from_slice(&g[..pd]);
            let mut q = vec![0.1; n];
            q[..pd].fill(1.0);
            let mut qf = vec![1.0; n];
            qf[..pd].fill(10.0);
            let m = if n == 4 { 2 } else { 4 };
            PlayerCost {
                goal,
                q,
                qf,
                r: vec![0.1; m],
            }
        })
        .collect()
}

fn circle(np: usize, radius: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut starts = Vec::new();
    let mut goals = Vec::new();
    for i in 0..np {
        let a = 2.0 * std::f64::consts::PI * i as f64 / np as f64 + 0.1;
        starts.push([radius * a.cos(), radius * a.sin(), 1.0]);
        goals.push([-radius * a.cos(), -radius * a.sin(), 1.0]);
    }
    (starts, goals)
}

struct Stats {
    median: Duration,
    p99: Duration,
    max: Duration,
    iters_median: usize,
    converged: f64,
}

fn stats(mut samples: Vec<(Duration, usize, bool)>) -> Stats {
    let conv = samples.iter().filter(|s| s.2).count() as f64 / samples.len() as f64;
    let mut it: Vec<usize> = samples.iter().map(|s| s.1).collect();
    it.sort_unstable();
    samples.sort_by_key(|s| s.0);
    let q = |p: f64| samples[((samples.len() - 1) as f64 * p).round() as usize].0;
    Stats {
        median: q(0.5),
        p99: q(0.99),
        max: q(1.0),
        iters_median: it[it.len() / 2],
        converged: conv,
    }
}

fn bench<D: Dynamics + Clone>(
    label: &str,
    dynamics: D,
    np: usize,
    ticks: usize,
    cold_reps: usize,
    settings: Settings,
) {
    let n = dynamics.state_dim();
    let m = dynamics.control_dim();
    let pd = dynamics.pos_dim();
    let (starts, goals) = circle(np, 1.5);
    let costs = costs_for(n, pd, &goals);
    let params = GameParams::new(1000.0, 0.6);
    let mut x0 = vec![0.0; np * n];
    for i in 0..np {
        x0[i * n..i * n + pd].copy_from_slice(&starts[i][..pd]);
    }
    let mut solver = Solver::new(dynamics.clone(), np, T, settings).expect("valid solver");
    let mut u = vec![0.0; np * T * m];

    // Cold: zero controls from the initial configuration.
    let mut cold = Vec::new();
    for _ in 0..cold_reps {
        u.fill(0.0);
        let p = Problem {
            x0: &x0,
            costs: &costs,
            params: &params,
            fixed: None,
        };
        let r = solver.solve(&p, &mut u).expect("valid problem");
        cold.push((r.elapsed, r.iterations, r.status == SolveStatus::Converged));
    }
    // Warm: receding horizon with every robot applying the first control of the joint plan.
    u.fill(0.0);
    let mut x = x0.clone();
    let mut next = vec![0.0; n];
    let mut warm = Vec::new();
    let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
    for _ in 0..ticks {
        let p = Problem {
            x0: &x,
            costs: &costs,
            params: &params,
            fixed: None,
        };
        let r = solver.solve(&p, &mut u).expect("valid problem");
        warm.push((r.elapsed, r.iterations, r.status == SolveStatus::Converged));
        for i in 0..np {
            dynamics.step(
                &x[i * n..(i + 1) * n],
                &u[i * T * m..i * T * m + m],
                &mut next,
            );
            x[i * n..(i + 1) * n].copy_from_slice(&next);
            let vel = if n == 4 { 2 } else { 6 };
            for d in 0..pd {
                x[i * n + d] += 0.02 * noise(&mut seed);
                x[i * n + vel + d] += 0.05 * noise(&mut seed);
            }
        }
        shift_controls(&mut u, np, T, m);
    }
    // The first warm tick is a cold solve; leave it out.
    let w = stats(warm.split_off(1));
    let c = stats(cold);
    println!(
        "{label:<18} N={np}  warm: median {:>9.3?} p99 {:>9.3?} max {:>9.3?} iters {:>2} conv {:>5.1}%  | cold: median {:>9.3?} p99 {:>9.3?} iters {:>2} conv {:>5.1}%",
        w.median,
        w.p99,
        w.max,
        w.iters_median,
        100.0 * w.converged,
        c.median,
        c.p99,
        c.iters_median,
        100.0 * c.converged
    );
}

/// Uniform in [-1, 1) from a 64-bit LCG (deterministic, no dependency).
fn noise(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

fn main() {
    // `cargo test --benches` passes `--bench`-less args; keep the run short there.
    let quick = std::env::args().any(|a| a == "--quick") || std::env::var("LG_BENCH_QUICK").is_ok();
    let (ticks, reps) = if quick { (10, 3) } else { (200, 30) };
    println!(
        "planner solve benchmark: T = {T}, dt = {DT}, {ticks} warm ticks, {reps} cold solves per size"
    );
    for np in [2, 3, 5, 9] {
        let s = Settings::default();
        bench(
            "double-integrator",
            DoubleIntegrator::new(DT),
            np,
            ticks,
            reps,
            s,
        );
    }
    for np in [2, 3, 5] {
        for (name, c) in [
            ("quad/never", Curvature::Never),
            ("quad/adaptive", Curvature::Adaptive),
            ("quad/always", Curvature::Always),
        ] {
            let settings = Settings {
                dynamics_curvature: c,
                ..Settings::default()
            };
            bench(name, Quadrotor::new(DT), np, ticks, reps, settings);
        }
    }
}
