//! Latency profiling of a run: `coordinator run ... --profile`, `coordinator profile` and
//! `coordinator bench-transport`.
//!
//! Every agent times the phases of each tick (waiting for the tick, reading the selected
//! players' plans, player selection, building the game, the solve, publishing) and
//! measures the thread CPU time of its solve and of its whole tick; it sends them inside its
//! [`messages::ControlMsg`] (no extra message, no extra wait), and the coordinator writes them
//! to `timings.bin` together with its own `CLOCK_MONOTONIC` publish time. Everything here is
//! post-processing of a finished run directory, so profiling never slows the tick loop.
//!
//! [`Profile::from_dir`] reads `log.bin` and `timings.bin` and collects every sample
//! ([`runlog::Samples`], exact quantiles) per phase, per agent and for the transport:
//!
//! - **round trip**: coordinator publish of the tick state → all N controls received;
//! - **slowest compute**: the largest agent time from having read the tick state to sending
//!   its control (`sent_at - received_at`);
//! - **transport** = round trip − slowest compute: what the iceoryx2 hand-offs and the
//!   scheduler cost per tick;
//! - **publish → first wake** / **publish → last wake**: from the coordinator's publish to the
//!   first / last agent having read the tick state (one system-wide clock);
//! - **collection**: from the last agent's send until the coordinator had all controls.
//!
//! With more agents than cores the wall-clock phases include preemption; `solve_cpu` (thread
//! CPU time, `CLOCK_THREAD_CPUTIME_ID`) is the solve's own compute.
//!
//! [`write_run_profile`] writes into the run directory: `latency.csv` (one row per tick and
//! agent), `profile.json` (the [`Profile`]), `latency_hist.{svg,png}` (histograms of the
//! phases) and `solve_vs_p.{svg,png}` (solve time versus the number of other players in the
//! game; `coordinator profile` draws the same figure over runs with p = 1..4 and the full game).

pub mod figures;
pub mod players;
pub mod transport;

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, ensure};
use coordinator::cli::{PlayerList, RunFlags};
use runlog::{AgentStatus, AgentTiming, RunLog, TickRecord, TimingRecord};
use scenario::PlanMethod;
use serde::{Deserialize, Serialize};

pub use runlog::{Quantiles, Samples};

// The files a profile writes into the run directory (`latency.csv`, one row per (tick,
// agent); the `Profile` as JSON; the latency histogram and solve time against p, each as SVG
// and PNG) are named in `runlog::files`, with every other file of a run directory.
use runlog::files::{HIST_FIGURE, LATENCY_CSV, PROFILE_JSON, SOLVE_VS_P_FIGURE};

/// The columns of `latency.csv` (times in nanoseconds; empty when the control was missed).
pub const CSV_COLUMNS: [&str; 19] = [
    "tick",
    "robot",
    "status",
    "players",
    "iterations",
    "wait_tick_ns",
    "wait_neighbours_ns",
    "selection_ns",
    "build_ns",
    "solve_ns",
    "solve_cpu_ns",
    "publish_ns",
    "latency_ns",
    "compute_cpu_ns",
    "tick_cpu_ns",
    "filter_ns",
    "agent_total_ns",
    "wake_ns",
    "round_trip_ns",
];

/// Reads one phase's duration (ns) from an [`AgentTiming`].
pub type PhaseGetter = fn(&AgentTiming) -> u64;

/// The per-agent phases in the profile, with how to read them from an [`AgentTiming`].
pub const PHASES: [(&str, PhaseGetter); 11] = [
    ("wait_tick", |a| a.phases.wait_tick_ns),
    ("wait_neighbours", |a| a.phases.wait_neighbours_ns),
    ("selection", |a| a.phases.selection_ns),
    ("build", |a| a.phases.build_ns),
    ("solve", |a| a.phases.solve_ns),
    ("solve_cpu", |a| a.phases.solve_cpu_ns),
    ("publish", |a| a.phases.publish_ns),
    ("latency", |a| a.latency_ns),
    ("compute_cpu", |a| a.phases.compute_cpu_ns),
    ("tick_cpu", |a| a.phases.tick_cpu_ns),
    ("agent_total", agent_total_ns),
];

