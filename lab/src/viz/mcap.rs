//! `coordinator export --format mcap`: runs written through the Foxglove SDK's MCAP writer
//! with the channels of [`super::channels`] and the frames of [`super::scene`].
//!
//! Message times are the simulated time (`tick * dt`, from 0). A sweep's runs go into one
//! file one after another on the same topics: each run starts [`RUN_GAP_NS`] after the
//! previous one's end with a scene update that deletes every entity and a `/log` line naming
//! the run, so that playing the file shows the runs in turn, never on top of each other.

use std::io::{Seek, Write};
use std::sync::Arc;

use anyhow::{Context as _, Result};
use foxglove::{Context, McapWriterHandle};
use runlog::RunLog;

use super::channels::Channels;
use super::scene::SceneBuilder;

/// Simulated time between the end of a sweep's run and the start of the next, ns.
pub const RUN_GAP_NS: u64 = 1_000_000_000;

/// An MCAP file being written.
pub struct McapExport<W: Write + Seek + Send + 'static> {
    // Kept alive while the file is written: the channels log through it.
    _ctx: Arc<Context>,
    handle: McapWriterHandle<W>,
    channels: Channels,
    /// Where the next run starts, ns.
    offset_ns: u64,
}

/// Simulated time `t` seconds in nanoseconds (0 for a negative or non-finite time).
pub fn time_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

impl<W: Write + Seek + Send + 'static> McapExport<W> {
    /// Starts the file on `w`.
    pub fn create(w: W) -> Result<Self> {
        let ctx = Context::new();
        let handle = ctx
            .mcap_writer()
            .create(w)
            .context("starting the MCAP file")?;
        let channels = Channels::new(&ctx, 0);
        Ok(Self {
            _ctx: ctx,
            handle,
            channels,
            offset_ns: 0,
        })
    }

    /// Writes one run (named `name` in its `/log` line); returns its number of (tick, robot)
    /// records, final states included.
    pub fn add_run(&mut self, name: &str, log: &RunLog) -> Result<u64> {
        let mut b = SceneBuilder::new(&log.header)?;
        let n = b.robots();
        self.channels.ensure_robots(n);
        let (offset, dt) = (self.offset_ns, log.header.dt);
        let at = |tick: u64| offset + time_ns(tick as f64 * dt);
        let (clear, line) = b.start(at(0), name);
        self.channels.log_start(&clear, &line, at(0));
        let mut count = 0u64;
        let mut last = at(0);
        for rec in &log.ticks {
            last = at(rec.tick);
            self.channels.log(&b.tick(rec, last));
            count += n as u64;
        }
        if let Some(end) = &log.end {
            last = at(end.ticks);
            self.channels.log(&b.end(end, last));
            count += n as u64;
        }
        self.offset_ns = last + RUN_GAP_NS;
        Ok(count)
    }

    /// Finishes the file (summary, index) and flushes it.
    pub fn finish(self) -> Result<()> {
        let mut w = self.handle.close().context("finishing the MCAP file")?;
        w.flush().context("flushing the MCAP file")?;
        Ok(())
    }
}
