//! The bench's coordinator side (`bench-wake run`): every combination's run, each a list of
//! steps (create the services, spawn the agents, wait for them, measure the ticks, stop).

use std::io::Write as _;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{blackboard, event, publish_subscribe};
use messages::clock::{monotonic_ns, thread_cpu_ns};
use messages::{PlanEntry, RunId, RunSecret, Topic};
use runlog::Samples;

use crate::RunArgs;
use crate::report::{RunResult, row, table};
use crate::wire::{
    BenchReply, BenchTick, Plans, READY, WARMUP, Wake, group_name, groups, plan_for,
    plan_service_name, plans_name, wake_name,
};

pub(crate) fn run_all(a: &RunArgs) -> Result<()> {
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
                    let key = RunKey {
                        n,
                        wake,
                        plans,
                        repeat,
                    };
                    let r = run_one(key, a.ticks)
                        .with_context(|| format!("N = {n}, {wake:?}, {plans:?}"))?;
                    eprintln!("{}", row(&r));
                    append_result(a, &r)?;
                    results.push(r);
                }
            }
        }
    }
    println!("{}", table(&results));
    Ok(())
}

/// Appends one run's JSON line to `--out` (opened per run, so that an aborted bench keeps
/// the runs before).
fn append_result(a: &RunArgs, r: &RunResult) -> Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&a.out)
        .with_context(|| format!("opening {}", a.out.display()))?;
    writeln!(f, "{}", serde_json::to_string(r)?)
        .with_context(|| format!("writing {}", a.out.display()))
}

fn load1() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

/// Which combination a run measures.
#[derive(Debug, Clone, Copy)]
struct RunKey {
    n: usize,
    wake: Wake,
    plans: Plans,
    repeat: usize,
}

fn run_one(key: RunKey, ticks: u64) -> Result<RunResult> {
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
        let ports = Ports::create(&node, &run, key.n, key.plans)?;
        let started = Instant::now();
        let mut children = spawn_agents(&run, &secret, key)?;
        let mut replies = vec![None::<BenchReply>; key.n];
        ports.collect(&mut replies, READY, &mut children, &mut Samples::new())?;
        let startup_ms = started.elapsed().as_secs_f64() * 1e3;
        let s = measure(&ports, &secret, ticks, &mut children, &mut replies)?;
        children.wait_all(Duration::from_secs(10))?;
        Ok(s.result(key, ticks, load, startup_ms))
    })();
    coordinator::cleanup::remove_run_files(&prefix, &root);
    result
}

/// The blackboard's writer side; the entries are declared first (dropped before the writer).
struct BoardWriter {
    entries: Vec<iceoryx2::port::writer::EntryHandleMut<ipc::Service, u32, PlanEntry>>,
    _writer: iceoryx2::port::writer::Writer<ipc::Service, u32>,
    _service: blackboard::PortFactory<ipc::Service, u32>,
}

/// The coordinator side's plan writers.
enum PlanWriters {
    Board(Box<BoardWriter>),
    Services(Vec<Publisher<ipc::Service, PlanEntry, ()>>),
}

