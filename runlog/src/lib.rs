//! # runlog — what a localgames run leaves behind, and how to read it
//!
//! The one definition of every file of a run directory that more than one program reads or
//! writes: the coordinator writes them, the analysis (`lab`) and the tests read them.
//!
//! - `log.bin` is **deterministic**: a [`LogHeader`] (format and protocol version, the
//!   resolved scenario), one [`TickRecord`] per tick (true states at the start of the tick,
//!   the applied controls, every agent's [`AgentStatus`], iterations, residual, selected
//!   players and scores), and an [`EndRecord`] (final states, goals reached, why the run
//!   ended). Two lockstep runs with the same seed produce byte-identical `log.bin` files.
//! - `timings.bin` holds everything that depends on wall-clock time: a [`TimingHeader`] and
//!   one [`TimingRecord`] per tick (the coordinator's tick round trip and every agent's
//!   latency and phase timings).
//! - `summary.json`: the [`Summary`] (safety metrics, statuses, latencies, [faults]).
//! - Every file name of a run directory, and which files `run --force` replaces, is in
//!   [`files`]; every writer creates them through [`output`], which follows no link and
//!   replaces nothing but a regular file.
//!
//! Both binary files are framed bincode ([`codec`]); every frame is flushed when written, so
//! after a crash they are readable up to the last complete tick ([`RunLog::truncated`]).
//! The trajectory of robot `j` is `ticks[k].states[j*n..(j+1)*n]` for `k = 0..ticks.len()`,
//! followed by `end.final_states`.
//!
//! What counts as a **fallback** is defined once, in [`status`].

pub mod codec;
pub mod faults;
pub mod files;
pub mod output;
pub mod records;
pub mod stats;
pub mod status;
pub mod summary;

pub use codec::{LogError, LogWriter, RunLog};
pub use faults::{FaultKind, FaultLog, FaultRecord};
pub use records::{
    AFTER_END, AgentRecord, AgentTiming, EndReason, EndRecord, FilterRecord, LogHeader, LogRecord,
    TickRecord, TimingHeader, TimingRecord, TrajectoryRow,
};
pub use stats::{LatencyStats, Quantiles, Samples};
pub use status::{AgentStatus, ControlSource, FallbackCause};
pub use summary::{
    AgentSummary, CommsSummary, ContinuousSummary, FilterSummary, MAX_CONTROL_MAGNITUDE,
    ObstacleSummary, RealtimeSummary, RejectCounts, RejectKind, Rejections, StatusCounts,
    StuckSummary, Summary,
};

pub use files::{LOG_FILE, SUMMARY_FILE, TIMINGS_FILE};
/// Version of the log format (bump on any change of the records; the order of
/// [`AgentStatus`]'s variants is part of it).
pub const FORMAT_VERSION: u32 = 7;