/// An agent's own time of a tick: from having read the tick state to sending its control.
pub fn agent_total_ns(a: &AgentTiming) -> u64 {
    let p = &a.phases;
    if p.sent_at_ns > 0 && p.received_at_ns > 0 {
        p.sent_at_ns.saturating_sub(p.received_at_ns)
    } else {
        a.latency_ns + p.publish_ns
    }
}

/// One phase's distribution over all agents and ticks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhaseStats {
    /// Phase name (see [`PHASES`]).
    pub phase: String,
    /// Its quantiles.
    pub q: Quantiles,
}

/// One agent's distributions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentProfile {
    /// Robot id.
    pub robot: u32,
    /// Tick state read → control ready.
    pub latency: Quantiles,
    /// Solve, wall clock.
    pub solve: Quantiles,
    /// Solve, thread CPU time.
    pub solve_cpu: Quantiles,
    /// Ticks whose control this agent missed.
    pub missed: u64,
}

/// The transport's cost per tick (ticks where every control arrived).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TransportStats {
    /// Coordinator publish → all controls in.
    pub round_trip: Quantiles,
    /// The slowest agent's own time (tick state read → control sent).
    pub slowest_compute: Quantiles,
    /// Round trip − slowest compute.
    pub transport: Quantiles,
    /// Publish → first agent has read the tick state.
    pub publish_to_first_wake: Quantiles,
    /// Publish → last agent has read the tick state.
    pub publish_to_last_wake: Quantiles,
    /// Last agent's send → coordinator has every control.
    pub collection: Quantiles,
}

/// Solve time of the games with a given number of other players.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolveByPlayers {
    /// Other players in the game (`p`).
    pub players: usize,
    /// Solve, wall clock.
    pub solve: Quantiles,
    /// Solve, thread CPU time.
    pub solve_cpu: Quantiles,
    /// Newton iterations, median.
    pub iterations_median: f64,
}

/// The latency profile of one run (`profile.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Profile {
    /// Scenario name.
    pub scenario: String,
    /// Selection method.
    pub method: PlanMethod,
    /// `p` of the scenario.
    pub players: usize,
    /// Robots.
    pub robots: usize,
    /// Ticks profiled.
    pub ticks: usize,
    /// Tick length, s.
    pub dt: f64,
    /// Per phase, over all agents and ticks.
    pub phases: Vec<PhaseStats>,
    /// Per agent.
    pub agents: Vec<AgentProfile>,
    /// Transport cost per tick.
    pub transport: TransportStats,
    /// Solve time by game size.
    pub solve_by_players: Vec<SolveByPlayers>,
    /// Ticks with a missed control (excluded from [`Profile::transport`]).
    pub incomplete_ticks: usize,
}

/// The samples of [`Profile::from_log`], one tick record at a time.
struct Accumulator {
    /// Per phase, in [`PHASES`] order.
    phases: Vec<Samples>,
    /// Per agent: latency, solve, solve CPU.
    agents: Vec<[Samples; 3]>,
    /// Per agent: ticks whose control it missed.
    missed: Vec<u64>,
    /// Per complete tick, in the order of [`transport_of`]'s values.
    transport: [Samples; 6],
    /// Per number of other players: solve, solve CPU, Newton iterations.
    by_players: std::collections::BTreeMap<usize, (Samples, Samples, Vec<u32>)>,
    /// Ticks with a missed control.
    incomplete: usize,
}

impl Accumulator {
    fn new(n: usize) -> Self {
        Accumulator {
            phases: PHASES.iter().map(|_| Samples::new()).collect(),
            agents: (0..n).map(|_| Default::default()).collect(),
            missed: vec![0u64; n],
            transport: [(); 6].map(|_| Samples::new()),
            by_players: Default::default(),
            incomplete: 0,
        }
    }

