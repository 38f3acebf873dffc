//! Solver benchmark: warm-started receding-horizon solves, cold solves, exactly symmetric
//! head-on games and jittered cold quadrotor swaps (T = 20, dt = 0.1).
//!
//! Run with `cargo bench -p planner --bench solve` (add `-- --quick` for a short run, and
//! `di`, `quad`, `headon` or `cold` to run only those groups, `n=3` or `n=2,5` for only those
//! game sizes). Robots start on a circle
//! (radius 1.5 m) and swap to the antipodal point, so every game is coupled through the
//! collision term.
//!
//! Two weight sets, labelled in every line:
//! - `scenario`: the weights of the shipped scenarios, `scenarios/grid5x5.toml` for the double
//!   integrator (q = [1 1 .1 .1], qf = [5 5 1 1], r = .5) and `scenarios/grid3x3x3.toml` for
//!   the quadrotor (q = 1 on positions, .1 on angles and velocities, .01 on rates; qf = 5 / 1 /
//!   .1; r = 8 per motor), both with `mu = 1000`, `R = 0.6`. These are the numbers the README
//!   reports.
//! - `bench`: the benchmark's own older set (q = 1 on positions, .1 elsewhere; qf = 10 / 1;
//!   r = .1), kept for comparison with earlier measurements.
//!
//! The warm case is the agent's hot path: apply the first control, shift the plan by one step,
//! re-solve. The true motion is disturbed every tick (deterministic pseudo-random, 2 cm /
//! 5 cm/s), as in the real system, where each robot's local game and the true motion differ
//! from what the last joint plan predicted. The first warm tick is a cold solve and is left
//! out. Every warm tick is solved `LG_BENCH_REPEAT` times (default 3) from the same warm start
//! and the fastest time is kept, which filters out preemption by other processes on a busy
//! machine. Prints median, p99 and max per case, the median iteration count and the share of
//! solves that ended `Converged` (a certified local Nash equilibrium).

use planner::solver::shift_controls;
use planner::{
    DoubleIntegrator, Dynamics, GameParams, PlayerCost, Quadrotor, Settings, SolveStatus, Solver,
};
use std::time::Duration;

// The test helpers: the scenario weights and the free-game problem, as the tests build them.
#[path = "../tests/common/mod.rs"]
mod common;

const T: usize = 20;
const DT: f64 = 0.1;

#[derive(Clone, Copy, PartialEq)]
enum Weights {
    Scenario,
    Bench,
}

impl Weights {
    fn label(self) -> &'static str {
        match self {
            Weights::Scenario => "scenario",
            Weights::Bench => "bench",
        }
    }
}

fn costs_for(n: usize, pd: usize, goals: &[[f64; 3]], w: Weights) -> Vec<PlayerCost> {
    goals
        .iter()
        .map(|g| {
            let mut goal = vec![0.0; n];
            goal[..pd].copy_from_slice(&g[..pd]);
            let (q, qf, r) = match (w, n) {
                (Weights::Scenario, 4) => (vec![1.0, 1.0, 0.1, 0.1], vec![5.0, 5.0, 1.0, 1.0], 0.5),
                (Weights::Scenario, _) => {
                    let (q, qf) = common::grid3x3x3_weights();
                    (q, qf, 8.0)
                }
                (Weights::Bench, _) => {
                    let mut q = vec![0.1; n];
                    q[..pd].fill(1.0);
                    let mut qf = vec![1.0; n];
                    qf[..pd].fill(10.0);
                    (q, qf, 0.1)
                }
            };
            let m = if n == 4 { 2 } else { 4 };
            PlayerCost {
                goal,
                q,
                qf,
                r: vec![r; m],
            }
        })
        .collect()
}

/// Starts on a circle and antipodal goals; `offset` (rad) rotates the circle, 0 makes the
/// game exactly symmetric (head-on through the centre).
fn circle(np: usize, radius: f64, offset: f64) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let mut starts = Vec::new();
    let mut goals = Vec::new();
    for i in 0..np {
        let a = 2.0 * std::f64::consts::PI * i as f64 / np as f64 + offset;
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
    count: usize,
}

type Sample = (Duration, usize, SolveStatus);

fn stats(mut samples: Vec<Sample>) -> Stats {
    let conv = samples
        .iter()
        .filter(|s| s.2 == SolveStatus::Converged)
        .count();
    let mut it: Vec<usize> = samples.iter().map(|s| s.1).collect();
    it.sort_unstable();
    samples.sort_by_key(|s| s.0);
    let q = |p: f64| samples[((samples.len() - 1) as f64 * p).round() as usize].0;
    Stats {
        median: q(0.5),
        p99: q(0.99),
        max: q(1.0),
        iters_median: it[it.len() / 2],
        converged: conv as f64 / samples.len() as f64,
        count: conv,
    }
}

