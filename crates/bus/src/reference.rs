//! Sending a new reference path to the daemon: what a robot-side program (`kmpc reference
//! send`, the ROS 2 bridge, a planner of your own) calls.
//!
//! A [`PathSender`] is a node `<kind>/<robot>` with the one publisher slot of
//! `<prefix>/<robot>/reference_path`. The daemon takes a path only from a node of a kind that
//! `[bus] reference_senders` lists (checked here too, so that a sender of another kind learns
//! it at once instead of being refused for every path), checks it and switches to it at its
//! next control step, or refuses it with a reason on its stderr and in its log (docs/bus.md,
//! "A new reference"). The bus has no acknowledgement.
use crate::config::BusConfig;
use crate::error::{BusError, Result};
use crate::messages::{REFERENCE_PATH_POINTS, ReferencePath};
use crate::services::{Bus, REFERENCE_PATH, Sender};

/// A sender of reference paths (module docs).
pub struct PathSender {
    bus: Bus,
    sender: Sender<ReferencePath>,
    sequence: u64,
}

impl PathSender {
    /// A node `<kind>/<robot>` on the bus of `settings` with the publisher of reference
    /// paths. Refused when `kind` is not in `settings.reference_senders`, or when another node
    /// publishes paths already (one writer per topic, naming it).
    pub fn new(settings: &BusConfig, kind: &str) -> Result<Self> {
        if !settings
            .reference_senders
            .iter()
            .any(|allowed| allowed == kind)
        {
            return Err(BusError::ReferenceKindRefused {
                kind: kind.into(),
                allowed: if settings.reference_senders.is_empty() {
                    "none".into()
                } else {
                    settings.reference_senders.join(", ")
                },
            });
        }
        let bus = Bus::new(settings, &settings.reference_node_name(kind))?;
        let sender = bus.reference_path_sender()?;
        Ok(Self {
            bus,
            sender,
            sequence: 0,
        })
    }

    /// Subscribers of the path service now (the daemon is one; 0: no daemon listens).
    pub fn subscribers(&self) -> usize {
        self.sender.subscribers()
    }

    /// Publishes `points` (`[t, X, Y]`, `t` in seconds from the step where the daemon
    /// switches) stamped `stamp_ns`; returns the path's sequence number, from 0. Refused
    /// without sending when there are more than [`REFERENCE_PATH_POINTS`] points or nobody
    /// subscribes (no daemon: the sample would be lost, since the service keeps no history).
    pub fn send(&mut self, stamp_ns: u64, points: &[[f64; 3]]) -> Result<u64> {
        let msg = ReferencePath::from_points(stamp_ns, self.sequence, points).ok_or(
            BusError::PathTooLong {
                points: points.len(),
                max: REFERENCE_PATH_POINTS,
            },
        )?;
        if self.subscribers() == 0 {
            return Err(BusError::NoSubscriber {
                service: self.bus.settings.service_name(REFERENCE_PATH),
            });
        }
        self.sender.send(msg)?;
        self.sequence += 1;
        Ok(msg.sequence)
    }

    /// The bus node (for a census, or to open more services beside it).
    pub fn bus(&self) -> &Bus {
        &self.bus
    }
}
