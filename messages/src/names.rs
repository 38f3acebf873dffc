//! Where a run's messages go: the service names (iceoryx2), keys (Zenoh) and the
//! shared-memory file prefix of a run, all built from the [`RunId`] and the protocol version.

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, SemanticString, ServiceName};

use crate::{MessagesError, PROTOCOL_VERSION, RunId};

/// The topics of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// Coordinator → agents: [`TickState`](crate::TickState) (publish-subscribe) and its wake-up event.
    Tick,
    /// Agents → coordinator: [`ControlMsg`](crate::ControlMsg) (publish-subscribe) and its wake-up event.
    Control,
    /// Coordinator → agents: the accepted plans, a blackboard of [`PlanEntry`](crate::PlanEntry) keyed by
    /// [`plan_key`](crate::plan_key).
    Plans,
}

impl Topic {
    /// The last component of the service name.
    pub fn as_str(self) -> &'static str {
        match self {
            Topic::Tick => "tick",
            Topic::Control => "control",
            Topic::Plans => "plans",
        }
    }
}

/// The service-name string of `topic` in run `run`: `localgames/v<PROTOCOL_VERSION>/<run>/<topic>`.
pub fn service_name_string(run: &RunId, topic: Topic) -> String {
    format!(
        "localgames/v{PROTOCOL_VERSION}/{}/{}",
        run.as_str(),
        topic.as_str()
    )
}

/// The iceoryx2 service name of `topic` in run `run` (see [`service_name_string`]). This is
/// the only function that builds service names.
pub fn service_name(run: &RunId, topic: Topic) -> Result<ServiceName, MessagesError> {
    let name = service_name_string(run, topic);
    ServiceName::new(&name).map_err(|e| MessagesError::InvalidName {
        name,
        reason: format!("{e:?}"),
    })
}

/// The Zenoh key of a topic's messages about robot `robot` (`.../control/3`,
/// `.../plans/3`), or, for `None`, the topic's key (`.../tick`; with `/*` appended, the
/// wildcard of every robot's key). Built from [`service_name_string`], so both transports
/// name a run's traffic the same way.
pub fn zenoh_key(run: &RunId, topic: Topic, robot: Option<u32>) -> String {
    let base = service_name_string(run, topic);
    match robot {
        Some(r) => format!("{base}/{r}"),
        None => base,
    }
}

/// The Zenoh liveliness token of robot `robot`'s agent (`Some`) or of the coordinator
/// (`None`): `localgames/v7/<run-id>/alive/agent/3`, `.../alive/coordinator`.
pub fn zenoh_alive_key(run: &RunId, robot: Option<u32>) -> String {
    let base = format!("localgames/v{PROTOCOL_VERSION}/{}/alive", run.as_str());
    match robot {
        Some(r) => format!("{base}/agent/{r}"),
        None => format!("{base}/coordinator"),
    }
}

/// The iceoryx2 file prefix of run `run`: `lg_<run>_`. Every shared-memory segment of the run
/// is `/dev/shm/<prefix>...`, every other file under the iceoryx2 root path starts with it.
pub fn iceoryx_prefix(run: &RunId) -> String {
    format!("lg_{}_", run.as_str())
}

/// The iceoryx2 configuration of run `run`: [`Config::default`] (no configuration files are
/// read) with the per-run file prefix [`iceoryx_prefix`].
pub fn iceoryx_config(run: &RunId) -> Result<Config, MessagesError> {
    let prefix = iceoryx_prefix(run);
    let mut cfg = Config::default();
    cfg.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| MessagesError::InvalidName {
            name: prefix.clone(),
            reason: format!("{e:?}"),
        })?;
    Ok(cfg)
}