    /// One tick's timings, with the tick's record of the log when it is the same tick (for
    /// the game sizes).
    fn record(&mut self, rec: &TimingRecord, agents_rec: Option<&TickRecord>) {
        let n = self.agents.len();
        let mut complete = true;
        for (i, a) in rec.agents.iter().enumerate().take(n) {
            let Some(a) = a else {
                self.missed[i] += 1;
                complete = false;
                continue;
            };
            for (hist, (_, f)) in self.phases.iter_mut().zip(PHASES.iter()) {
                hist.record(f(a));
            }
            self.agents[i][0].record(a.latency_ns);
            self.agents[i][1].record(a.phases.solve_ns);
            self.agents[i][2].record(a.phases.solve_cpu_ns);
            if let Some(r) = agents_rec.and_then(|r| r.agents.get(i))
                && r.status != AgentStatus::NoGame
            {
                let e = self.by_players.entry(r.selected.len()).or_default();
                e.0.record(a.phases.solve_ns);
                e.1.record(a.phases.solve_cpu_ns);
                e.2.push(r.iterations);
            }
        }
        if !complete {
            self.incomplete += 1;
            return;
        }
        if let Some(tr) = transport_of(rec) {
            for (hist, v) in self.transport.iter_mut().zip(tr) {
                hist.record(v);
            }
        }
    }

    fn agent_profiles(&self) -> Vec<AgentProfile> {
        self.agents
            .iter()
            .enumerate()
            .map(|(i, [l, s, c])| AgentProfile {
                robot: i as u32,
                latency: l.quantiles(),
                solve: s.quantiles(),
                solve_cpu: c.quantiles(),
                missed: self.missed[i],
            })
            .collect()
    }

    fn transport_stats(&self) -> TransportStats {
        let t = &self.transport;
        TransportStats {
            round_trip: t[0].quantiles(),
            slowest_compute: t[1].quantiles(),
            transport: t[2].quantiles(),
            publish_to_first_wake: t[3].quantiles(),
            publish_to_last_wake: t[4].quantiles(),
            collection: t[5].quantiles(),
        }
    }

    fn solve_by_players(&self) -> Vec<SolveByPlayers> {
        self.by_players
            .iter()
            .map(|(&p, (s, c, it))| {
                let mut it = it.clone();
                it.sort_unstable();
                SolveByPlayers {
                    players: p,
                    solve: s.quantiles(),
                    solve_cpu: c.quantiles(),
                    iterations_median: it.get(it.len() / 2).copied().unwrap_or(0) as f64,
                }
            })
            .collect()
    }
}

/// Histograms of a run, kept for the figures.
#[derive(Debug, Clone, Default)]
pub struct Hists {
    /// Per phase, in [`PHASES`] order.
    pub phases: Vec<Samples>,
    /// Round trip per tick.
    pub round_trip: Samples,
    /// Transport per tick.
    pub transport: Samples,
}

impl Profile {
    /// Reads `log.bin` and `timings.bin` of the run directory `dir`.
    pub fn from_dir(dir: &Path) -> Result<(Self, Hists)> {
        let log =
            RunLog::read(dir).with_context(|| format!("reading the run in {}", dir.display()))?;
        Self::from_log(&log)
    }

    /// Builds the profile of a run log.
    pub fn from_log(log: &RunLog) -> Result<(Self, Hists)> {
        let h = &log.header;
        let sc = h.scenario().context("the scenario in log.bin")?;
        let n = h.n_robots;
        let mut acc = Accumulator::new(n);
        for (k, rec) in log.timings.iter().enumerate() {
            acc.record(rec, log.ticks.get(k).filter(|r| r.tick == rec.tick));
        }
        let profile = Profile {
            scenario: sc.name.clone(),
            method: sc.planning.method,
            players: sc.planning.players,
            robots: n,
            ticks: log.timings.len(),
            dt: h.dt,
            phases: PHASES
                .iter()
                .zip(&acc.phases)
                .map(|((name, _), hist)| PhaseStats {
                    phase: (*name).to_owned(),
                    q: hist.quantiles(),
                })
                .collect(),
            agents: acc.agent_profiles(),
            transport: acc.transport_stats(),
            solve_by_players: acc.solve_by_players(),
            incomplete_ticks: acc.incomplete,
        };
        let [round_trip, _, transport, ..] = acc.transport;
        Ok((
            profile,
            Hists {
                phases: acc.phases,
                round_trip,
                transport,
            },
        ))
    }

