//! File attacks and machine limits (issue 22, items 3 and 4), with the real binaries: a run
//! directory whose `agents` is a link, export onto a device, a FIFO and a link, a corrupt
//! `log.bin`, hosts files that are a FIFO or a device, and a grid the machine cannot hold
//! (an agent started by hand for a run that does not exist: `agent/tests/cli.rs`). Each is refused with an error
//! that names the path and what is wrong, touches nothing foreign and leaves nothing behind.

use std::os::unix::fs::FileTypeExt as _;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, ensure};
use localgames_tests::{
    exclusive, run_coordinator, scenario_variant, short_grid3x3, start_run, temp_dir,
};

const TIMEOUT: Duration = Duration::from_secs(60);

fn mkfifo(path: &Path) -> Result<()> {
    let ok = Command::new("mkfifo").arg(path).status()?.success();
    ensure!(ok, "mkfifo {}", path.display());
    Ok(())
}

/// Names in `dir` that contain `.tmp`.
fn temporaries(dir: &Path) -> Result<Vec<String>> {
    Ok(std::fs::read_dir(dir)?
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect())
}

#[test]
fn force_into_a_directory_whose_agents_is_a_link_is_refused() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("files-agents-link")?;
    let scenario = short_grid3x3(&dir, Some(5))?;
    let victim = dir.join("victim");
    std::fs::create_dir_all(&victim)?;
    std::fs::write(victim.join("agent-000.log"), b"foreign")?;
    let out = dir.join("run");
    std::fs::create_dir_all(&out)?;
    std::os::unix::fs::symlink(&victim, out.join("agents"))?;
    let args = [
        "run",
        scenario.to_str().context("path")?,
        "--quiet",
        "--force",
    ];
    let out_s = out.to_str().context("path")?;
    let (code, _, stderr) = run_coordinator(
        &dir,
        "run",
        &[&args[..], &["--out", out_s]].concat(),
        TIMEOUT,
    )?;
    ensure!(code == Some(1), "exit {code:?}: {stderr}");
    ensure!(
        stderr.contains("agents") && stderr.contains("symbolic link"),
        "{stderr}"
    );
    ensure!(std::fs::read(victim.join("agent-000.log"))? == b"foreign");
    let names: Vec<_> = std::fs::read_dir(&victim)?.flatten().collect();
    ensure!(
        names.len() == 1,
        "written into the link's target: {names:?}"
    );
    ensure!(
        !out.join(runlog::LOG_FILE).exists(),
        "the run started: a log exists"
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn export_never_writes_through_a_device_a_fifo_or_a_link() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("files-export")?;
    let scenario = short_grid3x3(&dir, Some(5))?;
    let run = dir.join("run");
    start_run(&scenario, &run, &[])?.finish(TIMEOUT)?;
    let fifo = dir.join("fifo");
    mkfifo(&fifo)?;
    let victim = dir.join("victim.csv");
    std::fs::write(&victim, b"foreign")?;
    let link = dir.join("link.csv");
    std::os::unix::fs::symlink(&victim, &link)?;
    let run_s = run.to_str().context("path")?;
    for (target, what) in [
        (Path::new("/dev/null"), "a character device"),
        (fifo.as_path(), "a FIFO"),
        (link.as_path(), "a symbolic link"),
    ] {
        let t = Instant::now();
        let target_s = target.to_str().context("path")?;
        let (code, _, stderr) = run_coordinator(
            &dir,
            "export",
            &["export", run_s, "--format", "csv", "--out", target_s],
            TIMEOUT,
        )?;
        ensure!(code == Some(1), "{target_s}: exit {code:?}: {stderr}");
        ensure!(
            stderr.contains(target_s) && stderr.contains(what),
            "{target_s}: {stderr}"
        );
        ensure!(t.elapsed() < Duration::from_secs(10), "{target_s}: slow");
    }
    ensure!(
        std::fs::symlink_metadata("/dev/null")?
            .file_type()
            .is_char_device()
    );
    ensure!(std::fs::read(&victim)? == b"foreign");
    ensure!(std::fs::symlink_metadata(&link)?.file_type().is_symlink());
    ensure!(temporaries(&dir)?.is_empty(), "{:?}", temporaries(&dir)?);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn a_corrupt_log_is_an_error_with_its_offset_and_leaves_nothing() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("files-corrupt")?;
    let scenario = short_grid3x3(&dir, Some(5))?;
    let run = dir.join("run");
    start_run(&scenario, &run, &[])?.finish(TIMEOUT)?;
    let log = run.join(runlog::LOG_FILE);
    let mut bytes = std::fs::read(&log)?;
    let at = bytes.len() / 2;
    bytes[at] ^= 0x10;
    std::fs::write(&log, &bytes)?;
    let run_s = run.to_str().context("path")?;
    for cmd in [
        &["export", run_s][..],
        &["plot", run_s, "--no-animation"][..],
    ] {
        let (code, _, stderr) = run_coordinator(&dir, cmd[0], cmd, TIMEOUT)?;
        ensure!(code == Some(1), "{}: exit {code:?}: {stderr}", cmd[0]);
        ensure!(
            stderr.contains("log.bin") && stderr.contains("corrupt at offset"),
            "{}: {stderr}",
            cmd[0]
        );
    }
    ensure!(temporaries(&run)?.is_empty(), "{:?}", temporaries(&run)?);
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn hosts_files_that_are_a_fifo_or_a_device_are_refused_at_once() -> Result<()> {
    let dir = temp_dir("files-hosts")?;
    let fifo = dir.join("hosts.toml");
    mkfifo(&fifo)?;
    let run_s = dir.to_str().context("path")?;
    for hosts in [fifo.to_str().context("path")?, "/dev/zero", "/dev/urandom"] {
        let t = Instant::now();
        let (code, _, stderr) = run_coordinator(
            &dir,
            "launch",
            &["launch", "--hosts", hosts, run_s, "--wait", "0"],
            TIMEOUT,
        )?;
        ensure!(code == Some(1), "{hosts}: exit {code:?}: {stderr}");
        ensure!(
            stderr.contains(hosts) && stderr.contains("a hosts file must be a regular file"),
            "{hosts}: {stderr}"
        );
        ensure!(t.elapsed() < Duration::from_secs(10), "{hosts}: slow");
    }
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

#[test]
fn a_grid_this_machine_cannot_hold_is_refused_before_anything_starts() -> Result<()> {
    let _lock = exclusive();
    let dir = temp_dir("files-huge-grid")?;
    let scenario = scenario_variant("grid3x3.toml", &dir, |s| {
        if let Some(g) = s.grid.as_mut() {
            g.size = vec![4096, 4096];
        }
    })?;
    let out = dir.join("run");
    let t = Instant::now();
    let args = [
        "run",
        scenario.to_str().context("path")?,
        "--out",
        out.to_str().context("path")?,
    ];
    let (code, _, stderr) = run_coordinator(&dir, "run", &args, TIMEOUT)?;
    ensure!(code == Some(1), "exit {code:?}: {stderr}");
    ensure!(
        stderr.contains("16777216 robots") && stderr.contains("fewer robots"),
        "{stderr}"
    );
    ensure!(t.elapsed() < Duration::from_secs(10), "{:?}", t.elapsed());
    ensure!(!out.exists(), "the run directory was created");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Runs `coordinator run SCENARIO --out OUT` in a private mount namespace whose `/dev/shm`
/// is a tmpfs of `size` (`unshare -m`, root); `None` when this machine cannot do that.
fn run_with_shm(size: &str, scenario: &Path, out: &Path) -> Result<Option<(i32, String)>> {
    let probe = Command::new("unshare")
        .args([
            "-m",
            "sh",
            "-c",
            "mount -t tmpfs -o size=64k tmpfs /dev/shm",
        ])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        return Ok(None);
    }
    let script = format!(
        "mount -t tmpfs -o size={size} tmpfs /dev/shm && exec \"$0\" run \"$1\" --quiet --out \"$2\""
    );
    let o = Command::new("unshare")
        .args(["-m", "sh", "-c", &script])
        .arg(localgames_tests::binary("coordinator")?)
        .arg(scenario)
        .arg(out)
        .output()?;
    let code = o.status.code().context("killed by a signal")?;
    Ok(Some((
        code,
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )))
}

#[test]
fn a_dev_shm_too_small_is_refused_naming_shared_memory_and_the_size_needed() -> Result<()> {
    const TEST: &str = "a_dev_shm_too_small_is_refused_naming_shared_memory_and_the_size_needed";
    let _lock = exclusive();
    let dir = temp_dir("files-small-shm")?;
    let scenario = short_grid3x3(&dir, Some(10))?;
    // 512 KiB: 9 robots need about 688 KiB by the estimate; before the check an agent died
    // of SIGBUS here with an empty log.
    let Some((code, stderr)) = run_with_shm("512k", &scenario, &dir.join("small"))? else {
        std::fs::remove_dir_all(&dir)?;
        return localgames_tests::skip_unless_ci(TEST, "no root or no unshare/mount here");
    };
    ensure!(code == 1, "exit {code}: {stderr}");
    ensure!(
        stderr.contains("shared memory (/dev/shm)") && stderr.contains("needs about 0.7 MiB"),
        "{stderr}"
    );
    ensure!(!dir.join("small").exists(), "the run directory was created");
    // The estimate is not too strict: 8 MiB holds the same run.
    let (code, stderr) =
        run_with_shm("8m", &scenario, &dir.join("enough"))?.context("unshare went away")?;
    ensure!(code == 0, "exit {code}: {stderr}");
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}
