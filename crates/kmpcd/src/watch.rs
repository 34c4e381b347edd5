//! The bus watch: a thread of the daemon that, every `safety.check_period`,
//! * looks for the plant's iceoryx2 node and counts the dead ones it finds (cleaning them up,
//!   which frees the plant's publisher slot for a restarted plant);
//! * every [`FOREIGN_SCAN_PERIODS`] periods, looks at who is registered at the state and
//!   command services: a live node that is neither the plant nor the daemon and holds no port
//!   there in two scans running is a process whose publisher iceoryx2 refused (the one slot
//!   is taken). It is reported once, for a `foreign-node` fault.
//!
//! Listing the nodes reads several files per node (about 0.3 ms); on the control loop's
//! thread that would delay any state arriving meanwhile, so the loop only reads a counter and
//! a bounded queue, on its check tick. The thread has a node of its own
//! (`kmpcd-watch/<robot>`), since iceoryx2's ports and services cannot move between threads.
use anyhow::{Context, Result, anyhow};
use kmpc_bus::messages::{Command, RobotState};
use kmpc_bus::services::{COMMAND, PortOwner, STATE, ServiceCensus, node_census};
use kmpc_bus::{Bus, BusConfig};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::Duration;

/// The foreign-node scan runs every this many check periods.
pub const FOREIGN_SCAN_PERIODS: u64 = 5;

/// Foreign nodes queued for the loop at most (more are counted, not queued).
const QUEUED: usize = 16;

/// Handle of the watch thread; dropping it stops the thread.
pub struct BusWatch {
    dead: Arc<AtomicU64>,
    foreign: Receiver<PortOwner>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

/// Nodes without a port, remembered between scans.
struct ForeignScan {
    state: ServiceCensus<RobotState>,
    command: ServiceCensus<Command>,
    trusted: [String; 2],
    suspects: Vec<u128>,
    reported: Vec<u128>,
}

impl ForeignScan {
    /// One scan: the nodes seen without a port now and in the scan before, not yet reported.
    fn scan(&mut self) -> Vec<PortOwner> {
        let mut portless = self.state.portless();
        for o in self.command.portless() {
            if !portless.iter().any(|p| p.node_id == o.node_id) {
                portless.push(o);
            }
        }
        portless.retain(|o| !self.trusted.contains(&o.name));
        let found: Vec<PortOwner> = portless
            .iter()
            .filter(|o| self.suspects.contains(&o.node_id) && !self.reported.contains(&o.node_id))
            .cloned()
            .collect();
        self.suspects = portless.iter().map(|o| o.node_id).collect();
        self.reported.extend(found.iter().map(|o| o.node_id));
        found
    }
}

impl BusWatch {
    /// Starts the watch on the bus of `bus` every `period`; the dead-plant part only when
    /// `detect_plant_death` is set.
    pub fn start(bus: &BusConfig, detect_plant_death: bool, period: Duration) -> Result<Self> {
        let dead = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (send_foreign, foreign) = sync_channel(QUEUED);
        let (ready_tx, ready_rx) = sync_channel::<Result<()>>(1);
        let (thread_dead, thread_stop, settings) = (dead.clone(), stop.clone(), bus.clone());
        let thread = std::thread::Builder::new()
            .name("kmpc-watch".into())
            .spawn(move || {
                let opened = open_scan(&settings);
                let (node, mut scan) = match opened {
                    Ok(v) => {
                        let _ = ready_tx.send(Ok(()));
                        v
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                watch_loop(
                    &node,
                    &mut scan,
                    &settings.plant_node_name(),
                    detect_plant_death,
                    period,
                    &thread_dead,
                    &thread_stop,
                    &send_foreign,
                );
            })
            .context("cannot start the bus watch thread")?;
        ready_rx
            .recv()
            .map_err(|_| anyhow!("the bus watch thread ended before it was ready"))??;
        Ok(Self {
            dead,
            foreign,
            stop,
            thread: Some(thread),
        })
    }

    /// Dead plant nodes found since the last call.
    pub fn take_dead(&self) -> u64 {
        self.dead.swap(0, Ordering::AcqRel)
    }

    /// The next foreign node found (never blocks).
    pub fn take_foreign(&self) -> Option<PortOwner> {
        self.foreign.try_recv().ok()
    }
}

fn open_scan(settings: &BusConfig) -> Result<(Bus, ForeignScan)> {
    let node = Bus::new(settings, &settings.watch_node_name())?;
    let scan = ForeignScan {
        state: node.census::<RobotState>(STATE)?,
        command: node.census::<Command>(COMMAND)?,
        trusted: [settings.plant_node_name(), settings.daemon_node_name()],
        suspects: Vec::new(),
        reported: Vec::new(),
    };
    Ok((node, scan))
}

#[allow(clippy::too_many_arguments)]
fn watch_loop(
    node: &Bus,
    scan: &mut ForeignScan,
    plant: &str,
    detect_plant_death: bool,
    period: Duration,
    dead: &AtomicU64,
    stop: &AtomicBool,
    foreign: &SyncSender<PortOwner>,
) {
    let mut errors = 0u64;
    let mut periods = 0u64;
    while !stop.load(Ordering::Acquire) {
        if detect_plant_death {
            match node_census(&node.config, plant, true) {
                Ok((_, 0)) => {}
                Ok((_, n)) => {
                    dead.fetch_add(n as u64, Ordering::AcqRel);
                }
                Err(e) => {
                    errors += 1;
                    if errors <= 3 {
                        eprintln!("kmpcd: {e:#}");
                    }
                }
            }
        }
        if periods.is_multiple_of(FOREIGN_SCAN_PERIODS) {
            for owner in scan.scan() {
                match foreign.try_send(owner) {
                    Ok(()) | Err(TrySendError::Full(_)) => {}
                    Err(TrySendError::Disconnected(_)) => return,
                }
            }
        }
        periods += 1;
        std::thread::park_timeout(period);
    }
}

impl Drop for BusWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}
