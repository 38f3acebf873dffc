//! The agent's tick loop, one named step per phase: wait for the tick state, check it,
//! receive the broadcasts (broadcast mode), plan, send the control.
//!
//! Nothing here knows the transport or the planner's internals: the loop moves data between
//! an [`AgentTransport`] and a [`LocalPlanner`] and measures how long each phase took.

use std::cell::Cell;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use messages::{ControlMsg, PhaseTimings, TickState};
use scenario::Scenario;

use crate::comms::Knowledge;
use crate::pack::{Inbox, pack_control};
use crate::planning::{Heard, LocalPlanner, TickInput, TickOutput};
use crate::transport::{AgentTransport, Wake};
use crate::{Args, Exit};

pub(crate) fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// When this tick's phases began (for the [`PhaseTimings`] of the control).
struct Clocks {
    /// Thread CPU time when the agent began waiting for this tick.
    cpu_at_wait: u64,
    /// The same, on the monotonic clock the coordinator compares with.
    received_at_ns: u64,
    /// Thread CPU time when the tick state arrived.
    cpu_at_receive: u64,
    /// How long the agent waited for the tick state.
    wait_tick_ns: u64,
}

/// What planning one tick produced, besides the [`TickOutput`].
struct Planned {
    out: TickOutput,
    /// From the arrival of the tick state to the end of planning.
    latency_ns: u64,
    /// Time spent reading the players' plans from the blackboard.
    wait_neighbours_ns: u64,
}

/// One agent's state across ticks.
pub(crate) struct TickLoop<'a> {
    args: &'a Args,
    ports: Box<dyn AgentTransport>,
    planner: LocalPlanner,
    me: usize,
    n_robots: usize,
    n: usize,
    m: usize,
    horizon: usize,
    tick_state: TickState,
    inbox: Inbox,
    /// Broadcast mode: the channel model between the tick state and the planner.
    knowledge: Option<Knowledge>,
    /// Scratch: which robots' controls were accepted at the previous tick.
    reported: Vec<bool>,
    control: Box<ControlMsg>,
    last_tick: Option<u64>,
    idle_since: Instant,
}

impl<'a> TickLoop<'a> {
    pub(crate) fn new(
        args: &'a Args,
        scenario: &Scenario,
        me: usize,
        planner: LocalPlanner,
        ports: Box<dyn AgentTransport>,
    ) -> Self {
        let n_robots = scenario.n_robots();
        let (n, m) = (scenario.state_dim(), scenario.control_dim());
        Self {
            args,
            ports,
            planner,
            me,
            n_robots,
            n,
            m,
            horizon: scenario.planning.horizon,
            tick_state: TickState::with_robots(n_robots),
            inbox: Inbox::new(n_robots, n, m),
            knowledge: broadcast_knowledge(scenario, me),
            reported: vec![false; n_robots],
            control: Box::new(ControlMsg::zeroed()),
            last_tick: None,
            idle_since: Instant::now(),
        }
    }

    /// Ticks until the coordinator stops the agent (or the agent must exit).
    pub(crate) fn run(mut self) -> Result<Exit> {
        loop {
            let cpu_at_wait = messages::clock::thread_cpu_ns();
            match self.ports.wait_tick(self.last_tick, &mut self.tick_state)? {
                Wake::Tick => {}
                Wake::Stop => return Ok(Exit::Stopped),
                Wake::Terminated => return Ok(Exit::Terminated),
                Wake::ParentGone => return Ok(Exit::ParentGone),
            }
            let received = Instant::now();
            let clocks = Clocks {
                cpu_at_wait,
                received_at_ns: messages::clock::monotonic_ns(),
                cpu_at_receive: messages::clock::thread_cpu_ns(),
                wait_tick_ns: nanos(received - self.idle_since),
            };
            self.check_dimensions()?;
            let k = self.tick_state.tick;
            // Debug logging (LOCALGAMES_LOG=debug): a span per tick, an event per phase.
            // Disabled (the default), each macro is one check of a cached level; nothing is
            // formatted.
            let _tick_span = tracing::debug_span!("tick", robot = self.me, tick = k).entered();
            tracing::debug!(
                wait_tick_us = clocks.wait_tick_ns / 1000,
                "tick state received"
            );
            let have_prev = self.last_tick.is_some_and(|t| t + 1 == k);
            self.inbox.read_tick(&self.tick_state);
            self.receive_broadcasts(k);
            let planned = self.plan(k, have_prev, received)?;
            self.send(k, &clocks, &planned)?;
            self.idle_since = Instant::now();
            self.last_tick = Some(k);
        }
    }