fn fmt_stats(s: &Stats) -> String {
    format!(
        "median {:>9.3?} p99 {:>9.3?} max {:>9.3?} iters {:>2} conv {:>5.1}%",
        s.median,
        s.p99,
        s.max,
        s.iters_median,
        100.0 * s.converged
    )
}

struct Case<'a> {
    x0: Vec<f64>,
    costs: Vec<PlayerCost>,
    params: &'a GameParams,
}

fn case<'a, D: Dynamics>(
    d: &D,
    np: usize,
    offset: f64,
    w: Weights,
    params: &'a GameParams,
) -> Case<'a> {
    let (n, pd) = (d.state_dim(), d.pos_dim());
    let (starts, goals) = circle(np, 1.5, offset);
    let mut x0 = vec![0.0; np * n];
    for i in 0..np {
        x0[i * n..i * n + pd].copy_from_slice(&starts[i][..pd]);
    }
    Case {
        x0,
        costs: costs_for(n, pd, &goals, w),
        params,
    }
}

fn solve<D: Dynamics>(s: &mut Solver<D>, c: &Case<'_>, x0: &[f64], u: &mut [f64]) -> Sample {
    let p = common::problem(x0, &c.costs, c.params);
    let r = s.solve(&p, u).expect("valid problem");
    if std::env::var_os("LG_BENCH_VERBOSE").is_some() {
        println!(
            "  {:?} iterations {} escapes {} residual {:.2e}",
            r.status, r.iterations, r.escapes, r.residual
        );
    }
    (r.elapsed, r.iterations, r.status)
}

/// Warm receding-horizon sequence and repeated cold solves of the circle swap.
fn warm_and_cold<D: Dynamics + Clone>(
    label: &str,
    dynamics: D,
    np: usize,
    w: Weights,
    ticks: usize,
    cold_reps: usize,
) {
    if !size_chosen(np) {
        return;
    }
    let (n, m, pd) = (
        dynamics.state_dim(),
        dynamics.control_dim(),
        dynamics.pos_dim(),
    );
    let params = GameParams::new(1000.0, 0.6);
    let c = case(&dynamics, np, 0.1, w, &params);
    let mut solver = Solver::new(dynamics.clone(), np, T, settings()).expect("valid solver");
    let mut u = vec![0.0; np * T * m];
    let mut cold = Vec::new();
    for _ in 0..cold_reps {
        u.fill(0.0);
        cold.push(solve(&mut solver, &c, &c.x0, &mut u));
    }
    u.fill(0.0);
    let mut x = c.x0.clone();
    let mut next = vec![0.0; n];
    let mut warm = Vec::new();
    let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
    let repeat = repeats();
    let mut u_try = u.clone();
    for _ in 0..ticks {
        // The same warm start `repeat` times (solves are deterministic): the fastest run is
        // the solve's cost with the least interference from other processes.
        let mut best: Option<Sample> = None;
        for _ in 0..repeat {
            u_try.copy_from_slice(&u);
            let s = solve(&mut solver, &c, &x, &mut u_try);
            best = Some(match best {
                Some(b) if b.0 <= s.0 => b,
                _ => s,
            });
        }
        u.copy_from_slice(&u_try);
        warm.extend(best);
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
    let wst = stats(warm.split_off(1));
    let cst = stats(cold);
    println!(
        "{label:<6} {:<8} N={np}  warm: {} | cold: median {:>9.3?} iters {:>2} conv {:>5.1}%",
        w.label(),
        fmt_stats(&wst),
        cst.median,
        cst.iters_median,
        100.0 * cst.converged
    );
}

/// Exactly symmetric head-on games (no angle offset), solved cold.
fn head_on<D: Dynamics + Clone>(label: &str, dynamics: D, np: usize, reps: usize) {
    let m = dynamics.control_dim();
    let params = GameParams::new(1000.0, 0.6);
    let c = case(&dynamics, np, 0.0, Weights::Scenario, &params);
    let mut solver = Solver::new(dynamics, np, T, settings()).expect("valid solver");
    let mut u = vec![0.0; np * T * m];
    let mut samples = Vec::new();
    let mut last = SolveStatus::MaxIterations;
    for _ in 0..reps {
        u.fill(0.0);
        let s = solve(&mut solver, &c, &c.x0, &mut u);
        last = s.2;
        samples.push(s);
    }
    println!(
        "{label:<6} head-on  N={np}  cold: {} status {last:?}",
        fmt_stats(&stats(samples))
    );
}

/// Cold circle swaps from jittered starts (seeded, up to 5 cm per coordinate).
fn jittered_cold<D: Dynamics + Clone>(label: &str, dynamics: D, np: usize, seeds: u64) {
    let (n, m, pd) = (
        dynamics.state_dim(),
        dynamics.control_dim(),
        dynamics.pos_dim(),
    );
    let params = GameParams::new(1000.0, 0.6);
    let c = case(&dynamics, np, 0.1, Weights::Scenario, &params);
    let mut solver = Solver::new(dynamics, np, T, settings()).expect("valid solver");
    let mut u = vec![0.0; np * T * m];
    let mut samples = Vec::new();
    for s in 0..seeds {
        let mut seed = 0x2545_f491_4f6c_dd1d_u64 ^ s.wrapping_mul(0x9e37_79b9);
        let mut x0 = c.x0.clone();
        for i in 0..np {
            for d in 0..pd {
                x0[i * n + d] += 0.05 * noise(&mut seed);
            }
        }
        u.fill(0.0);
        let r = solve(&mut solver, &c, &x0, &mut u);
        if r.2 != SolveStatus::Converged {
            println!("  seed {s}: {:?} after {} iterations", r.2, r.1);
        }
        samples.push(r);
    }
    let st = stats(samples);
    println!(
        "{label:<6} jittered N={np}  cold: {} ({} of {seeds} converged)",
        fmt_stats(&st),
        st.count
    );
}

/// The default settings, with `LG_BENCH_CURVATURE=never|adaptive|always` overriding the
/// curvature mode (to compare modes side by side) and `LG_BENCH_MAX_ITER=K` the iteration cap.
fn settings() -> Settings {
    let mut s = Settings::default();
    match std::env::var("LG_BENCH_CURVATURE").as_deref() {
        Ok("never") => s.dynamics_curvature = planner::Curvature::Never,
        Ok("adaptive") => s.dynamics_curvature = planner::Curvature::Adaptive,
        Ok("always") => s.dynamics_curvature = planner::Curvature::Always,
        _ => {}
    }
    if let Some(cap) = std::env::var("LG_BENCH_MAX_ITER")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        s.max_newton_iterations = cap;
    }
    s
}

