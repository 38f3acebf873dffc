//! The bench's agent side (`bench-wake child`): open the ports, say ready, then per tick
//! wait for the tick sample, relay it (tree leaders), read one plan and reply.

use std::collections::HashMap;

use anyhow::{Context, Result};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::reader::EntryHandle;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use messages::clock::{monotonic_ns, thread_cpu_ns};
use messages::{PlanEntry, RunId, RunSecret, Topic};

use crate::ChildArgs;
use crate::wire::{
    BenchReply, BenchTick, PLAN_M, PLAN_T, Plans, READY, WAIT_SLICE, Wake, group_name, groups,
    neighbour, plan_service_name,
};

/// A plan service an agent opened, with the newest plan received on it.
type OpenPlan = (Subscriber<ipc::Service, PlanEntry, ()>, Box<PlanEntry>);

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

/// What one agent needs besides its plan readers.
struct AgentPorts {
    tick_sub: Subscriber<ipc::Service, BenchTick, ()>,
    listener: Listener<ipc::Service>,
    /// A tree leader's notifier of its group.
    relay: Option<Notifier<ipc::Service>>,
    control: Publisher<ipc::Service, BenchReply, ()>,
    control_notifier: Notifier<ipc::Service>,
}

/// The context of the plan reads.
struct Reads<'a> {
    node: &'a Node<ipc::Service>,
    run: &'a RunId,
    secret: &'a RunSecret,
    robot: usize,
    n: usize,
}

/// What a tick's plan read did.
struct Read {
    found: bool,
    open_ns: u64,
}

pub(crate) fn child(a: &ChildArgs) -> Result<()> {
    let run = RunId::new(&a.run_id)?;
    let secret = RunSecret::from_hex(&a.secret)?;
    let cfg = messages::iceoryx_config(&run)?;
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .context("node")?;
    let ports = AgentPorts::open(&node, &run, a)?;
    let mut readers = PlanReaders::open(&node, &run, a.plans, a.robots)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Service>()?;
    let guard = attach_waitset(&waitset, &ports.listener, a.wake)?;
    let mut reply = BenchReply::zeroed();
    reply.robot = a.robot;
    reply.tick = READY;
    ports.send(reply)?;

    let reads = Reads {
        node: &node,
        run: &run,
        secret: &secret,
        robot: a.robot as usize,
        n: a.robots,
    };
    let mut last: Option<u64> = None;
    let mut buf = Box::new(BenchTick::zeroed());
    let mut plan = vec![0.0; PLAN_T * PLAN_M];
    loop {
        let c0 = thread_cpu_ns();
        ports.wait_tick(&mut buf, last, &waitset, guard.as_ref())?;
        let wake_ns = monotonic_ns();
        if let Some(r) = &ports.relay {
            r.notify()?;
        }
        let wake_cpu = thread_cpu_ns() - c0;
        if buf.stop == 1 {
            return Ok(());
        }
        let tick = buf.tick;
        last = Some(tick);
        let (r0, rc0) = (monotonic_ns(), thread_cpu_ns());
        let read = readers.read(&reads, tick, &mut plan)?;
        std::hint::black_box(&plan);
        reply.tick = tick;
        reply.found = u32::from(read.found);
        reply.wake_ns = wake_ns;
        reply.wake_cpu_ns = wake_cpu;
        reply.read_ns = monotonic_ns() - r0;
        reply.read_cpu_ns = thread_cpu_ns() - rc0;
        reply.open_ns = read.open_ns;
        reply.tick_cpu_ns = thread_cpu_ns() - c0;
        ports.send(reply)?;
    }
}

/// The `waitset` variant's attachments: the listener, and an interval (the wait slice).
type Attached<'w, 'l> = (
    WaitSetGuard<'w, 'l, ipc::Service>,
    WaitSetGuard<'w, 'static, ipc::Service>,
);

fn attach_waitset<'w, 'l>(
    waitset: &'w WaitSet<ipc::Service>,
    listener: &'l Listener<ipc::Service>,
    wake: Wake,
) -> Result<Option<Attached<'w, 'l>>> {
    if wake != Wake::Waitset {
        return Ok(None);
    }
    Ok(Some((
        waitset
            .attach_notification(listener)
            .map_err(|e| anyhow::anyhow!("attaching the listener: {e:?}"))?,
        waitset
            .attach_interval(WAIT_SLICE)
            .map_err(|e| anyhow::anyhow!("attaching the interval: {e:?}"))?,
    )))
}

