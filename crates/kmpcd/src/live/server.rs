//! The Foxglove WebSocket server of the live view and of `kmpc replay --serve`. It is
//! read-only: it advertises no capability (no client publishing, no services, no parameters),
//! so a viewer can subscribe and watch but never steer. Its async runtime has one worker,
//! under `SCHED_IDLE` when asked (as the log writer: a waking control loop preempts it at
//! once), and its own [`Context`], so that its channels are seen by nothing else in the
//! process.
use anyhow::{Context as _, Result, anyhow};
use foxglove::websocket::ServerListener;
use foxglove::{
    ChannelBuilder, Context, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;

/// A running server and the channels it offers.
pub struct Server {
    // dropped last: the server's tasks run on it
    runtime: Option<tokio::runtime::Runtime>,
    handle: Option<WebSocketServerHandle>,
    context: Arc<Context>,
    addr: SocketAddr,
}

/// How to start a [`Server`].
pub struct ServerOptions {
    /// Where to listen (port 0: a free port).
    pub addr: SocketAddr,
    /// Messages buffered per viewer (a slower viewer loses the oldest).
    pub backlog: usize,
    /// Run the runtime's threads under `SCHED_IDLE`.
    pub background: bool,
    /// The server's name, shown by Foxglove.
    pub name: String,
    /// Told of subscriptions (`kmpc replay --serve` starts playing at the first).
    pub listener: Option<Arc<dyn ServerListener>>,
}

impl Server {
    /// Starts the server. Call it from the thread that will feed it: with `background`, that
    /// thread should already be under `SCHED_IDLE`, so that every thread it starts is too.
    pub fn start(options: ServerOptions) -> Result<Self> {
        let background = options.background;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .max_blocking_threads(1)
            .thread_name("kmpc-live-rt")
            .on_thread_start(move || {
                if background {
                    let _ = crate::sched::idle_priority();
                }
            })
            .enable_all()
            .build()
            .context("cannot start the live view's runtime")?;
        let context = Context::new();
        let mut server = WebSocketServer::new()
            .name(options.name)
            .bind(options.addr.ip().to_string(), options.addr.port())
            .capabilities([])
            .message_backlog_size(options.backlog)
            .context(&context);
        if let Some(l) = options.listener {
            server = server.listener(l);
        }
        let handle = runtime
            .block_on(server.start())
            .map_err(|e| anyhow!("cannot listen on {}: {e}", options.addr))?;
        let addr = SocketAddr::new(options.addr.ip(), handle.port());
        Ok(Self {
            runtime: Some(runtime),
            handle: Some(handle),
            context,
            addr,
        })
    }

    /// The address it listens on (with the port taken when 0 was asked).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Viewers connected now.
    pub fn clients(&self) -> usize {
        self.handle.as_ref().map_or(0, |h| h.client_count())
    }

    /// Adds a channel; `schema` is `(name, encoding, data)`.
    pub fn channel(
        &self,
        topic: &str,
        message_encoding: &str,
        schema: (&str, &str, Vec<u8>),
        metadata: BTreeMap<String, String>,
    ) -> Result<Arc<RawChannel>> {
        let (name, encoding, data) = schema;
        ChannelBuilder::new(topic)
            .context(&self.context)
            .message_encoding(message_encoding)
            .schema(Schema::new(name, encoding, data))
            .metadata(metadata)
            .build_raw()
            .map_err(|e| anyhow!("cannot add the channel {topic}: {e}"))
    }

    /// Stops the server and waits for its tasks.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let (Some(h), Some(rt)) = (self.handle.take(), self.runtime.as_ref()) {
            let tasks = h.stop();
            rt.block_on(async {
                let _ = tokio::time::timeout(std::time::Duration::from_secs(2), tasks.wait()).await;
            });
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(std::time::Duration::from_secs(1));
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.shutdown();
    }
}