impl PlanWriters {
    fn create(node: &Node<ipc::Service>, run: &RunId, n: usize, plans: Plans) -> Result<Self> {
        let nodes = n + 4;
        Ok(match plans {
            Plans::Blackboard => {
                let service = node
                    .service_builder(&messages::service_name(run, Topic::Plans)?)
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
                        .service_builder(&plan_service_name(run, j)?)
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
        })
    }

    /// Writes the N plans of `tick` (as production: before the next tick is published).
    fn write(&self, n: usize, tick: u64, secret: &RunSecret) -> Result<()> {
        for j in 0..n as u32 {
            let e = plan_for(j, tick, secret);
            match self {
                PlanWriters::Board(b) => {
                    b.entries[messages::plan_key(j, tick) as usize].update_with_copy(e)
                }
                PlanWriters::Services(p) => {
                    p[j as usize].send_copy(e).context("publishing a plan")?;
                }
            }
        }
        Ok(())
    }
}

/// The coordinator side's ports of one run. The ports are declared before the services
/// they were made from, so that they are dropped first (as the locals they were).
struct Ports {
    n: usize,
    tick_pub: Publisher<ipc::Service, BenchTick, ()>,
    tick_notifier: Notifier<ipc::Service>,
    control_sub: Subscriber<ipc::Service, BenchReply, ()>,
    control_listener: Listener<ipc::Service>,
    writers: PlanWriters,
    /// The tree's group services (created for every variant: the same setup each time).
    _groups: Vec<event::PortFactory<ipc::Service>>,
    _control_event: event::PortFactory<ipc::Service>,
    _control_service: publish_subscribe::PortFactory<ipc::Service, BenchReply, ()>,
    _tick_event: event::PortFactory<ipc::Service>,
    _tick_service: publish_subscribe::PortFactory<ipc::Service, BenchTick, ()>,
}

impl Ports {
    fn create(node: &Node<ipc::Service>, run: &RunId, n: usize, plans: Plans) -> Result<Self> {
        let nodes = n + 4;
        let tick_name = messages::service_name(run, Topic::Tick)?;
        let control_name = messages::service_name(run, Topic::Control)?;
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
        let groups = group_events(node, run, n)?;
        let writers = PlanWriters::create(node, run, n, plans)?;
        Ok(Ports {
            n,
            tick_pub: tick_service.publisher_builder().create()?,
            tick_notifier: tick_event.notifier_builder().create()?,
            control_sub: control_service.subscriber_builder().create()?,
            control_listener: control_event.listener_builder().create()?,
            writers,
            _groups: groups,
            _control_event: control_event,
            _control_service: control_service,
            _tick_event: tick_event,
            _tick_service: tick_service,
        })
    }

    /// Publishes the tick sample and wakes the agents.
    fn publish(&self, sample: BenchTick) -> Result<()> {
        self.tick_pub
            .send_copy(sample)
            .context("publishing the tick")?;
        self.tick_notifier.notify().context("notifying")?;
        Ok(())
    }

