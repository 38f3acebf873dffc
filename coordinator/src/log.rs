//! The run log codec: the one place that writes and reads `log.bin` and `timings.bin`.
//!
//! Both files are an 8-byte magic followed by frames; a frame is a little-endian `u32` length
//! and that many bytes of bincode 2 (serde, standard configuration). Every frame is flushed
//! when written, so after a crash the files are readable up to the last complete tick
//! ([`RunLog::truncated`] tells whether an incomplete frame was found at the end).
//!
//! - `log.bin` is **deterministic**: a [`LogHeader`] (format and protocol version, the
//!   resolved scenario), one [`TickRecord`] per tick (true states at the start of the tick,
//!   the applied controls, every agent's status, iterations, residual, selected players and
//!   scores), and an [`EndRecord`] (final states, goals reached, why the run ended). Two
//!   lockstep runs with the same seed produce byte-identical `log.bin` files.
//! - `timings.bin` holds everything that depends on wall-clock time: a [`TimingHeader`] and one
//!   [`TimingRecord`] per tick (the coordinator's tick round trip and every agent's latency and
//!   phase timings).
//!
//! The trajectory of robot `j` is `ticks[k].states[j*n..(j+1)*n]` for `k = 0..ticks.len()`,
//! followed by `end.final_states`.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

use scenario::Scenario;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// File name of the deterministic log inside a run directory.
pub const LOG_FILE: &str = "log.bin";
/// File name of the timing log inside a run directory.
pub const TIMINGS_FILE: &str = "timings.bin";
/// Magic bytes of `log.bin`.
pub const LOG_MAGIC: [u8; 8] = *b"LGAMELOG";
/// Magic bytes of `timings.bin`.
pub const TIMINGS_MAGIC: [u8; 8] = *b"LGAMETIM";
/// Version of the log format (bump on any change of the records below).
pub const FORMAT_VERSION: u32 = 2;
/// Largest frame accepted by the reader (guards against reading garbage as a length).
const MAX_FRAME: u32 = 256 << 20;

/// Errors of reading or writing a run log.
#[derive(Debug, Error)]
pub enum LogError {
    /// File-system error.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not a log of this format.
    #[error("{}: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A record could not be encoded.
    #[error("encoding a log record: {0}")]
    Encode(#[from] bincode::error::EncodeError),
}

/// First frame of `log.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogHeader {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// The wire protocol version of the run.
    pub protocol_version: u32,
    /// The resolved scenario (explicit starts and goals, overrides applied) as TOML text
    /// (text, because bincode cannot encode every serde feature a scenario may use); see
    /// [`LogHeader::scenario`].
    pub scenario_toml: String,
    /// Number of robots `N`.
    pub n_robots: usize,
    /// State dimension `n`.
    pub state_dim: usize,
    /// Control dimension `m`.
    pub control_dim: usize,
    /// Position dimension.
    pub pos_dim: usize,
    /// Tick length, seconds.
    pub dt: f64,
}

impl LogHeader {
    /// The resolved scenario.
    pub fn scenario(&self) -> Result<Scenario, scenario::ScenarioError> {
        Scenario::parse(&self.scenario_toml, Path::new("<log header>"))
    }
}

/// How an agent's control for a tick was obtained (or that it was missing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentStatus {
    /// The local game converged.
    Converged,
    /// Iteration cap; the finite best point was applied.
    MaxIterations,
    /// Time budget; the finite best point was applied.
    OutOfTime,
    /// Line search stalled; the finite best point was applied.
    LineSearchStalled,
    /// The agent's solver failed; it sent its fallback control.
    Fallback,
    /// Method `none` (PD law, no game).
    NoGame,
    /// No control arrived before the deadline: the coordinator applied the fallback control.
    Missed,
    /// The agent rejected its solve (error, non-finite, or not converged and worse than the
    /// warm start) and applied its previous plan shifted by one step.
    ShiftedPlan,
    /// The robot's agent process is gone (it died earlier): the coordinator applied the
    /// fallback control (brake / hover) and keeps publishing the robot's true state.
    Dead,
    /// The agent's solve ended on an uncertified stationary point (a saddle, see
    /// `planner::SolveStatus::Saddle`); judged like a non-converged solve and applied.
    Saddle,
}

