//! A foreign iceoryx2 client built against `messages`, for the hostile-process tests: it
//! finds a running run's id the way any local process can (in an agent's command line), opens
//! the run's services and injects forged controls, garbage and messages of another protocol
//! version, tries to write forged plans into the plan blackboard, and reads tick states and
//! plans. It has no run secret.

use anyhow::{Context, Result, anyhow};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::reader::Reader;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::blackboard::PortFactory as BlackboardFactory;
use messages::{
    ControlHeader, ControlKind, ControlMsg, MAX_CONTROL, PROTOCOL_VERSION, PlanEntry, RobotTick,
    RunId, SelectedPlayer, TickHeader, Topic, iceoryx_config, plan_key, service_name,
};

/// Longest selection a foreign control carries (its publisher's slice capacity).
const FOREIGN_MAX_PLAYERS: usize = 16;

/// The `--run-id` of the first agent of coordinator `pid` (from `/proc/PID/cmdline`).
pub fn run_id_of(coordinator: u32) -> Result<RunId> {
    for pid in crate::children_of(coordinator) {
        let cmd = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let args: Vec<&[u8]> = cmd.split(|&b| b == 0).collect();
        if let Some(w) = args.windows(2).find(|w| w[0] == b"--run-id") {
            return Ok(RunId::new(&String::from_utf8_lossy(w[1]))?);
        }
    }
    Err(anyhow!(
        "no agent of coordinator {coordinator} with a --run-id"
    ))
}

/// A deterministic generator of garbage (SplitMix64).
#[derive(Debug, Clone)]
pub struct Garbage(pub u64);

impl Garbage {
    /// The next 64 random bits.
    pub fn bits(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
}

/// Ports of a foreign process on a run's services.
pub struct ForeignClient {
    control_pub: Publisher<ipc::Service, [SelectedPlayer], ControlHeader>,
    control_notifier: Notifier<ipc::Service>,
    plan_reader: Reader<ipc::Service, u32>,
    plans: BlackboardFactory<ipc::Service, u32>,
    tick_sub: Subscriber<ipc::Service, [RobotTick], TickHeader>,
    // Declared last: dropped after its ports.
    _node: Node<ipc::Service>,
    /// Messages sent so far: forged controls, garbage, other protocol, forged plans written,
    /// and malformed garbage (a selection whose length disagrees with its `n_selected`, or
    /// of N or more players).
    pub sent: [u64; 5],
    /// Attempts to become a writer of the plan blackboard that iceoryx2 refused.
    pub plan_writes_refused: u64,
}

impl std::fmt::Debug for ForeignClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ForeignClient")
            .field("sent", &self.sent)
            .finish_non_exhaustive()
    }
}

impl ForeignClient {
    /// Opens run `run`'s control, plan and tick services (as a publisher, a reader and a
    /// subscriber).
    pub fn open(run: &RunId) -> Result<Self> {
        let cfg = iceoryx_config(run)?;
        let node = NodeBuilder::new()
            .name(&NodeName::new("intruder").context("node name")?)
            .config(&cfg)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .context("foreign node")?;
        let control = node
            .service_builder(&service_name(run, Topic::Control)?)
            .publish_subscribe::<[SelectedPlayer]>()
            .user_header::<ControlHeader>()
            .open()
            .context("opening the control service")?;
        let control_event = node
            .service_builder(&service_name(run, Topic::Control)?)
            .event()
            .open()
            .context("opening the control event")?;
        let plans = node
            .service_builder(&service_name(run, Topic::Plans)?)
            .blackboard_opener::<u32>()
            .open()
            .context("opening the plan blackboard")?;
        let tick = node
            .service_builder(&service_name(run, Topic::Tick)?)
            .publish_subscribe::<[RobotTick]>()
            .user_header::<TickHeader>()
            .open()
            .context("opening the tick service")?;
        Ok(Self {
            control_pub: control
                .publisher_builder()
                .initial_max_slice_len(FOREIGN_MAX_PLAYERS)
                .create()
                .context("foreign control publisher")?,
            control_notifier: control_event
                .notifier_builder()
                .create()
                .context("foreign control notifier")?,
            plan_reader: plans
                .reader_builder()
                .create()
                .context("foreign plan reader")?,
            plans,
            tick_sub: tick
                .subscriber_builder()
                .create()
                .context("foreign tick subscriber")?,
            _node: node,
            sent: [0; 5],
            plan_writes_refused: 0,
        })
    }

    /// Sends `msg`'s header as it is (its `n_selected` need not match) and its selection.
    fn send(&mut self, msg: ControlMsg, which: usize) -> Result<()> {
        let players = &msg.selected[..msg.selected.len().min(FOREIGN_MAX_PLAYERS)];
        let mut sample = self
            .control_pub
            .loan_slice_uninit(players.len())
            .context("loaning")?;
        *sample.user_header_mut() = msg.head;
        sample.write_from_slice(players).send().context("sending")?;
        self.control_notifier.notify().context("notifying")?;
        self.sent[which] += 1;
        Ok(())
    }

