//! Bad input (issue 5) never panics and is reported clearly: a fuzz test of the scenario
//! validator over hundreds of generated mutations of the shipped scenarios (each must be an
//! error naming the file and a field or the parse position), and bad files / command lines
//! given to the coordinator (non-zero exit, a clear message, no process spawned).

use std::collections::BTreeMap;
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, ensure};
use localgames_tests::{binary, processes_with_arg, short_grid3x3, temp_dir, workspace_root};
use scenario::Scenario;

/// A small deterministic generator (SplitMix64).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
}

type Table = toml::Table;
type Value = toml::Value;

fn get_mut<'a>(t: &'a mut Table, path: &[&str]) -> Option<&'a mut Value> {
    let (first, rest) = path.split_first()?;
    let v = t.get_mut(*first)?;
    if rest.is_empty() {
        Some(v)
    } else {
        get_mut(v.as_table_mut()?, rest)
    }
}

fn set(t: &mut Table, path: &str, v: Value) -> bool {
    let parts: Vec<&str> = path.split('.').collect();
    let Some((last, parents)) = parts.split_last() else {
        return false;
    };
    let table = if parents.is_empty() {
        Some(&mut *t)
    } else {
        get_mut(t, parents).and_then(Value::as_table_mut)
    };
    match table {
        Some(table) => {
            table.insert((*last).to_owned(), v);
            true
        }
        None => false,
    }
}

fn f(v: f64) -> Value {
    Value::Float(v)
}
fn i(v: i64) -> Value {
    Value::Integer(v)
}
fn st(v: &str) -> Value {
    Value::String(v.to_owned())
}