impl AgentStatus {
    /// Snake-case name (as in `summary.json`).
    pub fn name(self) -> &'static str {
        match self {
            AgentStatus::Converged => "converged",
            AgentStatus::MaxIterations => "max_iterations",
            AgentStatus::OutOfTime => "out_of_time",
            AgentStatus::LineSearchStalled => "line_search_stalled",
            AgentStatus::Fallback => "fallback",
            AgentStatus::NoGame => "no_game",
            AgentStatus::Missed => "missed",
            AgentStatus::ShiftedPlan => "shifted_plan",
            AgentStatus::Dead => "dead",
            AgentStatus::Saddle => "saddle",
        }
    }

    /// From the wire status.
    pub fn from_wire(s: messages::ControlStatus) -> Self {
        use messages::ControlStatus as C;
        match s {
            C::Converged => Self::Converged,
            C::MaxIterations => Self::MaxIterations,
            C::OutOfTime => Self::OutOfTime,
            C::LineSearchStalled => Self::LineSearchStalled,
            C::Fallback => Self::Fallback,
            C::NoGame => Self::NoGame,
            C::ShiftedPlan => Self::ShiftedPlan,
            C::Saddle => Self::Saddle,
        }
    }
}

/// One agent's part of a [`TickRecord`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentRecord {
    /// Status of the control that was applied.
    pub status: AgentStatus,
    /// Newton iterations.
    pub iterations: u32,
    /// Residual of the first-order conditions at the returned point.
    pub residual: f64,
    /// Selected players, most significant first.
    pub selected: Vec<u32>,
    /// Their selection scores.
    pub scores: Vec<f64>,
    /// Robots within the communication radius.
    pub candidates: u32,
    /// Selected players warm-started from their broadcast plan.
    pub warm_started: u32,
}

/// One tick of `log.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TickRecord {
    /// Tick number `k`.
    pub tick: u64,
    /// True states at the start of the tick, `N * n`, robot-major.
    pub states: Vec<f64>,
    /// Controls applied over the tick, `N * m`.
    pub controls: Vec<f64>,
    /// One entry per robot.
    pub agents: Vec<AgentRecord>,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Every robot was at its goal.
    AllReached,
    /// The tick limit was reached.
    MaxTicks,
    /// SIGINT/SIGTERM.
    Interrupted,
}

/// Last frame of `log.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EndRecord {
    /// Number of ticks run.
    pub ticks: u64,
    /// True states after the last tick, `N * n`.
    pub final_states: Vec<f64>,
    /// Whether each robot is at its goal at the end.
    pub reached: Vec<bool>,
    /// First tick at which each robot was at its goal.
    pub first_reached: Vec<Option<u64>>,
    /// Why the run ended.
    pub reason: EndReason,
}

/// A frame of `log.bin` after the header.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum LogRecord {
    /// A tick.
    Tick(TickRecord),
    /// The end of the run.
    End(EndRecord),
}

/// First frame of `timings.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingHeader {
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Number of robots.
    pub n_robots: usize,
    /// The run id (differs between runs).
    pub run_id: String,
}

/// One agent's timings of a tick (nanoseconds), from its [`messages::ControlMsg`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct AgentTiming {
    /// From reading the tick state to the control being ready.
    pub latency_ns: u64,
    /// Idle before the tick state arrived.
    pub wait_tick_ns: u64,
    /// Collecting the neighbours' broadcasts.
    pub wait_neighbours_ns: u64,
    /// Player selection.
    pub selection_ns: u64,
    /// Building the game.
    pub build_ns: u64,
    /// Solving.
    pub solve_ns: u64,
    /// Publishing the broadcast.
    pub publish_ns: u64,
    /// Thread CPU time of the solve (excludes preemption).
    pub solve_cpu_ns: u64,
    /// Thread CPU time from reading the tick state to the control being ready.
    pub compute_cpu_ns: u64,
    /// `CLOCK_MONOTONIC` when the agent had read the tick state.
    pub received_at_ns: u64,
    /// `CLOCK_MONOTONIC` right before the agent sent its control.
    pub sent_at_ns: u64,
}

impl From<&messages::ControlMsg> for AgentTiming {
    fn from(c: &messages::ControlMsg) -> Self {
        Self {
            latency_ns: c.latency_ns,
            wait_tick_ns: c.timings.wait_tick_ns,
            wait_neighbours_ns: c.timings.wait_neighbours_ns,
            selection_ns: c.timings.selection_ns,
            build_ns: c.timings.build_ns,
            solve_ns: c.timings.solve_ns,
            publish_ns: c.timings.publish_ns,
            solve_cpu_ns: c.timings.solve_cpu_ns,
            compute_cpu_ns: c.timings.compute_cpu_ns,
            received_at_ns: c.timings.received_at_ns,
            sent_at_ns: c.timings.sent_at_ns,
        }
    }
}

/// One tick of `timings.bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingRecord {
    /// Tick number.
    pub tick: u64,
    /// Coordinator: from publishing the tick state until all controls were in (or the deadline).
    pub round_trip_ns: u64,
    /// Coordinator: `CLOCK_MONOTONIC` right before publishing the tick state (compare with
    /// [`AgentTiming::received_at_ns`]).
    pub published_at_ns: u64,
    /// Realtime mode: how late the tick was published after its wall-clock boundary
    /// `t0 + k dt` (0 in lockstep).
    pub start_lag_ns: u64,
    /// Per robot; `None` when its control was missed.
    pub agents: Vec<Option<AgentTiming>>,
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

