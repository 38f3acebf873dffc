//! The live view end to end, with a WebSocket client speaking Foxglove's protocol
//! (subprotocol `foxglove.sdk.v1`, tungstenite): `coordinator run --live` serves
//! `serverInfo`, `advertise` and binary message frames while the run goes, the scene frames
//! decode to positions of `log.bin`, and `log.bin` is byte-identical to that of the same run
//! without `--live`; `coordinator replay` serves a recorded run, every tick in order.

use std::time::Duration;

use anyhow::{Context, Result, ensure};
use foxglove::Decode;
use foxglove::messages::SceneUpdate;
use lab::viz::SCENE_TOPIC;
use localgames_tests::live::{connect_retrying, wait_for_address};
use localgames_tests::{ProcessGuard, binary, endless, exclusive, start_run, temp_dir};

const TIMEOUT: Duration = Duration::from_secs(120);

/// The robots' body positions (x, y) of a scene update, by robot id.
fn scene_positions(scene: &SceneUpdate) -> Result<Vec<(usize, [f64; 2])>> {
    scene
        .entities
        .iter()
        .map(|e| {
            let i: usize = e.id.strip_prefix("robot").context("id")?.parse()?;
            let c = e.cylinders.first().context("no body")?;
            let p = c.pose.and_then(|p| p.position).context("no position")?;
            Ok((i, [p.x, p.y]))
        })
        .collect()
}

/// Whether the positions are exactly those of some state vector of the log.
fn matches_a_state(log: &runlog::RunLog, pos: &[(usize, [f64; 2])]) -> bool {
    let nx = log.header.state_dim;
    let states = log
        .ticks
        .iter()
        .map(|t| t.states.as_slice())
        .chain(log.end.iter().map(|e| e.final_states.as_slice()));
    let same = |x: &[f64]| {
        pos.iter()
            .all(|&(i, [px, py])| x[i * nx] == px && x[i * nx + 1] == py)
    };
    !pos.is_empty() && states.into_iter().any(same)
}

#[test]
fn a_live_run_serves_the_scene_and_leaves_the_log_unchanged() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("live")?;
    let scenario = endless(&dir)?;
    // Long enough (a few seconds) for the client to connect while the run goes.
    let args = ["--max-ticks", "2000", "--seed", "3"];
    let live = dir.join("live");
    let mut live_args = args.to_vec();
    live_args.extend(["--live", "127.0.0.1:0"]);
    let run = start_run(&scenario, &live, &live_args)?;
    let addr = wait_for_address(&live.with_extension("stderr"), TIMEOUT)?;
    let mut client = connect_retrying(&addr, Duration::from_secs(20))?;
    let scene_id = client.wait_for_channel(SCENE_TOPIC)?;
    // The channels are advertised as they are made; the last robot's status is the last.
    client.wait_for_channel("/robot8/status")?;
    let info = client.server_info.clone().context("serverInfo")?;
    ensure!(info["name"] == "localgames run", "{info}");
    ensure!(
        client.channels.contains_key("/tf") && client.channels.contains_key("/robot8/status"),
        "{:?}",
        client.channels
    );
    client.subscribe(7, scene_id)?;
    let mut scenes = Vec::new();
    while scenes.len() < 5 {
        let (sub, _t, payload) = client.next_binary()?;
        ensure!(sub == 7, "subscription {sub}");
        scenes.push(SceneUpdate::decode(&payload[..])?);
    }
    drop(client);
    run.finish(TIMEOUT)?;
    let log = runlog::RunLog::read(&live)?;
    let mut matched = 0;
    for scene in scenes.iter().filter(|s| !s.entities.is_empty()) {
        let pos = scene_positions(scene)?;
        ensure!(pos.len() == 9, "{} robots in a scene", pos.len());
        ensure!(
            matches_a_state(&log, &pos),
            "a live scene matches no logged state"
        );
        matched += 1;
    }
    ensure!(matched >= 4, "only {matched} scenes with robots");

    // The same run without --live: the same log.bin, byte for byte.
    let plain = dir.join("plain");
    start_run(&scenario, &plain, &args)?.finish(TIMEOUT)?;
    let a = std::fs::read(live.join(runlog::LOG_FILE))?;
    let b = std::fs::read(plain.join(runlog::LOG_FILE))?;
    ensure!(
        a == b,
        "log.bin differs with --live ({} vs {} bytes)",
        a.len(),
        b.len()
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

#[test]
fn a_recorded_run_replays_every_tick_in_order() -> Result<()> {
    let _g = exclusive();
    let dir = temp_dir("replay")?;
    let scenario = endless(&dir)?;
    let run = dir.join("run");
    start_run(&scenario, &run, &["--max-ticks", "20"])?.finish(TIMEOUT)?;
    let log = runlog::RunLog::read(&run)?;
    let stderr_path = dir.join("replay.stderr");
    let child = std::process::Command::new(binary("coordinator")?)
        .arg("replay")
        .arg(&run)
        .args(["--live", "127.0.0.1:0", "--speed", "10"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&stderr_path)?)
        .spawn()?;
    let mut guard = ProcessGuard::new(child);
    let addr = wait_for_address(&stderr_path, TIMEOUT)?;
    let mut client = connect_retrying(&addr, Duration::from_secs(20))?;
    let scene_id = client.wait_for_channel(SCENE_TOPIC)?;
    ensure!(
        client
            .server_info
            .as_ref()
            .is_some_and(|i| i["name"] == "localgames replay"),
        "{:?}",
        client.server_info
    );
    // The replay waits for this subscription before it starts.
    client.subscribe(1, scene_id)?;
    let nx = log.header.state_dim;
    let (_, _, first) = client.next_binary()?;
    ensure!(
        !SceneUpdate::decode(&first[..])?.deletions.is_empty(),
        "the replay does not start with a clear"
    );
    let mut last_t = 0;
    for rec in &log.ticks {
        let (_, t, payload) = client.next_binary()?;
        ensure!(t >= last_t, "time goes back");
        last_t = t;
        let pos = scene_positions(&SceneUpdate::decode(&payload[..])?)?;
        for (i, [x, y]) in pos {
            ensure!(
                rec.states[i * nx] == x && rec.states[i * nx + 1] == y,
                "tick {}: robot {i} at {x}, {y}",
                rec.tick
            );
        }
    }
    let status = guard.wait_timeout(TIMEOUT)?;
    ensure!(status.success(), "replay exited with {status}");
    let stderr = std::fs::read_to_string(&stderr_path)?;
    ensure!(stderr.contains("ticks served"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}
