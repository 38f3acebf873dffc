//! The safety filter against its mathematics: the rows written out independently of the
//! filter, the projection against a brute-force search, the brake's feasibility on random
//! crowds, and closed-loop invariance in continuous time (blind, braking and dead robots).

mod common;
use common::Lcg;
use planner::{DoubleIntegrator, Dynamics, FilterOutcome, FilterParams, Model, SafetyFilter};

const DT: f64 = 0.1;

fn params() -> FilterParams {
    FilterParams {
        radius: 0.3,
        kappa: 3.0,
        sensing_radius: 4.0,
        control_bounds: (vec![-3.0, -3.0], vec![3.0, 3.0]),
        speed_limit: 1.5,
        substeps: 1,
    }
}

fn di() -> Model {
    Model::DoubleIntegrator(DoubleIntegrator::new(DT))
}

fn sigma(s: f64, alpha: f64) -> f64 {
    s * s / (2.0 * alpha) + 0.5 * s * DT
}

fn brake(x: &[f64]) -> [f64; 2] {
    let mut u = [-x[2] / DT, -x[3] / DT];
    planner::filter::scale_into_box(&mut u, &[-3.0, -3.0], &[3.0, 3.0]);
    u
}

/// A robot's braking segment `[p, p + v (|v| / (2 alpha) + dt / 2)]`.
fn segment(x: &[f64], alpha: f64) -> ([f64; 2], [f64; 2]) {
    let y = x[2].hypot(x[3]) / (2.0 * alpha) + 0.5 * DT;
    ([x[0], x[1]], [x[0] + x[2] * y, x[1] + x[3] * y])
}

fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let dd = d[0] * d[0] + d[1] * d[1];
    let t = if dd > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
}

