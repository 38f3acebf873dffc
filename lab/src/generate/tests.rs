use super::*;
use crate::cli::{Cli, Command};

fn family(args: &[&str]) -> Result<Family> {
    let argv = ["coordinator", "generate"].iter().chain(args);
    match Cli::try_parse_from(argv)?.command {
        Command::Generate(g) => Ok(g.family),
        other => bail!("parsed as {other:?}"),
    }
}

fn parsed(text: &str) -> Result<Scenario> {
    Ok(Scenario::parse(text, Path::new("generated.toml"))?.resolve())
}

#[test]
fn the_shipped_settings_leave_max_ticks_to_the_generator() -> Result<()> {
    for model in [ModelArg::DoubleIntegrator, ModelArg::Quadrotor] {
        let (text, file) = model.settings();
        let (body, dt) = settings_body(text, file)?;
        assert_eq!(dt, 0.1, "{file}");
        assert!(!text.contains("max_ticks ="), "{file} sets max_ticks");
        assert!(
            body.starts_with("[dynamics]"),
            "{file}: header not stripped"
        );
        assert!(
            text.contains(&body),
            "{file}: the body is not the file's text"
        );
        with_max_ticks(&body, 1, "why", file)?;
    }
    assert!(with_max_ticks("[sim]\n[sim]\n", 1, "why", "f").is_err());
    assert!(with_max_ticks("[cost]\n", 1, "why", "f").is_err());
    Ok(())
}

#[test]
fn every_family_renders_a_valid_scenario_with_the_shipped_settings() -> Result<()> {
    let cases: [(&[&str], usize, ModelKind); 6] = [
        (
            &["grid", "--size", "4x3", "--out", "g.toml"],
            12,
            ModelKind::DoubleIntegrator,
        ),
        (
            &[
                "grid",
                "--size",
                "2x2x2",
                "--model",
                "quadrotor",
                "--out",
                "q.toml",
            ],
            8,
            ModelKind::Quadrotor,
        ),
        (
            &["circle", "--n", "16", "--jitter", "0.02", "--out", "c.toml"],
            16,
            ModelKind::DoubleIntegrator,
        ),
        (
            &[
                "circle",
                "--n",
                "5",
                "--model",
                "quadrotor",
                "--out",
                "c.toml",
            ],
            5,
            ModelKind::Quadrotor,
        ),
        (
            &["box", "--n", "50", "--density", "1.0", "--out", "b.toml"],
            50,
            ModelKind::DoubleIntegrator,
        ),
        (
            &["streams", "--n", "3", "--out", "s.toml"],
            6,
            ModelKind::DoubleIntegrator,
        ),
    ];
    for (args, n, model) in cases {
        let text = render(&family(args)?, "coordinator generate ...")?;
        let s = parsed(&text)?;
        assert_eq!((s.n_robots(), s.dynamics.model), (n, model), "{args:?}");
        let robots = s.robots.as_ref().context("unresolved")?;
        assert_eq!(robots.start.len(), n);
        assert!(robots.start.iter().all(|p| p.len() == s.pos_dim()));
        let (settings, _) = ModelArg::settings(match model {
            ModelKind::DoubleIntegrator => ModelArg::DoubleIntegrator,
            ModelKind::Quadrotor => ModelArg::Quadrotor,
            ModelKind::Unicycle => ModelArg::Unicycle,
        });
        // Every section after [sim]'s header is the settings text, byte for byte.
        let tail = settings.split("[sim]\n").nth(1).context("no [sim]")?;
        assert!(
            text.ends_with(tail),
            "{args:?}: settings not copied verbatim"
        );
        // Both models ship their safety filter on.
        assert!(s.filter_on(), "{args:?}");
    }
    Ok(())
}

#[test]
fn the_same_arguments_give_the_same_bytes_and_the_seed_matters() -> Result<()> {
    let cases: [&[&str]; 3] = [
        &["box", "--n", "20", "--out", "b.toml", "--seed"],
        &[
            "circle", "--n", "12", "--jitter", "0.01", "--out", "c.toml", "--seed",
        ],
        &["streams", "--n", "4", "--out", "s.toml", "--seed"],
    ];
    for args in cases {
        let with_seed = |seed: &'static str| [args, &[seed]].concat();
        let a = render(&family(&with_seed("3"))?, "cmd")?;
        assert_eq!(a, render(&family(&with_seed("3"))?, "cmd")?, "{args:?}");
        let b = render(&family(&with_seed("4"))?, "cmd")?;
        assert_ne!(a, b, "{args:?}: seed ignored");
    }
    Ok(())
}

#[test]
fn the_header_names_the_command_and_the_scene() -> Result<()> {
    let f = family(&["circle", "--n", "8", "--out", "dir/c8.toml"])?;
    let text = render(&f, "coordinator generate circle --n 8 --out dir/c8.toml")?;
    assert!(text.starts_with("# Antipodal circle: 8 robots"));
    assert!(
        text.contains("\n# Written by:  coordinator generate circle --n 8 --out dir/c8.toml\n")
    );
    assert!(text.lines().all(|l| l.len() <= 100), "a long line");
    assert!(text.contains("name = \"circle8\"\nseed = 1\n"));
    assert!(text.contains("coordinator run dir/c8.toml"));
    Ok(())
}

