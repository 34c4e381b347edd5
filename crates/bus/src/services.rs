//! Opening the services with the QoS of [`BusConfig`], and the sender/receiver pairs.
//!
//! Every topic is a publish-subscribe service with an event service of the same name beside
//! it: a sender publishes the sample, then notifies; a receiver attaches its listener to a
//! WaitSet (a subscriber cannot be waited on) and, when woken, drains the notifications and
//! the samples. Whoever comes first creates a service with these QoS values; later openers ask
//! for the same, which is accepted (they are minimums).
//!
//! Each service has **one** publisher slot ([`PUBLISHERS_PER_SERVICE`]): a [`Sender`] is
//! refused, naming the node that holds the slot, when somebody else publishes there already,
//! also on a service that a foreign process created with more slots. A [`Receiver`] tells
//! whose publisher each sample came from ([`Receiver::receive_from`], [`Receiver::owner_of`]),
//! so that the daemon takes states from the plant's node only.
use super::config::{BusConfig, PUBLISHERS_PER_SERVICE, max_nodes};
use super::messages::{Command, ControllerStatus, Plan, ReferencePath, ReferencePoint, RobotState};
use crate::error::{BusError, Result};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;

/// Topic of the robot state.
pub const STATE: &str = "state";
/// Topic of the commands.
pub const COMMAND: &str = "command";
/// Topic of the tracked reference.
pub const REFERENCE: &str = "reference";
/// Topic of the controller status.
pub const STATUS: &str = "status";
/// Topic of new reference paths (to the daemon).
pub const REFERENCE_PATH: &str = "reference_path";
/// Topic of the plans of the solves.
pub const PLAN: &str = "plan";

/// The iceoryx2 configuration of `bus`: its global prefix and root path.
pub fn iceoryx_config(bus: &BusConfig) -> Result<Config> {
    let mut config = Config::default();
    config.global.prefix =
        FileName::new(bus.iceoryx_prefix.as_bytes()).map_err(BusError::iceoryx(format!(
            "invalid `bus.iceoryx_prefix` {:?}",
            bus.iceoryx_prefix
        )))?;
    if let Some(root) = &bus.root_path {
        let mut text = root.to_str().unwrap_or_default().to_string();
        if !text.ends_with('/') {
            text.push('/');
        }
        let path = Path::new(text.as_bytes()).map_err(BusError::iceoryx(format!(
            "invalid `bus.root_path` {text:?}"
        )))?;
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
    service: PubSubFactory<ipc::Service, T, ()>,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> Sender<T> {
    /// Subscribers connected to the service now (0: nobody would get a sample).
    pub fn subscribers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Publishes `msg` (a copy into shared memory) and wakes the listeners.
    pub fn send(&self, msg: T) -> Result<()> {
        self.publisher
            .send_copy(msg)
            .map_err(BusError::iceoryx("cannot publish"))?;
        self.notifier
            .notify()
            .map_err(BusError::iceoryx("cannot notify"))?;
        Ok(())
    }
}

/// Receives samples of one topic; its listener goes on a WaitSet.
pub struct Receiver<T: ZeroCopySend + Debug + Copy + 'static> {
    service: PubSubFactory<ipc::Service, T, ()>,
    subscriber: Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
}

/// The node behind a port: who publishes (or tried to) on a service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortOwner {
    /// iceoryx2's unique id of the node.
    pub node_id: u128,
    /// The node's name (empty when the node gave none or its details cannot be read).
    pub name: String,
    /// The process id of the node (0 when unknown).
    pub pid: i32,
    /// False when the node's process is gone without cleaning up (a dead node).
    pub alive: bool,
}

impl std::fmt::Display for PortOwner {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "node {:?} (pid {}", self.name, self.pid)?;
        if !self.alive {
            write!(f, ", dead")?;
        }
        write!(f, ")")
    }
}

/// The owners of the nodes registered at a service, by node id, read from their node files
/// (some 0.1 ms per node).
fn owners_of<F: iceoryx2::service::port_factory::PortFactory<Service = ipc::Service>>(
    factory: &F,
) -> Vec<PortOwner> {
    let mut owners = Vec::new();
    let _ = factory.nodes(|state| {
        let (id, details, alive) = match &state {
            NodeState::Alive(v) => (*v.id(), v.details().clone(), true),
            NodeState::Dead(v) => (*v.id(), v.details().clone(), false),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => (*id, None, true),
        };
        owners.push(PortOwner {
            node_id: id.value(),
            name: details
                .map(|d| d.name().as_str().to_string())
                .unwrap_or_default(),
            pid: id.pid::<ipc::Service>().map(|p| p.value()).unwrap_or(0),
            alive,
        });
        CallbackProgression::Continue
    });
    owners
}

