//! What a `kmpc plant` run did: its `--json` summary, which `kmpc soak` reads back.

/// What a plant run did.
#[derive(Debug, Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub struct PlantSummary {
    /// States published.
    pub states: u64,
    /// Commands applied.
    pub commands: u64,
    /// Real-time ticks whose command did not answer the previous state: missed deadlines (a
    /// command later than the plant's next tick).
    pub late: u64,
    /// Real time: from publishing a state to receiving the first command that answers it, for
    /// the states answered before the tick after the next one (later answers are not
    /// measured; they are `late` anyway).
    pub latency: crate::latency::Latency,
    /// Real time: the longest time between two ticks (µs; `Ts` when the plant keeps time).
    pub max_tick_gap_us: f64,
    /// Real time: ticks that came more than `Ts / 2` after their due time (`Ts` after the
    /// previous tick): the plant itself was held up (its state went out late).
    pub late_ticks: u64,
    /// Daemon sessions whose commands were applied ([`kmpc_bus::Command::session`]).
    pub sessions: u64,
    /// Commands refused because a newer daemon session had already commanded.
    pub stale_session: u64,
    /// Real time: stops because no command came for `safety.command_timeout`.
    pub command_timeouts: u64,
    /// Real time: the longest silence (s, from the last command) at which the robot stopped;
    /// `None` without a stop. At most `command_timeout` + one period.
    pub max_silence_at_stop_s: Option<f64>,
    /// The final state.
    pub final_state: [f64; 3],
    /// True when a signal ended the run early.
    pub interrupted: bool,
}
