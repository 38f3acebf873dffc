//! A Foxglove WebSocket client (subprotocol `foxglove.sdk.v1`, blocking tungstenite) for
//! the live-view tests and `examples/live_client.rs`: it records `serverInfo` and the
//! advertised channels, subscribes, and reads binary message frames (opcode 1: subscription
//! id u32, log time u64, payload; little-endian).

use std::collections::BTreeMap;
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail, ensure};
use serde_json::{Value, json};
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The address the server printed on stderr (`ws://HOST:PORT`).
pub fn wait_for_address(stderr: &Path, timeout: Duration) -> Result<String> {
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(stderr).unwrap_or_default();
        if let Some(i) = text.find("ws://") {
            let rest = &text[i + 5..];
            let end = rest.find(|c: char| c.is_whitespace()).unwrap_or(rest.len());
            return Ok(rest[..end].to_owned());
        }
        ensure!(
            start.elapsed() < timeout,
            "no ws:// address on stderr:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A Foxglove WebSocket client: the server's info, its channels by topic.
pub struct Client {
    /// The connection.
    pub ws: WebSocket<MaybeTlsStream<TcpStream>>,
    /// The `serverInfo` message, once received.
    pub server_info: Option<Value>,
    /// The advertised channels: topic -> channel id.
    pub channels: BTreeMap<String, u64>,
}

impl Client {
    /// Connects to `ws://ADDR` with the subprotocol `foxglove.sdk.v1`.
    pub fn connect(addr: &str) -> Result<Self> {
        let mut req = format!("ws://{addr}").into_client_request()?;
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
        let (ws, resp) = tungstenite::connect(req).context("connecting")?;
        let proto = resp.headers().get("Sec-WebSocket-Protocol");
        ensure!(
            proto.and_then(|p| p.to_str().ok()) == Some("foxglove.sdk.v1"),
            "subprotocol {proto:?}"
        );
        if let MaybeTlsStream::Plain(s) = ws.get_ref() {
            s.set_read_timeout(Some(Duration::from_secs(10)))?;
        }
        Ok(Self {
            ws,
            server_info: None,
            channels: BTreeMap::new(),
        })
    }

    /// The next binary frame's (subscription, time, payload); text frames on the way are
    /// `serverInfo` and `advertise` (recorded) or other operations (ignored).
    pub fn next_binary(&mut self) -> Result<(u32, u64, Vec<u8>)> {
        loop {
            match self.ws.read().context("reading a frame")? {
                Message::Text(t) => self.text(&t)?,
                Message::Binary(b) => {
                    ensure!(b.len() >= 13 && b[0] == 1, "not a message frame: {b:?}");
                    let sub = u32::from_le_bytes(b[1..5].try_into()?);
                    let t = u64::from_le_bytes(b[5..13].try_into()?);
                    return Ok((sub, t, b[13..].to_vec()));
                }
                Message::Close(c) => bail!("the server closed the connection: {c:?}"),
                _ => {}
            }
        }
    }

    fn text(&mut self, t: &str) -> Result<()> {
        let v: Value = serde_json::from_str(t)?;
        match v["op"].as_str() {
            Some("serverInfo") => self.server_info = Some(v),
            Some("advertise") => {
                for ch in v["channels"].as_array().context("channels")? {
                    let topic = ch["topic"].as_str().context("topic")?;
                    let id = ch["id"].as_u64().context("id")?;
                    self.channels.insert(topic.to_owned(), id);
                }
            }
            _ => {}
        }
        Ok(())
    }

    /// Reads text frames until `topic` is advertised.
    pub fn wait_for_channel(&mut self, topic: &str) -> Result<u64> {
        while !self.channels.contains_key(topic) {
            match self.ws.read().context("waiting for the advertisement")? {
                Message::Text(t) => self.text(&t)?,
                Message::Close(c) => bail!("closed before advertising {topic}: {c:?}"),
                _ => {}
            }
        }
        ensure!(self.server_info.is_some(), "no serverInfo before advertise");
        Ok(self.channels[topic])
    }

    /// Subscribes `channel` as subscription `sub`.
    pub fn subscribe(&mut self, sub: u32, channel: u64) -> Result<()> {
        let msg = json!({"op": "subscribe", "subscriptions": [{"id": sub, "channelId": channel}]});
        self.ws.send(Message::Text(msg.to_string().into()))?;
        Ok(())
    }
}

/// Connects, retrying while the server is not up yet.
pub fn connect_retrying(addr: &str, timeout: Duration) -> Result<Client> {
    let start = Instant::now();
    loop {
        match Client::connect(addr) {
            Ok(c) => return Ok(c),
            Err(e) if start.elapsed() < timeout => {
                let _ = e;
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => return Err(e),
        }
    }
}

/// Frames and payload bytes a client received.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Received {
    /// Binary message frames.
    pub frames: u64,
    /// Their payload bytes.
    pub bytes: u64,
}

impl Client {
    /// Subscribes every channel advertised (now and later) and counts the message frames
    /// until the server closes the connection or nothing arrives for the read timeout.
    pub fn receive_everything(&mut self) -> Result<Received> {
        let mut subscribed = BTreeMap::new();
        let mut got = Received::default();
        loop {
            for (topic, &id) in &self.channels {
                if !subscribed.contains_key(topic) {
                    let sub = subscribed.len() as u32 + 1;
                    subscribed.insert(topic.clone(), sub);
                    let msg =
                        json!({"op": "subscribe", "subscriptions": [{"id": sub, "channelId": id}]});
                    self.ws.send(Message::Text(msg.to_string().into()))?;
                }
            }
            match self.ws.read() {
                Ok(Message::Text(t)) => self.text(&t)?,
                Ok(Message::Binary(b)) => {
                    got.frames += 1;
                    got.bytes += b.len().saturating_sub(13) as u64;
                }
                Ok(Message::Close(_)) => return Ok(got),
                Ok(_) => {}
                Err(_) => return Ok(got),
            }
        }
    }
}
