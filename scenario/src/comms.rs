//! The optional `[comms]` section: what an agent knows about the other robots.
//!
//! - `mode = "global"` (the default, and the paper's setting): every agent reads every
//!   robot's true state and last control from the coordinator's tick state each tick.
//! - `mode = "broadcast"`: an agent knows its own true state; of every other robot it knows
//!   only the last broadcast (state, last control, plan) it heard. A broadcast of robot `j`
//!   sent at tick `s` reaches robot `i` at tick `s + delay_ticks` when both robots were within
//!   `planning.comm_radius` of each other at tick `s` (unlimited when absent) and the seeded
//!   draw for `(seed, s, j, i)` does not drop it (probability `drop`). The draw is a pure
//!   function of those four numbers ([`planner::channel`]), so a run is reproducible whatever
//!   the process scheduling. The radius is deliberately the planning section's
//!   `comm_radius`, not a second field: it is the same communication range, emulated on the
//!   true states in global mode and a property of the channel in broadcast mode, so one
//!   scenario cannot claim two different ranges.
//!
//! The defaults live in [`CommsConfig::default`] (and the serde defaults that call it); an
//! absent section is the default and is not written back, so the resolved `scenario.toml` of
//! an existing scenario is unchanged.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::validate::invalid;
use crate::{Scenario, ScenarioError};

/// Longest broadcast delay, ticks (the agent keeps `delay_ticks + 1` tick states).
pub const MAX_DELAY_TICKS: u64 = 1000;

/// How an agent learns about the other robots.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CommsMode {
    /// Every agent reads every robot's true state (the paper's experiments).
    #[default]
    Global,
    /// Agents know other robots only from the broadcasts they heard.
    Broadcast,
}

impl CommsMode {
    /// The name in the scenario file.
    pub fn name(self) -> &'static str {
        match self {
            Self::Global => "global",
            Self::Broadcast => "broadcast",
        }
    }
}

/// `[comms]`. See the module documentation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommsConfig {
    /// `global` (default) or `broadcast`.
    pub mode: CommsMode,
    /// Broadcast delay in ticks: at tick `k` an agent hears what was broadcast at tick
    /// `k - delay_ticks`. Default `0`; at most [`MAX_DELAY_TICKS`]. Broadcast mode only.
    pub delay_ticks: u64,
    /// Probability that one broadcast to one receiver is lost, `0 <= drop <= 1`. Default `0`.
    /// Broadcast mode only.
    pub drop: f64,
    /// Dead reckoning: before selection and the game, move every entry heard `a > 0` ticks
    /// ago forward by `a` steps of the model under its last heard control (at most
    /// [`MAX_PREDICT_TICKS`] steps). Default `false` (entries are used as heard). Broadcast
    /// mode only.
    pub predict: bool,
}

/// Most steps of dead reckoning applied to one entry (`[comms] predict`): an entry older
/// than this is moved forward by this many steps only (a long-silent robot's last control
/// says little about where it is).
pub const MAX_PREDICT_TICKS: u64 = 20;

impl Default for CommsConfig {
    fn default() -> Self {
        Self {
            mode: CommsMode::Global,
            delay_ticks: 0,
            drop: 0.0,
            predict: false,
        }
    }
}

impl Scenario {
    /// The `[comms]` section (the defaults, global mode, when absent).
    pub fn comms_config(&self) -> CommsConfig {
        self.comms.clone().unwrap_or_default()
    }

    /// The broadcast channel of `[comms] mode = "broadcast"` (`None` in global mode): the one
    /// place its draws are parameterised, so the agents' channel model and the coordinator's
    /// count of it (`summary.json` `comms`) cannot disagree.
    pub fn broadcast_channel(&self) -> Option<crate::channel::Channel> {
        let c = self.comms_config();
        (c.mode == CommsMode::Broadcast).then_some(crate::channel::Channel {
            seed: self.seed,
            drop: c.drop,
            delay: c.delay_ticks,
        })
    }

    pub(crate) fn validate_comms(&self, file: &Path) -> Result<(), ScenarioError> {
        let Some(c) = &self.comms else {
            return Ok(());
        };
        if !(c.drop.is_finite() && (0.0..=1.0).contains(&c.drop)) {
            return Err(invalid(
                file,
                "comms.drop",
                format!("must be a probability between 0 and 1, got {}", c.drop),
            ));
        }
        if c.delay_ticks > MAX_DELAY_TICKS {
            return Err(invalid(
                file,
                "comms.delay_ticks",
                format!("must be at most {MAX_DELAY_TICKS}, got {}", c.delay_ticks),
            ));
        }
        if c.mode == CommsMode::Global {
            // A global-mode agent reads the true states: a drop rate or delay there would be
            // silently ignored, which is never what the author of the file meant.
            if c.drop != 0.0 {
                return Err(invalid(
                    file,
                    "comms.drop",
                    format!(
                        "{} has no effect with mode = \"global\" (use mode = \"broadcast\")",
                        c.drop
                    ),
                ));
            }
            if c.predict {
                return Err(invalid(
                    file,
                    "comms.predict",
                    "has no effect with mode = \"global\" (use mode = \"broadcast\")",
                ));
            }
            if c.delay_ticks != 0 {
                return Err(invalid(
                    file,
                    "comms.delay_ticks",
                    format!(
                        "{} has no effect with mode = \"global\" (use mode = \"broadcast\")",
                        c.delay_ticks
                    ),
                ));
            }
        }
        Ok(())
    }
}