/// One tree mutation that makes any valid scenario invalid; returns its class, or `None`
/// when it does not apply to this document.
fn mutate_tree(t: &mut Table, rng: &mut Rng) -> Option<&'static str> {
    let n_robots = robot_count(t);
    let pd = t
        .get("dynamics")
        .and_then(|d| d.get("model"))
        .and_then(Value::as_str)
        .map_or(2, |m| if m == "quadrotor" { 3 } else { 2 });
    let radius = t
        .get("cost")
        .and_then(|c| c.get("radius"))
        .and_then(Value::as_float)
        .unwrap_or(0.6);
    match rng.below(9) {
        0 => {
            // A required field removed.
            let mut required = vec![
                "name",
                "dynamics",
                "cost",
                "dynamics.model",
                "dynamics.dt",
                "cost.q",
                "cost.qf",
                "cost.r",
                "cost.mu",
                "cost.radius",
            ];
            if t.contains_key("grid") {
                required.extend(["grid.size", "grid.spacing"]);
            }
            if t.contains_key("robots") {
                required.extend(["robots.start", "robots.goal"]);
            }
            let path = *rng.pick(&required);
            let parts: Vec<&str> = path.split('.').collect();
            let (last, parents) = parts.split_last()?;
            let table = if parents.is_empty() {
                Some(&mut *t)
            } else {
                get_mut(t, parents).and_then(Value::as_table_mut)
            }?;
            table.remove(*last)?;
            Some("missing field")
        }
        1 => {
            // An unknown field.
            let tables = [
                "", "grid", "dynamics", "cost", "planning", "solver", "sim", "robots",
            ];
            let table = *rng.pick(&tables);
            let key = format!("zz_{}", rng.next() % 1000);
            let path = if table.is_empty() {
                key
            } else {
                format!("{table}.{key}")
            };
            if !table.is_empty() && !t.contains_key(table) {
                t.insert(table.to_owned(), Value::Table(Table::new()));
            }
            set(t, &path, i(1)).then_some("unknown field")
        }
        2 => {
            // A wrong type.
            let choices = [
                ("name", i(7)),
                ("seed", st("one")),
                ("seed", f(1.5)),
                ("dynamics.model", i(3)),
                ("dynamics.dt", st("fast")),
                ("dynamics.substeps", f(1.5)),
                ("cost.q", f(1.0)),
                ("cost.mu", st("big")),
                ("cost.radius", Value::Array(vec![f(0.6)])),
                ("planning.method", i(1)),
                ("planning.players", f(2.5)),
                ("planning.horizon", st("10")),
                ("sim.max_ticks", i(-5)),
                ("sim.deadline_ms", f(-1.0)),
                ("sim.goal_tolerance", Value::Boolean(true)),
                ("cost", i(3)),
                ("dynamics", st("double_integrator")),
            ];
            let (path, v) = rng.pick(&choices);
            let (path, v) = (*path, v.clone());
            if !path.contains('.') || t.contains_key(path.split('.').next()?) {
                set(t, path, v).then_some("wrong type")
            } else {
                t.insert(
                    path.split('.').next()?.to_owned(),
                    Value::Table(Table::new()),
                );
                set(t, path, v).then_some("wrong type")
            }
        }
        3 => {
            // dt <= 0 (or not finite), substeps out of range.
            let v = *rng.pick(&[0.0, -0.1, f64::NAN, f64::INFINITY, f64::NEG_INFINITY]);
            if rng.below(4) == 0 {
                set(t, "dynamics.substeps", i(*rng.pick(&[0, 1001]))).then_some("invalid dynamics")
            } else {
                set(t, "dynamics.dt", f(v)).then_some("invalid dynamics")
            }
        }
        4 => {
            // Planning: horizon 0 or too long, p >= N or < 1, unknown method, bad kappa.
            if !t.contains_key("planning") {
                t.insert("planning".into(), Value::Table(Table::new()));
            }
            let n = n_robots as i64;
            match rng.below(5) {
                0 => set(t, "planning.horizon", i(*rng.pick(&[0, 41, 1000]))),
                1 => {
                    // `full` and `none` ignore p but still check it.
                    set(t, "planning.players", i(*rng.pick(&[0, n, n + 5])))
                }
                2 => set(
                    t,
                    "planning.method",
                    st(rng.pick::<&str>(&["magic", "", "cbf2", "nearest-friend"])),
                ),
                3 => set(t, "planning.kappa", f(*rng.pick(&[0.0, -5.0, f64::NAN]))),
                _ => set(t, "planning.comm_radius", f(*rng.pick(&[0.0, -3.0]))),
            }
            .then_some("invalid planning")
        }
        5 => {
            // Negative / zero weights, radius <= 0.
            let which = *rng.pick(&["cost.q", "cost.qf", "cost.r", "cost.mu", "cost.radius"]);
            if which == "cost.mu" || which == "cost.radius" {
                return set(t, which, f(*rng.pick(&[-1.0, f64::NAN, f64::NEG_INFINITY])))
                    .then_some("invalid cost");
            }
            let bad = if which == "cost.r" {
                *rng.pick(&[0.0, -0.5, f64::NAN])
            } else {
                *rng.pick(&[-1.0, f64::NAN, f64::INFINITY])
            };
            let arr = get_mut(t, &["cost", which.trim_start_matches("cost.")])?.as_array_mut()?;
            if arr.is_empty() {
                return None;
            }
            let k = rng.below(arr.len());
            arr[k] = f(bad);
            Some("invalid cost")
        }
        6 => {
            // The grid: zero robots, wrong dimension, too many, bad spacing / jitter.
            if !t.contains_key("grid") {
                return None;
            }
            let spacing = get_mut(t, &["grid", "spacing"])
                .and_then(|v| v.as_float())
                .unwrap_or(1.0);
            let size = |v: &[i64]| Value::Array(v.iter().map(|&x| i(x)).collect());
            match rng.below(6) {
                0 => set(
                    t,
                    "grid.size",
                    if pd == 2 {
                        size(&[0, 3])
                    } else {
                        size(&[3, 0, 3])
                    },
                ),
                1 => set(t, "grid.size", size(&[])),
                2 => set(
                    t,
                    "grid.size",
                    if pd == 2 { size(&[3]) } else { size(&[3, 3]) },
                ),
                3 => set(t, "grid.size", size(&vec![20; pd])),
                4 => set(t, "grid.spacing", f(*rng.pick(&[0.0, -1.0, 0.05]))),
                _ => set(t, "grid.jitter", f(*rng.pick(&[-0.1, 0.3 * spacing]))),
            }
            .then_some("invalid grid")
        }
        7 => {
            // Explicit positions: outside the grid, duplicates, wrong length, counts.
            let has_grid = t.contains_key("grid");
            let robots = get_mut(t, &["robots"])?.as_table_mut()?;
            let field = if rng.below(2) == 0 { "start" } else { "goal" };
            let list = robots.get_mut(field)?.as_array_mut()?;
            if list.len() < 2 {
                return None;
            }
            let (a, b) = (rng.below(list.len()), rng.below(list.len()));
            match rng.below(4) {
                0 if has_grid => {
                    let p = list[a].as_array_mut()?;
                    let c = rng.below(p.len());
                    let v = p[c].as_float()?;
                    p[c] = f(v + 100.0);
                    Some("position outside the grid")
                }
                1 if a != b => {
                    list[a] = list[b].clone();
                    Some("duplicate position")
                }
                2 => {
                    list[a].as_array_mut()?.push(f(0.0));
                    Some("position of wrong dimension")
                }
                _ => {
                    list.pop();
                    Some("wrong number of positions")
                }
            }
        }
        _ => {
            // Simulation limits.
            if !t.contains_key("sim") {
                t.insert("sim".into(), Value::Table(Table::new()));
            }
            let (path, v) = match rng.below(5) {
                0 => ("sim.max_ticks", i(0)),
                1 => ("sim.deadline_ms", i(0)),
                2 => ("sim.goal_tolerance", f(*rng.pick(&[0.0, -0.1]))),
                3 => (
                    "sim.collision_radius",
                    f(*rng.pick(&[0.0, radius, 2.0 * radius])),
                ),
                _ => ("sim.speed_tolerance", f(f64::NAN)),
            };
            set(t, path, v).then_some("invalid sim")
        }
    }
}

