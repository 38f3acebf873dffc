//! Safety at scale with the real binaries: continuous-time collision metrics, actuator limits
//! in the true dynamics, and the agents' safety filter.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use localgames_tests::{FinishedRun, exclusive, scenario_variant, start_run, temp_dir};
use runlog::{FilterRecord, RunLog};
use scenario::{FilterKind, LimitsConfig, PlanMethod, SafetyConfig};

const TIMEOUT: Duration = Duration::from_secs(120);

fn run(scenario: &Path, out: &Path, extra: &[&str]) -> Result<FinishedRun> {
    start_run(scenario, out, extra)?.finish(TIMEOUT)
}

/// Two robots swapping head-on 5 cm off axis with the PD baseline (no game) and a long tick:
/// they pass through each other between two samples.
fn head_on_pass(dir: &Path) -> Result<PathBuf> {
    let text = r#"
name = "pass"
[robots]
start = [[-3.0, 0.0], [3.0, 0.05]]
goal = [[3.0, 0.0], [-3.0, 0.05]]
[dynamics]
model = "double_integrator"
dt = 0.3
[cost]
q = [1.0, 1.0, 0.1, 0.1]
qf = [5.0, 5.0, 1.0, 1.0]
r = [0.5, 0.5]
mu = 1000.0
radius = 0.6
[planning]
method = "none"
players = 1
[sim]
max_ticks = 60
"#;
    let path = dir.join("pass.toml");
    std::fs::write(&path, text)?;
    Ok(path)
}

