//! The faults of a run as `summary.json` records them. Detection and fault injection are the
//! coordinator's (`coordinator::faults`).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// At most this many fault records are kept in `summary.json` (the counts are exact).
pub const MAX_FAULT_RECORDS: usize = 1000;

/// Kinds of faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The agent process exited during the run (crashed, was killed, or `--kill-agent`).
    AgentExited,
    /// The agent's control of a tick did not arrive before the tick deadline.
    DeadlineMissed,
    /// The agent rejected its solve and applied its shifted previous plan or the brake/hover
    /// control.
    SolverFallback,
}

impl FaultKind {
    /// Snake-case name (as in `summary.json`).
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::AgentExited => "agent_exited",
            FaultKind::DeadlineMissed => "deadline_missed",
            FaultKind::SolverFallback => "solver_fallback",
        }
    }
}

impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One fault of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    /// What happened.
    pub kind: FaultKind,
    /// The robot.
    pub robot: u32,
    /// The tick during which the coordinator noticed it.
    pub tick: u64,
    /// Details (exit status, status of the fallback, ...).
    pub detail: String,
    /// Time from the fault to the coordinator noticing it, milliseconds, when the fault time
    /// is known: an injected kill (`--kill-agent`), or a missed deadline (from publishing the
    /// tick to the deadline).
    pub detection_ms: Option<f64>,
    /// Wall-clock time (Unix epoch, ms) when the coordinator noticed the fault: lets a test
    /// that killed an agent itself measure the detection latency.
    pub detected_unix_ms: u64,
}

/// The faults of a run: exact counts per kind, the first [`MAX_FAULT_RECORDS`] records.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FaultLog {
    /// The records kept.
    pub records: Vec<FaultRecord>,
    /// Count per kind.
    pub counts: BTreeMap<FaultKind, u64>,
}

impl FaultLog {
    /// Records a fault noticed now.
    pub fn push(
        &mut self,
        kind: FaultKind,
        robot: u32,
        tick: u64,
        detail: String,
        detection_ms: Option<f64>,
    ) {
        *self.counts.entry(kind).or_insert(0) += 1;
        if self.records.len() < MAX_FAULT_RECORDS {
            self.records.push(FaultRecord {
                kind,
                robot,
                tick,
                detail,
                detection_ms,
                detected_unix_ms: unix_ms(),
            });
        }
    }
}

/// Milliseconds since the Unix epoch, now.
pub fn unix_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_millis()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}