#[test]
fn max_ticks_scales_with_the_diameter() -> Result<()> {
    assert_eq!(max_ticks(1.0, 0.1), 300, "the minimum of 30 s");
    // The crossing scene: 32 robots 0.8 m apart, diameter about 8.15 m.
    assert_eq!(max_ticks(8.0, 0.1), 400);
    assert_eq!(max_ticks(21.0, 0.1), 1050);
    let f = family(&["circle", "--n", "32", "--out", "c.toml"])?;
    let s = parsed(&render(&f, "cmd")?)?;
    let radius = 32.0 * 0.8 / std::f64::consts::TAU;
    assert_eq!(s.sim.max_ticks, max_ticks(2.0 * radius, 0.1));
    assert!(s.sim.max_ticks > 400 && s.sim.max_ticks < 420);
    Ok(())
}

#[test]
fn generated_grids_use_the_scenario_grid_and_quadrotors_fly() -> Result<()> {
    let text = render(
        &family(&["grid", "--size", "10x10", "--out", "g.toml"])?,
        "cmd",
    )?;
    assert!(text.contains("[grid]\nsize = [10, 10]\nspacing = 1.0\njitter = 0.02\n"));
    assert!(text.contains("name = \"grid10x10\""));
    let f = family(&[
        "streams",
        "--n",
        "2",
        "--model",
        "quadrotor",
        "--out",
        "s.toml",
    ])?;
    let s = parsed(&render(&f, "cmd")?)?;
    let robots = s.robots.context("unresolved")?;
    assert!(
        robots
            .start
            .iter()
            .chain(&robots.goal)
            .all(|p| p[2] == ALTITUDE)
    );
    Ok(())
}

#[test]
fn bad_options_are_clear_errors() -> Result<()> {
    let message = |args: &[&str]| -> Result<String> {
        let f = family(args)?;
        Ok(format!(
            "{:#}",
            render(&f, "cmd").err().context("no error")?
        ))
    };
    // A grid of the wrong dimension and a crowded box: tests/tests/generate.rs, through the
    // binary (the message, the exit code and that nothing is written).
    let m = message(&["circle", "--n", "8", "--name", "a b", "--out", "c.toml"])?;
    assert!(m.contains("--name"), "{m}");
    let m = message(&["streams", "--n", "1", "--out", "s.toml"])?;
    assert!(m.contains("--n") && m.contains("got 1"), "{m}");
    for bad in ["10", "10x", "0x3", "2x2x2x2", "axb"] {
        assert!(parse_size(bad).is_err(), "{bad}");
    }
    assert_eq!(
        parse_size("3x4").map_err(anyhow::Error::msg)?,
        GridSize(vec![3, 4])
    );
    assert!(
        family(&["circle", "--n", "8"]).is_err(),
        "--out is required"
    );
    Ok(())
}

#[test]
fn shell_command_quotes_what_a_shell_would_interpret() {
    let argv = [
        "/x/coordinator",
        "generate",
        "circle",
        "--name",
        "a b",
        "--out",
        "it's.toml",
    ];
    assert_eq!(
        shell_command(argv.map(String::from)),
        r"coordinator generate circle --name 'a b' --out 'it'\''s.toml'"
    );
}

#[test]
fn the_obstacle_families_render_valid_scenes_with_their_obstacles() -> Result<()> {
    let cases: [(&[&str], usize, usize); 3] = [
        (&["corridor", "--n", "10", "--gap", "2"], 20, 6),
        (&["doorway", "--n", "20", "--door", "1.5"], 20, 6),
        (&["pillars", "--n", "50", "--pillars", "12"], 50, 16),
    ];
    for (args, robots, obstacles) in cases {
        let mut argv = args.to_vec();
        argv.extend(["--out", "x.toml"]);
        let text = render(&family(&argv)?, "cmd")?;
        let s = parsed(&text)?;
        assert_eq!(s.n_robots(), robots, "{args:?}");
        assert_eq!(s.obstacles.len(), obstacles, "{args:?}");
        // The settings are the shipped ones, untouched: the obstacle terms take their
        // documented defaults.
        assert_eq!(s.cost.obstacle_radius, None);
        // The obstacle-free twin: the same robots, no obstacles.
        argv.push("--no-obstacles");
        let bare = parsed(&render(&family(&argv)?, "cmd")?)?;
        assert!(bare.obstacles.is_empty());
        assert_eq!(bare.robots, s.robots, "{args:?}");
        assert_eq!(bare.name, format!("{}_bare", s.name));
    }
    // The door's width is the gap between its two wall segments.
    let text = render(
        &family(&["doorway", "--n", "5", "--door", "1.2", "--out", "x.toml"])?,
        "cmd",
    )?;
    let s = parsed(&text)?;
    let door: Vec<f64> = (-200..=200)
        .map(|k| f64::from(k) * 0.01)
        .filter(|&y| s.obstacles.iter().all(|o| o.distance(&[0.0, y]) > 0.0))
        .collect();
    assert!(
        (door.len() as f64 * 0.01 - 1.2).abs() < 0.021,
        "door {}",
        door.len()
    );
    Ok(())
}

#[test]
fn pillars_move_with_the_seed_and_other_models_are_refused() -> Result<()> {
    let a = render(
        &family(&["pillars", "--n", "20", "--seed", "1", "--out", "x.toml"])?,
        "c",
    )?;
    let b = render(
        &family(&["pillars", "--n", "20", "--seed", "2", "--out", "x.toml"])?,
        "c",
    )?;
    assert_ne!(parsed(&a)?.obstacles, parsed(&b)?.obstacles);
    let quad = family(&[
        "corridor",
        "--n",
        "5",
        "--model",
        "quadrotor",
        "--out",
        "x.toml",
    ])?;
    let Err(e) = render(&quad, "c") else {
        bail!("a quadrotor corridor was rendered");
    };
    let e = e.to_string();
    assert!(e.contains("double-integrator"), "{e}");
    Ok(())
}