#[test]
fn a_pass_between_samples_is_a_continuous_time_collision() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("ct-pass")?;
    let done = run(&head_on_pass(&dir)?, &dir.join("run"), &[])?;
    let s = done.summary()?;
    let c = s
        .continuous
        .as_ref()
        .context("no continuous-time summary")?;
    ensure!(
        s.collisions == 0,
        "the samples should miss it: {}",
        s.min_distance
    );
    ensure!(s.min_distance > 0.2, "sampled minimum {}", s.min_distance);
    ensure!(c.collisions == 1 && c.collision_pairs == [[0, 1]], "{c:?}");
    ensure!(c.method == "exact");
    // Both move along x only, so the closest approach is the 5 cm offset.
    ensure!(
        (c.min_distance - 0.05).abs() < 1e-9,
        "min {} m, expected 0.05 m",
        c.min_distance
    );

    // The same minimum by brute force from the log: the exact motion under the held
    // accelerations, 2000 samples per tick.
    let log = RunLog::read(&done.out)?;
    let dt = log.header.dt;
    let mut brute = f64::INFINITY;
    for t in &log.ticks {
        let (x, u) = (&t.states, &t.controls);
        for k in 0..=2000 {
            let tau = dt * f64::from(k) / 2000.0;
            let p = |i: usize, a: usize| {
                x[i * 4 + a] + x[i * 4 + 2 + a] * tau + 0.5 * u[i * 2 + a] * tau * tau
            };
            brute = brute.min(((p(0, 0) - p(1, 0)).powi(2) + (p(0, 1) - p(1, 1)).powi(2)).sqrt());
        }
    }
    ensure!(
        c.min_distance <= brute + 1e-12 && brute - c.min_distance < 1e-4,
        "exact {} vs sampled {brute}",
        c.min_distance
    );
    // The stdout table and the warning show the continuous-time figures.
    ensure!(
        done.stdout
            .contains("1 pair(s) closer than 0.2 m in continuous time (0 at the tick samples)"),
        "{}",
        done.stdout
    );
    ensure!(
        done.stderr
            .contains("WARNING: the run ended with 1 robot pair(s)"),
        "{}",
        done.stderr
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

fn limits(lo: f64, hi: f64, speed: Option<f64>) -> LimitsConfig {
    LimitsConfig {
        control_min: Some(vec![lo; 2]),
        control_max: Some(vec![hi; 2]),
        speed_max: speed,
        game_speed_limit: true,
        min_separation: None,
        obstacle_clearance: None,
    }
}

#[test]
fn limits_saturate_the_true_dynamics_and_are_counted() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("limits")?;
    // The PD baseline asks for up to 2 m/s^2 and knows nothing of the limits, so the
    // coordinator must clip.
    let scenario = scenario_variant("grid3x3.toml", &dir, |s| {
        s.planning.method = PlanMethod::None;
        s.sim.max_ticks = 40;
        s.limits = Some(limits(-0.4, 0.3, Some(0.5)));
    })?;
    let done = run(&scenario, &dir.join("run"), &[])?;
    let s = done.summary()?;
    let log = RunLog::read(&done.out)?;
    let header = log.header.scenario()?;
    ensure!(header.limits == Some(limits(-0.4, 0.3, Some(0.5))));
    let mut clipped = 0;
    let mut max_speed = 0.0_f64;
    for t in &log.ticks {
        for (i, a) in t.agents.iter().enumerate() {
            clipped += u64::from(a.clipped);
            for c in 0..2 {
                let u = t.controls[i * 2 + c];
                ensure!(
                    (-0.4..=0.3).contains(&u),
                    "tick {} robot {i}: applied {u} outside [-0.4, 0.3]",
                    t.tick
                );
            }
            let v = &t.states[i * 4 + 2..i * 4 + 4];
            max_speed = max_speed.max((v[0] * v[0] + v[1] * v[1]).sqrt());
        }
    }
    ensure!(clipped > 0, "the PD law must have been clipped");
    ensure!(
        s.clipped_controls == clipped,
        "{} vs {clipped}",
        s.clipped_controls
    );
    ensure!(
        max_speed <= 0.5 + 1e-9,
        "speed {max_speed} above the 0.5 m/s limit"
    );
    ensure!(
        done.stdout.contains("clipped to [limits]"),
        "{}",
        done.stdout
    );
    ensure!(s.filter.is_none(), "no filter in this scenario");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn the_filter_keeps_apart_robots_that_do_not_select_each_other() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("filter")?;
    // The `none` baseline selects nobody; without the filter robots 3 and 5 of the 3x3 swap
    // run through each other.
    let plain = scenario_variant("grid3x3.toml", &dir, |s| {
        s.planning.method = PlanMethod::None;
        s.sim.max_ticks = 150;
    })?;
    let done = run(&plain, &dir.join("plain"), &[])?;
    let c = done.summary()?.continuous.context("continuous")?;
    ensure!(c.collisions >= 1, "the unfiltered run must collide: {c:?}");

    let safe_dir = dir.join("safe");
    std::fs::create_dir_all(&safe_dir)?;
    let filtered = scenario_variant("grid3x3.toml", &safe_dir, |s| {
        s.planning.method = PlanMethod::None;
        s.sim.max_ticks = 150;
        s.limits = Some(limits(-3.0, 3.0, Some(1.5)));
        s.safety = Some(SafetyConfig {
            filter: FilterKind::Cbf,
            radius: 0.3,
            kappa: 3.0,
            ..SafetyConfig::default()
        });
    })?;
    let done = run(&filtered, &dir.join("filtered"), &[])?;
    let s = done.summary()?;
    let c = s.continuous.as_ref().context("continuous")?;
    ensure!(c.collisions == 0, "filtered run collided: {c:?}");
    ensure!(c.min_distance >= 0.2, "{}", c.min_distance);
    ensure!(s.all_reached, "{} of 9 at their goals", s.goals_reached);
    let f = s.filter.context("no filter summary")?;
    ensure!(f.modified > 0, "the filter never acted: {f:?}");
    // Per agent-tick records match the summary, and nobody selected anybody.
    let log = RunLog::read(&done.out)?;
    let mut modified = 0;
    for t in &log.ticks {
        for a in &t.agents {
            ensure!(a.selected.is_empty());
            if let FilterRecord::Modified { change } = a.filter {
                ensure!(change > 0.0);
                modified += 1;
            }
        }
    }
    ensure!(modified == f.modified, "{modified} vs {}", f.modified);
    ensure!(done.stdout.contains("safety filter"), "{}", done.stdout);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn bad_limits_are_rejected_naming_the_field() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("bad-limits")?;
    let src = localgames_tests::workspace_root().join("scenarios/grid3x3.toml");
    let text = std::fs::read_to_string(&src)?;
    for (extra, field, reason) in [
        (
            "[limits]\ncontrol_min = [0.5, -1.0]\ncontrol_max = [1.0, 1.0]\n",
            "limits.control_min[0]",
            "<= 0",
        ),
        (
            "[limits]\ncontrol_min = [-1.0, -1.0]\ncontrol_max = [1.0, nan]\n",
            "limits.control_max[1]",
            "finite",
        ),
        ("[limits]\nspeed_max = -2.0\n", "limits.speed_max", "(0,"),
        (
            "[safety]\nfilter = \"cbf\"\n",
            "safety.filter",
            "needs [limits]",
        ),
        (
            "[limits]\ncontrol_min = [-3.0, -3.0]\ncontrol_max = [3.0, 3.0]\nspeed_max = 1.5\n\
             [safety]\nfilter = \"cbf\"\nsensing_radius = 0.5\n",
            "safety.sensing_radius",
            "must be at least 1.492 m",
        ),
    ] {
        let path = dir.join("bad.toml");
        std::fs::write(&path, format!("{text}\n{extra}"))?;
        let out = std::process::Command::new(localgames_tests::binary("coordinator")?)
            .arg("run")
            .arg(&path)
            .args(["--quiet", "--out"])
            .arg(dir.join("never"))
            .stdin(std::process::Stdio::null())
            .output()?;
        let err = String::from_utf8_lossy(&out.stderr);
        ensure!(out.status.code() == Some(1), "exit {:?}: {err}", out.status);
        ensure!(
            err.contains(&format!("field `{field}`")) && err.contains(reason),
            "{extra}: {err}"
        );
        ensure!(err.contains("bad.toml"), "file not named: {err}");
        ensure!(!dir.join("never").exists(), "a run directory was created");
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Issue 26: the continuous-time minimum is never above the minimum at the tick samples, on
/// a whole shipped run of each model (grid3x3 seed 1 is where a broken pair pruning once
/// reported 0.968 m against 0.516 m at the samples). `FinishedRun::summary` checks it
/// (`localgames_tests::check_summary`) on every run a test reads; here it is checked
/// explicitly as well, so this test fails even if that check were removed.
#[test]
fn continuous_minimum_is_never_above_the_samples_on_shipped_runs() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("continuous-vs-sampled")?;
    let root = localgames_tests::workspace_root().join("scenarios");
    for (name, extra) in [
        ("grid3x3.toml", vec!["--seed", "1"]),
        ("grid3x3x3.toml", vec!["--max-ticks", "15"]),
    ] {
        let done = run(&root.join(name), &dir.join(name), &extra)?;
        let s = done.summary()?;
        let c = s.continuous.context("no continuous metrics")?;
        ensure!(
            c.min_distance <= s.min_distance + 1e-9,
            "{name}: continuous {} m above the samples' {} m",
            c.min_distance,
            s.min_distance
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