    /// The tick state has the scenario's robots and dimensions.
    fn check_dimensions(&self) -> Result<()> {
        let ts = &self.tick_state;
        let (n_robots, n, m) = (self.n_robots, self.n, self.m);
        if ts.n_robots as usize != n_robots
            || ts.robots.len() != n_robots
            || ts.state_dim as usize != n
            || ts.control_dim as usize != m
        {
            bail!(
                "tick {} has {} robots, n = {}, m = {}; the scenario says {n_robots}, {n}, {m}",
                ts.tick,
                ts.n_robots,
                ts.state_dim,
                ts.control_dim
            );
        }
        Ok(())
    }

    /// Broadcast mode: what this agent hears of tick `k` (global mode: nothing to do).
    fn receive_broadcasts(&mut self, k: u64) {
        let Some(kn) = &mut self.knowledge else {
            return;
        };
        let ts = &self.tick_state;
        for (j, r) in self.reported.iter_mut().enumerate() {
            *r = ts.robots.get(j).is_some_and(|t| t.reported == 1);
        }
        let inbox = &self.inbox;
        kn.receive(
            k,
            &inbox.states,
            &inbox.last_controls,
            &self.reported,
            &inbox.inert,
        );
        let r = kn.receptions;
        tracing::debug!(
            heard = r.heard,
            dropped = r.dropped,
            out_of_range = r.out_of_range,
            known = r.known,
            "broadcasts received"
        );
    }

    /// Plans tick `k`: the planner reads the plans it needs from the blackboard.
    fn plan(&mut self, k: u64, have_prev: bool, received: Instant) -> Result<Planned> {
        let (me, n_robots, m, horizon) = (self.me, self.n_robots, self.m, self.horizon);
        let ts = &self.tick_state;
        let inbox = &self.inbox;
        let knowledge = self.knowledge.as_ref();
        let ports = &self.ports;
        // The plan of robot j for tick k-1, read when the planner asks for it (its selected
        // players only), and only of robots whose tick-(k-1) control was accepted.
        let reading_ns = Cell::new(0u64);
        let missing = Cell::new(0u32);
        let read_plan = |j: usize, out: &mut [f64]| {
            if j == me || k == 0 || j >= n_robots || ts.robots[j].reported != 1 {
                return false;
            }
            if knowledge.is_some_and(|kn| !kn.plan_heard[j]) {
                return false;
            }
            let start = Instant::now();
            let found = ports.read_plan(j as u32, k - 1, horizon, m, out);
            missing.set(missing.get() + u32::from(!found));
            reading_ns.set(reading_ns.get() + nanos(start.elapsed()));
            found
        };
        let input = match knowledge {
            None => TickInput {
                tick: k,
                states: &inbox.states,
                last_controls: &inbox.last_controls,
                prev_states: have_prev.then_some(&inbox.prev_states[..]),
                plans: &read_plan,
                heard: None,
                inert: &inbox.inert,
            },
            Some(kn) => TickInput {
                tick: k,
                states: kn.planning_states(),
                last_controls: &kn.last_controls,
                prev_states: Some(&kn.prev_states),
                plans: &read_plan,
                heard: Some(Heard {
                    known: &kn.known,
                    prev_known: &kn.prev_known,
                    sensed_states: &inbox.states,
                }),
                inert: &inbox.inert,
            },
        };
        let out = self.planner.plan(&input)?;
        let latency_ns = nanos(received.elapsed());
        if missing.get() > 0 {
            // By the protocol an accepted robot's plan is in the blackboard before the tick
            // state; only a violation (or a coordinator that moved on past a deadline) gets here.
            tracing::warn!(
                tick = k,
                missing = missing.get(),
                "plans of the previous tick missing for accepted robots"
            );
        }
        log_plan(&out);
        Ok(Planned {
            out,
            latency_ns,
            wait_neighbours_ns: reading_ns.get(),
        })
    }