struct FrameWriter {
    path: PathBuf,
    w: BufWriter<File>,
}

impl FrameWriter {
    fn create(path: PathBuf, magic: &[u8; 8]) -> Result<Self, LogError> {
        let io = |source| LogError::Io {
            path: path.clone(),
            source,
        };
        let file = File::create(&path).map_err(io)?;
        let mut w = BufWriter::new(file);
        w.write_all(magic).map_err(io)?;
        Ok(Self { path, w })
    }

    fn frame<T: Serialize>(&mut self, value: &T) -> Result<(), LogError> {
        let bytes = bincode::serde::encode_to_vec(value, config())?;
        let len = u32::try_from(bytes.len())
            .ok()
            .filter(|&l| l <= MAX_FRAME)
            .ok_or_else(|| LogError::Format {
                path: self.path.clone(),
                reason: "record too large".into(),
            })?;
        let io = |source| LogError::Io {
            path: self.path.clone(),
            source,
        };
        self.w.write_all(&len.to_le_bytes()).map_err(io)?;
        self.w.write_all(&bytes).map_err(io)?;
        self.w.flush().map_err(io)
    }
}

/// Writes `log.bin` and `timings.bin` of one run, record by record, flushing each.
pub struct LogWriter {
    log: FrameWriter,
    timings: FrameWriter,
}

impl std::fmt::Debug for LogWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogWriter")
            .field("log", &self.log.path)
            .finish_non_exhaustive()
    }
}

impl LogWriter {
    /// Creates (truncates) both files in `dir` and writes the headers.
    pub fn create(dir: &Path, header: &LogHeader, timing: &TimingHeader) -> Result<Self, LogError> {
        let mut log = FrameWriter::create(dir.join(LOG_FILE), &LOG_MAGIC)?;
        log.frame(header)?;
        let mut timings = FrameWriter::create(dir.join(TIMINGS_FILE), &TIMINGS_MAGIC)?;
        timings.frame(timing)?;
        Ok(Self { log, timings })
    }

    /// Appends one tick to both files.
    pub fn tick(&mut self, tick: &TickRecord, timing: &TimingRecord) -> Result<(), LogError> {
        self.log.frame(&LogRecord::Tick(tick.clone()))?;
        self.timings.frame(timing)
    }

    /// Appends the end record.
    pub fn end(&mut self, end: &EndRecord) -> Result<(), LogError> {
        self.log.frame(&LogRecord::End(end.clone()))
    }
}

/// Reads frames after checking the magic; returns them and whether the file ended inside a
/// frame.
fn read_frames(path: &Path, magic: &[u8; 8]) -> Result<(Vec<Vec<u8>>, bool), LogError> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    if bytes.len() < 8 || &bytes[..8] != magic {
        return Err(LogError::Format {
            path: path.to_path_buf(),
            reason: "not a localgames log (bad magic)".into(),
        });
    }
    let mut frames = Vec::new();
    let mut rest = &bytes[8..];
    while !rest.is_empty() {
        if rest.len() < 4 {
            return Ok((frames, true));
        }
        let len = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]);
        if len > MAX_FRAME {
            return Err(LogError::Format {
                path: path.to_path_buf(),
                reason: format!("frame length {len} too large"),
            });
        }
        let len = len as usize;
        if rest.len() < 4 + len {
            return Ok((frames, true));
        }
        frames.push(rest[4..4 + len].to_vec());
        rest = &rest[4 + len..];
    }
    Ok((frames, false))
}

fn decode<T: DeserializeOwned>(path: &Path, bytes: &[u8], what: &str) -> Result<T, LogError> {
    bincode::serde::decode_from_slice(bytes, config())
        .map(|(v, _)| v)
        .map_err(|e| LogError::Format {
            path: path.to_path_buf(),
            reason: format!("bad {what}: {e}"),
        })
}

/// A run log read back from a run directory.
#[derive(Debug, Clone, PartialEq)]
pub struct RunLog {
    /// Header of `log.bin`.
    pub header: LogHeader,
    /// Tick records in order.
    pub ticks: Vec<TickRecord>,
    /// The end record (absent after a crash).
    pub end: Option<EndRecord>,
    /// Header of `timings.bin` (absent if the file is missing).
    pub timing_header: Option<TimingHeader>,
    /// Timing records in order.
    pub timings: Vec<TimingRecord>,
    /// Whether either file ended inside a frame (the run was killed while writing).
    pub truncated: bool,
}