/// A text mutation that breaks the TOML syntax; `None` if it does not apply.
fn mutate_text(text: &str, rng: &mut Rng) -> Option<(String, &'static str)> {
    let lines: Vec<&str> = text.lines().collect();
    let assignments: Vec<usize> = (0..lines.len())
        .filter(|&k| {
            let l = lines[k].trim_start();
            !l.starts_with('#') && l.contains(" = ")
        })
        .collect();
    let mut out: Vec<String> = lines.iter().map(|l| (*l).to_owned()).collect();
    let class = match rng.below(6) {
        0 => {
            let garbage = *rng.pick(&["= 1", "[grid", "key =", "x = \"unterminated", "[[", "]"]);
            out.insert(rng.below(lines.len() + 1), garbage.to_owned());
            "syntax error"
        }
        1 => {
            let k = *rng.pick(&assignments);
            let cut = out[k].find(" = ")? + 2;
            out[k].truncate(cut);
            "value missing"
        }
        2 => {
            let k = *rng.pick(&assignments);
            out[k] = out[k].replacen(" = ", " : ", 1);
            "syntax error"
        }
        3 => {
            // A duplicate key.
            let k = *rng.pick(&assignments);
            let dup = out[k].clone();
            out.insert(k + 1, dup);
            "duplicate key"
        }
        4 => {
            // Cut the file inside a string or an array.
            let k = *rng.pick(&assignments);
            let code = out[k].split('#').next().unwrap_or_default();
            let at = code.find(['"', '['])?;
            out[k].truncate(at + 1);
            out.truncate(k + 1);
            "truncated file"
        }
        _ => {
            // Not TOML at all.
            return Some((
                rng.pick(&[
                    "{\"name\": \"json\"}",
                    "<scenario/>",
                    "name: yaml\ngrid:\n  size: [3, 3]",
                    "\u{0}\u{1}\u{2}",
                ])
                .to_string(),
                "not TOML",
            ));
        }
    };
    Some((out.join("\n") + "\n", class))
}

/// The number of robots of a raw document (for the `players` mutations).
fn robot_count(t: &Table) -> usize {
    if let Some(start) = t
        .get("robots")
        .and_then(|r| r.get("start"))
        .and_then(Value::as_array)
    {
        return start.len();
    }
    t.get("grid")
        .and_then(|g| g.get("size"))
        .and_then(Value::as_array)
        .map_or(0, |s| {
            s.iter()
                .map(|v| v.as_integer().unwrap_or(0).max(0) as usize)
                .product()
        })
}

/// The message names the file and a field or the parser's position.
fn clear(msg: &str, file: &str) -> bool {
    msg.contains(file)
        && (msg.contains("field `") || msg.contains("line ") || msg.contains("TOML parse error"))
}