    /// Quantiles of a phase by name.
    pub fn phase(&self, name: &str) -> Option<Quantiles> {
        self.phases.iter().find(|p| p.phase == name).map(|p| p.q)
    }

    /// The text printed by `--profile`.
    pub fn table(&self) -> String {
        let mut t = String::new();
        let row = |t: &mut String, name: &str, q: &Quantiles| {
            let _ = writeln!(
                t,
                "  {name:<24}{:>8} {:>10} {:>10} {:>10} {:>10}",
                q.count,
                fmt_us(q.median_us),
                fmt_us(q.p90_us),
                fmt_us(q.p99_us),
                fmt_us(q.max_us)
            );
        };
        let head = |t: &mut String, title: &str| {
            let _ = writeln!(
                t,
                "  {title:<24}{:>8} {:>10} {:>10} {:>10} {:>10}",
                "count", "median", "p90", "p99", "max"
            );
        };
        let _ = writeln!(
            t,
            "profile {} — method {}, p = {}, {} robots, {} ticks (dt = {} s)",
            self.scenario, self.method, self.players, self.robots, self.ticks, self.dt
        );
        head(&mut t, "phase (all agents)");
        for p in &self.phases {
            row(&mut t, &p.phase, &p.q);
        }
        let tr = &self.transport;
        head(&mut t, "per tick (coordinator)");
        row(&mut t, "round_trip", &tr.round_trip);
        row(&mut t, "slowest_agent_compute", &tr.slowest_compute);
        row(&mut t, "transport (rt - slowest)", &tr.transport);
        row(&mut t, "publish_to_first_wake", &tr.publish_to_first_wake);
        row(&mut t, "publish_to_last_wake", &tr.publish_to_last_wake);
        row(&mut t, "collection", &tr.collection);
        if self.incomplete_ticks > 0 {
            let _ = writeln!(
                t,
                "  ({} ticks with a missed control are left out of the per-tick rows)",
                self.incomplete_ticks
            );
        }
        if !self.solve_by_players.is_empty() {
            let _ = writeln!(
                t,
                "  {:<24}{:>8} {:>10} {:>10} {:>10} {:>10}",
                "solve by players p", "count", "median", "p99", "cpu med", "cpu p99"
            );
            for s in &self.solve_by_players {
                let _ = writeln!(
                    t,
                    "  {:<24}{:>8} {:>10} {:>10} {:>10} {:>10}",
                    format!("p = {} ({} it.)", s.players, s.iterations_median),
                    s.solve.count,
                    fmt_us(s.solve.median_us),
                    fmt_us(s.solve.p99_us),
                    fmt_us(s.solve_cpu.median_us),
                    fmt_us(s.solve_cpu.p99_us)
                );
            }
        }
        let _ = writeln!(
            t,
            "  {:<8}{:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>7}",
            "agent", "lat med", "lat p90", "lat p99", "lat max", "solve med", "cpu med", "missed"
        );
        for a in &self.agents {
            let _ = writeln!(
                t,
                "  {:<8}{:>10} {:>10} {:>10} {:>10} {:>10} {:>10} {:>7}",
                a.robot,
                fmt_us(a.latency.median_us),
                fmt_us(a.latency.p90_us),
                fmt_us(a.latency.p99_us),
                fmt_us(a.latency.max_us),
                fmt_us(a.solve.median_us),
                fmt_us(a.solve_cpu.median_us),
                a.missed
            );
        }
        t
    }
}

/// The per-tick transport numbers `[round trip, slowest compute, transport, first wake,
/// last wake, collection]` of a tick where every control arrived, in ns.
pub fn transport_of(rec: &TimingRecord) -> Option<[u64; 6]> {
    let agents: Vec<&AgentTiming> = rec
        .agents
        .iter()
        .map(Option::as_ref)
        .collect::<Option<_>>()?;
    let slowest = agents.iter().map(|a| agent_total_ns(a)).max()?;
    let rt = rec.round_trip_ns;
    let (mut first, mut last, mut last_sent) = (u64::MAX, 0u64, 0u64);
    for a in &agents {
        let wake = a.phases.received_at_ns.saturating_sub(rec.published_at_ns);
        first = first.min(wake);
        last = last.max(wake);
        last_sent = last_sent.max(a.phases.sent_at_ns);
    }
    let complete = rec.published_at_ns.saturating_add(rt);
    Some([
        rt,
        slowest,
        rt.saturating_sub(slowest),
        first,
        last,
        complete.saturating_sub(last_sent),
    ])
}

