//! `bench-wake`: how the coordinator wakes N agent processes, and how an agent reads the
//! plans of its selected players, measured with real processes and nothing else in the
//! way (no planner, no simulation, no run log), so that the variants differ only in the
//! iceoryx2 mechanism.
//!
//! A separate binary rather than a flag on `coordinator bench-transport`: the variants
//! that lost would otherwise have to live in the production agent and coordinator, and a
//! full run adds the simulation and the log writer to every number. The bench's processes
//! re-execute this binary (`bench-wake child ...`), one per agent; each run has its own
//! iceoryx2 prefix (from [`messages::RunId::generate`]) and removes its files afterwards.
//!
//! Per tick the bench coordinator writes the N plans of the previous tick, publishes a
//! tick sample of the size of today's `TickState`, wakes the agents and waits (event
//! driven) for one reply per agent. Each agent, once awake, reads the plan of one other
//! robot (p = 2: one selected player; a grid neighbour that changes every 5 ticks) and
//! replies with its timings.
//!
//! Wake-up variants (`--wake`):
//! - `listener` (production): one event service, one notifier, N listeners; the agents wait
//!   in `Listener::timed_wait` slices. One `notify()` sends one datagram per listener.
//! - `waitset`: the same event, but every agent waits in a `WaitSet` with its listener
//!   attached (plus an interval, the slice). iceoryx2 0.10 cannot attach a subscriber to a
//!   WaitSet (only listeners, deadlines and intervals: `SynchronousMultiplexing`), so this
//!   is the WaitSet form that exists.
//! - `tree`: the coordinator notifies G = ceil(sqrt N) group leaders only; each leader
//!   relays with one `notify()` on its group's own event service to the rest of its
//!   group. The coordinator's sends drop from N to G, at the price of a second hop.
//!
//! Plan-read variants (`--plans`):
//! - `blackboard` (production): one blackboard of `PlanEntry` (2 entries per robot, by
//!   tick parity), every entry handle opened at startup; a read is `EntryHandle::get()`.
//! - `services`: one publish-subscribe service of `PlanEntry` per robot (history 1), which
//!   an agent opens when it first selects that robot and then keeps (a cache); a read
//!   drains the subscriber and keeps the newest sample.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use clap::{Parser, Subcommand, ValueEnum};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::reader::EntryHandle;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use messages::clock::{monotonic_ns, thread_cpu_ns};
use messages::{PROTOCOL_VERSION, PlanEntry, RunId, RunSecret, Topic, service_name_string};
use runlog::{Quantiles, Samples};
use serde::{Deserialize, Serialize};

/// The agents' longest single wait (as in production).
const WAIT_SLICE: Duration = Duration::from_millis(200);
/// Horizon and control dimension of the plans read (grid10x10's T = 20, double integrator).
const PLAN_T: usize = 20;
const PLAN_M: usize = 2;
/// Ticks left out at the start of every run (caches, page faults).
const WARMUP: u64 = 10;
/// The robot of a ready reply's tick field.
const READY: u64 = u64::MAX;

/// The tick sample: the size of today's `TickState` at 128 robots (16.5 kB), so that the
/// copy an agent makes of it costs what it costs in production.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.bench.Tick")]
pub struct BenchTick {
    /// Tick number.
    pub tick: u64,
    /// 1: stop.
    pub stop: u64,
    /// `CLOCK_MONOTONIC` just before the publish, ns.
    pub pub_ns: u64,
    /// Payload ballast.
    pub ballast: [u8; 16_544],
}

/// An agent's reply (the size of a `ControlMsg`, about 2.3 kB).
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("localgames.bench.Reply")]
pub struct BenchReply {
    /// Robot.
    pub robot: u32,
    /// Whether the plan read found the plan of the previous tick (1) or not (0).
    pub found: u32,
    /// Tick, or [`READY`].
    pub tick: u64,
    /// `CLOCK_MONOTONIC` when the tick sample was in hand, ns.
    pub wake_ns: u64,
    /// Thread CPU from entering the wait to holding the sample (the leaders' relay
    /// included), ns.
    pub wake_cpu_ns: u64,
    /// Wall time of the plan read (an open included), ns.
    pub read_ns: u64,
    /// Thread CPU of the plan read (an open included), ns.
    pub read_cpu_ns: u64,
    /// Wall time of opening a plan service this tick (0: none opened), ns.
    pub open_ns: u64,
    /// Thread CPU of the whole tick but the reply's send, ns.
    pub tick_cpu_ns: u64,
    /// Payload ballast.
    pub ballast: [u8; 2_240],
}

