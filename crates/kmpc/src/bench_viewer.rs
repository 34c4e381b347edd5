//! The viewer of `kmpc bench-bus --viewer`: a Foxglove WebSocket client (subprotocol
//! `foxglove.sdk.v1`) on a thread of its own that subscribes to every channel the live view
//! advertises and reads until the server closes, optionally slowly (a pause after each
//! message), counting what it received per topic.
use anyhow::{Context, Result, anyhow};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

/// What the viewer received.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Received {
    /// Messages per topic.
    pub messages: BTreeMap<String, u64>,
}

/// A viewer attached to a live view.
pub struct Viewer {
    thread: JoinHandle<Result<Received>>,
    count: Arc<AtomicU64>,
}

/// Connects to `ws://addr`, subscribes to everything and reads on its own thread, pausing
/// `pause` after each message (zero: as fast as it can).
pub fn attach(addr: SocketAddr, pause: Duration) -> Result<Viewer> {
    let mut request = format!("ws://{addr}").into_client_request()?;
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse()?);
    let (mut ws, _) = tungstenite::connect(request)
        .with_context(|| format!("the viewer cannot connect to ws://{addr}"))?;
    let count = Arc::new(AtomicU64::new(0));
    let counter = count.clone();
    let thread = std::thread::Builder::new()
        .name("kmpc-viewer".into())
        .spawn(move || -> Result<Received> {
            let mut topics: BTreeMap<u32, String> = BTreeMap::new();
            let mut received = Received::default();
            loop {
                let msg = match ws.read() {
                    Ok(m) => m,
                    // the server stopped with the daemon
                    Err(_) => return Ok(received),
                };
                match msg {
                    Message::Text(text) => {
                        let v: serde_json::Value = serde_json::from_str(&text)?;
                        if v["op"] != "advertise" {
                            continue;
                        }
                        let mut subscriptions = Vec::new();
                        for c in v["channels"].as_array().into_iter().flatten() {
                            let id = c["id"].as_u64().ok_or_else(|| anyhow!("advertise: {c}"))?;
                            let topic = c["topic"].as_str().unwrap_or_default().to_string();
                            topics.insert(id as u32, topic);
                            subscriptions.push(serde_json::json!({"id": id, "channelId": id}));
                        }
                        let sub =
                            serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                        ws.send(Message::text(sub.to_string()))?;
                    }
                    Message::Binary(data) if data.len() >= 13 && data[0] == 1 => {
                        let sub = u32::from_le_bytes([data[1], data[2], data[3], data[4]]);
                        let topic = topics.get(&sub).cloned().unwrap_or_default();
                        *received.messages.entry(topic).or_default() += 1;
                        counter.fetch_add(1, Ordering::Relaxed);
                        if !pause.is_zero() {
                            std::thread::sleep(pause);
                        }
                    }
                    Message::Close(_) => return Ok(received),
                    _ => {}
                }
            }
        })
        .context("cannot start the viewer's thread")?;
    Ok(Viewer { thread, count })
}

impl Viewer {
    /// Waits until the first message arrived (the server, a background thread, has taken the
    /// subscriptions: the reference path comes every `live.reference_period`).
    pub fn wait_for_first(&self, timeout: Duration) -> Result<()> {
        let until = std::time::Instant::now() + timeout;
        while self.count.load(Ordering::Relaxed) == 0 {
            if std::time::Instant::now() > until || self.thread.is_finished() {
                return Err(anyhow!("the viewer received nothing in {timeout:?}"));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Ok(())
    }

    /// Waits until the server closed (the daemon stopped) and returns what it received.
    pub fn finish(self) -> Result<Received> {
        self.thread
            .join()
            .map_err(|_| anyhow!("the viewer's thread panicked"))?
    }
}