#[test]
fn fuzzed_scenarios_are_rejected_clearly_and_never_panic() -> Result<()> {
    let dir = workspace_root().join("scenarios");
    let mut bases: Vec<(String, String)> = Vec::new();
    for name in ["grid3x3.toml", "grid5x5.toml", "grid3x3x3.toml"] {
        let path = dir.join(name);
        let text = std::fs::read_to_string(&path)?;
        let resolved = Scenario::load(&path)?.resolve().to_toml()?;
        bases.push((name.to_owned(), text));
        bases.push((format!("resolved-{name}"), resolved));
    }
    let mut tried = 0usize;
    let mut clear_errors = 0usize;
    let mut per_class: BTreeMap<&str, (usize, String)> = BTreeMap::new();
    let mut failures: Vec<String> = Vec::new();
    for (b, (name, text)) in bases.iter().enumerate() {
        let table: Table = toml::from_str(text).with_context(|| name.clone())?;
        for seed in 0..150u64 {
            let mut rng = Rng(seed * 1000 + b as u64);
            // 1 in 4: a syntax mutation of the text; otherwise 1-3 tree mutations.
            let (mutated, classes) = if rng.below(4) == 0 {
                match mutate_text(text, &mut rng) {
                    Some((m, c)) => (m, vec![c]),
                    None => continue,
                }
            } else {
                let mut t = table.clone();
                let mut classes = Vec::new();
                for _ in 0..1 + rng.below(3) {
                    if let Some(c) = mutate_tree(&mut t, &mut rng) {
                        classes.push(c);
                    }
                }
                if classes.is_empty() {
                    continue;
                }
                (toml::to_string(&t)?, classes)
            };
            tried += 1;
            let file = format!("fuzz/{name}-{seed}.toml");
            let outcome = std::panic::catch_unwind(AssertUnwindSafe(|| {
                Scenario::parse(&mutated, Path::new(&file)).map(|_| ())
            }));
            let label = classes.join(" + ");
            match outcome {
                Err(_) => failures.push(format!("{file} ({label}): PANIC")),
                Ok(Ok(())) => failures.push(format!("{file} ({label}) was accepted:\n{mutated}")),
                Ok(Err(e)) => {
                    let msg = e.to_string();
                    if clear(&msg, &file) {
                        clear_errors += 1;
                        // Examples only from single mutations (they show that class).
                        let example = if classes.len() == 1 {
                            msg.clone()
                        } else {
                            String::new()
                        };
                        let entry = per_class.entry(classes[0]).or_insert((0, String::new()));
                        entry.0 += 1;
                        if entry.1.is_empty() {
                            entry.1 = example;
                        }
                    } else {
                        failures.push(format!("{file} ({label}): unclear error: {msg}"));
                    }
                }
            }
        }
    }
    println!("fuzz: {tried} malformed scenarios tried, {clear_errors} clear errors");
    for (class, (count, example)) in &per_class {
        let lines: Vec<&str> = example.lines().collect();
        let first = match (lines.first(), lines.last()) {
            (Some(a), Some(b)) if lines.len() > 1 => format!("{a} ... {b}"),
            (Some(a), _) => (*a).to_owned(),
            _ => String::new(),
        };
        println!("  {class:<28} {count:>4}   e.g. {first}");
    }
    ensure!(
        failures.is_empty(),
        "{} of {tried} cases failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
    ensure!(tried >= 800, "only {tried} cases generated");
    ensure!(
        per_class.len() >= 12,
        "classes covered: {:?}",
        per_class.keys()
    );
    Ok(())
}

#[test]
fn bad_files_and_options_exit_nonzero_and_spawn_nothing() -> Result<()> {
    let dir = temp_dir("bad-input")?;
    let good = short_grid3x3(&dir, Some(10))?;
    let good_text = std::fs::read_to_string(&good)?;
    let write = |name: &str, text: &str| -> Result<PathBuf> {
        let p = dir.join(name);
        std::fs::write(&p, text)?;
        Ok(p)
    };
    let not_toml = write("not-toml.toml", "this is not toml\n")?;
    let unknown = write("unknown.toml", &format!("{good_text}\nbogus = 1\n"))?;
    let p_too_big = write(
        "players.toml",
        &good_text.replace("players = 2", "players = 9"),
    )?;
    let dt = write("dt.toml", &good_text.replace("dt = 0.1", "dt = 0.0"))?;
    // Issue 11: values that used to get through (NaN states, panics, wrap-around), and
    // files that blocked or read forever.
    let dt_huge = write("dt-huge.toml", &good_text.replace("dt = 0.1", "dt = 1e300"))?;
    let budget = write(
        "budget.toml",
        &good_text.replace("[solver]", "[solver]\ntime_budget_ms = 1e300"),
    )?;
    let spacing = write(
        "spacing.toml",
        &good_text.replace("spacing = 1.0", "spacing = 1e308"),
    )?;
    let wrap = write(
        "wrap.toml",
        &good_text.replace("size = [3, 3]", "size = [4611686018427387905, 4]"),
    )?;
    ensure!(
        [&budget, &wrap, &spacing, &dt_huge]
            .iter()
            .all(|p| std::fs::read_to_string(p).is_ok_and(|t| t != good_text)),
        "the test's replacements did not apply"
    );
    let fifo = dir.join("fifo.toml");
    ensure!(
        Command::new("mkfifo").arg(&fifo).status()?.success(),
        "mkfifo failed"
    );
    let s = |p: &Path| p.display().to_string();
    // (arguments, exit code, what stderr must contain)
    let cases: Vec<(Vec<String>, i32, Vec<String>)> = vec![
        (vec![s(&not_toml)], 1, vec![s(&not_toml), "line 1".into()]),
        (
            vec![s(&unknown)],
            1,
            vec![s(&unknown), "unknown field `bogus`".into()],
        ),
        (
            vec![s(&p_too_big)],
            1,
            vec![s(&p_too_big), "planning.players".into()],
        ),
        (
            vec![s(&dt)],
            1,
            vec![s(&dt), "dynamics.dt".into(), "> 0".into()],
        ),
        (
            vec![s(&good), "--kill-agent".into(), "9".into()],
            1,
            vec!["--kill-agent 9".into(), "9 robots".into()],
        ),
        (
            vec![s(&good), "--slow-agent".into(), "1".into()],
            2,
            vec!["--slow-ms".into()],
        ),
        (
            vec![s(&good), "--deadline-ms".into(), "soon".into()],
            2,
            vec!["--deadline-ms".into(), "invalid digit".into()],
        ),
        (
            vec![s(&good), "--deadline-ms".into(), "0".into()],
            1,
            vec!["sim.deadline_ms".into(), "command line".into()],
        ),
        (
            vec![s(&good), "--players".into(), "0".into()],
            1,
            vec!["planning.players".into(), ">= 1".into()],
        ),
        (
            vec![s(&dt_huge)],
            1,
            vec![s(&dt_huge), "dynamics.dt".into(), "at most 10 s".into()],
        ),
        (
            vec![s(&dt_huge), "--realtime".into()],
            1,
            vec![s(&dt_huge), "dynamics.dt".into()],
        ),
        (
            vec![s(&budget)],
            1,
            vec![s(&budget), "time_budget_ms".into(), "3600000".into()],
        ),
        (
            vec![s(&spacing)],
            1,
            vec![s(&spacing), "grid.spacing".into(), "at most 1000 m".into()],
        ),
        (
            vec![s(&wrap)],
            1,
            vec![s(&wrap), "grid.size".into(), "<= 16777216".into()],
        ),
        (
            vec![s(&good), "--players".into(), "18446744073709551615".into()],
            1,
            vec!["planning.players".into(), "command line".into()],
        ),
        (
            vec![
                s(&good),
                "--max-ticks".into(),
                "18446744073709551615".into(),
            ],
            1,
            vec!["sim.max_ticks".into(), "at most".into()],
        ),
        (
            vec![
                s(&good),
                "--deadline-ms".into(),
                "18446744073709551615".into(),
            ],
            1,
            vec!["sim.deadline_ms".into(), "at most".into()],
        ),
        (
            vec![s(&fifo)],
            1,
            vec![s(&fifo), "a FIFO".into(), "regular file".into()],
        ),
        (
            vec!["/dev/urandom".into()],
            1,
            vec!["/dev/urandom".into(), "character device".into()],
        ),
        (
            vec!["/dev/zero".into()],
            1,
            vec!["/dev/zero".into(), "character device".into()],
        ),
    ];
    for (k, (args, code, wants)) in cases.iter().enumerate() {
        let out_dir = dir.join(format!("out-{k}"));
        let started = std::time::Instant::now();
        let out = Command::new(binary("coordinator")?)
            .arg("run")
            .args(args)
            .arg("--quiet")
            .arg("--out")
            .arg(&out_dir)
            .output()?;
        // Refused at once: nothing blocks on a FIFO or reads a device to its end.
        ensure!(
            started.elapsed() < std::time::Duration::from_secs(10),
            "{args:?}: took {:?}",
            started.elapsed()
        );
        let err = String::from_utf8_lossy(&out.stderr);
        ensure!(
            out.status.code() == Some(*code),
            "{args:?}: exit {:?}, want {code}: {err}",
            out.status.code()
        );
        for want in wants {
            ensure!(
                err.contains(want.as_str()),
                "{args:?}: {want:?} not in: {err}"
            );
        }
        // Nothing started: no run directory, no agent log, no process of it.
        ensure!(
            !out_dir.join("agents").exists(),
            "{args:?}: agents were started"
        );
        ensure!(
            processes_with_arg(&out_dir.display().to_string()).is_empty(),
            "{args:?}: processes left"
        );
    }
    println!(
        "bad command lines / files given to the coordinator: {} tried, {} clear errors",
        cases.len(),
        cases.len()
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Faults during a run.