impl BenchReply {
    fn zeroed() -> Self {
        Self {
            robot: 0,
            found: 0,
            tick: 0,
            wake_ns: 0,
            wake_cpu_ns: 0,
            read_ns: 0,
            read_cpu_ns: 0,
            open_ns: 0,
            tick_cpu_ns: 0,
            ballast: [0; 2_240],
        }
    }
}

/// How the coordinator wakes the agents.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Wake {
    /// One notifier, N listeners, `Listener::timed_wait` (production).
    Listener,
    /// The same event, waited for in a `WaitSet`.
    Waitset,
    /// Coordinator → sqrt(N) leaders → their groups.
    Tree,
}

/// How an agent reads the plans.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Plans {
    /// One blackboard, all entry handles opened at startup (production).
    Blackboard,
    /// One publish-subscribe service per robot, opened on first use and cached.
    Services,
}

/// Command line.
#[derive(Debug, Parser)]
#[command(
    name = "bench-wake",
    about = "Wake-up and plan-read variants with real processes"
)]
pub struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Runs every (N, wake, plans) combination `--repeats` times, alternating.
    Run(RunArgs),
    /// One agent (started by `run`).
    #[command(hide = true)]
    Child(ChildArgs),
}

#[derive(Debug, Clone, clap::Args)]
struct RunArgs {
    /// Robot counts.
    #[arg(long, value_delimiter = ',', default_value = "9,25,100")]
    robots: Vec<usize>,
    /// Wake-up variants.
    #[arg(long, value_delimiter = ',', default_value = "listener,waitset,tree")]
    wake: Vec<Wake>,
    /// Plan-read variants.
    #[arg(long, value_delimiter = ',', default_value = "blackboard")]
    plans: Vec<Plans>,
    /// Ticks per run (the first 10 are left out).
    #[arg(long, default_value_t = 300)]
    ticks: u64,
    /// Rounds; each round runs every combination once (A B A B).
    #[arg(long, default_value_t = 2)]
    repeats: usize,
    /// Output: one JSON object per run, appended.
    #[arg(long, default_value = "runs/bench-wake/results.jsonl")]
    out: PathBuf,
}

#[derive(Debug, Clone, clap::Args)]
struct ChildArgs {
    #[arg(long)]
    run_id: String,
    #[arg(long)]
    robot: u32,
    #[arg(long)]
    robots: usize,
    #[arg(long)]
    wake: Wake,
    #[arg(long)]
    plans: Plans,
    /// The run's secret, hex.
    #[arg(long)]
    secret: String,
}

/// One run's numbers (µs quantiles over the ticks after the warm-up).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    /// Robots.
    pub robots: usize,
    /// Wake-up variant.
    pub wake: Wake,
    /// Plan-read variant.
    pub plans: Plans,
    /// Round of the run.
    pub repeat: usize,
    /// Ticks measured.
    pub ticks: u64,
    /// `uptime`'s 1-minute load when the run started.
    pub load1: f64,
    /// Publish → the last agent holds the tick sample.
    pub last_wake: Quantiles,
    /// Publish → the first agent holds it.
    pub first_wake: Quantiles,
    /// Publish → the last reply received (the tick round trip).
    pub round_trip: Quantiles,
    /// Per agent and tick: CPU of the wake-up (wait, drain, relay).
    pub wake_cpu: Quantiles,
    /// Per tick: the coordinator's CPU of publish + notify.
    pub notify_cpu: Quantiles,
    /// Per tick: the coordinator's CPU of writing the N plans.
    pub write_cpu: Quantiles,
    /// Per tick: the coordinator's CPU of the whole tick (writes, publish, collection).
    pub coordinator_tick_cpu: Quantiles,
    /// Per tick: agents' wake-up CPU summed.
    pub sum_wake_cpu: Quantiles,
    /// Per tick: agents' whole-tick CPU summed.
    pub sum_tick_cpu: Quantiles,
    /// Per agent and tick: plan read, wall (ticks that opened a service included).
    pub read: Quantiles,
    /// Per agent and tick: plan read, CPU.
    pub read_cpu: Quantiles,
    /// Opening a plan service and its subscriber (only `services`), wall.
    pub open: Quantiles,
    /// Plan reads that found no plan of the previous tick.
    pub missed_reads: u64,
    /// Plan reads.
    pub reads: u64,
    /// Spawn → every agent ready, ms.
    pub startup_ms: f64,
}