    /// Packs and sends the control of tick `k` (with the fault injections of the command
    /// line, if any).
    fn send(&mut self, k: u64, clocks: &Clocks, planned: &Planned) -> Result<()> {
        let args = self.args;
        let out = &planned.out;
        let latency_ns = planned.latency_ns;
        let compute_cpu_ns = messages::clock::thread_cpu_ns().saturating_sub(clocks.cpu_at_receive);
        if let Some(ms) = args.inject_slow_ms
            && args.fault_ticks().contains(&k)
        {
            tracing::warn!(tick = k, ms, "fault injection: slow agent, sleeping");
            std::thread::sleep(Duration::from_millis(ms));
        }

        let publish_start = Instant::now();
        // A fresh message each tick (no stale entries beyond this tick's lengths), written
        // into the same box.
        self.control.reset();

        let timings = PhaseTimings {
            wait_tick_ns: clocks.wait_tick_ns,
            wait_neighbours_ns: planned.wait_neighbours_ns,
            selection_ns: out.selection_ns,
            build_ns: out.build_ns,
            solve_ns: out.solve_ns,
            publish_ns: nanos(publish_start.elapsed()),
            solve_cpu_ns: out.solve_cpu_ns,
            compute_cpu_ns,
            filter_ns: out.filter_ns,
            received_at_ns: clocks.received_at_ns,
            sent_at_ns: 0,
            tick_cpu_ns: 0,
        };
        let control = &mut self.control;
        pack_control(
            control,
            args.robot,
            k,
            out,
            self.planner.own_plan(),
            latency_ns,
            timings,
        );
        if let Some(v) = args.inject_control
            && args.fault_ticks().contains(&k)
        {
            tracing::warn!(tick = k, v, "fault injection: raw control value sent");
            let m = out.control.len().min(control.control.len());
            control.control[..m].fill(v);
        }
        control.timings.tick_cpu_ns =
            messages::clock::thread_cpu_ns().saturating_sub(clocks.cpu_at_wait);
        control.timings.sent_at_ns = messages::clock::monotonic_ns();
        self.ports.send_control(control)?;
        tracing::debug!(
            phase = "publish",
            us = timings.publish_ns / 1000,
            latency_us = latency_ns / 1000,
            "control sent"
        );
        Ok(())
    }
}

/// Broadcast mode (`[comms] mode = "broadcast"`): what this agent knows through the channel.
fn broadcast_knowledge(scenario: &Scenario, me: usize) -> Option<Knowledge> {
    let channel = scenario.broadcast_channel()?;
    let (n, m) = (scenario.state_dim(), scenario.control_dim());
    let kn = Knowledge::new(
        me,
        scenario.n_robots(),
        (n, m, scenario.pos_dim()),
        scenario.planning.comm_radius,
        channel,
    );
    Some(if scenario.comms_config().predict {
        kn.with_prediction(scenario.model())
    } else {
        kn
    })
}

/// The selection and solve phases, for debug logging.
fn log_plan(out: &TickOutput) {
    tracing::debug!(
        phase = "selection",
        us = out.selection_ns / 1000,
        candidates = out.candidates,
        selected = ?out.selected.iter().map(|&(j, _)| j).collect::<Vec<_>>(),
        "players selected"
    );
    tracing::debug!(
        phase = "solve",
        build_us = out.build_ns / 1000,
        us = out.solve_ns / 1000,
        cpu_us = out.solve_cpu_ns / 1000,
        status = out.status.name(),
        iterations = out.iterations,
        residual = out.residual,
        warm_started = out.warm_started,
        "game solved"
    );
}
