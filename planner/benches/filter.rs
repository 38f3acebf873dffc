//! Safety-filter benchmark: one `SafetyFilter::filter` call of a double integrator among `k`
//! neighbours within the sensing radius, with limits and a speed limit (the shipped
//! `grid10x10.toml` / `crossing.toml` settings), for the three cases the agent meets: far
//! from everyone (the control already satisfies every row: no QP), a QP that changes the
//! control, and crowds closing in (the braking barrier is never infeasible).
//!
//! Run with `cargo bench -p planner --bench filter`. Prints median, p99 and max per case over
//! `LG_BENCH_SAMPLES` calls (default 2000) on fresh pseudo-random states of each kind.

use planner::{DoubleIntegrator, FilterOutcome, FilterParams, Model, SafetyFilter};
use std::time::Instant;

fn params() -> FilterParams {
    FilterParams {
        radius: 0.3,
        kappa: 3.0,
        sensing_radius: 4.0,
        control_bounds: (vec![-3.0; 2], vec![3.0; 2]),
        speed_limit: 1.5,
        substeps: 1,
    }
}

fn noise(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// Robot 0 at the origin moving +x at `speed`, `k` others on a ring of radius `ring` (m)
/// moving toward it at `closing` m/s.
fn states(k: usize, ring: f64, speed: f64, closing: f64, rng: &mut u64) -> Vec<f64> {
    let mut x = vec![0.0, 0.0, speed, 0.0];
    for j in 0..k {
        let a = std::f64::consts::TAU * (j as f64 + 0.3 * noise(rng)) / k as f64;
        let (s, c) = a.sin_cos();
        x.extend([ring * c, ring * s, -closing * c, -closing * s]);
    }
    x
}

fn report(label: &str, mut ns: Vec<u64>, outcomes: &[FilterOutcome]) {
    ns.sort_unstable();
    let q = |f: f64| ns[((ns.len() - 1) as f64 * f) as usize] as f64 / 1e3;
    let count = |o| outcomes.iter().filter(|&&x| x == o).count();
    println!(
        "{label:<34} median {:>7.1} us  p99 {:>7.1} us  max {:>8.1} us  ({} unchanged, {} modified, {} infeasible)",
        q(0.5),
        q(0.99),
        ns[ns.len() - 1] as f64 / 1e3,
        count(FilterOutcome::Unchanged),
        count(FilterOutcome::Modified),
        count(FilterOutcome::Infeasible),
    );
}

fn main() {
    let samples: usize = std::env::var("LG_BENCH_SAMPLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000);
    let model = Model::DoubleIntegrator(DoubleIntegrator::new(0.1));
    let mut filter = match SafetyFilter::new(model, params()) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("filter: {e}");
            std::process::exit(1);
        }
    };
    // (label, neighbours, ring radius, own speed, closing speed, desired control)
    type Case = (&'static str, usize, f64, f64, f64, [f64; 2]);
    let cases: [Case; 6] = [
        ("far (3 at 3.5 m, slow)", 3, 3.5, 0.2, 0.1, [0.5, 0.0]),
        (
            "approach, 3 neighbours at 1 m",
            3,
            1.0,
            1.0,
            1.0,
            [2.0, 0.0],
        ),
        (
            "approach, 10 neighbours at 1 m",
            10,
            1.0,
            1.0,
            1.0,
            [2.0, 0.0],
        ),
        (
            "approach, 30 neighbours at 1.5 m",
            30,
            1.5,
            1.0,
            1.0,
            [2.0, 0.0],
        ),
        ("close, 6 at 0.35 m closing", 6, 0.35, 1.0, 1.5, [2.0, 0.0]),
        (
            "boxed in, 30 at 0.5 m closing",
            30,
            0.5,
            1.0,
            1.5,
            [2.0, 0.0],
        ),
    ];
    let mut rng = 12345_u64;
    for (label, k, ring, speed, closing, u) in cases {
        let mut ns = Vec::with_capacity(samples);
        let mut outcomes = Vec::with_capacity(samples);
        let mut out = [0.0; 2];
        for _ in 0..samples {
            let x = states(k, ring, speed, closing, &mut rng);
            let t = Instant::now();
            let r = filter.filter(0, &x, &[], &u, &mut out);
            ns.push(u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX));
            match r {
                Ok(r) => outcomes.push(r.outcome),
                Err(e) => {
                    eprintln!("filter: {e}");
                    std::process::exit(1);
                }
            }
        }
        report(label, ns, &outcomes);
    }
}