/// Entry point of the `bench-wake` binary.
pub fn main() -> Result<()> {
    let cli = Cli::parse();
    // iceoryx2's own warnings (e.g. that no config file was loaded) only when asked for.
    set_log_level_from_env_or(LogLevel::Fatal);
    match cli.cmd {
        Cmd::Run(a) => run_all(&a),
        Cmd::Child(a) => child(&a),
    }
}

fn run_all(a: &RunArgs) -> Result<()> {
    ensure!(
        a.ticks > WARMUP + 10,
        "--ticks must be above {}",
        WARMUP + 10
    );
    if let Some(dir) = a.out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut results = Vec::new();
    for repeat in 0..a.repeats {
        for &n in &a.robots {
            ensure!(
                (2..=messages::MAX_ROBOTS).contains(&n),
                "N = {n} is outside 2..={}",
                messages::MAX_ROBOTS
            );
            for &plans in &a.plans {
                for &wake in &a.wake {
                    let r = run_one(n, wake, plans, a.ticks, repeat)
                        .with_context(|| format!("N = {n}, {wake:?}, {plans:?}"))?;
                    eprintln!("{}", row(&r));
                    let mut f = std::fs::OpenOptions::new()
                        .create(true)
                        .append(true)
                        .open(&a.out)
                        .with_context(|| format!("opening {}", a.out.display()))?;
                    writeln!(f, "{}", serde_json::to_string(&r)?)
                        .with_context(|| format!("writing {}", a.out.display()))?;
                    results.push(r);
                }
            }
        }
    }
    println!("{}", table(&results));
    Ok(())
}

fn load1() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Name of a bench service: under the run's plans/tick service names (from `messages`).
fn sub_name(run: &RunId, topic: Topic, suffix: &str) -> Result<ServiceName> {
    let s = format!("{}/bench/{suffix}", service_name_string(run, topic));
    ServiceName::new(&s).map_err(|e| anyhow::anyhow!("service name {s}: {e:?}"))
}

/// Number of groups of the `tree` variant.
fn groups(n: usize) -> usize {
    (n as f64).sqrt().ceil() as usize
}

/// The robot whose plan `robot` reads at `tick`: one of its grid neighbours (up to 8), a
/// new one every 5 ticks, so that an agent's cache of opened services grows to a few.
fn neighbour(robot: usize, tick: u64, n: usize) -> usize {
    let [rows, cols] = crate::profile::transport::grid_for(n);
    let (r, c) = (robot / cols, robot % cols);
    let mut nb = Vec::with_capacity(8);
    for dr in -1i64..=1 {
        for dc in -1i64..=1 {
            let (rr, cc) = (r as i64 + dr, c as i64 + dc);
            if (dr, dc) != (0, 0)
                && (0..rows as i64).contains(&rr)
                && (0..cols as i64).contains(&cc)
            {
                nb.push(rr as usize * cols + cc as usize);
            }
        }
    }
    let h = (robot as u64)
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add((tick / 5).wrapping_mul(0xBF58_476D_1CE4_E5B9));
    nb[((h >> 33) % nb.len() as u64) as usize]
}

fn plan_for(robot: u32, tick: u64, secret: &RunSecret) -> PlanEntry {
    let mut e = PlanEntry::empty();
    e.protocol = PROTOCOL_VERSION;
    e.robot = robot;
    e.tick = tick;
    e.control_dim = PLAN_M as u32;
    e.plan_len = PLAN_T as u32;
    e.secret = secret.0;
    e.plan[0][0] = tick as f64;
    e
}

/// The blackboard's writer side; the entries are declared first (dropped before the writer).
struct BoardWriter {
    entries: Vec<iceoryx2::port::writer::EntryHandleMut<ipc::Service, u32, PlanEntry>>,
    _writer: iceoryx2::port::writer::Writer<ipc::Service, u32>,
    _service: iceoryx2::service::port_factory::blackboard::PortFactory<ipc::Service, u32>,
}

/// A plan service an agent opened, with the newest plan received on it.
type OpenPlan = (Subscriber<ipc::Service, PlanEntry, ()>, Box<PlanEntry>);

/// The coordinator side's plan writers.
enum PlanWriters {
    Board(Box<BoardWriter>),
    Services(Vec<Publisher<ipc::Service, PlanEntry, ()>>),
}

