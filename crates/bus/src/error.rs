//! The bus's one error type: a bad `[bus]` value, a refused port, a failed iceoryx2 call.
use std::fmt::Debug;

/// What can go wrong on the bus. A refused port names the node that holds the slot.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// A `[bus]` value outside its allowed range, in the wording of every configuration check
    /// of the workspace (``invalid `field` = value: allowed range``, as `sim::invalid`'s).
    #[error("invalid `{field}` = {value}: allowed {allowed}")]
    InvalidConfig {
        /// The field with its table, e.g. `bus.robot`.
        field: String,
        /// The rejected value, formatted.
        value: String,
        /// The allowed range in words.
        allowed: String,
    },
    /// Somebody publishes on the topic already: each topic has one writer.
    #[error(
        "cannot publish on {service:?}: it already has a publisher, of {holders}; each topic \
         has one writer (docs/bus.md, \"Trust model\")"
    )]
    PublisherTaken {
        /// The service's name.
        service: String,
        /// The holders of the slot (node name and pid each).
        holders: String,
    },
    /// The service exists with more publisher slots than ours: another process created it.
    #[error(
        "the service {service:?} was created with {slots} publisher slots, not {expected}: a \
         process with an old or foreign configuration created it (docs/bus.md, \"Trust \
         model\"); stop it, then remove the service"
    )]
    ForeignService {
        /// The service's name.
        service: String,
        /// Its publisher slots.
        slots: usize,
        /// Ours ([`crate::config::PUBLISHERS_PER_SERVICE`]).
        expected: usize,
    },
    /// A node kind that the `[bus] reference_senders` list does not name tried to send
    /// reference paths (the daemon would refuse every one).
    #[error(
        "the node kind {kind:?} may not send reference paths: `bus.reference_senders` allows \
         {allowed}"
    )]
    ReferenceKindRefused {
        /// The kind asked for.
        kind: String,
        /// The kinds allowed, listed.
        allowed: String,
    },
    /// A reference path with more points than a message holds.
    #[error("a reference path of {points} points is too long: a message holds at most {max}")]
    PathTooLong {
        /// Points given.
        points: usize,
        /// [`crate::messages::REFERENCE_PATH_POINTS`].
        max: usize,
    },
    /// Nobody reads the service a sample was meant for (the daemon is not running there).
    #[error("nobody subscribes to {service:?}: is kmpcd running on this bus?")]
    NoSubscriber {
        /// The service's name.
        service: String,
    },
    /// An iceoryx2 call failed: what was tried, and iceoryx2's error.
    #[error("{what}: {detail}")]
    Iceoryx {
        /// What was tried, e.g. `cannot publish`.
        what: String,
        /// iceoryx2's error, debug-formatted (its errors have no `Display` worth showing).
        detail: String,
    },
}

impl BusError {
    /// [`BusError::InvalidConfig`] of `field` = `value` outside `allowed`.
    pub fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        BusError::InvalidConfig {
            field: field.into(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    /// A mapper of an iceoryx2 error to [`BusError::Iceoryx`] with `what` in front. `what`
    /// becomes a `String` only when there is an error: `Sender::send` and `Receiver::receive`
    /// map theirs on every sample of the control loop, and allocate nothing when they succeed.
    pub(crate) fn iceoryx<E: Debug>(what: impl Into<String>) -> impl FnOnce(E) -> BusError {
        move |e| BusError::Iceoryx {
            what: what.into(),
            detail: format!("{e:?}"),
        }
    }
}

/// The bus's results.
pub type Result<T, E = BusError> = std::result::Result<T, E>;
