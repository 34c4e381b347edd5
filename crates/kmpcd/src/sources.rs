//! Whose states the daemon takes: only those of a publisher whose iceoryx2 node is the
//! configured plant node (`kmpc-plant/<robot>`, [`kmpc_bus::BusConfig::plant_node_name`]).
//!
//! The state service has one publisher slot, so a foreign process that comes after the plant
//! is refused by iceoryx2 itself. One that comes first (the daemon runs, the plant is not up
//! yet), or one on a service that a foreign process created with more slots, publishes; its
//! samples reach the daemon's subscriber beside the plant's. Every sample carries the unique
//! id of its publisher; the first sample of a publisher the daemon has not seen is looked up
//! (the service's port list and the node files, some 0.1–0.5 ms, once per publisher), and the
//! answer is kept: the plant's publisher is trusted until another plant publisher replaces it
//! (a restarted plant), a foreign one is rejected for good.
use kmpc_bus::services::PortOwner;

/// How many foreign publishers are remembered (older ones are looked up again).
const REMEMBERED: usize = 8;

/// Where a state came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// The plant's publisher: the state goes to the controller.
    Plant,
    /// Another publisher: the state is rejected. `owner` is its node (`None` when its port is
    /// already gone); `first` is set for its first sample.
    Foreign {
        /// The node behind the publisher, when it could be found.
        owner: Option<PortOwner>,
        /// True for the first sample of this publisher.
        first: bool,
    },
}

/// The publisher ids seen on the state service and what they turned out to be.
#[derive(Debug, Clone)]
pub struct StateSources {
    plant_node: String,
    plant: Option<u128>,
    foreign: [Option<(u128, i32)>; REMEMBERED],
    next_foreign: usize,
}

impl StateSources {
    /// Trusts the publishers of nodes named `plant_node`.
    pub fn new(plant_node: String) -> Self {
        Self {
            plant_node,
            plant: None,
            foreign: [None; REMEMBERED],
            next_foreign: 0,
        }
    }

    /// The origin of a sample from `publisher`; `lookup` finds the node of a publisher not
    /// seen before (called at most once per new publisher).
    pub fn classify(
        &mut self,
        publisher: u128,
        lookup: impl FnOnce(u128) -> Option<PortOwner>,
    ) -> Origin {
        if self.plant == Some(publisher) {
            return Origin::Plant;
        }
        if let Some((_, pid)) = self
            .foreign
            .iter()
            .flatten()
            .find(|(id, _)| *id == publisher)
        {
            return Origin::Foreign {
                owner: Some(PortOwner {
                    node_id: 0,
                    name: String::new(),
                    pid: *pid,
                    alive: true,
                }),
                first: false,
            };
        }
        match lookup(publisher) {
            Some(owner) if owner.name == self.plant_node => {
                self.plant = Some(publisher);
                Origin::Plant
            }
            Some(owner) => {
                self.foreign[self.next_foreign] = Some((publisher, owner.pid));
                self.next_foreign = (self.next_foreign + 1) % REMEMBERED;
                Origin::Foreign {
                    owner: Some(owner),
                    first: true,
                }
            }
            // its port is gone: a sample left behind by a publisher that exited (a dead plant's
            // samples are discarded on purpose), not remembered
            None => Origin::Foreign {
                owner: None,
                first: true,
            },
        }
    }

    /// The process id of a foreign origin (0 when unknown).
    pub fn pid(origin: &Origin) -> i32 {
        match origin {
            Origin::Foreign { owner: Some(o), .. } => o.pid,
            _ => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn owner(name: &str, pid: i32) -> Option<PortOwner> {
        Some(PortOwner {
            node_id: 7,
            name: name.into(),
            pid,
            alive: true,
        })
    }

    #[test]
    fn the_plant_is_trusted_a_stranger_rejected_each_looked_up_once() {
        let mut s = StateSources::new("kmpc-plant/r".into());
        let mut lookups = 0;
        let mut classify = |s: &mut StateSources, id: u128, who: Option<PortOwner>| {
            s.classify(id, |_| {
                lookups += 1;
                who
            })
        };
        assert_eq!(
            classify(&mut s, 1, owner("kmpc-plant/r", 10)),
            Origin::Plant
        );
        assert_eq!(classify(&mut s, 1, None), Origin::Plant);
        let first = classify(&mut s, 2, owner("intruder", 66));
        assert_eq!(
            first,
            Origin::Foreign {
                owner: owner("intruder", 66),
                first: true
            }
        );
        let again = classify(&mut s, 2, owner("kmpc-plant/r", 10));
        assert!(matches!(again, Origin::Foreign { first: false, .. }));
        assert_eq!(StateSources::pid(&again), 66);
        assert_eq!(classify(&mut s, 1, None), Origin::Plant);
        assert_eq!(lookups, 2, "each publisher is looked up once");
    }

    #[test]
    fn a_restarted_plant_replaces_the_old_one_and_a_vanished_port_is_rejected() {
        let mut s = StateSources::new("kmpc-plant/r".into());
        assert_eq!(s.classify(1, |_| owner("kmpc-plant/r", 10)), Origin::Plant);
        assert_eq!(s.classify(3, |_| owner("kmpc-plant/r", 11)), Origin::Plant);
        // the old id is no longer trusted once the new plant is: it must be looked up again
        let old = s.classify(1, |_| None);
        assert_eq!(
            old,
            Origin::Foreign {
                owner: None,
                first: true
            }
        );
        // a name that only starts like the plant's is not the plant
        assert!(matches!(
            s.classify(4, |_| owner("kmpc-plant/r2", 12)),
            Origin::Foreign { first: true, .. }
        ));
    }

    #[test]
    fn more_strangers_than_remembered_are_still_all_rejected() {
        let mut s = StateSources::new("p".into());
        for id in 0..(3 * REMEMBERED as u128) {
            assert!(matches!(
                s.classify(100 + id, |_| owner("x", 1)),
                Origin::Foreign { .. }
            ));
        }
        for id in 0..(3 * REMEMBERED as u128) {
            assert!(matches!(
                s.classify(100 + id, |_| owner("x", 1)),
                Origin::Foreign { .. }
            ));
        }
    }
}
