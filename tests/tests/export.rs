//! `coordinator export` end to end: a short 3x3 run and a tiny quadrotor run exported as CSV,
//! JSON lines and MCAP (read back with `mcap::MessageStream`, the Foxglove messages decoded
//! and compared with `log.bin`), errors naming the file, and
//! the README's pandas snippet (run with `python3` where pandas and matplotlib are
//! importable; otherwise a standard-library check of the same columns, with a skip message).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use foxglove::Decode;
use foxglove::messages::{FrameTransforms, SceneUpdate};
use lab::export::{columns, control_names, state_names};
use lab::viz::scene::{LINE_PLAN, LINE_SELECTED};
use lab::viz::{LOG_TOPIC, SCENE_TOPIC, TF_TOPIC, status_topic};
use localgames_tests::{
    exclusive, run_coordinator, scenario_variant, short_grid3x3, skip_unless_ci, start_run,
    temp_dir, workspace_root,
};
use scenario::ModelKind;

const TIMEOUT: Duration = Duration::from_secs(120);

/// Runs `coordinator <args>`; returns (exit code, stdout, stderr).
fn coordinator(dir: &Path, tag: &str, args: &[&str]) -> Result<(Option<i32>, String, String)> {
    run_coordinator(dir, tag, args, TIMEOUT)
}

fn export(dir: &Path, run: &Path, format: &str) -> Result<()> {
    let run_s = run.to_str().context("path")?;
    let (code, stdout, stderr) = coordinator(
        dir,
        &format!("export-{format}"),
        &["export", run_s, "--format", format],
    )?;
    ensure!(
        code == Some(0),
        "export {format} failed: {stdout}\n{stderr}"
    );
    ensure!(stdout.contains("exported"), "{stdout}");
    Ok(())
}

/// An MCAP file read back: messages per topic, and the decoded scene and transforms.
struct Mcap {
    topics: BTreeMap<String, usize>,
    scenes: Vec<(u64, SceneUpdate)>,
    transforms: Vec<(u64, FrameTransforms)>,
}

/// Reads an MCAP of the export, checking every channel's encoding and schema name (the
/// official `foxglove.*` names for the scene, transforms and log).
fn read_mcap(path: &Path) -> Result<Mcap> {
    let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
    let mut m = Mcap {
        topics: BTreeMap::new(),
        scenes: Vec::new(),
        transforms: Vec::new(),
    };
    for msg in mcap::MessageStream::new(&bytes)? {
        let msg = msg?;
        let topic = msg.channel.topic.clone();
        let schema = msg
            .channel
            .schema
            .as_ref()
            .context("a channel without schema")?;
        ensure!(
            schema.encoding == "protobuf",
            "{topic}: {}",
            schema.encoding
        );
        ensure!(msg.channel.message_encoding == "protobuf", "{topic}");
        let want = match topic.as_str() {
            SCENE_TOPIC => "foxglove.SceneUpdate",
            TF_TOPIC => "foxglove.FrameTransforms",
            LOG_TOPIC => "foxglove.Log",
            t if t.starts_with("/robot") && t.ends_with("/status") => "RobotStatus",
            t => anyhow::bail!("unexpected topic {t}"),
        };
        ensure!(
            schema.name == want || (want == "RobotStatus" && schema.name.ends_with(want)),
            "{topic}: schema {}",
            schema.name
        );
        match topic.as_str() {
            SCENE_TOPIC => m
                .scenes
                .push((msg.log_time, SceneUpdate::decode(&msg.data[..])?)),
            TF_TOPIC => m
                .transforms
                .push((msg.log_time, FrameTransforms::decode(&msg.data[..])?)),
            _ => {}
        }
        *m.topics.entry(topic).or_insert(0) += 1;
    }
    Ok(m)
}

/// Robot `i`'s body position in a scene update (`None` when the entity is missing).
fn body_position(scene: &SceneUpdate, i: usize) -> Option<[f64; 3]> {
    let e = scene
        .entities
        .iter()
        .find(|e| e.id == format!("robot{i}"))?;
    let pose = match (e.spheres.first(), e.cylinders.first()) {
        (Some(s), _) => s.pose?,
        (None, Some(c)) => c.pose?,
        _ => return None,
    };
    let p = pose.position?;
    Some([p.x, p.y, p.z])
}

