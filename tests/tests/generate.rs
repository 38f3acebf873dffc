//! `coordinator generate` with the real binary: the file it writes is reproducible byte for
//! byte and runs; bad options are refused with a clear error and write nothing.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, ensure};
use localgames_tests::{binary, exclusive, start_run, temp_dir};

fn generate(args: &[&str], out: &Path) -> Result<Output> {
    Command::new(binary("coordinator")?)
        .arg("generate")
        .args(args)
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .output()
        .context("running coordinator generate")
}

#[test]
fn a_generated_scene_is_reproducible_and_runs() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("generate")?;
    let file = dir.join("scenes").join("streams.toml");
    let args = ["streams", "--n", "2", "--seed", "5"];
    let first = generate(&args, &file)?;
    ensure!(first.status.success(), "{first:?}");
    let bytes = std::fs::read(&file)?;
    let again = generate(&args, &file)?;
    ensure!(again.status.success(), "{again:?}");
    ensure!(
        std::fs::read(&file)? == bytes,
        "the same arguments wrote other bytes"
    );
    let text = String::from_utf8(bytes)?;
    let command = format!(
        "# Written by:  coordinator generate streams --n 2 --seed 5 --out {}\n",
        file.display()
    );
    ensure!(text.contains(&command), "no command in the header:\n{text}");

    let done = start_run(&file, &dir.join("run"), &["--max-ticks", "30"])?
        .finish(Duration::from_secs(60))?;
    let summary = done.summary()?;
    ensure!(
        summary.scenario == "streams2" && summary.robots == 4 && summary.seed == 5,
        "{summary:?}"
    );
    ensure!(summary.ticks == 30, "ticks {}", summary.ticks);
    // The shipped planar settings have the safety filter: every agent-tick went through it.
    let filter = summary
        .filter
        .context("no filter counts: [safety] was not copied")?;
    ensure!(filter.total() == 4 * 30, "filter counts {filter:?}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn a_box_too_crowded_is_refused_and_nothing_is_written() -> Result<()> {
    let dir = temp_dir("generate-bad")?;
    let file = dir.join("box.toml");
    let args = [
        "box",
        "--n",
        "50",
        "--density",
        "5",
        "--min-separation",
        "1",
    ];
    let out = generate(&args, &file)?;
    let err = String::from_utf8_lossy(&out.stderr);
    ensure!(out.status.code() == Some(1), "exit {:?}: {err}", out.status);
    ensure!(
        err.contains("cannot place robot")
            && err.contains("--min-separation")
            && err.contains("--density"),
        "{err}"
    );
    ensure!(!file.exists(), "a file was written");
    let out = generate(&["grid", "--size", "10x10", "--model", "quadrotor"], &file)?;
    let err = String::from_utf8_lossy(&out.stderr);
    ensure!(
        out.status.code() == Some(1) && err.contains("--size") && err.contains("needs 3"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
