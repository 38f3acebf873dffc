//! Parsing: defaults, the shipped scenarios, unknown fields and methods, syntax errors,
//! and which files are read at all.

use super::*;

#[test]
fn minimal_scenario_gets_documented_defaults() -> Result<(), ScenarioError> {
    let s = parse(MINIMAL)?;
    assert_eq!(s.seed, 0);
    assert_eq!(s.dynamics.substeps, 1);
    assert_eq!(
        s.planning.method,
        PlanMethod::Game(Method::ControlBarrierFunction)
    );
    assert_eq!(s.planning.players, 2);
    assert_eq!(s.planning.horizon, 20);
    assert_eq!(s.planning.kappa, 5.0);
    assert_eq!(s.planning.comm_radius, None);
    assert_eq!(s.sim, SimConfig::default());
    assert_eq!(s.sim.deadline_ms, 10_000);
    assert_eq!(s.solver_settings(), Settings::default());
    assert_eq!(s.n_robots(), 4);
    Ok(())
}

#[test]
fn shipped_scenarios_are_valid() -> Result<(), ScenarioError> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    for (file, robots, model) in [
        ("grid3x3.toml", 9, ModelKind::DoubleIntegrator),
        ("grid5x5.toml", 25, ModelKind::DoubleIntegrator),
        ("grid3x3x3.toml", 27, ModelKind::Quadrotor),
        ("grid3x3x3_safe.toml", 27, ModelKind::Quadrotor),
        ("grid16x16.toml", 256, ModelKind::DoubleIntegrator),
        ("unicycle5x5.toml", 25, ModelKind::Unicycle),
    ] {
        let s = Scenario::load(&dir.join(file))?;
        assert_eq!(s.n_robots(), robots, "{file}");
        assert_eq!(s.dynamics.model, model, "{file}");
        // Resolving gives a permutation of the grid positions.
        let r = s.clone().resolve();
        let robots_section = r
            .robots
            .clone()
            .ok_or_else(|| ScenarioError::Serialize("no robots".into()))?;
        let mut starts = s.grid_positions();
        let mut goals = robots_section.goal.clone();
        let key = |p: &Vec<f64>| {
            p.iter()
                .map(|v| (v * 1000.0).round() as i64)
                .collect::<Vec<_>>()
        };
        starts.sort_by_key(key);
        goals.sort_by_key(key);
        assert_eq!(
            starts, goals,
            "{file}: goals must be a permutation of the starts"
        );
    }
    Ok(())
}

/// No robot-count cap of the old fixed-size wire format (128): a run's payloads are sized
/// for its N.
#[test]
fn more_than_128_robots_are_accepted() -> Result<(), ScenarioError> {
    for (size, n) in [("[13, 10]", 130), ("[16, 16]", 256), ("[100, 100]", 10_000)] {
        let s = parse(&MINIMAL.replace("size = [2, 2]", &format!("size = {size}")))?;
        assert_eq!(s.n_robots(), n);
        assert_eq!(s.resolve().robots.map(|r| r.start.len()), Some(n));
    }
    Ok(())
}

#[test]
fn unknown_fields_are_rejected() {
    let msg = error_of(&format!("{MINIMAL}\nbogus = 1\n"));
    assert!(msg.contains("test.toml") && msg.contains("bogus"), "{msg}");
    let msg = error_of(&MINIMAL.replace("spacing = 1.0", "spacing = 1.0\nspcing = 2.0"));
    assert!(msg.contains("spcing"), "{msg}");
    let msg = error_of(&format!("{MINIMAL}\n[sim]\nmax_tick = 3\n"));
    assert!(msg.contains("max_tick"), "{msg}");
}

#[test]
fn syntax_and_type_errors_name_the_file() {
    let msg = error_of("name = ");
    assert!(msg.contains("cannot parse scenario test.toml"), "{msg}");
    let msg = error_of(&MINIMAL.replace("dt = 0.1", "dt = \"fast\""));
    assert!(msg.contains("test.toml") && msg.contains("dt"), "{msg}");
}

#[test]
fn unknown_method_is_rejected_with_the_valid_names() {
    let msg = error_of(&format!("{MINIMAL}\n[planning]\nmethod = \"magic\"\n"));
    assert!(
        msg.contains("magic") && msg.contains("cbf") && msg.contains("none"),
        "{msg}"
    );
}

#[test]
fn methods_parse_including_none() -> Result<(), ScenarioError> {
    for (name, want) in [
        ("none", PlanMethod::None),
        ("nn", PlanMethod::Game(Method::NearestNeighbor)),
        ("full", PlanMethod::Game(Method::FullGame)),
        ("bf", PlanMethod::Game(Method::BarrierFunction)),
    ] {
        let s = parse(&format!("{MINIMAL}\n[planning]\nmethod = \"{name}\"\n"))?;
        assert_eq!(s.planning.method, want);
        assert_eq!(want.name(), name);
    }
    Ok(())
}

/// A unique scratch directory below the system temp directory.
fn scratch(name: &str) -> std::io::Result<PathBuf> {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let dir = std::env::temp_dir().join(format!(
        "scenario-test-{name}-{}-{nanos}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}

/// Issue 11: a scenario must be a regular file below 1 MiB; a FIFO, `/dev/urandom`,
/// `/dev/zero` and a directory are refused at once (the FIFO without a writer: opening it
/// must not block), and a file above the limit is never read to its end.
#[test]
fn only_regular_files_below_the_size_limit_are_read() -> std::io::Result<()> {
    let dir = scratch("files")?;
    let fifo = dir.join("fifo.toml");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status()?;
    assert!(made.success(), "mkfifo failed");
    let big = dir.join("big.toml");
    std::fs::write(&big, vec![b'#'; (MAX_SCENARIO_BYTES + 1) as usize])?;
    let cases: [(&Path, &str); 5] = [
        (&fifo, "a FIFO"),
        (Path::new("/dev/urandom"), "a character device"),
        (Path::new("/dev/zero"), "a character device"),
        (&dir, "a directory"),
        (&big, "at most 1048576 bytes"),
    ];
    for (path, want) in cases {
        let start = std::time::Instant::now();
        let msg = match Scenario::load(path) {
            Ok(_) => panic!("{} was accepted", path.display()),
            Err(e) => e.to_string(),
        };
        assert!(
            msg.contains(&path.display().to_string()) && msg.contains(want),
            "{}: {msg}",
            path.display()
        );
        assert!(
            start.elapsed() < std::time::Duration::from_secs(2),
            "{} took {:?}",
            path.display(),
            start.elapsed()
        );
    }
    // Exactly at the limit: read (and then a parse error, not a size error).
    let edge = dir.join("edge.toml");
    let mut text = MINIMAL.as_bytes().to_vec();
    text.resize(MAX_SCENARIO_BYTES as usize, b' ');
    std::fs::write(&edge, &text)?;
    assert!(Scenario::load(&edge).is_ok());
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
