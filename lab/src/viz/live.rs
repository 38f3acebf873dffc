//! The live view: the channels of [`super::channels`] served over Foxglove's WebSocket
//! protocol (the SDK's `WebSocketServer`, subprotocol `foxglove.sdk.v1`).
//!
//! - `coordinator run --live [ADDR]`: a [`LiveObserver`] sees every record the tick loop
//!   writes (`coordinator::TickObserver`) and hands a copy to a worker thread over a bounded
//!   channel; the worker builds the frames ([`super::scene`]) and logs them. The tick loop
//!   never waits for the viewer: when the worker is [`QUEUE_TICKS`] ticks behind, the tick
//!   is dropped for the viewer (counted, and said at the end), and while no client is
//!   connected nothing is copied at all. `log.bin` is written before the observer sees a
//!   record and the observer only reads it, so the log is the same with or without `--live`.
//! - `coordinator replay RUN`: a recorded run served at its real-time pace (`--speed`
//!   scales it), starting when the first client subscribes (unless `--no-wait`).
//!
//! Message times are the wall clock when the tick happened (live) or is replayed.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context as _, Result, bail, ensure};
use clap::Parser;
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{Context, WebSocketServer, WebSocketServerHandle};
use runlog::{EndRecord, LogHeader, RunLog, TickRecord};

use super::channels::Channels;
use super::scene::SceneBuilder;

/// The address `--live` serves on when none is given (loopback only: the run's data is not
/// offered to the network unless asked for).
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// How many ticks the live worker may be behind before ticks are dropped for the viewer.
pub const QUEUE_TICKS: usize = 64;

/// Nanoseconds since the Unix epoch now.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Signals the first subscription of any client (replay waits for it).
#[derive(Default)]
struct FirstSubscriber {
    subscribed: Mutex<bool>,
    cv: Condvar,
}

impl ServerListener for FirstSubscriber {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        if let Ok(mut s) = self.subscribed.lock() {
            *s = true;
            self.cv.notify_all();
        }
    }
}

impl FirstSubscriber {
    fn wait(&self) {
        let Ok(mut s) = self.subscribed.lock() else {
            return;
        };
        while !*s {
            match self.cv.wait(s) {
                Ok(g) => s = g,
                Err(_) => return,
            }
        }
    }
}

/// The nice value of the live view's threads (the frame builder and the server's runtime):
/// on a machine whose cores the agents keep busy, the scheduler runs them when the run
/// leaves time, so a viewer slows the run as little as it can.
pub const LIVE_NICE: i32 = 10;

/// Lowers the calling thread's priority to [`LIVE_NICE`] (on Linux a nice value is a
/// thread's); best effort: the view works the same without.
#[allow(unsafe_code)]
fn lower_priority() {
    // SAFETY: gettid and setpriority take and return plain integers; no memory is shared.
    let ok = unsafe {
        let tid = libc::gettid();
        libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, LIVE_NICE) == 0
    };
    if !ok {
        tracing::debug!("live view: could not lower the thread priority");
    }
}

/// The server's tokio runtime: one worker thread (and any blocking threads) at
/// [`LIVE_NICE`].
fn low_priority_runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("live-server")
        .on_thread_start(lower_priority)
        .enable_all()
        .build()
        .context("starting the live view's runtime")
}

/// A running Foxglove WebSocket server with its own context.
pub struct LiveServer {
    ctx: Arc<Context>,
    handle: WebSocketServerHandle,
    runtime: tokio::runtime::Runtime,
    first: Arc<FirstSubscriber>,
    /// Where it listens (the port the system chose for port 0).
    pub addr: SocketAddr,
}

impl LiveServer {
    /// Starts serving on `addr` and says so on stderr (`ws://HOST:PORT`).
    pub fn start(addr: SocketAddr, name: &str) -> Result<Self> {
        let ctx = Context::new();
        let first = Arc::new(FirstSubscriber::default());
        let runtime = low_priority_runtime()?;
        let handle = WebSocketServer::new()
            .name(name)
            .bind(addr.ip().to_string(), addr.port())
            .context(&ctx)
            .listener(first.clone())
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .with_context(|| format!("cannot serve the live view on {addr}"))?;
        let addr = SocketAddr::new(addr.ip(), handle.port());
        eprintln!(
            "live: Foxglove WebSocket server on ws://{addr} (Foxglove: Open connection > Foxglove WebSocket; layout docs/foxglove/layout.json)"
        );
        Ok(Self {
            ctx,
            handle,
            runtime,
            first,
            addr,
        })
    }

    /// How many clients are connected.
    pub fn clients(&self) -> usize {
        self.handle.client_count()
    }

    /// Blocks until some client subscribed to a channel.
    pub fn wait_for_subscriber(&self) {
        self.first.wait();
    }

    /// Stops the server (clients are disconnected).
    pub fn stop(self) {
        let shutdown = self.handle.stop();
        // A moment for the close frames; then the runtime and its tasks go.
        // (The timer is made inside the runtime: it needs its time driver.)
        let _ = self.runtime.block_on(async {
            tokio::time::timeout(Duration::from_secs(1), shutdown.wait()).await
        });
        self.runtime.shutdown_timeout(Duration::from_millis(100));
    }
}

enum Msg {
    Start(Box<LogHeader>),
    Tick(Box<TickRecord>, u64),
    End(Box<EndRecord>, u64),
}

/// The `coordinator::TickObserver` of `run --live` (see the module documentation).
pub struct LiveObserver {
    server: Arc<LiveServer>,
    tx: Option<SyncSender<Msg>>,
    worker: Option<JoinHandle<()>>,
    /// Ticks not sent to the viewer because the worker was behind.
    pub dropped: u64,
    /// Ticks skipped while no client was connected.
    pub unwatched: u64,
}