/// `LG_BENCH_N=5` restricts the warm/cold cases to one game size.
fn size_chosen(np: usize) -> bool {
    std::env::var("LG_BENCH_N")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .is_none_or(|n| n == np)
}

/// Repetitions of every warm tick (`LG_BENCH_REPEAT`, default 3); the fastest is reported.
fn repeats() -> usize {
    std::env::var("LG_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(3)
        .max(1)
}

/// Uniform in [-1, 1) from a 64-bit LCG (deterministic, no dependency).
fn noise(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6_364_136_223_846_793_005)
        .wrapping_add(1_442_695_040_888_963_407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let quick = args.iter().any(|a| a == "--quick") || std::env::var("LG_BENCH_QUICK").is_ok();
    let groups = ["di", "quad", "headon", "cold"];
    let chosen: Vec<&str> = groups
        .iter()
        .copied()
        .filter(|g| args.iter().any(|a| a == g))
        .collect();
    let run = |g: &str| chosen.is_empty() || chosen.contains(&g);
    // `n=3` (or `n=3,5`) keeps only those game sizes in the warm/cold groups.
    let sizes: Option<Vec<usize>> = args
        .iter()
        .find_map(|a| a.strip_prefix("n="))
        .map(|l| l.split(',').filter_map(|v| v.parse().ok()).collect());
    let size = |np: usize| sizes.as_ref().is_none_or(|s| s.contains(&np));
    let (ticks, reps) = if quick { (10, 3) } else { (200, 30) };
    println!(
        "planner solve benchmark: T = {T}, dt = {DT}, {ticks} warm ticks, {reps} cold solves per size"
    );
    let di = DoubleIntegrator::new(DT);
    let quad = Quadrotor::new(DT);
    if run("di") {
        for w in [Weights::Scenario, Weights::Bench] {
            for np in [2, 3, 5, 9].into_iter().filter(|&np| size(np)) {
                warm_and_cold("di", di, np, w, ticks, reps);
            }
        }
    }
    if run("quad") {
        for w in [Weights::Scenario, Weights::Bench] {
            for np in [2, 3, 5].into_iter().filter(|&np| size(np)) {
                warm_and_cold("quad", quad, np, w, ticks, reps.min(10));
            }
        }
    }
    if run("headon") {
        head_on("di", di, 2, reps);
        head_on("quad", quad, 2, reps.min(10));
        head_on("quad", quad, 4, reps.min(10));
    }
    if run("cold") {
        jittered_cold("quad", quad, 5, if quick { 5 } else { 20 });
    }
}
