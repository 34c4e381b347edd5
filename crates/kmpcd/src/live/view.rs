//! The daemon's live view. The control loop calls [`LiveView::publish`] and
//! [`LiveView::publish_plan`], which only put plain data on bounded queues (the plans in
//! buffers allocated at setup) and count a drop when one is full: the loop never waits on a
//! viewer, a lock of the server's, or the network. The `kmpc-live` thread (under `SCHED_IDLE`
//! with `live.background`, like the log writer) sleeps `live.drain_period`, drains the queues,
//! encodes each record as the log does ([`crate::log::encode`]) and hands the messages to the
//! server, which sends them to each subscribed viewer (a viewer that reads slower loses the
//! oldest of its `live.backlog`). The reference path is published at the start and every
//! `live.reference_period`, for viewers that join later.
use super::server::{Server, ServerOptions};
use crate::config::LiveConfig;
use crate::log::encode::Encoder;
use crate::log::file::wall_ns;
use crate::log::queue::{DrainThread, Inbox, Queues};
use crate::log::record::LogRecord;
use crate::log::schemas::CHANNELS;
use anyhow::Result;
use foxglove::{PartialMetadata, RawChannel};
use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::TryRecvError;
use std::time::{Duration, Instant};

/// What the live view did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LiveStats {
    /// Records handed to the server.
    pub records: u64,
    /// Records dropped because the queue was full.
    pub dropped: u64,
    /// Plans dropped for want of a free buffer.
    pub plans_dropped: u64,
}

/// Handle of the live view's thread.
pub struct LiveView {
    drain: DrainThread<LogRecord, u64>,
    addr: SocketAddr,
}

/// The channels of the log on a server, by topic.
pub fn log_channels(server: &Server) -> Result<BTreeMap<&'static str, Arc<RawChannel>>> {
    let mut channels = BTreeMap::new();
    for spec in &CHANNELS {
        let (encoding, data) = spec.schema();
        let meta = BTreeMap::from([("description".to_string(), spec.description.to_string())]);
        let channel = server.channel(
            spec.topic,
            spec.message_encoding(),
            (spec.schema_name, encoding, data),
            meta,
        )?;
        channels.insert(spec.topic, channel);
    }
    Ok(channels)
}

