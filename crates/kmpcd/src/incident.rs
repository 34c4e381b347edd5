//! Faults and lifecycle events of the daemon: logged on `/faults` and `/events`.
use serde::{Deserialize, Serialize};

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IncidentKind {
    /// Fault: a state with a non-finite `X, Y, θ` or time was rejected.
    NonFiniteState,
    /// Fault: a state whose sequence or time did not increase was rejected.
    OutOfOrderState,
    /// Fault: a state whose sequence or time ran ahead of the daemon's clock by more than
    /// `safety.max_jump` was rejected (a foreign publisher or a corrupted clock, not a new
    /// session).
    ImplausibleJump,
    /// Fault: a state from a publisher whose node is not the configured plant node was
    /// rejected (nothing is commanded in answer); `value` is the publisher's process id.
    ForeignPublisher,
    /// Fault: a node that is neither the plant nor the daemon holds the state or command
    /// service without a port on it (a publisher refused because the one slot is taken);
    /// `value` is its process id. Reported once per node.
    ForeignNode,
    /// Fault: no state for `hold_after_periods · Ts`; the last safe command is held.
    StaleHold,
    /// Fault: no state for `stop_after`; a stop was commanded.
    StaleStop,
    /// Fault: the plant's iceoryx2 node died; a stop was commanded.
    PlantDied,
    /// Fault: the controller produced a non-finite input; the last safe command was held.
    NonFiniteCommand,
    /// Fault: the controller's input was outside the limits and was clamped.
    CommandClamped,
    /// Fault: the controller returned an error; a stop was commanded.
    ControllerError,
    /// Fault: writing the MCAP log failed (disk full, file too large, I/O error): the log ends
    /// at its last complete chunk, the control goes on (`value`: records dropped so far).
    LogFailed,
    /// Fault: a reference path sent at run time was refused (too few points, a non-finite
    /// value, times that do not increase, more than the input box gives); the old reference
    /// stays. `value` is the path's sequence number; the reason is in the log's
    /// `/reference/update` and on stderr.
    ReferenceRefused,
    /// Fault: a reference path came from a node whose kind `[bus] reference_senders` does not
    /// list; it was not looked at. `value` is the node's process id.
    ForeignReference,
    /// Event: the controller switched to a reference path sent at run time, at the state
    /// `state_sequence` (its first point's step); `value` is the path's sequence number.
    ReferenceSwitched,
    /// Event: a new run of states began (first state, or after the plant finished or died).
    SessionStart,
    /// Event: the plant flagged its last state.
    PlantFinished,
    /// Event: the controller was reset (its plan and observer forgotten) before the state
    /// `state_sequence`.
    ControllerReset,
    /// Event: states arrive again after a hold or stop.
    StateResumed,
    /// Event: the daemon shut down (a stop was commanded).
    Shutdown,
}

impl IncidentKind {
    /// True for faults (logged on `/faults`), false for lifecycle events (`/events`).
    pub fn is_fault(self) -> bool {
        !matches!(
            self,
            IncidentKind::SessionStart
                | IncidentKind::ReferenceSwitched
                | IncidentKind::PlantFinished
                | IncidentKind::ControllerReset
                | IncidentKind::StateResumed
                | IncidentKind::Shutdown
        )
    }

    /// The kebab-case name used in logs.
    pub fn name(self) -> &'static str {
        match self {
            IncidentKind::NonFiniteState => "non-finite-state",
            IncidentKind::OutOfOrderState => "out-of-order-state",
            IncidentKind::ImplausibleJump => "implausible-jump",
            IncidentKind::ForeignPublisher => "foreign-publisher",
            IncidentKind::ForeignNode => "foreign-node",
            IncidentKind::StaleHold => "stale-hold",
            IncidentKind::StaleStop => "stale-stop",
            IncidentKind::PlantDied => "plant-died",
            IncidentKind::NonFiniteCommand => "non-finite-command",
            IncidentKind::CommandClamped => "command-clamped",
            IncidentKind::ControllerError => "controller-error",
            IncidentKind::LogFailed => "log-failed",
            IncidentKind::ReferenceRefused => "reference-refused",
            IncidentKind::ForeignReference => "foreign-reference",
            IncidentKind::ReferenceSwitched => "reference-switched",
            IncidentKind::SessionStart => "session-start",
            IncidentKind::PlantFinished => "plant-finished",
            IncidentKind::ControllerReset => "controller-reset",
            IncidentKind::StateResumed => "state-resumed",
            IncidentKind::Shutdown => "shutdown",
        }
    }
}

/// One fault or event.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Incident {
    /// What happened.
    pub kind: IncidentKind,
    /// Plant clock of the state concerned, or the last state's stamp (ns).
    pub stamp_ns: u64,
    /// Sequence of the state concerned (the last accepted one when no state is involved).
    pub state_sequence: u64,
    /// Seconds since the last state (stale, plant died), or the offending value; else 0.
    #[serde(deserialize_with = "kmpc_bus::messages::null_as_nan")]
    pub value: f64,
}