/// `µs` with a unit that keeps 3-4 significant digits.
pub fn fmt_us(us: f64) -> String {
    if us >= 1e6 {
        format!("{:.2} s", us / 1e6)
    } else if us >= 1e3 {
        format!("{:.2} ms", us / 1e3)
    } else {
        format!("{us:.1} us")
    }
}

/// Writes `latency.csv` of a run log.
pub fn write_latency_csv(log: &RunLog, path: &Path) -> Result<()> {
    let file = runlog::output::create_regular(path)
        .with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
    writeln!(w, "{}", CSV_COLUMNS.join(","))?;
    for (k, rec) in log.timings.iter().enumerate() {
        let recs = log.ticks.get(k).filter(|r| r.tick == rec.tick);
        for (i, a) in rec.agents.iter().enumerate() {
            let r = recs.and_then(|r| r.agents.get(i));
            let status = r.map_or(
                if a.is_some() {
                    ""
                } else {
                    AgentStatus::Missed.name()
                },
                |r| r.status.name(),
            );
            let players = r.map(|r| r.selected.len().to_string()).unwrap_or_default();
            let iters = r.map(|r| r.iterations.to_string()).unwrap_or_default();
            match a {
                Some(a) => writeln!(
                    w,
                    "{},{i},{status},{players},{iters},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    rec.tick,
                    a.phases.wait_tick_ns,
                    a.phases.wait_neighbours_ns,
                    a.phases.selection_ns,
                    a.phases.build_ns,
                    a.phases.solve_ns,
                    a.phases.solve_cpu_ns,
                    a.phases.publish_ns,
                    a.latency_ns,
                    a.phases.compute_cpu_ns,
                    a.phases.tick_cpu_ns,
                    a.phases.filter_ns,
                    agent_total_ns(a),
                    a.phases.received_at_ns.saturating_sub(rec.published_at_ns),
                    rec.round_trip_ns
                )?,
                None => writeln!(
                    w,
                    "{},{i},{status},{players},{iters},,,,,,,,,,,,,,{}",
                    rec.tick, rec.round_trip_ns
                )?,
            }
        }
    }
    w.flush()?;
    Ok(())
}

/// The files [`write_run_profile`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct ProfileFiles {
    /// `latency.csv`.
    pub csv: PathBuf,
    /// `profile.json`.
    pub json: PathBuf,
    /// The figures that could be drawn.
    pub figures: Vec<PathBuf>,
}

/// `--profile`: reads the finished run in `dir`, writes `latency.csv`, `profile.json` and the
/// figures, and returns the profile and the files. A figure that cannot be drawn is reported
/// as a warning, not an error.
pub fn write_run_profile(dir: &Path) -> Result<(Profile, ProfileFiles)> {
    let log = RunLog::read(dir).with_context(|| format!("reading the run in {}", dir.display()))?;
    ensure!(
        !log.timings.is_empty(),
        "{}: no timing records",
        dir.display()
    );
    let (profile, hists) = Profile::from_log(&log)?;
    let csv = dir.join(LATENCY_CSV);
    write_latency_csv(&log, &csv)?;
    let json = dir.join(PROFILE_JSON);
    runlog::output::write_regular(&json, serde_json::to_string_pretty(&profile)? + "\n")
        .with_context(|| format!("writing {}", json.display()))?;
    let mut files = Vec::new();
    let hist = dir.join(HIST_FIGURE);
    match figures::latency_histograms(&hists, &profile, &hist) {
        Ok(f) => files.extend(f),
        Err(e) => tracing::warn!(error = %format!("{e:#}"), "cannot draw {}", hist.display()),
    }
    let points: Vec<figures::SolvePoint> = profile
        .solve_by_players
        .iter()
        .map(|s| figures::SolvePoint {
            label: format!("{}", s.players),
            players: s.players as f64,
            solve: s.solve,
            solve_cpu: s.solve_cpu,
        })
        .collect();
    let svp = dir.join(SOLVE_VS_P_FIGURE);
    let title = format!(
        "{} ({} robots, {}): solve time vs players in the game",
        profile.scenario, profile.robots, profile.method
    );
    // Solve time versus p only says something for several values of p (a comm_radius lets
    // the number of players vary; `coordinator profile` runs several p).
    if points.len() >= 2 {
        match figures::solve_vs_players(&points, &title, &svp) {
            Ok(f) => files.extend(f),
            Err(e) => tracing::warn!(error = %format!("{e:#}"), "cannot draw {}", svp.display()),
        }
    }
    Ok((
        profile,
        ProfileFiles {
            csv,
            json,
            figures: files,
        },
    ))
}