    /// A well-formed control of this protocol for `robot` at `tick` (everything right but
    /// the run's secret, which a foreign process does not have): `u` on every entry.
    pub fn forge_control(&mut self, robot: u32, tick: u64, u: f64) -> Result<()> {
        let mut c = ControlMsg::zeroed();
        c.kind = ControlKind::Control as u32;
        c.robot = robot;
        c.tick = tick;
        c.control = [u; MAX_CONTROL];
        self.send(c, 0)
    }

    /// A forged ready message for `robot`.
    pub fn forge_ready(&mut self, robot: u32) -> Result<()> {
        let mut c = ControlMsg::zeroed();
        c.kind = ControlKind::Ready as u32;
        c.robot = robot;
        c.tick = u64::MAX;
        self.send(c, 0)
    }

    /// Random bytes behind a valid header (this protocol, kind control, a robot id of the
    /// run, a plausible tick), including a random secret and controls such as 1.9e124, and
    /// a random selection of up to 15 players; every other one has an `n_selected` that
    /// disagrees with its selection's length. Those, and those with N or more players, are
    /// malformed (counted in [`ForeignClient::sent`]`[4]`, not `[1]`).
    pub fn garbage(&mut self, rng: &mut Garbage, n_robots: u32, tick: u64) -> Result<()> {
        let mut c = ControlMsg::zeroed();
        c.kind = ControlKind::Control as u32;
        c.robot = (rng.bits() % u64::from(n_robots.max(1))) as u32;
        c.tick = tick;
        c.status = rng.bits() as u32;
        c.iterations = rng.bits() as u32;
        c.residual = f64::from_bits(rng.bits());
        c.secret = [rng.bits(), rng.bits()];
        for v in &mut c.control {
            *v = f64::from_bits(rng.bits());
        }
        // A random selection, and (every other message) an n_selected that disagrees with it.
        let len = (rng.bits() % FOREIGN_MAX_PLAYERS as u64) as usize;
        c.set_selection((0..len).map(|_| (rng.bits() as u32, f64::from_bits(rng.bits()))));
        if rng.bits().is_multiple_of(2) {
            c.n_selected = rng.bits() as u32;
        }
        c.latency_ns = rng.bits();
        // Not a control of this protocol: a length field that disagrees, or more players
        // than the N - 1 other robots.
        let malformed = c.n_selected as usize != c.selected.len()
            || c.selected.len() >= n_robots.max(1) as usize;
        self.send(c, if malformed { 4 } else { 1 })
    }

    /// A message claiming protocol version `version` for `robot`.
    pub fn other_protocol(&mut self, version: u32, robot: u32, tick: u64) -> Result<()> {
        let mut c = ControlMsg::zeroed();
        c.protocol = version;
        c.robot = robot;
        c.tick = tick;
        c.control = [50.0; MAX_CONTROL];
        self.send(c, 2)
    }

    /// Tries to write a forged plan of `robot` for `tick` (`u` everywhere) into the plan
    /// blackboard: it needs a writer port, and the blackboard has exactly one, the
    /// coordinator's. A refusal is counted in [`ForeignClient::plan_writes_refused`]; a write
    /// that got through in [`ForeignClient::sent`]`[3]`.
    pub fn forge_plan(&mut self, robot: u32, tick: u64, u: f64) -> Result<()> {
        let Ok(writer) = self.plans.writer_builder().create() else {
            self.plan_writes_refused += 1;
            return Ok(());
        };
        let entry = writer
            .entry::<PlanEntry>(&plan_key(robot, tick))
            .map_err(|e| anyhow!("plan entry: {e:?}"))?;
        let mut p = PlanEntry::empty();
        p.protocol = PROTOCOL_VERSION;
        p.robot = robot;
        p.tick = tick;
        p.plan_len = 10;
        p.plan = [[u; MAX_CONTROL]; messages::MAX_HORIZON];
        entry.update_with_copy(p);
        self.sent[3] += 1;
        Ok(())
    }

    /// The tick of robot `robot`'s plan entry of `tick`'s parity, as a foreign reader sees it
    /// (a local process of the same user can read the plans, as it can read tick states).
    pub fn read_plan_tick(&self, robot: u32, tick: u64) -> Result<u64> {
        let entry = self
            .plan_reader
            .entry::<PlanEntry>(&plan_key(robot, tick))
            .map_err(|e| anyhow!("plan entry: {e:?}"))?;
        Ok(entry.get().tick)
    }

    /// Tick states read so far by this foreign subscriber (a local process of the same user
    /// can read them; other users cannot open the owner-only files).
    pub fn read_ticks(&self) -> Result<Vec<u64>> {
        let mut out = Vec::new();
        while let Some(s) = self.tick_sub.receive().context("receiving a tick")? {
            if s.user_header().protocol == PROTOCOL_VERSION {
                out.push(s.user_header().tick);
            }
        }
        Ok(out)
    }
}