impl AgentPorts {
    fn open(node: &Node<ipc::Service>, run: &RunId, a: &ChildArgs) -> Result<Self> {
        let robot = a.robot as usize;
        let tick_name = messages::service_name(run, Topic::Tick)?;
        let control_name = messages::service_name(run, Topic::Control)?;
        let tick_sub = node
            .service_builder(&tick_name)
            .publish_subscribe::<BenchTick>()
            .open()?
            .subscriber_builder()
            .create()?;
        let g = groups(a.robots);
        let leader = robot < g;
        // Who wakes this agent: the tick event, or (tree, not a leader) its group's event.
        let wake_event = if a.wake == Wake::Tree && !leader {
            node.service_builder(&group_name(run, robot % g)?)
                .event()
                .open()?
        } else {
            node.service_builder(&tick_name).event().open()?
        };
        let listener = wake_event.listener_builder().create()?;
        let relay = if a.wake == Wake::Tree && leader {
            Some(
                node.service_builder(&group_name(run, robot)?)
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
        Ok(AgentPorts {
            tick_sub,
            listener,
            relay,
            control,
            control_notifier,
        })
    }

    /// Waits until a tick sample newer than `last` is in `buf`.
    fn wait_tick(
        &self,
        buf: &mut BenchTick,
        last: Option<u64>,
        waitset: &WaitSet<ipc::Service>,
        guard: Option<&Attached<'_, '_>>,
    ) -> Result<()> {
        loop {
            let mut have = false;
            while let Some(s) = self.tick_sub.receive()? {
                if last.is_none_or(|t| s.tick > t) {
                    *buf = *s;
                    have = true;
                }
            }
            if have {
                return Ok(());
            }
            match guard {
                Some((g, _)) => {
                    waitset
                        .wait_and_process_once_with_timeout(
                            |id| {
                                if id.has_event_from(g) {
                                    let _ = self.listener.try_wait(|_| {});
                                }
                                CallbackProgression::Continue
                            },
                            WAIT_SLICE,
                        )
                        .map_err(|e| anyhow::anyhow!("waitset: {e:?}"))?;
                }
                None => {
                    self.listener
                        .timed_wait(|_| {}, WAIT_SLICE)
                        .map_err(|e| anyhow::anyhow!("listener: {e:?}"))?;
                }
            }
        }
    }

    fn send(&self, reply: BenchReply) -> Result<()> {
        self.control.send_copy(reply)?;
        self.control_notifier.notify()?;
        Ok(())
    }
}

impl PlanReaders {
    fn open(node: &Node<ipc::Service>, run: &RunId, plans: Plans, n: usize) -> Result<Self> {
        Ok(match plans {
            Plans::Blackboard => {
                let reader = node
                    .service_builder(&messages::service_name(run, Topic::Plans)?)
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
        })
    }

    /// Reads the previous tick's plan of this tick's neighbour into `plan` (nothing at tick
    /// 0: there is no previous plan).
    fn read(&mut self, c: &Reads<'_>, tick: u64, plan: &mut [f64]) -> Result<Read> {
        let mut read = Read {
            found: false,
            open_ns: 0,
        };
        if tick == 0 {
            return Ok(read);
        }
        let j = neighbour(c.robot, tick, c.n);
        match self {
            PlanReaders::Board { entries, .. } => {
                let e = entries[messages::plan_key(j as u32, tick - 1) as usize].get();
                read.found = e.copy_plan_of(j as u32, tick - 1, c.secret, (PLAN_T, PLAN_M), plan);
            }
            PlanReaders::Services { open } => {
                if let std::collections::hash_map::Entry::Vacant(slot) = open.entry(j) {
                    let o0 = monotonic_ns();
                    let sub = c
                        .node
                        .service_builder(&plan_service_name(c.run, j)?)
                        .publish_subscribe::<PlanEntry>()
                        .open()?
                        .subscriber_builder()
                        .create()?;
                    read.open_ns = (monotonic_ns() - o0).max(1);
                    slot.insert((sub, Box::new(PlanEntry::empty())));
                }
                if let Some((sub, latest)) = open.get_mut(&j) {
                    while let Some(s) = sub.receive()? {
                        **latest = *s;
                    }
                    read.found =
                        latest.copy_plan_of(j as u32, tick - 1, c.secret, (PLAN_T, PLAN_M), plan);
                }
            }
        }
        Ok(read)
    }
}
