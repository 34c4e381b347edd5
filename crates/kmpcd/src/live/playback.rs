//! `kmpc replay --serve`: a log played into a Foxglove WebSocket server with the channels it
//! holds (the same as the live view's for a new log; an old log's JSON poses as they are), at
//! the pace of its log times divided by `speed`. Playing starts at the first subscription, so
//! that a viewer that connects after the command sees the run from its start.
use super::server::{Server, ServerOptions};
use anyhow::{Context, Result, bail};
use foxglove::websocket::{ChannelView, Client, ServerListener};
use foxglove::{PartialMetadata, RawChannel};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a playback did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Playback {
    /// Messages published.
    pub messages: u64,
    /// Log time from the first to the last message (s).
    pub duration: f64,
    /// Wall time of the playing (s).
    pub wall: f64,
}

#[derive(Default)]
struct FirstSubscription(AtomicBool);

impl ServerListener for FirstSubscription {
    fn on_subscribe(&self, _client: Client, _channel: ChannelView) {
        self.0.store(true, Ordering::Release);
    }
}

/// Serves the log `path` on `addr` and plays it once at `speed` (1 is real time), from the
/// first subscription on; `ready` is told the address listened on (port 0: a free one).
pub fn play(
    path: &Path,
    addr: SocketAddr,
    speed: f64,
    ready: impl FnOnce(SocketAddr),
) -> Result<Playback> {
    if !(speed.is_finite() && (0.01..=10_000.0).contains(&speed)) {
        bail!("invalid --speed {speed}: allowed 0.01 ..= 10000");
    }
    let bytes =
        std::fs::read(path).with_context(|| format!("cannot read the log `{}`", path.display()))?;
    // the reader refuses what is not a log, and reads a cut or damaged one up to and past its
    // damage as replay does
    let (_, raw) = crate::log::reader::read_bytes_with_records(&bytes)
        .with_context(|| format!("cannot read the log `{}`", path.display()))?;
    let listener = Arc::new(FirstSubscription::default());
    let server = Server::start(ServerOptions {
        addr,
        backlog: 4096,
        background: false,
        name: format!("kmpc replay {}", path.display()),
        listener: Some(listener.clone()),
    })?;
    // every channel of the log first, also those without messages (a viewer subscribes to
    // what is advertised), then the messages
    let mut channels: BTreeMap<u16, Arc<RawChannel>> = BTreeMap::new();
    for c in raw.channels.into_values() {
        let (name, encoding, data) = raw.schemas.get(&c.schema_id).cloned().unwrap_or_default();
        let channel = server.channel(
            &c.topic,
            &c.message_encoding,
            (&name, &encoding, data),
            c.metadata,
        )?;
        channels.insert(c.id, channel);
    }
    let mut messages: Vec<(u16, u64, Vec<u8>)> = raw
        .messages
        .into_iter()
        .filter(|(id, _, _)| channels.contains_key(id))
        .collect();
    messages.sort_by_key(|(_, t, _)| *t);
    ready(server.addr());
    while !listener.0.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(20));
    }
    // the viewer's other subscriptions follow the first within a moment
    std::thread::sleep(Duration::from_millis(500));
    let first = messages.first().map_or(0, |m| m.1);
    let start = Instant::now();
    for (id, log_time, data) in &messages {
        let due = Duration::from_secs_f64((log_time - first) as f64 * 1e-9 / speed);
        if let Some(wait) = (start + due).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        channels[id].log_with_meta(data, PartialMetadata::with_log_time(*log_time));
    }
    let wall = start.elapsed().as_secs_f64();
    // the last messages leave the server's queues
    std::thread::sleep(Duration::from_millis(500));
    drop(channels);
    server.stop();
    Ok(Playback {
        messages: messages.len() as u64,
        duration: messages.last().map_or(0.0, |m| (m.1 - first) as f64 * 1e-9),
        wall,
    })
}
