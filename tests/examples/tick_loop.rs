//! `cargo run --release -p localgames-tests --example tick_loop -- RUN...`: each run's
//! tick-loop time from `timings.bin` (first tick published to the last tick's controls
//! collected), without the agents' startup that dominates the wall time of short runs; for
//! side-by-side measurements such as `run` with and without `--live`.

use anyhow::{Context, Result};

fn main() -> Result<()> {
    for dir in std::env::args().skip(1) {
        let log = runlog::RunLog::read(std::path::Path::new(&dir))
            .with_context(|| format!("cannot read {dir}"))?;
        let (first, last) = (log.timings.first(), log.timings.last());
        let (Some(first), Some(last)) = (first, last) else {
            println!("{dir} no ticks");
            continue;
        };
        let ns = last.published_at_ns - first.published_at_ns + last.round_trip_ns;
        println!(
            "{dir} {} ticks, tick loop {:.4} s",
            log.timings.len(),
            ns as f64 * 1e-9
        );
    }
    Ok(())
}