    /// Waits until every agent's reply of `tick` is in `replies` (5 s at most).
    fn collect(
        &self,
        replies: &mut [Option<BenchReply>],
        tick: u64,
        children: &mut Children,
        opens: &mut Samples,
    ) -> Result<()> {
        replies.iter_mut().for_each(|r| *r = None);
        let mut missing = replies.len();
        let end = Instant::now() + Duration::from_secs(5);
        loop {
            while let Some(r) = self.control_sub.receive()? {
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
            if self
                .control_listener
                .timed_wait(|_| {}, Duration::from_millis(100))
                .map_err(|e| anyhow::anyhow!("waiting for replies: {e:?}"))?
                == 0
            {
                children.check()?;
            }
        }
    }
}

/// The event services of the `tree` variant's groups.
fn group_events(
    node: &Node<ipc::Service>,
    run: &RunId,
    n: usize,
) -> Result<Vec<event::PortFactory<ipc::Service>>> {
    (0..groups(n))
        .map(|g| {
            node.service_builder(&group_name(run, g)?)
                .event()
                .max_listeners(n + 1)
                .max_notifiers(2)
                .max_nodes(n + 4)
                .create()
                .context("group event")
        })
        .collect()
}

/// Starts the N agents: this executable again, as `bench-wake child`.
fn spawn_agents(run: &RunId, secret: &RunSecret, key: RunKey) -> Result<Children> {
    let exe = std::env::current_exe().context("locating bench-wake")?;
    let mut children = Children(Vec::new());
    for robot in 0..key.n {
        children.0.push(
            Command::new(&exe)
                .args(["child", "--run-id", run.as_str(), "--robot"])
                .arg(robot.to_string())
                .arg("--robots")
                .arg(key.n.to_string())
                .arg("--wake")
                .arg(wake_name(key.wake))
                .arg("--plans")
                .arg(plans_name(key.plans))
                .arg("--secret")
                .arg(secret.to_hex())
                .stdin(Stdio::null())
                .spawn()
                .context("spawning an agent")?,
        );
    }
    Ok(children)
}

/// The tick loop: plans, publish, replies, statistics; then the stop sample.
fn measure(
    ports: &Ports,
    secret: &RunSecret,
    ticks: u64,
    children: &mut Children,
    replies: &mut [Option<BenchReply>],
) -> Result<Stats> {
    let mut s = Stats::default();
    let mut sample = BenchTick::zeroed();
    for tick in 0..ticks {
        let c_tick = thread_cpu_ns();
        if tick > 0 {
            let c = thread_cpu_ns();
            ports.writers.write(ports.n, tick - 1, secret)?;
            if tick >= WARMUP {
                s.write_cpu.record(thread_cpu_ns() - c);
            }
        }
        sample.tick = tick;
        let c = thread_cpu_ns();
        sample.pub_ns = monotonic_ns();
        ports.publish(sample)?;
        let notify_cpu = thread_cpu_ns() - c;
        ports.collect(replies, tick, children, &mut s.open)?;
        let done = monotonic_ns();
        if tick < WARMUP {
            continue;
        }
        s.notify_cpu.record(notify_cpu);
        s.round_trip.record(done - sample.pub_ns);
        s.record_replies(replies, tick, sample.pub_ns);
        s.coordinator_tick_cpu.record(thread_cpu_ns() - c_tick);
    }
    sample.tick = ticks;
    sample.stop = 1;
    ports.tick_pub.send_copy(sample)?;
    ports.tick_notifier.notify()?;
    Ok(s)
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
    /// Service opens the agents reported (every tick, warm-up included: most happen early).
    open: Samples,
    missed: u64,
    reads: u64,
}

impl Stats {
    /// The agents' numbers of one measured tick.
    fn record_replies(&mut self, replies: &[Option<BenchReply>], tick: u64, pub_ns: u64) {
        let r: Vec<&BenchReply> = replies.iter().flatten().collect();
        let wakes = r.iter().map(|x| x.wake_ns.saturating_sub(pub_ns));
        self.last_wake.record(wakes.clone().max().unwrap_or(0));
        self.first_wake.record(wakes.min().unwrap_or(0));
        self.sum_wake_cpu
            .record(r.iter().map(|x| x.wake_cpu_ns).sum());
        self.sum_tick_cpu
            .record(r.iter().map(|x| x.tick_cpu_ns).sum());
        for x in &r {
            self.wake_cpu.record(x.wake_cpu_ns);
            if tick > 0 {
                self.read.record(x.read_ns);
                self.read_cpu.record(x.read_cpu_ns);
                self.reads += 1;
                self.missed += u64::from(x.found == 0);
            }
        }
    }

    fn result(&self, key: RunKey, ticks: u64, load1: f64, startup_ms: f64) -> RunResult {
        RunResult {
            robots: key.n,
            wake: key.wake,
            plans: key.plans,
            repeat: key.repeat,
            ticks: ticks - WARMUP,
            load1,
            last_wake: self.last_wake.quantiles(),
            first_wake: self.first_wake.quantiles(),
            round_trip: self.round_trip.quantiles(),
            wake_cpu: self.wake_cpu.quantiles(),
            notify_cpu: self.notify_cpu.quantiles(),
            write_cpu: self.write_cpu.quantiles(),
            coordinator_tick_cpu: self.coordinator_tick_cpu.quantiles(),
            sum_wake_cpu: self.sum_wake_cpu.quantiles(),
            sum_tick_cpu: self.sum_tick_cpu.quantiles(),
            read: self.read.quantiles(),
            read_cpu: self.read_cpu.quantiles(),
            open: self.open.quantiles(),
            missed_reads: self.missed,
            reads: self.reads,
            startup_ms,
        }
    }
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
