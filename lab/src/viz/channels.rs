//! The Foxglove channels of a run, bound to one [`foxglove::Context`] (whose sinks are an
//! MCAP file, a WebSocket server, or both): the topic names are defined here only.

use std::sync::Arc;

use foxglove::messages::{FrameTransforms, Log, SceneUpdate};
use foxglove::{Channel, Context};

use super::scene::{Frame, RobotStatus};

/// Topic of the scene (`foxglove.SceneUpdate`).
pub const SCENE_TOPIC: &str = "/scene";
/// Topic of the robots' frames (`foxglove.FrameTransforms`).
pub const TF_TOPIC: &str = "/tf";
/// Topic of the status log (`foxglove.Log`).
pub const LOG_TOPIC: &str = "/log";

/// Topic of robot `i`'s [`RobotStatus`].
pub fn status_topic(i: usize) -> String {
    format!("/robot{i}/status")
}

/// The channels of a run (the status channels are made as robots appear: a sweep's runs may
/// have different robot counts).
pub struct Channels {
    ctx: Arc<Context>,
    scene: Channel<SceneUpdate>,
    tf: Channel<FrameTransforms>,
    log: Channel<Log>,
    status: Vec<Channel<RobotStatus>>,
}

impl Channels {
    /// The fixed channels on `ctx` and the status channels of `robots` robots.
    pub fn new(ctx: &Arc<Context>, robots: usize) -> Self {
        let mut c = Self {
            ctx: ctx.clone(),
            scene: ctx.channel_builder(SCENE_TOPIC).build(),
            tf: ctx.channel_builder(TF_TOPIC).build(),
            log: ctx.channel_builder(LOG_TOPIC).build(),
            status: Vec::new(),
        };
        c.ensure_robots(robots);
        c
    }

    /// Makes sure robots `0..robots` have a status channel.
    pub fn ensure_robots(&mut self, robots: usize) {
        for i in self.status.len()..robots {
            let ch = self.ctx.channel_builder(status_topic(i)).build();
            self.status.push(ch);
        }
    }

    /// Logs every message of `frame` at its time.
    pub fn log(&self, frame: &Frame) {
        let t = frame.time_ns;
        self.tf.log_with_time(&frame.transforms, t);
        self.scene.log_with_time(&frame.scene, t);
        for s in &frame.status {
            if let Some(ch) = self.status.get(s.robot as usize) {
                ch.log_with_time(s, t);
            }
        }
        for l in &frame.logs {
            self.log.log_with_time(l, t);
        }
    }

    /// Logs a scene update (a clearing one between a sweep's runs) and a log line.
    pub fn log_start(&self, scene: &SceneUpdate, line: &Log, time_ns: u64) {
        self.scene.log_with_time(scene, time_ns);
        self.log.log_with_time(line, time_ns);
    }
}
