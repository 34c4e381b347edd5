//! Opening the services with the QoS of [`BusConfig`], and the sender/receiver pairs.
//!
//! Every topic is a publish-subscribe service with an event service of the same name beside
//! it: a sender publishes the sample, then notifies; a receiver attaches its listener to a
//! WaitSet (a subscriber cannot be waited on) and, when woken, drains the notifications and
//! the samples. Whoever comes first creates a service with these QoS values; later openers ask
//! for the same, which is accepted (they are minimums).
use super::config::BusConfig;
use super::messages::{Command, ControllerStatus, ReferencePoint, RobotState};
use anyhow::{Context, Result, anyhow};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::fmt::Debug;

/// Topic of the robot state.
pub const STATE: &str = "state";
/// Topic of the commands.
pub const COMMAND: &str = "command";
/// Topic of the tracked reference.
pub const REFERENCE: &str = "reference";
/// Topic of the controller status.
pub const STATUS: &str = "status";

/// The iceoryx2 configuration of `bus`: its global prefix and root path.
pub fn iceoryx_config(bus: &BusConfig) -> Result<Config> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(bus.iceoryx_prefix.as_bytes()).map_err(|e| {
        anyhow!(
            "invalid `bus.iceoryx_prefix` {:?}: {e:?}",
            bus.iceoryx_prefix
        )
    })?;
    if let Some(root) = &bus.root_path {
        let mut text = root.to_str().unwrap_or_default().to_string();
        if !text.ends_with('/') {
            text.push('/');
        }
        let path = Path::new(text.as_bytes())
            .map_err(|e| anyhow!("invalid `bus.root_path` {text:?}: {e:?}"))?;
        config.global.set_root_path(&path);
    }
    Ok(config)
}

/// A node on the bus with the services of one robot.
pub struct Bus {
    /// The iceoryx2 node (its name identifies the process for dead-node detection).
    pub node: Node<ipc::Service>,
    /// The iceoryx2 configuration in use.
    pub config: Config,
    /// The bus settings.
    pub settings: BusConfig,
}

/// Publishes samples of one topic and notifies the listeners.
pub struct Sender<T: ZeroCopySend + Debug + Copy + 'static> {
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Sender<T> {
    /// Publishes `msg` (a copy into shared memory) and wakes the listeners.
    pub fn send(&self, msg: T) -> Result<()> {
        self.publisher
            .send_copy(msg)
            .map_err(|e| anyhow!("cannot publish: {e:?}"))?;
        self.notifier
            .notify()
            .map_err(|e| anyhow!("cannot notify: {e:?}"))?;
        Ok(())
    }
}

/// Receives samples of one topic; its listener goes on a WaitSet.
pub struct Receiver<T: ZeroCopySend + Debug + Copy + 'static> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Receiver<T> {
    /// The listener, to attach to a WaitSet.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Consumes the pending notifications (without this a WaitSet keeps waking up).
    pub fn drain_notifications(&self) {
        let _ = self.listener.try_wait(|_| {});
    }

    /// The next queued sample, copied out of shared memory.
    pub fn receive(&self) -> Result<Option<T>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some(*sample.payload())),
            Ok(None) => Ok(None),
            Err(e) => Err(anyhow!("cannot receive: {e:?}")),
        }
    }

    /// Discards every queued sample; returns how many there were.
    pub fn discard_all(&self) -> Result<usize> {
        let mut n = 0;
        while self.receive()?.is_some() {
            n += 1;
        }
        Ok(n)
    }
}

