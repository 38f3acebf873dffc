//! `cargo run --release -p localgames-tests --example live_client -- ADDR`: a headless
//! Foxglove WebSocket client that subscribes to every channel of a `coordinator run --live`
//! (or `replay`) server and prints how many message frames and bytes it received, for
//! measuring the live view's cost with a viewer attached.

use std::time::Duration;

use anyhow::{Context, Result};
use localgames_tests::live::connect_retrying;

fn main() -> Result<()> {
    let addr = std::env::args()
        .nth(1)
        .context("usage: live_client HOST:PORT")?;
    let mut client = connect_retrying(&addr, Duration::from_secs(60))?;
    let got = client.receive_everything()?;
    println!(
        "{} frames, {} bytes, {} channels",
        got.frames,
        got.bytes,
        client.channels.len()
    );
    Ok(())
}