fn send<'a>(
    channels: &'a BTreeMap<&'static str, Arc<RawChannel>>,
) -> impl FnMut(&'static str, u64, u64, &[u8]) -> Result<()> + 'a {
    |topic, log_ns, _, data| {
        if let Some(c) = channels.get(topic) {
            c.log_with_meta(data, PartialMetadata::with_log_time(log_ns));
        }
        Ok(())
    }
}

impl LiveView {
    /// Starts the server and its thread; `reference_path` is the reference `[X, Y]`,
    /// `plan_points` the most points of a plan. Errors starting the server (a taken port)
    /// are returned here.
    pub fn start(
        config: &LiveConfig,
        reference_path: Vec<[f64; 2]>,
        plan_points: usize,
    ) -> Result<Self> {
        config.validate()?;
        let addr = config.address()?;
        let queues = Queues {
            records: config.queue,
            plans: config.plans,
            plan_points,
        };
        let config = config.clone();
        let serve_config = config.clone();
        let setup = move || -> Result<_> {
            if config.background
                && let Err(e) = crate::sched::idle_priority()
            {
                eprintln!("kmpc-live: cannot lower the live view's priority: {e}");
            }
            let server = Server::start(ServerOptions {
                addr,
                backlog: config.backlog,
                background: config.background,
                name: "kmpcd".into(),
                listener: None,
            })?;
            let channels = log_channels(&server)?;
            Ok((server.addr(), (server, channels)))
        };
        let (drain, addr) = DrainThread::start(
            "kmpc-live",
            "the live view's thread",
            queues,
            setup,
            move |(server, channels), inbox| {
                let records = serve(&serve_config, inbox, &channels, &reference_path);
                drop(channels);
                server.stop();
                records
            },
        )?;
        Ok(Self { drain, addr })
    }

    /// The address viewers connect to (`ws://ADDR`).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Queues a record without waiting; a full queue counts a drop.
    pub fn publish(&self, record: LogRecord) {
        self.drain.send(record);
    }

    /// Queues the plan of the solve at step `k` without waiting (dropped and counted without a
    /// free buffer).
    pub fn publish_plan(
        &self,
        log_ns: u64,
        stamp_ns: u64,
        k: u64,
        points: impl IntoIterator<Item = [f64; 3]>,
    ) {
        self.drain.send_plan(log_ns, stamp_ns, k, points);
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.drain.dropped()
    }

    /// Publishes what is still queued, stops the server and returns the counters.
    pub fn finish(self) -> Result<LiveStats> {
        let plans_dropped = self.drain.plans_dropped();
        let dropped = self.drain.dropped_counter();
        let records = self.drain.finish()?;
        Ok(LiveStats {
            records,
            dropped: dropped.load(Ordering::Relaxed),
            plans_dropped,
        })
    }
}

/// The thread's loop: returns the records handed to the server.
fn serve(
    config: &LiveConfig,
    inbox: &Inbox<LogRecord>,
    channels: &BTreeMap<&'static str, Arc<RawChannel>>,
    reference_path: &[[f64; 2]],
) -> Result<u64> {
    let mut encoder = Encoder::new();
    let drain_period = Duration::from_secs_f64(config.drain_period);
    let reference_period = Duration::from_secs_f64(config.reference_period);
    let mut next_reference = Instant::now();
    let mut records = 0u64;
    loop {
        if Instant::now() >= next_reference && !reference_path.is_empty() {
            encoder.reference_path(wall_ns(), reference_path, &mut send(channels))?;
            next_reference = Instant::now() + reference_period;
        }
        let open = loop {
            match inbox.records.try_recv() {
                Ok(r) => {
                    encoder.record(&r, &mut send(channels))?;
                    records += 1;
                }
                Err(TryRecvError::Empty) => break true,
                Err(TryRecvError::Disconnected) => break false,
            }
        };
        inbox
            .plans
            .drain(|p| encoder.plan(p, &mut send(channels)))?;
        if !open {
            return Ok(records);
        }
        // woken early by `finish`
        std::thread::park_timeout(drain_period);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kmpc_bus::messages::RobotState;

    fn loopback() -> LiveConfig {
        LiveConfig {
            listen: "127.0.0.1:0".into(),
            queue: 16,
            ..LiveConfig::default()
        }
    }

    #[test]
    fn a_full_queue_drops_and_counts_and_finish_publishes_the_rest() {
        let view = LiveView::start(&loopback(), vec![[0.0, 0.0], [1.0, 1.0]], 26).unwrap();
        assert!(view.addr().ip().is_loopback());
        assert_ne!(view.addr().port(), 0, "the port taken is reported");
        for k in 0..5000u64 {
            view.publish(LogRecord::State {
                log_ns: k,
                msg: RobotState {
                    sequence: k,
                    ..RobotState::default()
                },
                accepted: true,
            });
        }
        for k in 0..200 {
            view.publish_plan(k, k, k, [[0.0; 3]; 30]);
        }
        let dropped = view.dropped();
        let stats = view.finish().unwrap();
        assert_eq!(stats.records + stats.dropped, 5000);
        assert!(stats.dropped >= dropped);
        assert!(stats.plans_dropped <= 200);
    }

    #[test]
    fn a_taken_port_is_an_error_at_start() {
        let first = LiveView::start(&loopback(), Vec::new(), 26).unwrap();
        let taken = LiveConfig {
            listen: first.addr().to_string(),
            ..loopback()
        };
        let e = LiveView::start(&taken, Vec::new(), 26).err().unwrap();
        assert!(
            format!("{e:#}").contains(&first.addr().to_string()),
            "{e:#}"
        );
        first.finish().unwrap();
    }

    #[test]
    fn the_views_threads_run_at_idle_priority() {
        let view = LiveView::start(&loopback(), Vec::new(), 26).unwrap();
        // every thread of this process named kmpc-live*: the view's and its runtime's. A
        // thread lowers its own priority as it starts, and the other tests of this binary start
        // views of their own in parallel, so a scan can meet a thread in the instant between
        // its creation and that call: scan again until every thread is idle, for at most 5 s
        let scan = || {
            let mut policies = Vec::new();
            for task in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
                let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
                if comm.starts_with("kmpc-live") {
                    let tid: i32 = task.file_name().to_string_lossy().parse().unwrap();
                    // SAFETY: a thread id of this process
                    policies.push(unsafe { libc::sched_getscheduler(tid) });
                }
            }
            policies
        };
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        let mut policies = scan();
        while !policies.iter().all(|p| *p == libc::SCHED_IDLE)
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(std::time::Duration::from_millis(20));
            policies = scan();
        }
        view.finish().unwrap();
        assert!(policies.len() >= 2, "{policies:?}");
        assert!(
            policies.iter().all(|p| *p == libc::SCHED_IDLE),
            "{policies:?}"
        );
    }
}