impl Bus {
    /// Creates a node named `node_name` on the bus of `settings`.
    pub fn new(settings: &BusConfig, node_name: &str) -> Result<Self> {
        settings.validate()?;
        let config = iceoryx_config(settings)?;
        let name = NodeName::new(node_name)
            .map_err(|e| anyhow!("invalid node name {node_name:?}: {e:?}"))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("cannot create the iceoryx2 node {node_name:?}: {e:?}"))?;
        Ok(Self {
            node,
            config,
            settings: settings.clone(),
        })
    }

    fn service_name(&self, topic: &str) -> Result<ServiceName> {
        let text = self.settings.service_name(topic);
        ServiceName::new(&text).map_err(|e| anyhow!("invalid service name {text:?}: {e:?}"))
    }

    fn pubsub<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>>
    {
        let s = &self.settings;
        self.node
            .service_builder(&self.service_name(topic)?)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(s.subscriber_buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_publishers(s.max_publishers)
            .max_subscribers(s.max_subscribers)
            .max_nodes(s.max_publishers + s.max_subscribers)
            .open_or_create()
            .map_err(|e| anyhow!("{e:?}"))
            .with_context(|| {
                format!(
                    "cannot open or create the publish-subscribe service {:?}",
                    s.service_name(topic)
                )
            })
    }

    fn event(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
        let s = &self.settings;
        self.node
            .service_builder(&self.service_name(topic)?)
            .event()
            .max_notifiers(s.max_publishers)
            .max_listeners(s.max_subscribers)
            .max_nodes(s.max_publishers + s.max_subscribers)
            .open_or_create()
            .map_err(|e| anyhow!("{e:?}"))
            .with_context(|| {
                format!(
                    "cannot open or create the event service {:?}",
                    s.service_name(topic)
                )
            })
    }

    /// A sender on `topic`.
    pub fn sender<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<Sender<T>> {
        let publisher = self
            .pubsub::<T>(topic)?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("cannot create a publisher on {topic:?}: {e:?}"))?;
        let notifier = self
            .event(topic)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow!("cannot create a notifier on {topic:?}: {e:?}"))?;
        Ok(Sender {
            publisher,
            notifier,
        })
    }

    /// A receiver on `topic`.
    pub fn receiver<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<Receiver<T>> {
        let subscriber = self
            .pubsub::<T>(topic)?
            .subscriber_builder()
            .buffer_size(self.settings.subscriber_buffer)
            .create()
            .map_err(|e| anyhow!("cannot create a subscriber on {topic:?}: {e:?}"))?;
        let listener = self
            .event(topic)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow!("cannot create a listener on {topic:?}: {e:?}"))?;
        Ok(Receiver {
            subscriber,
            listener,
        })
    }

    /// Sender of robot states (the plant).
    pub fn state_sender(&self) -> Result<Sender<RobotState>> {
        self.sender(STATE)
    }
    /// Receiver of robot states (the daemon).
    pub fn state_receiver(&self) -> Result<Receiver<RobotState>> {
        self.receiver(STATE)
    }
    /// Sender of commands (the daemon).
    pub fn command_sender(&self) -> Result<Sender<Command>> {
        self.sender(COMMAND)
    }
    /// Receiver of commands (the plant).
    pub fn command_receiver(&self) -> Result<Receiver<Command>> {
        self.receiver(COMMAND)
    }
    /// Sender of reference points (the daemon).
    pub fn reference_sender(&self) -> Result<Sender<ReferencePoint>> {
        self.sender(REFERENCE)
    }
    /// Receiver of reference points.
    pub fn reference_receiver(&self) -> Result<Receiver<ReferencePoint>> {
        self.receiver(REFERENCE)
    }
    /// Sender of controller status (the daemon).
    pub fn status_sender(&self) -> Result<Sender<ControllerStatus>> {
        self.sender(STATUS)
    }
    /// Receiver of controller status.
    pub fn status_receiver(&self) -> Result<Receiver<ControllerStatus>> {
        self.receiver(STATUS)
    }

    /// Number of subscribers connected to the state service (the daemon is one).
    pub fn state_subscriber_count(&self) -> Result<usize> {
        Ok(self
            .pubsub::<RobotState>(STATE)?
            .dynamic_config()
            .number_of_subscribers())
    }

    /// The state of the nodes named `name`: `(alive, dead)` counts. Dead ones are cleaned up
    /// (their stale ports removed) when `cleanup` is set.
    pub fn node_census(&self, name: &str, cleanup: bool) -> Result<(usize, usize)> {
        node_census(&self.config, name, cleanup)
    }
}

/// [`Bus::node_census`] on the bus of `config`, from any thread: reads every node's files
/// (some 0.3 ms on a small bus), so the daemon runs it off its control loop.
pub fn node_census(config: &Config, name: &str, cleanup: bool) -> Result<(usize, usize)> {
    let (mut alive, mut dead) = (0, 0);
    Node::<ipc::Service>::list(config, |state| {
        let named = |d: &Option<iceoryx2::node::NodeDetails>| {
            d.as_ref().is_some_and(|d| d.name().as_str() == name)
        };
        match state {
            NodeState::Alive(view) if named(view.details()) => alive += 1,
            NodeState::Dead(view) if named(view.details()) => {
                dead += 1;
                if cleanup {
                    let _ = view.try_remove_stale_resources();
                }
            }
            _ => {}
        }
        CallbackProgression::Continue
    })
    .map_err(|e| anyhow!("cannot list the iceoryx2 nodes: {e:?}"))?;
    Ok((alive, dead))
}

/// Removes what a bus with `iceoryx_prefix` left in `/dev/shm` (after a test or a crash of every
/// participant). Returns the number of files removed.
pub fn remove_shared_memory(iceoryx_prefix: &str) -> usize {
    let mut n = 0;
    if let Ok(dir) = std::fs::read_dir("/dev/shm") {
        for entry in dir.flatten() {
            if entry
                .file_name()
                .to_string_lossy()
                .starts_with(iceoryx_prefix)
                && std::fs::remove_file(entry.path()).is_ok()
            {
                n += 1;
            }
        }
    }
    n
}