/// The owners of the publishers on `service` (empty when nobody publishes).
fn publisher_owners<T: ZeroCopySend + Debug + Copy + 'static>(
    service: &PubSubFactory<ipc::Service, T, ()>,
) -> Vec<PortOwner> {
    let mut ids = Vec::new();
    service.dynamic_config().list_publishers(|p| {
        ids.push(p.node_id.value());
        CallbackProgression::Continue
    });
    if ids.is_empty() {
        return Vec::new();
    }
    let owners = owners_of(service);
    ids.iter()
        .map(|id| {
            owners
                .iter()
                .find(|o| o.node_id == *id)
                .cloned()
                .unwrap_or(PortOwner {
                    node_id: *id,
                    name: String::new(),
                    pid: 0,
                    alive: false,
                })
        })
        .collect()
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
        Ok(self.receive_from()?.map(|(msg, _)| msg))
    }

    /// The next queued sample and the unique id of the publisher that sent it (iceoryx2's
    /// `UniquePublisherId`, as a number for [`Receiver::owner_of`]).
    pub fn receive_from(&self) -> Result<Option<(T, u128)>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => Ok(Some((*sample.payload(), sample.origin().value()))),
            Ok(None) => Ok(None),
            Err(e) => Err(BusError::iceoryx("cannot receive")(e)),
        }
    }

    /// The node of the publisher `publisher_id` on this service, if it still publishes there
    /// (reads the service's port list in shared memory and the node files: some 0.1–0.5 ms).
    pub fn owner_of(&self, publisher_id: u128) -> Option<PortOwner> {
        let mut node = None;
        self.service.dynamic_config().list_publishers(|p| {
            if p.publisher_id.value() == publisher_id {
                node = Some(p.node_id.value());
                return CallbackProgression::Stop;
            }
            CallbackProgression::Continue
        });
        let node = node?;
        owners_of(&self.service)
            .into_iter()
            .find(|o| o.node_id == node)
    }

    /// The owners of the publishers on this service now.
    pub fn publishers(&self) -> Vec<PortOwner> {
        publisher_owners(&self.service)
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
        let name = NodeName::new(node_name).map_err(BusError::iceoryx(format!(
            "invalid node name {node_name:?}"
        )))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&config)
            .create::<ipc::Service>()
            .map_err(BusError::iceoryx(format!(
                "cannot create the iceoryx2 node {node_name:?}"
            )))?;
        Ok(Self {
            node,
            config,
            settings: settings.clone(),
        })
    }

    fn service_name(&self, topic: &str) -> Result<ServiceName> {
        let text = self.settings.service_name(topic);
        ServiceName::new(&text).map_err(BusError::iceoryx(format!("invalid service name {text:?}")))
    }

    fn pubsub<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>>
    {
        let s = &self.settings;
        let service = self
            .node
            .service_builder(&self.service_name(topic)?)
            .publish_subscribe::<T>()
            .subscriber_max_buffer_size(s.subscriber_buffer)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .enable_safe_overflow(true)
            .max_publishers(PUBLISHERS_PER_SERVICE)
            .max_subscribers(s.max_subscribers)
            .max_nodes(max_nodes(s.max_subscribers))
            .open_or_create()
            .map_err(BusError::iceoryx(format!(
                "cannot open or create the publish-subscribe service {:?}",
                s.service_name(topic)
            )))?;
        // an opener's QoS are minimums: a service that another process created with more
        // publisher slots opens fine, and would let a second writer in beside ours
        let slots = service.static_config().max_publishers();
        if slots > PUBLISHERS_PER_SERVICE {
            return Err(BusError::ForeignService {
                service: s.service_name(topic),
                slots,
                expected: PUBLISHERS_PER_SERVICE,
            });
        }
        Ok(service)
    }

    fn event(
        &self,
        topic: &str,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
        let s = &self.settings;
        self.node
            .service_builder(&self.service_name(topic)?)
            .event()
            .max_notifiers(PUBLISHERS_PER_SERVICE)
            .max_listeners(s.max_subscribers)
            .max_nodes(max_nodes(s.max_subscribers))
            .open_or_create()
            .map_err(BusError::iceoryx(format!(
                "cannot open or create the event service {:?}",
                s.service_name(topic)
            )))
    }

    /// A sender on `topic`: refused when somebody publishes there already (one writer per
    /// topic), with the name and pid of the node that holds the slot.
    pub fn sender<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<Sender<T>> {
        let service = self.pubsub::<T>(topic)?;
        let mut held = publisher_owners(&service);
        if !held.is_empty() && held.iter().all(|o| !o.alive) {
            // a crashed predecessor (a restarted plant): free its slot first
            let _ = service.try_cleanup_dead_nodes();
            held = publisher_owners(&service);
        }
        if !held.is_empty() {
            let holders: Vec<String> = held.iter().map(|o| o.to_string()).collect();
            return Err(BusError::PublisherTaken {
                service: self.settings.service_name(topic),
                holders: holders.join(", "),
            });
        }
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(BusError::iceoryx(format!(
                "cannot create a publisher on {topic:?}"
            )))?;
        let notifier =
            self.event(topic)?
                .notifier_builder()
                .create()
                .map_err(BusError::iceoryx(format!(
                    "cannot create a notifier on {topic:?}"
                )))?;
        Ok(Sender {
            service,
            publisher,
            notifier,
        })
    }

    /// A receiver on `topic`.
    pub fn receiver<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<Receiver<T>> {
        let service = self.pubsub::<T>(topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(self.settings.subscriber_buffer)
            .create()
            .map_err(BusError::iceoryx(format!(
                "cannot create a subscriber on {topic:?}"
            )))?;
        let listener =
            self.event(topic)?
                .listener_builder()
                .create()
                .map_err(BusError::iceoryx(format!(
                    "cannot create a listener on {topic:?}"
                )))?;
        Ok(Receiver {
            service,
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
    /// Sender of new reference paths (`kmpc reference send`, a bridge: see
    /// [`crate::reference::PathSender`], which also checks the node kind).
    pub fn reference_path_sender(&self) -> Result<Sender<ReferencePath>> {
        self.sender(REFERENCE_PATH)
    }
    /// Receiver of new reference paths (the daemon).
    pub fn reference_path_receiver(&self) -> Result<Receiver<ReferencePath>> {
        self.receiver(REFERENCE_PATH)
    }
    /// Sender of the solves' plans (the daemon).
    pub fn plan_sender(&self) -> Result<Sender<Plan>> {
        self.sender(PLAN)
    }
    /// Receiver of the solves' plans (a bridge, a viewer).
    pub fn plan_receiver(&self) -> Result<Receiver<Plan>> {
        self.receiver(PLAN)
    }

    /// The census of the publish-subscribe service of `topic`, for [`ServiceCensus::portless`].
    pub fn census<T: ZeroCopySend + Debug + Copy + 'static>(
        &self,
        topic: &str,
    ) -> Result<ServiceCensus<T>> {
        Ok(ServiceCensus {
            service: self.pubsub::<T>(topic)?,
            own_node: self.node.id().value(),
        })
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

/// Who is registered at one publish-subscribe service, for the daemon's bus watch.
pub struct ServiceCensus<T: ZeroCopySend + Debug + Copy + 'static> {
    service: PubSubFactory<ipc::Service, T, ()>,
    own_node: u128,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> ServiceCensus<T> {
    /// The live nodes registered at the service that hold neither a publisher nor a
    /// subscriber there, but the census's own node: a process that opened the service and
    /// whose publisher was refused (or one between opening and creating its port).
    pub fn portless(&self) -> Vec<PortOwner> {
        let mut with_ports = Vec::new();
        let dynamic = self.service.dynamic_config();
        dynamic.list_publishers(|p| {
            with_ports.push(p.node_id.value());
            CallbackProgression::Continue
        });
        dynamic.list_subscribers(|p| {
            with_ports.push(p.node_id.value());
            CallbackProgression::Continue
        });
        owners_of(&self.service)
            .into_iter()
            .filter(|o| o.alive && o.node_id != self.own_node && !with_ports.contains(&o.node_id))
            .collect()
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
    .map_err(BusError::iceoryx("cannot list the iceoryx2 nodes"))?;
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