fn cross(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// The barrier written independently of the filter: the distance of the two braking
/// segments (0 if they cross, else the nearest endpoint-to-segment distance) less `D_s`.
fn barrier(a: &[f64], b: &[f64], p: &FilterParams) -> f64 {
    let alpha = p.braking();
    let ((a0, a1), (b0, b1)) = (segment(a, alpha), segment(b, alpha));
    let crossing =
        cross(a0, a1, b0) * cross(a0, a1, b1) < 0.0 && cross(b0, b1, a0) * cross(b0, b1, a1) < 0.0;
    let d = if crossing {
        0.0
    } else {
        point_segment(a0, b0, b1)
            .min(point_segment(a1, b0, b1))
            .min(point_segment(b0, a0, a1))
            .min(point_segment(b1, a0, a1))
    };
    d - p.radius
}

/// `n` robots at random in a `side` x `side` square at random speeds, every pair at `h >= 0`.
fn crowd(n: usize, side: f64, rng: &mut Lcg, p: &FilterParams) -> Vec<f64> {
    let mut x: Vec<f64> = Vec::new();
    while x.len() < 4 * n {
        let cand = [
            side * rng.next(),
            side * rng.next(),
            1.5 * rng.next(),
            1.5 * rng.next(),
        ];
        if cand[2].hypot(cand[3]) > p.speed_limit {
            continue;
        }
        if x.chunks(4).all(|o| barrier(&cand, o, p) >= 0.0) {
            x.extend(cand);
        }
    }
    x
}

fn step_all(states: &[f64], controls: &[[f64; 2]]) -> Vec<f64> {
    let model = di();
    let mut next = vec![0.0; states.len()];
    for (i, u) in controls.iter().enumerate() {
        model.step(&states[i * 4..i * 4 + 4], u, &mut next[i * 4..i * 4 + 4]);
    }
    next
}

#[test]
fn far_robots_leave_the_control_unchanged() -> Result<(), planner::PlannerError> {
    let mut f = SafetyFilter::new(di(), params())?;
    let states = [0.0, 0.0, 1.0, 0.0, 5.0, 0.0, -1.0, 0.0];
    let mut out = [0.0; 2];
    let r = f.filter(0, &states, &[], &[0.3, -0.2], &mut out)?;
    assert_eq!(r.outcome, FilterOutcome::Unchanged);
    assert_eq!(r.neighbours, 0);
    assert_eq!(out, [0.3, -0.2]);
    Ok(())
}

#[test]
fn the_brake_is_always_accepted_and_no_answer_is_farther_than_it()
-> Result<(), planner::PlannerError> {
    let p = params();
    let mut f = SafetyFilter::new(di(), p.clone())?;
    let mut rng = Lcg(7);
    let mut modified = 0;
    for _ in 0..400 {
        let states = crowd(6, 1.5, &mut rng, &p);
        let b = brake(&states[..4]);
        let mut out = [0.0; 2];
        let r = f.filter(0, &states, &[], &b, &mut out)?;
        assert_eq!(
            r.outcome,
            FilterOutcome::Unchanged,
            "brake refused: {states:?}"
        );
        let u_des = [3.0 * rng.next(), 3.0 * rng.next()];
        let r = f.filter(0, &states, &[], &u_des, &mut out)?;
        assert_ne!(r.outcome, FilterOutcome::Infeasible, "states {states:?}");
        let dist = |u: [f64; 2]| (u[0] - u_des[0]).hypot(u[1] - u_des[1]);
        assert!(
            dist(out) <= dist(b) + 1e-9,
            "{out:?} farther than the brake {b:?}"
        );
        assert!((r.change - dist(out)).abs() < 1e-12);
        if r.outcome == FilterOutcome::Modified {
            modified += 1;
        }
    }
    assert!(
        modified > 40,
        "only {modified} of 400 cases needed the program"
    );
    Ok(())
}

#[test]
fn every_pair_keeps_its_barrier_condition_over_a_tick() -> Result<(), planner::PlannerError> {
    // The theorem of the module docs, one tick at a time: every robot filters a random
    // control; every pair then has h+ >= (1 - kappa dt) h (h of the independent formula).
    let p = params();
    let mut f = SafetyFilter::new(di(), p.clone())?;
    let mut rng = Lcg(11);
    let mut tight = 0;
    for _ in 0..300 {
        let n = 5;
        let states = crowd(n, 1.6, &mut rng, &p);
        let mut controls = vec![[0.0; 2]; n];
        for (i, c) in controls.iter_mut().enumerate() {
            let u_des = [3.0 * rng.next(), 3.0 * rng.next()];
            f.filter(i, &states, &[], &u_des, c)?;
        }
        let next = step_all(&states, &controls);
        for i in 0..n {
            for j in i + 1..n {
                let before = barrier(&states[i * 4..], &states[j * 4..], &p);
                let after = barrier(&next[i * 4..], &next[j * 4..], &p);
                let need = (1.0 - p.kappa * DT) * before;
                assert!(
                    after >= need - 1e-9,
                    "pair ({i},{j}): h {before} -> {after}"
                );
                if after < need + 0.05 {
                    tight += 1;
                }
            }
        }
    }
    assert!(tight > 20, "only {tight} pairs came near their bound");
    Ok(())
}

/// `n` robots on a circle of radius `ring` swap to the antipodes with PD laws blind to each
/// other; `faulty(tick, i)` makes robot `i` brake instead (as the coordinator does for a
/// missed, rejected or dead robot), `dead` marks robots that brake from tick 0 and are known
/// inert. Returns the smallest distance of any pair over a fine sampling of the exact motion,
/// and checks `h >= 0` at every tick.
fn swap(
    n: usize,
    ring: f64,
    filtered: bool,
    faulty: &dyn Fn(usize, usize) -> bool,
    dead: &[bool],
) -> Result<f64, planner::PlannerError> {
    let model = di();
    let p = params();
    let mut filter = SafetyFilter::new(model.clone(), p.clone())?;
    let mut states = Vec::new();
    let mut goals = Vec::new();
    for i in 0..n {
        let a = std::f64::consts::TAU * i as f64 / n as f64;
        states.extend([ring * a.cos(), ring * a.sin(), 0.0, 0.0]);
        goals.push([-ring * a.cos() + 0.01, -ring * a.sin()]);
    }
    let mut min_d = f64::INFINITY;
    for tick in 0..250 {
        let mut controls = vec![[0.0; 2]; n];
        for i in 0..n {
            let x = &states[i * 4..i * 4 + 4];
            if dead.get(i) == Some(&true) || faulty(tick, i) {
                controls[i] = brake(x);
                continue;
            }
            let mut u = [0.0; 2];
            for a in 0..2 {
                u[a] = (2.0 * (goals[i][a] - x[a]) - 2.5 * x[2 + a]).clamp(-3.0, 3.0);
            }
            if filtered {
                common::feasible(&mut filter, i, tick, &states, dead, &u, &mut controls[i])?;
            } else {
                controls[i] = u;
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                if filtered {
                    let h = barrier(&states[i * 4..], &states[j * 4..], &p);
                    assert!(h >= -1e-9, "tick {tick}: h({i},{j}) = {h}");
                }
                for s in 0..=20 {
                    let tau = DT * f64::from(s) / 20.0;
                    let pos = |k: usize, a: usize| {
                        let x = &states[k * 4..];
                        x[a] + x[2 + a] * tau + 0.5 * controls[k][a] * tau * tau
                    };
                    let d = (pos(i, 0) - pos(j, 0)).hypot(pos(i, 1) - pos(j, 1));
                    min_d = min_d.min(d);
                }
            }
        }
        let mut next = vec![0.0; 4 * n];
        for i in 0..n {
            model.step(
                &states[i * 4..i * 4 + 4],
                &controls[i],
                &mut next[i * 4..i * 4 + 4],
            );
        }
        states = next;
    }
    Ok(min_d)
}

#[test]
fn blind_robots_collide_without_the_filter_and_keep_the_clearance_with_it()
-> Result<(), planner::PlannerError> {
    let never = |_: usize, _: usize| false;
    let blind = swap(8, 2.0, false, &never, &[])?;
    assert!(
        blind < 0.1,
        "without the filter they must collide, min {blind}"
    );
    let clearance = params().guaranteed_clearance(&di());
    for n in [2, 8, 16] {
        let safe = swap(n, 0.13 * n as f64 + 0.5, true, &never, &[])?;
        assert!(
            safe >= clearance,
            "{n} filtered robots came within {safe} m (guaranteed {clearance})"
        );
    }
    Ok(())
}

#[test]
fn robots_that_brake_at_random_ticks_or_are_dead_do_not_break_the_guarantee()
-> Result<(), planner::PlannerError> {
    let clearance = params().guaranteed_clearance(&di());
    // A pseudo-random third of the robot-ticks brake instead of filtering.
    let faulty = |tick: usize, i: usize| (tick * 7 + i * 13).is_multiple_of(3);
    let safe = swap(12, 2.0, true, &faulty, &[])?;
    assert!(safe >= clearance, "min {safe} < {clearance}");
    // Two robots dead from the start, in the middle of everyone's path: known inert.
    let mut dead = vec![false; 12];
    dead[0] = true;
    dead[6] = true;
    let never = |_: usize, _: usize| false;
    let safe = swap(12, 2.0, true, &never, &dead)?;
    assert!(safe >= clearance, "min {safe} < {clearance}");
    Ok(())
}

#[test]
fn an_inert_neighbour_gives_the_ego_its_whole_share() -> Result<(), planner::PlannerError> {
    // Robot 1 at rest 0.9 m ahead of robot 0, which wants to speed up toward it.
    let states = [0.0, 0.0, 1.0, 0.0, 0.9, 0.0, 0.0, 0.0];
    let mut f = SafetyFilter::new(di(), params())?;
    let (mut shared, mut whole) = ([0.0; 2], [0.0; 2]);
    let a = f.filter(0, &states, &[], &[3.0, 0.0], &mut shared)?;
    let b = f.filter(0, &states, &[false, true], &[3.0, 0.0], &mut whole)?;
    assert_eq!(a.outcome, FilterOutcome::Modified);
    assert!(
        whole[0] > shared[0] + 1e-3,
        "inert: {whole:?}, shared: {shared:?}"
    );
    // Robot 1 brakes (it is at rest): the pair keeps its condition with the whole share.
    let p = params();
    let next = step_all(&states, &[whole, brake(&states[4..])]);
    let (before, after) = (
        barrier(&states, &states[4..], &p),
        barrier(&next, &next[4..], &p),
    );
    assert!(
        after >= (1.0 - p.kappa * DT) * before - 1e-9,
        "{before} -> {after}"
    );
    assert!(b.change < a.change);
    // Robot 1 marked inert itself brakes, whatever it wanted.
    let mut own = [0.0; 2];
    f.filter(1, &states, &[false, true], &[-3.0, 1.0], &mut own)?;
    assert_eq!(own, brake(&states[4..]));
    Ok(())
}

#[test]
fn unsafe_parameters_are_refused() {
    let mut p = params();
    p.substeps = 0;
    assert!(SafetyFilter::new(di(), p).is_err());
    let mut p = params();
    p.sensing_radius = 1.0;
    let err = SafetyFilter::new(di(), p).err().map(|e| e.to_string());
    assert!(
        err.as_deref().is_some_and(|e| e.contains("sensing_radius")),
        "{err:?}"
    );
    let mut p = params();
    p.kappa = 20.0;
    assert!(SafetyFilter::new(di(), p).is_err());
    let mut p = params();
    p.control_bounds = (vec![0.0, -3.0], vec![3.0, 3.0]);
    assert!(SafetyFilter::new(di(), p).is_err());
}

#[test]
fn the_clearance_and_sensing_formulas() {
    let p = params();
    // alpha = 3, u_max = 3 sqrt(2): dt^2 (alpha/4 + u_max).
    let margin = DT * DT * (0.75 + 18f64.sqrt());
    assert!((p.intra_tick_margin(&di()) - margin).abs() < 1e-12);
    assert!((p.guaranteed_clearance(&di()) - (0.3 - margin)).abs() < 1e-12);
    let need = 0.3 + 2.0 * sigma(1.5, 3.0) + 2.0 * 1.5 * DT + 18f64.sqrt() * DT * DT;
    assert!((p.min_sensing_radius(&di()) - need).abs() < 1e-12);
}