fn run_one(n: usize, wake: Wake, plans: Plans, ticks: u64, repeat: usize) -> Result<RunResult> {
    let load = load1();
    let run = RunId::generate()?;
    let secret = RunSecret::generate()?;
    let cfg = messages::iceoryx_config(&run)?;
    let prefix = messages::iceoryx_prefix(&run);
    let root = coordinator::cleanup::root_path(&cfg);
    let result = (|| {
        let node = NodeBuilder::new()
            .config(&cfg)
            .create::<ipc::Service>()
            .context("node")?;
        let nodes = n + 4;
        let tick_name = messages::service_name(&run, Topic::Tick)?;
        let control_name = messages::service_name(&run, Topic::Control)?;
        let tick_service = node
            .service_builder(&tick_name)
            .publish_subscribe::<BenchTick>()
            .max_subscribers(n + 1)
            .max_publishers(1)
            .max_nodes(nodes)
            .create()
            .context("tick service")?;
        let tick_event = node
            .service_builder(&tick_name)
            .event()
            .max_listeners(n + 1)
            .max_notifiers(groups(n) + 1)
            .max_nodes(nodes)
            .create()
            .context("tick event")?;
        let control_service = node
            .service_builder(&control_name)
            .publish_subscribe::<BenchReply>()
            .max_publishers(n + 1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(n + 1)
            .max_nodes(nodes)
            .create()
            .context("control service")?;
        let control_event = node
            .service_builder(&control_name)
            .event()
            .max_notifiers(n + 1)
            .max_listeners(1)
            .max_nodes(nodes)
            .create()
            .context("control event")?;
        // The tree's group services (created for every variant: the same setup each time).
        let group_events = (0..groups(n))
            .map(|g| {
                node.service_builder(&sub_name(&run, Topic::Tick, &format!("group{g}"))?)
                    .event()
                    .max_listeners(n + 1)
                    .max_notifiers(2)
                    .max_nodes(nodes)
                    .create()
                    .context("group event")
            })
            .collect::<Result<Vec<_>>>()?;
        let writers = match plans {
            Plans::Blackboard => {
                let service = node
                    .service_builder(&messages::service_name(&run, Topic::Plans)?)
                    .blackboard_creator::<u32>()
                    .max_readers(n + 1)
                    .max_nodes(nodes);
                let service = (0..messages::plan_keys(n))
                    .fold(service, |b, key| {
                        b.add::<PlanEntry>(key, PlanEntry::empty())
                    })
                    .create()
                    .context("plan blackboard")?;
                let writer = service.writer_builder().create().context("writer")?;
                let entries = (0..messages::plan_keys(n))
                    .map(|k| writer.entry::<PlanEntry>(&k).context("entry"))
                    .collect::<Result<Vec<_>>>()?;
                PlanWriters::Board(Box::new(BoardWriter {
                    entries,
                    _writer: writer,
                    _service: service,
                }))
            }
            Plans::Services => {
                let mut pubs = Vec::new();
                for j in 0..n {
                    let s = node
                        .service_builder(&sub_name(&run, Topic::Plans, &j.to_string())?)
                        .publish_subscribe::<PlanEntry>()
                        .history_size(1)
                        .max_publishers(1)
                        .max_subscribers(n + 1)
                        .max_nodes(nodes)
                        .create()
                        .context("plan service")?;
                    pubs.push(s.publisher_builder().create().context("plan publisher")?);
                }
                PlanWriters::Services(pubs)
            }
        };
        let tick_pub = tick_service.publisher_builder().create()?;
        let tick_notifier = tick_event.notifier_builder().create()?;
        let control_sub = control_service.subscriber_builder().create()?;
        let control_listener = control_event.listener_builder().create()?;
        // Keep the group services alive for the run.
        let _groups = group_events;

        let exe = std::env::current_exe().context("locating bench-wake")?;
        let started = Instant::now();
        let mut children = Children(Vec::new());
        for robot in 0..n {
            children.0.push(
                Command::new(&exe)
                    .args(["child", "--run-id", run.as_str(), "--robot"])
                    .arg(robot.to_string())
                    .arg("--robots")
                    .arg(n.to_string())
                    .arg("--wake")
                    .arg(wake_name(wake))
                    .arg("--plans")
                    .arg(plans_name(plans))
                    .arg("--secret")
                    .arg(secret.to_hex())
                    .stdin(Stdio::null())
                    .spawn()
                    .context("spawning an agent")?,
            );
        }
        let mut replies = vec![None::<BenchReply>; n];
        collect(
            &control_sub,
            &control_listener,
            &mut replies,
            READY,
            &mut children,
            &mut Samples::new(),
        )?;
        let startup_ms = started.elapsed().as_secs_f64() * 1e3;

        let mut s = Stats::default();
        let mut sample = BenchTick {
            tick: 0,
            stop: 0,
            pub_ns: 0,
            ballast: [0; 16_544],
        };
        for tick in 0..ticks {
            let c_tick = thread_cpu_ns();
            // The plans of the previous tick, before the tick is published (as production).
            if tick > 0 {
                let c = thread_cpu_ns();
                for j in 0..n as u32 {
                    let e = plan_for(j, tick - 1, &secret);
                    match &writers {
                        PlanWriters::Board(b) => {
                            b.entries[messages::plan_key(j, tick - 1) as usize].update_with_copy(e)
                        }
                        PlanWriters::Services(p) => {
                            p[j as usize].send_copy(e).context("publishing a plan")?;
                        }
                    }
                }
                if tick >= WARMUP {
                    s.write_cpu.record(thread_cpu_ns() - c);
                }
            }
            sample.tick = tick;
            let c = thread_cpu_ns();
            sample.pub_ns = monotonic_ns();
            tick_pub.send_copy(sample).context("publishing the tick")?;
            tick_notifier.notify().context("notifying")?;
            let notify_cpu = thread_cpu_ns() - c;
            collect(
                &control_sub,
                &control_listener,
                &mut replies,
                tick,
                &mut children,
                &mut s.open,
            )?;
            let done = monotonic_ns();
            if tick < WARMUP {
                continue;
            }
            s.notify_cpu.record(notify_cpu);
            s.round_trip.record(done - sample.pub_ns);
            let r: Vec<&BenchReply> = replies.iter().flatten().collect();
            let wakes = r.iter().map(|x| x.wake_ns.saturating_sub(sample.pub_ns));
            s.last_wake.record(wakes.clone().max().unwrap_or(0));
            s.first_wake.record(wakes.min().unwrap_or(0));
            s.sum_wake_cpu.record(r.iter().map(|x| x.wake_cpu_ns).sum());
            s.sum_tick_cpu.record(r.iter().map(|x| x.tick_cpu_ns).sum());
            for x in &r {
                s.wake_cpu.record(x.wake_cpu_ns);
                if tick > 0 {
                    s.read.record(x.read_ns);
                    s.read_cpu.record(x.read_cpu_ns);
                    s.reads += 1;
                    s.missed += u64::from(x.found == 0);
                }
            }
            s.coordinator_tick_cpu.record(thread_cpu_ns() - c_tick);
        }
        // Opens are counted over all ticks (most happen early).
        sample.tick = ticks;
        sample.stop = 1;
        tick_pub.send_copy(sample)?;
        tick_notifier.notify()?;
        children.wait_all(Duration::from_secs(10))?;
        Ok(RunResult {
            robots: n,
            wake,
            plans,
            repeat,
            ticks: ticks - WARMUP,
            load1: load,
            last_wake: s.last_wake.quantiles(),
            first_wake: s.first_wake.quantiles(),
            round_trip: s.round_trip.quantiles(),
            wake_cpu: s.wake_cpu.quantiles(),
            notify_cpu: s.notify_cpu.quantiles(),
            write_cpu: s.write_cpu.quantiles(),
            coordinator_tick_cpu: s.coordinator_tick_cpu.quantiles(),
            sum_wake_cpu: s.sum_wake_cpu.quantiles(),
            sum_tick_cpu: s.sum_tick_cpu.quantiles(),
            read: s.read.quantiles(),
            read_cpu: s.read_cpu.quantiles(),
            open: s.open.quantiles(),
            missed_reads: s.missed,
            reads: s.reads,
            startup_ms,
        })
    })();
    coordinator::cleanup::remove_run_files(&prefix, &root);
    result
}

#[derive(Default)]
struct Stats {
    last_wake: Samples,
    first_wake: Samples,
    round_trip: Samples,
    wake_cpu: Samples,
    notify_cpu: Samples,
    write_cpu: Samples,
    coordinator_tick_cpu: Samples,
    sum_wake_cpu: Samples,
    sum_tick_cpu: Samples,
    read: Samples,
    read_cpu: Samples,
    /// Service opens the agents reported (every tick, warm-up included).
    open: Samples,
    missed: u64,
    reads: u64,
}

/// The bench's agent processes; killed and reaped when dropped before `wait_all`.
struct Children(Vec<Child>);

impl Children {
    fn check(&mut self) -> Result<()> {
        for (i, c) in self.0.iter_mut().enumerate() {
            if let Some(status) = c.try_wait()? {
                bail!("agent {i} exited early: {status}");
            }
        }
        Ok(())
    }

    fn wait_all(&mut self, timeout: Duration) -> Result<()> {
        let end = Instant::now() + timeout;
        for (i, c) in self.0.iter_mut().enumerate() {
            loop {
                if let Some(status) = c.try_wait()? {
                    ensure!(status.success(), "agent {i} failed: {status}");
                    break;
                }
                ensure!(Instant::now() < end, "agent {i} did not stop");
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        self.0.clear();
        Ok(())
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Waits until every agent's reply of `tick` is in `replies` (5 s at most).
fn collect(
    sub: &Subscriber<ipc::Service, BenchReply, ()>,
    listener: &Listener<ipc::Service>,
    replies: &mut [Option<BenchReply>],
    tick: u64,
    children: &mut Children,
    opens: &mut Samples,
) -> Result<()> {
    replies.iter_mut().for_each(|r| *r = None);
    let mut missing = replies.len();
    let end = Instant::now() + Duration::from_secs(5);
    loop {
        while let Some(r) = sub.receive()? {
            let i = r.robot as usize;
            if r.tick == tick && i < replies.len() && replies[i].is_none() {
                if r.open_ns > 0 {
                    opens.record(r.open_ns);
                }
                replies[i] = Some(*r);
                missing -= 1;
            }
        }
        if missing == 0 {
            return Ok(());
        }
        if Instant::now() > end {
            children.check()?;
            bail!("{missing} replies of tick {tick} missing after 5 s");
        }
        if listener
            .timed_wait(|_| {}, Duration::from_millis(100))
            .map_err(|e| anyhow::anyhow!("waiting for replies: {e:?}"))?
            == 0
        {
            children.check()?;
        }
    }
}

fn wake_name(w: Wake) -> &'static str {
    match w {
        Wake::Listener => "listener",
        Wake::Waitset => "waitset",
        Wake::Tree => "tree",
    }
}

fn plans_name(p: Plans) -> &'static str {
    match p {
        Plans::Blackboard => "blackboard",
        Plans::Services => "services",
    }
}

/// The agent side's plan readers.
enum PlanReaders {
    Board {
        entries: Vec<EntryHandle<ipc::Service, u32, PlanEntry>>,
        _reader: iceoryx2::port::reader::Reader<ipc::Service, u32>,
    },
    Services {
        open: HashMap<usize, OpenPlan>,
    },
}

fn child(a: &ChildArgs) -> Result<()> {
    let run = RunId::new(&a.run_id)?;
    let secret = RunSecret::from_hex(&a.secret)?;
    let cfg = messages::iceoryx_config(&run)?;
    let n = a.robots;
    let robot = a.robot as usize;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .context("node")?;
    let tick_name = messages::service_name(&run, Topic::Tick)?;
    let control_name = messages::service_name(&run, Topic::Control)?;
    let tick_sub = node
        .service_builder(&tick_name)
        .publish_subscribe::<BenchTick>()
        .open()?
        .subscriber_builder()
        .create()?;
    let g = groups(n);
    let leader = robot < g;
    // Who wakes this agent: the tick event, or (tree, not a leader) its group's event.
    let wake_event = if a.wake == Wake::Tree && !leader {
        node.service_builder(&sub_name(
            &run,
            Topic::Tick,
            &format!("group{}", robot % g),
        )?)
        .event()
        .open()?
    } else {
        node.service_builder(&tick_name).event().open()?
    };
    let listener = wake_event.listener_builder().create()?;
    let relay: Option<Notifier<ipc::Service>> = if a.wake == Wake::Tree && leader {
        Some(
            node.service_builder(&sub_name(&run, Topic::Tick, &format!("group{robot}"))?)
                .event()
                .open()?
                .notifier_builder()
                .create()?,
        )
    } else {
        None
    };
    let control = node
        .service_builder(&control_name)
        .publish_subscribe::<BenchReply>()
        .open()?
        .publisher_builder()
        .create()?;
    let control_notifier = node
        .service_builder(&control_name)
        .event()
        .open()?
        .notifier_builder()
        .create()?;
    let mut readers = match a.plans {
        Plans::Blackboard => {
            let reader = node
                .service_builder(&messages::service_name(&run, Topic::Plans)?)
                .blackboard_opener::<u32>()
                .open()?
                .reader_builder()
                .create()?;
            let entries = (0..messages::plan_keys(n))
                .map(|k| reader.entry::<PlanEntry>(&k).context("entry"))
                .collect::<Result<Vec<_>>>()?;
            PlanReaders::Board {
                entries,
                _reader: reader,
            }
        }
        Plans::Services => PlanReaders::Services {
            open: HashMap::new(),
        },
    };
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let guard = if a.wake == Wake::Waitset {
        Some((
            waitset
                .attach_notification(&listener)
                .map_err(|e| anyhow::anyhow!("attaching the listener: {e:?}"))?,
            waitset
                .attach_interval(WAIT_SLICE)
                .map_err(|e| anyhow::anyhow!("attaching the interval: {e:?}"))?,
        ))
    } else {
        None
    };
    let mut reply = BenchReply::zeroed();
    reply.robot = a.robot;
    reply.tick = READY;
    control.send_copy(reply)?;
    control_notifier.notify()?;

    let mut last: Option<u64> = None;
    let mut buf = Box::new(BenchTick {
        tick: 0,
        stop: 0,
        pub_ns: 0,
        ballast: [0; 16_544],
    });
    let mut plan = vec![0.0; PLAN_T * PLAN_M];
    loop {
        let c0 = thread_cpu_ns();
        // Wait until a new tick sample is in `buf`.
        let mut have = false;
        loop {
            while let Some(s) = tick_sub.receive()? {
                if last.is_none_or(|t| s.tick > t) {
                    *buf = *s;
                    have = true;
                }
            }
            if have {
                break;
            }
            match (&guard, a.wake) {
                (Some((g, _)), Wake::Waitset) => {
                    waitset
                        .wait_and_process_once_with_timeout(
                            |id| {
                                if id.has_event_from(g) {
                                    let _ = listener.try_wait(|_| {});
                                }
                                CallbackProgression::Continue
                            },
                            WAIT_SLICE,
                        )
                        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
                }
                _ => {
                    listener
                        .timed_wait(|_| {}, WAIT_SLICE)
                        .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;
                }
            }
        }
        let wake_ns = monotonic_ns();
        if let Some(r) = &relay {
            r.notify()?;
        }
        let wake_cpu = thread_cpu_ns() - c0;
        if buf.stop == 1 {
            return Ok(());
        }
        let tick = buf.tick;
        last = Some(tick);
        let (r0, rc0) = (monotonic_ns(), thread_cpu_ns());
        let mut open_ns = 0;
        let mut found = false;
        if tick > 0 {
            let j = neighbour(robot, tick, n);
            match &mut readers {
                PlanReaders::Board { entries, .. } => {
                    let e = entries[messages::plan_key(j as u32, tick - 1) as usize].get();
                    found =
                        e.copy_plan_of(j as u32, tick - 1, &secret, (PLAN_T, PLAN_M), &mut plan);
                }
                PlanReaders::Services { open } => {
                    if let std::collections::hash_map::Entry::Vacant(slot) = open.entry(j) {
                        let o0 = monotonic_ns();
                        let sub = node
                            .service_builder(&sub_name(&run, Topic::Plans, &j.to_string())?)
                            .publish_subscribe::<PlanEntry>()
                            .open()?
                            .subscriber_builder()
                            .create()?;
                        open_ns = (monotonic_ns() - o0).max(1);
                        slot.insert((sub, Box::new(PlanEntry::empty())));
                    }
                    if let Some((sub, latest)) = open.get_mut(&j) {
                        while let Some(s) = sub.receive()? {
                            **latest = *s;
                        }
                        found = latest.copy_plan_of(
                            j as u32,
                            tick - 1,
                            &secret,
                            (PLAN_T, PLAN_M),
                            &mut plan,
                        );
                    }
                }
            }
        }
        std::hint::black_box(&plan);
        reply.tick = tick;
        reply.found = u32::from(found);
        reply.wake_ns = wake_ns;
        reply.wake_cpu_ns = wake_cpu;
        reply.read_ns = monotonic_ns() - r0;
        reply.read_cpu_ns = thread_cpu_ns() - rc0;
        reply.open_ns = open_ns;
        reply.tick_cpu_ns = thread_cpu_ns() - c0;
        control.send_copy(reply)?;
        control_notifier.notify()?;
    }
}

fn us(q: &Quantiles) -> String {
    crate::profile::fmt_us(q.median_us)
}

fn row(r: &RunResult) -> String {
    format!(
        "N={:<4}{:>9}{:>11} r{} load {:.2}: last wake {} (p99 {}), rt {} (p99 {}), wake CPU/agent {}, notify CPU {}, read {} (p99 {}), open {} (n {}), missed {}/{}",
        r.robots,
        wake_name(r.wake),
        plans_name(r.plans),
        r.repeat,
        r.load1,
        us(&r.last_wake),
        crate::profile::fmt_us(r.last_wake.p99_us),
        us(&r.round_trip),
        crate::profile::fmt_us(r.round_trip.p99_us),
        us(&r.wake_cpu),
        us(&r.notify_cpu),
        us(&r.read),
        crate::profile::fmt_us(r.read.p99_us),
        us(&r.open),
        r.open.count,
        r.missed_reads,
        r.reads
    )
}

/// The summary table: per (N, wake, plans), the median over the rounds of each run's
/// median (and of its p99).
pub fn table(results: &[RunResult]) -> String {
    let mut keys: Vec<(usize, Wake, Plans)> = Vec::new();
    for r in results {
        if !keys.contains(&(r.robots, r.wake, r.plans)) {
            keys.push((r.robots, r.wake, r.plans));
        }
    }
    let mut t = String::new();
    let _ = writeln!(
        t,
        "| N | wake | plans | runs | last wake med | last wake p99 | round trip med | round trip p99 | wake CPU/agent med | notify CPU med | sum agent CPU/tick med | coord CPU/tick med | plan write CPU med | read med | read p99 | open med | opens | missed reads |"
    );
    let _ = writeln!(t, "|{}", "---|".repeat(18));
    for (n, w, p) in keys {
        let rs: Vec<&RunResult> = results
            .iter()
            .filter(|r| (r.robots, r.wake, r.plans) == (n, w, p))
            .collect();
        let med = |f: &dyn Fn(&RunResult) -> f64| {
            let mut v: Vec<f64> = rs.iter().map(|r| f(r)).collect();
            v.sort_by(f64::total_cmp);
            let m = v.len() / 2;
            if v.len() % 2 == 1 {
                v[m]
            } else {
                (v[m - 1] + v[m]) / 2.0
            }
        };
        let f = |x: f64| crate::profile::fmt_us(x);
        let _ = writeln!(
            t,
            "| {n} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            wake_name(w),
            plans_name(p),
            rs.len(),
            f(med(&|r| r.last_wake.median_us)),
            f(med(&|r| r.last_wake.p99_us)),
            f(med(&|r| r.round_trip.median_us)),
            f(med(&|r| r.round_trip.p99_us)),
            f(med(&|r| r.wake_cpu.median_us)),
            f(med(&|r| r.notify_cpu.median_us)),
            f(med(&|r| r.sum_tick_cpu.median_us)),
            f(med(&|r| r.coordinator_tick_cpu.median_us)),
            f(med(&|r| r.write_cpu.median_us)),
            f(med(&|r| r.read.median_us)),
            f(med(&|r| r.read.p99_us)),
            f(med(&|r| r.open.median_us)),
            med(&|r| r.open.count as f64),
            rs.iter().map(|r| r.missed_reads).sum::<u64>(),
        );
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_are_adjacent_and_vary() {
        let n = 100;
        let mut seen = std::collections::BTreeSet::new();
        for tick in 0..200 {
            let j = neighbour(55, tick, n);
            let (dr, dc) = ((j / 10) as i64 - 5, (j % 10) as i64 - 5);
            assert!(dr.abs() <= 1 && dc.abs() <= 1 && j != 55, "{j}");
            seen.insert(j);
        }
        assert!(seen.len() > 3, "{seen:?}");
        // A corner has 3 neighbours.
        for tick in 0..50 {
            assert!([1, 10, 11].contains(&neighbour(0, tick, n)));
        }
        assert_eq!(groups(100), 10);
        assert_eq!(groups(9), 3);
        assert_eq!(groups(25), 5);
    }
}