impl LiveObserver {
    /// An observer serving on `server`.
    pub fn new(server: LiveServer) -> Self {
        let server = Arc::new(server);
        let (tx, rx) = sync_channel(QUEUE_TICKS);
        let ctx = server.ctx.clone();
        let worker = std::thread::Builder::new()
            .name("live-view".into())
            .spawn(move || {
                lower_priority();
                live_worker(&ctx, &rx);
            })
            .ok();
        Self {
            server,
            tx: Some(tx),
            worker,
            dropped: 0,
            unwatched: 0,
        }
    }

    fn send(&mut self, msg: Msg) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(msg) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => self.dropped += 1,
            // The worker is gone (it cannot build frames of this run): nothing more to do.
            Err(TrySendError::Disconnected(_)) => self.tx = None,
        }
    }

    /// Waits for the worker to send what it has, then stops the server; says how many ticks
    /// the viewer did not get.
    pub fn finish(mut self) {
        drop(self.tx.take());
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
        if self.dropped > 0 {
            eprintln!(
                "live: {} ticks were not sent to the viewer (it was {QUEUE_TICKS} ticks behind); log.bin has every tick",
                self.dropped
            );
        }
        if let Ok(server) = Arc::try_unwrap(self.server) {
            server.stop();
        }
    }
}

impl coordinator::TickObserver for LiveObserver {
    fn start(&mut self, header: &LogHeader) {
        // Before the first tick: waiting here costs the run nothing.
        if let Some(tx) = &self.tx {
            let _ = tx.send(Msg::Start(Box::new(header.clone())));
        }
    }

    fn tick(&mut self, record: &TickRecord) {
        if self.server.clients() == 0 {
            self.unwatched += 1;
            return;
        }
        self.send(Msg::Tick(Box::new(record.clone()), now_ns()));
    }

    fn end(&mut self, end: &EndRecord) {
        if let Some(tx) = &self.tx {
            let _ = tx.send(Msg::End(Box::new(end.clone()), now_ns()));
        }
    }
}

fn live_worker(ctx: &Arc<Context>, rx: &Receiver<Msg>) {
    let mut scene: Option<(SceneBuilder, Channels)> = None;
    for msg in rx {
        match msg {
            Msg::Start(h) => match SceneBuilder::new(&h) {
                Ok(b) => {
                    let ch = Channels::new(ctx, b.robots());
                    let t = now_ns();
                    let (clear, line) = b.start(t, "live");
                    ch.log_start(&clear, &line, t);
                    scene = Some((b, ch));
                }
                Err(e) => {
                    tracing::warn!("live view off: {e:#}");
                    return;
                }
            },
            Msg::Tick(rec, t) => {
                if let Some((b, ch)) = &mut scene {
                    ch.log(&b.tick(&rec, t));
                }
            }
            Msg::End(end, t) => {
                if let Some((b, ch)) = &mut scene {
                    ch.log(&b.end(&end, t));
                }
            }
        }
    }
}

/// `coordinator replay` options.
#[derive(Debug, Clone, Parser)]
pub struct ReplayArgs {
    /// A run directory (with log.bin).
    pub dir: PathBuf,
    /// Address of the Foxglove WebSocket server.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_value = DEFAULT_ADDR, default_missing_value = DEFAULT_ADDR)]
    pub live: SocketAddr,
    /// Playback speed factor (2 = twice real time).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Start at once instead of waiting for a client's first subscription.
    #[arg(long)]
    pub no_wait: bool,
}

/// `coordinator replay`'s `main`: serves the run's frames at `dt / speed` per tick.
pub fn main_replay(args: &ReplayArgs) -> Result<()> {
    ensure!(
        args.speed.is_finite() && args.speed > 0.0,
        "--speed {}: must be a positive number",
        args.speed
    );
    let path = args.dir.join(runlog::LOG_FILE);
    if !path.is_file() {
        bail!(
            "{}: no {} (not a run directory)",
            args.dir.display(),
            runlog::LOG_FILE
        );
    }
    let log = RunLog::read(&args.dir).with_context(|| format!("cannot read {}", path.display()))?;
    let mut b = SceneBuilder::new(&log.header)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let server = LiveServer::start(args.live, "localgames replay")?;
    let ch = Channels::new(&server.ctx, b.robots());
    if !args.no_wait {
        eprintln!("replay: waiting for a client to subscribe");
        server.wait_for_subscriber();
        // The client subscribes channel by channel: a moment for the rest.
        std::thread::sleep(Duration::from_millis(300));
    }
    let dt = log.header.dt / args.speed;
    let t0 = Instant::now();
    let (clear, line) = b.start(now_ns(), &args.dir.display().to_string());
    ch.log_start(&clear, &line, now_ns());
    for rec in &log.ticks {
        sleep_until(t0 + Duration::from_secs_f64(rec.tick as f64 * dt));
        ch.log(&b.tick(rec, now_ns()));
    }
    if let Some(end) = &log.end {
        sleep_until(t0 + Duration::from_secs_f64(end.ticks as f64 * dt));
        ch.log(&b.end(end, now_ns()));
    }
    eprintln!(
        "replay: {} ticks served in {:.1} s",
        log.ticks.len(),
        t0.elapsed().as_secs_f64()
    );
    // A moment for the last messages to leave before the server stops.
    std::thread::sleep(Duration::from_millis(200));
    server.stop();
    Ok(())
}

fn sleep_until(t: Instant) {
    let now = Instant::now();
    if t > now {
        std::thread::sleep(t - now);
    }
}
