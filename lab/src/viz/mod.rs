//! Runs in Foxglove, with the official `foxglove` SDK: [`scene`] turns a tick of a run log
//! into messages (`foxglove.SceneUpdate`, `foxglove.FrameTransforms`, `foxglove.Log` and a
//! plottable status per robot; a scenario's obstacles through [`obstacles`]), [`channels`] names their topics, [`mcap`] writes them to an
//! MCAP file (`coordinator export --format mcap`) and [`live`] serves them over Foxglove's
//! WebSocket protocol while a run goes (`coordinator run --live`) or from a recorded run
//! (`coordinator replay`). The export and the live view send the same messages.

pub mod channels;
pub mod live;
pub mod mcap;
pub mod obstacles;
pub mod scene;

pub use channels::{Channels, LOG_TOPIC, SCENE_TOPIC, TF_TOPIC, status_topic};
pub use scene::{Frame, RobotStatus, SceneBuilder};