impl RunLog {
    /// Reads `log.bin` (required) and `timings.bin` (optional) from `dir`.
    pub fn read(dir: &Path) -> Result<Self, LogError> {
        let path = dir.join(LOG_FILE);
        let (frames, mut truncated) = read_frames(&path, &LOG_MAGIC)?;
        let mut frames = frames.into_iter();
        let first = frames.next().ok_or_else(|| LogError::Format {
            path: path.clone(),
            reason: "no header".into(),
        })?;
        let header: LogHeader = decode(&path, &first, "header")?;
        if header.format_version != FORMAT_VERSION {
            return Err(LogError::Format {
                path,
                reason: format!(
                    "format version {} (this build reads {FORMAT_VERSION})",
                    header.format_version
                ),
            });
        }
        let mut ticks = Vec::new();
        let mut end = None;
        for f in frames {
            match decode::<LogRecord>(&path, &f, "record")? {
                LogRecord::Tick(t) => ticks.push(t),
                LogRecord::End(e) => end = Some(e),
            }
        }
        let tpath = dir.join(TIMINGS_FILE);
        let (timing_header, timings) = if tpath.exists() {
            let (frames, t) = read_frames(&tpath, &TIMINGS_MAGIC)?;
            truncated |= t;
            let mut frames = frames.into_iter();
            match frames.next() {
                Some(h) => {
                    let h: TimingHeader = decode(&tpath, &h, "timing header")?;
                    let recs = frames
                        .map(|f| decode(&tpath, &f, "timing record"))
                        .collect::<Result<Vec<TimingRecord>, _>>()?;
                    (Some(h), recs)
                }
                None => (None, Vec::new()),
            }
        } else {
            (None, Vec::new())
        };
        Ok(Self {
            header,
            ticks,
            end,
            timing_header,
            timings,
            truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Result<LogHeader, Box<dyn std::error::Error>> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/grid3x3.toml");
        let s = Scenario::load(&path)?.resolve();
        Ok(LogHeader {
            format_version: FORMAT_VERSION,
            protocol_version: messages::PROTOCOL_VERSION,
            n_robots: s.n_robots(),
            state_dim: 4,
            control_dim: 2,
            pos_dim: 2,
            dt: s.dynamics.dt,
            scenario_toml: s.to_toml()?,
        })
    }

    fn tick(k: u64) -> (TickRecord, TimingRecord) {
        let agent = AgentRecord {
            status: AgentStatus::Converged,
            iterations: 3,
            residual: 1e-7,
            selected: vec![1, 2],
            scores: vec![0.5, 0.7],
            candidates: 8,
            warm_started: 2,
        };
        (
            TickRecord {
                tick: k,
                states: vec![k as f64; 36],
                controls: vec![0.5; 18],
                agents: vec![agent; 9],
            },
            TimingRecord {
                tick: k,
                round_trip_ns: 10,
                published_at_ns: 0,
                start_lag_ns: 0,
                agents: vec![Some(AgentTiming::default()); 9],
            },
        )
    }

    #[test]
    fn round_trip_and_truncation() -> Result<(), Box<dyn std::error::Error>> {
        let dir = std::env::temp_dir().join(format!("lg-logtest-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let h = header()?;
        let th = TimingHeader {
            format_version: FORMAT_VERSION,
            n_robots: 9,
            run_id: "x".into(),
        };
        let mut w = LogWriter::create(&dir, &h, &th)?;
        for k in 0..3 {
            let (t, tt) = tick(k);
            w.tick(&t, &tt)?;
        }
        let end = EndRecord {
            ticks: 3,
            final_states: vec![1.0; 36],
            reached: vec![true; 9],
            first_reached: vec![Some(2); 9],
            reason: EndReason::AllReached,
        };
        w.end(&end)?;
        drop(w);
        let log = RunLog::read(&dir)?;
        assert_eq!(log.header, h);
        assert_eq!(log.header.scenario()?, header()?.scenario()?);
        assert_eq!(log.ticks.len(), 3);
        assert_eq!(log.ticks[2], tick(2).0);
        assert_eq!(log.end, Some(end));
        assert_eq!(log.timings.len(), 3);
        assert!(!log.truncated);

        // Cut the log in the middle of the last frame: the complete ticks stay readable.
        let path = dir.join(LOG_FILE);
        let bytes = std::fs::read(&path)?;
        std::fs::write(&path, &bytes[..bytes.len() - 5])?;
        let log = RunLog::read(&dir)?;
        assert!(log.truncated);
        assert_eq!(log.ticks.len(), 3);
        assert_eq!(log.end, None);

        std::fs::write(&path, b"garbage!")?;
        assert!(RunLog::read(&dir).is_err());
        std::fs::remove_dir_all(&dir)?;
        Ok(())
    }
}