/// Every robot of every tick (and of the final state) is in the scene and the transforms
/// at its logged position, stamped with the simulated time; plans are drawn from the robot
/// with `T + 1` points, selections as one segment per selected player.
fn check_scene(m: &Mcap, log: &runlog::RunLog, planar: bool) -> Result<()> {
    let end = log.end.as_ref().context("no end record")?;
    let robots = log.header.n_robots;
    let (nx, dt) = (log.header.state_dim, log.header.dt);
    // The first scene update clears the scene; then one per tick and the final state.
    ensure!(
        m.scenes.len() == log.ticks.len() + 2,
        "{} scenes",
        m.scenes.len()
    );
    ensure!(m.scenes[0].1.deletions.len() == 1 && m.scenes[0].1.entities.is_empty());
    ensure!(m.transforms.len() == log.ticks.len() + 1);
    let states = log
        .ticks
        .iter()
        .map(|t| (t.tick, t.states.as_slice(), Some(&t.agents)))
        .chain(std::iter::once((
            end.ticks,
            end.final_states.as_slice(),
            None,
        )));
    for (k, (tick, x, agents)) in states.enumerate() {
        let (t_scene, scene) = &m.scenes[k + 1];
        let (t_tf, tf) = &m.transforms[k];
        let want_t = (tick as f64 * dt * 1e9).round() as u64;
        ensure!(
            *t_scene == want_t && *t_tf == want_t,
            "tick {tick}: {t_scene} {t_tf}"
        );
        ensure!(scene.entities.len() == robots && tf.transforms.len() == robots);
        for i in 0..robots {
            let p = body_position(scene, i).with_context(|| format!("tick {tick}: robot {i}"))?;
            let (bx, by) = (x[i * nx], x[i * nx + 1]);
            ensure!(
                p[0] == bx && p[1] == by,
                "tick {tick} robot {i}: {p:?} vs {bx} {by}"
            );
            if !planar {
                ensure!(p[2] == x[i * nx + 2], "tick {tick} robot {i}: z {}", p[2]);
            }
            let t = &tf.transforms[i];
            let tr = t.translation.context("no translation")?;
            ensure!(t.child_frame_id == format!("robot{i}") && t.parent_frame_id == "world");
            ensure!(tr.x == bx && tr.y == by, "tick {tick} robot {i}: tf {tr:?}");
            let Some(agents) = agents else { continue };
            let e = &scene.entities[i];
            let a = &agents[i];
            let m_dim = log.header.control_dim;
            let steps = a.plan.len() / m_dim;
            let plan = e.lines.get(LINE_PLAN).context("no plan line")?;
            ensure!(plan.r#type == 0, "the plan is not a line strip");
            ensure!(
                plan.points.len() == if steps > 0 { steps + 1 } else { 0 },
                "tick {tick} robot {i}: {} plan points for {steps} steps",
                plan.points.len()
            );
            if let Some(first) = plan.points.first() {
                ensure!(first.x == bx && first.y == by, "the plan starts elsewhere");
            }
            let sel = e.lines.get(LINE_SELECTED).context("no selection lines")?;
            ensure!(sel.r#type == 2, "the selections are not a line list");
            ensure!(
                sel.points.len() == 2 * a.selected.len(),
                "tick {tick} robot {i}"
            );
        }
    }
    Ok(())
}

#[test]
fn a_run_exports_as_csv_jsonl_and_mcap() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("export")?;
    let scenario = short_grid3x3(&dir, Some(12))?;
    let run = dir.join("run");
    start_run(&scenario, &run, &[])?.finish(TIMEOUT)?;
    let log = runlog::RunLog::read(&run)?;
    let ticks = log.ticks.len();
    let robots = log.header.n_robots;
    ensure!(ticks > 0 && robots == 9);
    let end = log.end.as_ref().context("no end record")?;
    // The goals the export must carry: the resolved scenario's.
    let goals = log.header.scenario()?.robots.context("unresolved")?.goal;
    // One record per (tick, robot) and the final state of each robot.
    let records = (ticks + 1) * robots;
    for f in ["csv", "jsonl", "mcap"] {
        export(&dir, &run, f)?;
    }
    // `--out -` is refused with the reason, not written to a file named `-`.
    let run_s = run.to_str().context("path")?;
    let (code, _, stderr) = coordinator(&dir, "export-dash", &["export", run_s, "--out", "-"])?;
    ensure!(
        code == Some(1) && stderr.contains("--out -"),
        "{code:?}: {stderr}"
    );
    ensure!(!Path::new("-").exists() && !dir.join("-").exists());

    // CSV: a header of named columns, one row per (tick, robot), values as logged.
    let text = std::fs::read_to_string(run.join("trajectories.csv"))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().context("empty csv")?.split(',').collect();
    ensure!(
        header == columns(ModelKind::DoubleIntegrator, false),
        "{header:?}"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    ensure!(rows.len() == records, "{} rows", rows.len());
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .context(name.to_string())
    };
    let (tick_c, robot_c, x_c, uy_c, status_c, sel_c) = (
        col("tick")?,
        col("robot")?,
        col("x")?,
        col("uy")?,
        col("status")?,
        col("selected")?,
    );
    let (gx_c, gy_c) = (col("goal_x")?, col("goal_y")?);
    for row in &rows {
        ensure!(row.len() == header.len(), "{row:?}");
        let k: usize = row[tick_c].parse()?;
        let r: usize = row[robot_c].parse()?;
        ensure!(row[gx_c].parse::<f64>()? == goals[r][0], "{row:?}");
        ensure!(row[gy_c].parse::<f64>()? == goals[r][1], "{row:?}");
        if k == ticks {
            // The final state: after the last tick, no control, status `end`.
            ensure!(k as u64 == end.ticks, "{row:?}");
            ensure!(
                row[x_c].parse::<f64>()? == end.final_states[r * 4],
                "{row:?}"
            );
            ensure!(row[status_c] == "end" && row[uy_c].is_empty(), "{row:?}");
            continue;
        }
        let rec = &log.ticks[k];
        ensure!(row[x_c].parse::<f64>()? == rec.states[r * 4], "{row:?}");
        ensure!(
            row[uy_c].parse::<f64>()? == rec.controls[r * 2 + 1],
            "{row:?}"
        );
        ensure!(row[status_c] == rec.agents[r].status.name(), "{row:?}");
        let sel: Vec<u32> = if row[sel_c].is_empty() {
            Vec::new()
        } else {
            row[sel_c]
                .split(';')
                .map(str::parse)
                .collect::<Result<_, _>>()?
        };
        ensure!(sel == rec.agents[r].selected, "{row:?}");
    }

    // JSON lines: the same records.
    let text = std::fs::read_to_string(run.join("trajectories.jsonl"))?;
    let objs: Vec<serde_json::Value> = text
        .lines()
        .map(serde_json::from_str)
        .collect::<Result<_, _>>()?;
    ensure!(objs.len() == records);
    for o in &objs {
        for c in columns(ModelKind::DoubleIntegrator, false) {
            ensure!(o.get(c).is_some(), "{c} missing in {o}");
        }
        let k = o["tick"].as_u64().context("tick")? as usize;
        let r = o["robot"].as_u64().context("robot")? as usize;
        // serde_json parses without `float_roundtrip`: equal to the last bits or so.
        let vy = o["vy"].as_f64().context("vy")?;
        let (want, plan) = match log.ticks.get(k) {
            Some(t) => (t.states[r * 4 + 3], t.agents[r].plan.as_slice()),
            None => (end.final_states[r * 4 + 3], &[][..]),
        };
        ensure!((vy - want).abs() <= 1e-12 * want.abs().max(1.0), "{o}");
        let got: Vec<f64> = o["plan"]
            .as_array()
            .context("plan")?
            .iter()
            .filter_map(serde_json::Value::as_f64)
            .collect();
        ensure!(got.len() == plan.len(), "{o}");
        ensure!(
            got.iter()
                .zip(plan)
                .all(|(a, b)| (a - b).abs() <= 1e-12 * b.abs().max(1.0)),
            "{o}"
        );
    }

    // MCAP: the scene, the transforms, the log and a status channel per robot (one message
    // per tick), every robot at its logged position on every tick.
    let m = read_mcap(&run.join("trajectories.mcap"))?;
    ensure!(m.topics.len() == 3 + robots, "{:?}", m.topics);
    for i in 0..robots {
        ensure!(
            m.topics.get(&status_topic(i)) == Some(&ticks),
            "{:?}",
            m.topics
        );
    }
    ensure!(
        m.topics.get(LOG_TOPIC).is_some_and(|&c| c >= 2),
        "{:?}",
        m.topics
    );
    check_scene(&m, &log, true)?;
    let with_plans = log
        .ticks
        .iter()
        .flat_map(|t| &t.agents)
        .filter(|a| !a.plan.is_empty());
    ensure!(
        with_plans.count() > 0,
        "no plan in the log: the plan lines went untested"
    );

    // --out, and errors that name the file and the reason.
    let custom = dir.join("custom.csv");
    let (code, _, stderr) = coordinator(
        &dir,
        "export-out",
        &[
            "export",
            run.to_str().context("path")?,
            "--out",
            custom.to_str().context("path")?,
        ],
    )?;
    ensure!(code == Some(0) && custom.is_file(), "{stderr}");
    let (code, _, stderr) = coordinator(
        &dir,
        "export-bad-out",
        &[
            "export",
            run.to_str().context("path")?,
            "--out",
            "/nonexistent/dir/t.csv",
        ],
    )?;
    ensure!(code == Some(1), "{code:?}");
    ensure!(
        stderr.contains("cannot write /nonexistent/dir/t.csv")
            && stderr.contains("No such file or directory"),
        "{stderr}"
    );
    let (code, _, stderr) = coordinator(&dir, "export-nodir", &["export", "/nonexistent"])?;
    ensure!(
        code == Some(1) && stderr.contains("/nonexistent is neither"),
        "{stderr}"
    );
    let broken = dir.join("broken");
    std::fs::create_dir_all(&broken)?;
    std::fs::write(broken.join("log.bin"), b"not a log")?;
    let (code, _, stderr) = coordinator(
        &dir,
        "export-broken",
        &["export", broken.to_str().context("path")?],
    )?;
    ensure!(
        code == Some(1) && stderr.contains("cannot read") && stderr.contains("log.bin"),
        "{stderr}"
    );
    ensure!(
        !broken.join("trajectories.csv").exists(),
        "a failed export left its file"
    );
    let (code, _, stderr) = coordinator(
        &dir,
        "export-format",
        &["export", run.to_str().context("path")?, "--format", "xml"],
    )?;
    ensure!(code == Some(2) && stderr.contains("--format"), "{stderr}");

    readme_snippet(&dir, &run.join("trajectories.csv"))?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// The README's pandas snippet, run on `csv` with `python3` when pandas and matplotlib can
/// be imported (`.ci/run` installs them; under `CI=true` their absence fails the test);
/// otherwise the columns it uses are checked with Python's `csv` module (or skipped without
/// `python3`), with a visible `SKIPPED` line saying so.
fn readme_snippet(dir: &Path, csv: &Path) -> Result<()> {
    let readme = std::fs::read_to_string(workspace_root().join("README.md"))?;
    let start = readme
        .find("```python\nimport pandas")
        .context("README has no pandas snippet")?;
    let body = &readme[start + "```python\n".len()..];
    let snippet = &body[..body.find("```").context("unterminated snippet")?];
    const PATH: &str = "runs/grid3x3-cbf-p2-s1/trajectories.csv";
    ensure!(snippet.contains(PATH), "the snippet no longer reads {PATH}");
    let csv_s = csv.to_str().context("path")?;
    let snippet = snippet.replace(PATH, csv_s);
    let has = |modules: &str| {
        Command::new("python3")
            .args(["-c", &format!("import {modules}")])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    if has("pandas, matplotlib") {
        let out = Command::new("python3")
            .args(["-c", &snippet])
            .current_dir(dir)
            .env("MPLBACKEND", "Agg")
            .output()
            .context("running python3")?;
        ensure!(
            out.status.success(),
            "the README snippet failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        ensure!(dir.join("robot0.png").is_file(), "no robot0.png");
        return Ok(());
    }
    const TEST: &str = "the README's pandas snippet";
    if !has("csv") {
        return skip_unless_ci(TEST, "no python3 on this machine");
    }
    skip_unless_ci(
        TEST,
        "pandas or matplotlib not importable by python3 (outside CI its columns are checked \
         with Python's csv module instead)",
    )?;
    let check = format!(
        "import csv\nrows = list(csv.DictReader(open({csv_s:?})))\n\
         r0 = [r for r in rows if r['robot'] == '0']\n\
         assert r0, 'no rows of robot 0'\n\
         [float(r['x']) + float(r['y']) for r in r0]\nprint(len(rows))\n"
    );
    let out = Command::new("python3")
        .args(["-c", &check])
        .output()
        .context("running python3")?;
    ensure!(
        out.status.success(),
        "python3 could not read the CSV:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(())
}

#[test]
fn a_quadrotor_run_exports_its_twelve_states_and_orientation() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("export-quad")?;
    let scenario = scenario_variant("grid3x3x3.toml", &dir, |s| {
        if let Some(g) = s.grid.as_mut() {
            g.size = vec![2, 1, 1];
        }
        s.planning.players = 1;
        s.planning.horizon = 8;
        s.sim.max_ticks = 6;
    })?;
    let run = dir.join("run");
    start_run(&scenario, &run, &[])?.finish(TIMEOUT)?;
    let log = runlog::RunLog::read(&run)?;
    export(&dir, &run, "csv")?;
    export(&dir, &run, "mcap")?;
    let text = std::fs::read_to_string(run.join("trajectories.csv"))?;
    let header: Vec<&str> = text.lines().next().context("empty")?.split(',').collect();
    for name in state_names(ModelKind::Quadrotor)
        .iter()
        .chain(control_names(ModelKind::Quadrotor))
    {
        ensure!(header.contains(name), "{name} missing: {header:?}");
    }
    ensure!(header.contains(&"psi") && header.contains(&"u4") && header.contains(&"wz"));
    ensure!(
        header.ends_with(&["goal_x", "goal_y", "goal_z"]),
        "{header:?}"
    );
    // Two robots: a record per tick and the final state of each.
    let records = 2 * (log.ticks.len() + 1);
    ensure!(text.lines().count() == 1 + records);
    let m = read_mcap(&run.join("trajectories.mcap"))?;
    check_scene(&m, &log, false)?;
    // Spheres in 3-D, and the robots' frames carry the quadrotor's orientation.
    let scene = &m.scenes[1].1;
    ensure!(
        scene
            .entities
            .iter()
            .all(|e| e.spheres.len() == 2 && e.cylinders.is_empty())
    );
    for (_, tf) in &m.transforms {
        for t in &tf.transforms {
            let q = t.rotation.context("no rotation")?;
            let norm = q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w;
            ensure!((norm - 1.0).abs() < 1e-9, "not a unit quaternion: {q:?}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// Every game control in `log.bin` comes with the agent's plan (`T * m` values) whose first
/// step is the control the agent published; with `--no-plans` the plans are left out and
/// the run is otherwise the same.
#[test]
fn plans_are_logged_and_start_with_the_applied_control() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("export-plans")?;
    let scenario = short_grid3x3(&dir, Some(12))?;
    start_run(&scenario, &dir.join("with"), &[])?.finish(TIMEOUT)?;
    start_run(&scenario, &dir.join("without"), &["--no-plans"])?.finish(TIMEOUT)?;
    let with = runlog::RunLog::read(&dir.join("with"))?;
    let without = runlog::RunLog::read(&dir.join("without"))?;
    let horizon = with.header.scenario()?.planning.horizon;
    let mut checked = 0;
    for t in &with.ticks {
        for (r, a) in t.agents.iter().enumerate() {
            let game = matches!(a.status.source(), runlog::ControlSource::Game { .. });
            if !game {
                ensure!(a.plan.is_empty(), "tick {} robot {r}: {a:?}", t.tick);
                continue;
            }
            ensure!(a.plan.len() == horizon * 2, "tick {} robot {r}", t.tick);
            // No filter, no clipping on this scene: the published control is applied as is.
            if a.filter == runlog::FilterRecord::Off && !a.clipped {
                ensure!(
                    a.plan[..2] == t.controls[2 * r..2 * r + 2],
                    "tick {} robot {r}",
                    t.tick
                );
                checked += 1;
            }
        }
    }
    ensure!(checked > 50, "{checked} plans checked");
    ensure!(without.ticks.len() == with.ticks.len());
    for (a, b) in with.ticks.iter().zip(&without.ticks) {
        ensure!(
            a.states == b.states && a.controls == b.controls,
            "tick {}",
            a.tick
        );
        ensure!(
            b.agents.iter().all(|x| x.plan.is_empty()),
            "tick {}",
            b.tick
        );
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
