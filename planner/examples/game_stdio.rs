//! A receding-horizon loop of one game, specified on stdin, with every number as the hex of
//! its `f64` bits: the Rust side of the Python bindings' bit-for-bit test and of their
//! speed comparison (`python/tests/test_game.py`, `python/examples/bench_solve.py`).
//!
//! ```text
//! cargo run --release -p planner --example game_stdio [-- --bench REPS] < spec.txt
//! ```
//!
//! The spec is one `key value...` line per key: `model double_integrator|quadrotor|unicycle`,
//! `dt`, `players`, `horizon`, `ticks`, `mu`, `radius`, `q`, `qf`, `r` (one weight set for
//! every player), optional `bounds` (the `m` lower then the `m` upper control bounds), `x0`
//! and `goals` (`players * n` each). Integers are decimal, every other number hex bits.
//!
//! Tick `k` solves from the previous solution shifted by one step (zeros at `k = 0`); the
//! next initial state is the plan's state at step 1 plus the disturbance
//! `0.01 * (((7k + 3i + s) mod 5) - 2)` on coordinate `s` of robot `i` (integer arithmetic,
//! then one product: the same bits in NumPy). Without `--bench` it prints per tick
//! `tick K STATUS ITERATIONS RESIDUAL`, then `u` and `x` lines with the controls and states
//! as hex bits. With `--bench REPS` it runs the loop REPS times and prints the wall time of
//! every solve after the first tick of each loop, in nanoseconds, one per line.

use std::collections::HashMap;
use std::io::Read;
use std::time::Instant;

use planner::solver::{Problem, shift_controls};
use planner::{
    DoubleIntegrator, Dynamics, GameParams, Model, PlayerCost, Quadrotor, Settings, Solver,
    Unicycle,
};

type Spec = HashMap<String, Vec<String>>;

fn floats(spec: &Spec, key: &str) -> Result<Vec<f64>, String> {
    spec.get(key)
        .ok_or(format!("missing {key}"))?
        .iter()
        .map(|h| {
            u64::from_str_radix(h, 16)
                .map(f64::from_bits)
                .map_err(|e| format!("{key}: {h}: {e}"))
        })
        .collect()
}

fn int(spec: &Spec, key: &str) -> Result<usize, String> {
    spec.get(key)
        .and_then(|v| v.first())
        .ok_or(format!("missing {key}"))?
        .parse()
        .map_err(|e| format!("{key}: {e}"))
}

fn one(spec: &Spec, key: &str) -> Result<f64, String> {
    floats(spec, key)?
        .first()
        .copied()
        .ok_or(format!("{key}: no value"))
}

/// The disturbance of coordinate `s` of robot `i` after tick `k`.
fn disturbance(k: usize, i: usize, s: usize) -> f64 {
    0.01 * (((7 * k + 3 * i + s) % 5) as f64 - 2.0)
}

fn hex(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{:016x}", x.to_bits()))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The game of the spec: dynamics, player costs, shared parameters.
fn game(spec: &Spec) -> Result<(Model, Vec<PlayerCost>, GameParams), String> {
    let dt = one(spec, "dt")?;
    let name = spec
        .get("model")
        .and_then(|v| v.first())
        .ok_or("missing model")?;
    let model = match name.as_str() {
        "double_integrator" => Model::DoubleIntegrator(DoubleIntegrator::new(dt)),
        "quadrotor" => Model::Quadrotor(Quadrotor::new(dt)),
        "unicycle" => Model::Unicycle(Unicycle::new(dt)),
        other => return Err(format!("unknown model {other}")),
    };
    let (np, n, m) = (
        int(spec, "players")?,
        model.state_dim(),
        model.control_dim(),
    );
    let goals = floats(spec, "goals")?;
    if goals.len() != np * n {
        return Err(format!("goals: {} values, need {}", goals.len(), np * n));
    }
    let costs = (0..np)
        .map(|i| {
            Ok(PlayerCost {
                goal: goals[i * n..(i + 1) * n].to_vec(),
                q: floats(spec, "q")?,
                qf: floats(spec, "qf")?,
                r: floats(spec, "r")?,
            })
        })
        .collect::<Result<Vec<_>, String>>()?;
    let mut params = GameParams::new(one(spec, "mu")?, one(spec, "radius")?);
    if spec.contains_key("bounds") {
        let b = floats(spec, "bounds")?;
        params.control_bounds = Some((b[..m].to_vec(), b[m..].to_vec()));
    }
    Ok((model, costs, params))
}

fn main() -> Result<(), String> {
    let mut text = String::new();
    std::io::stdin()
        .read_to_string(&mut text)
        .map_err(|e| e.to_string())?;
    let spec: Spec = text
        .lines()
        .filter_map(|l| {
            let mut w = l.split_whitespace();
            let k = w.next()?;
            Some((k.to_owned(), w.map(str::to_owned).collect()))
        })
        .collect();
    let args: Vec<String> = std::env::args().collect();
    let reps = match args.iter().position(|a| a == "--bench") {
        Some(i) => Some(
            args.get(i + 1)
                .ok_or("--bench REPS")?
                .parse::<usize>()
                .map_err(|e| e.to_string())?,
        ),
        None => None,
    };
    let (model, costs, params) = game(&spec)?;
    let (np, t, ticks) = (
        int(&spec, "players")?,
        int(&spec, "horizon")?,
        int(&spec, "ticks")?,
    );
    let (n, m) = (model.state_dim(), model.control_dim());
    let x_start = floats(&spec, "x0")?;
    let mut solver = Solver::new(model, np, t, Settings::default()).map_err(|e| e.to_string())?;
    // Timings are printed at the end: no output between the timed solves.
    let mut times: Vec<u128> = Vec::new();
    for _ in 0..reps.unwrap_or(1) {
        let mut x0 = x_start.clone();
        let mut u = vec![0.0; np * t * m];
        for k in 0..ticks {
            let problem = Problem {
                x0: &x0,
                costs: &costs,
                params: &params,
                fixed: None,
            };
            let started = Instant::now();
            let report = solver.solve(&problem, &mut u).map_err(|e| e.to_string())?;
            let ns = started.elapsed().as_nanos();
            match reps {
                Some(_) if k > 0 => times.push(ns),
                Some(_) => {}
                None => {
                    println!(
                        "tick {k} {} {} {:016x}",
                        report.status.name(),
                        report.iterations,
                        report.residual.to_bits()
                    );
                    println!("u {}", hex(&u));
                    println!("x {}", hex(solver.states()));
                }
            }
            let x = solver.states();
            for i in 0..np {
                for s in 0..n {
                    x0[i * n + s] = x[(i * (t + 1) + 1) * n + s] + disturbance(k, i, s);
                }
            }
            shift_controls(&mut u, np, t, m);
        }
    }
    for ns in times {
        println!("{ns}");
    }
    Ok(())
}