/// `coordinator profile` options.
#[derive(Debug, Clone, clap::Parser)]
pub struct ProfileArgs {
    /// Scenario file (TOML), e.g. scenarios/grid3x3.toml.
    pub scenario: PathBuf,
    /// Values of p: a range `1..4` (inclusive), a list `1,2,4`, or one number.
    #[arg(long, default_value = "1..4")]
    pub players: PlayerList,
    /// Also run the full game (every other robot a player): the local/full ratio.
    #[arg(long)]
    pub full: bool,
    /// Player selection of the local games [default: the scenario's].
    #[arg(long)]
    pub method: Option<PlanMethod>,
    /// Seed of the goal permutation.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output directory [default: runs/profile-<scenario file stem>].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Options of every run.
    #[command(flatten)]
    pub run: RunFlags,
}

/// `coordinator bench-transport` options.
#[derive(Debug, Clone, clap::Parser)]
pub struct BenchTransportArgs {
    /// Robot counts, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "9,25,100")]
    pub robots: Vec<usize>,
    /// Ticks per run (the generated scenario's sim.max_ticks; --max-ticks overrides it).
    #[arg(long, default_value_t = 500)]
    pub ticks: u64,
    /// Transports to measure at every N, comma separated (shm, zenoh).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "shm")]
    pub transports: Vec<coordinator::transport::TransportKind>,
    /// Zenoh over plain TCP instead of mutual TLS (as `coordinator run --insecure`), to
    /// measure what TLS costs.
    #[arg(long)]
    pub insecure: bool,
    /// Output directory.
    #[arg(long, default_value = "runs/bench-transport")]
    pub out: PathBuf,
    /// Options of every run.
    #[command(flatten)]
    pub run: RunFlags,
}

/// `coordinator run --profile`: profiles the finished run in `dir` and prints the tables.
pub fn print_run_profile(dir: &Path) -> Result<()> {
    let (profile, files) = write_run_profile(dir)?;
    print!("{}", profile.table());
    println!("  latency.csv               {}", files.csv.display());
    for f in &files.figures {
        println!("  figure                    {}", f.display());
    }
    Ok(())
}

/// `coordinator profile`.
pub fn main_profile(args: &ProfileArgs) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| {
        let stem = args
            .scenario
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".into());
        PathBuf::from("runs").join(format!("profile-{stem}"))
    });
    let rows = players::profile_players(&players::PlayersOptions {
        scenario: args.scenario.clone(),
        players: args.players.0.clone(),
        full: args.full,
        method: args.method,
        seed: args.seed,
        out: out.clone(),
        run: args.run.clone(),
    })?;
    print!("{}", players::table(&rows));
    println!("  output                    {}", out.display());
    Ok(())
}

/// `coordinator bench-transport`.
pub fn main_bench_transport(args: &BenchTransportArgs) -> Result<()> {
    let rows = transport::bench(&transport::BenchOptions {
        robots: args.robots.clone(),
        ticks: args.ticks,
        transports: args.transports.clone(),
        insecure: args.insecure,
        out: args.out.clone(),
        run: args.run.clone(),
    })?;
    print!("{}", transport::table(&rows));
    println!("  output                    {}", args.out.display());
    Ok(())
}
