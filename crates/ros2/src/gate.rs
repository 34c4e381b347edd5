//! The robot side's rules for the daemon's commands (docs/bus.md): one daemon session at a
//! time, and a stop when the commands stop.
use kmpc_bus::Command;

/// What to do with a command from the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Send it to the robot.
    Apply,
    /// Send it; it ends a stop for no command (say so).
    Resume,
    /// Of an older daemon session than the current one: refused.
    StaleSession,
    /// An answer to a state from before a stop for no command: not sent.
    BeforeStop,
}

/// The rules: a command of a newer session (a restarted daemon) becomes current and older
/// sessions are refused; after `timeout` s without a command the robot is stopped (`v = 0`,
/// `δ` held) until a command answers a state published after the stop. Times are seconds on
/// any monotonic clock; before the first command nothing is timed.
#[derive(Debug, Clone)]
pub struct CommandGate {
    timeout: f64,
    session: Option<u64>,
    last: Option<f64>,
    stopped_from: Option<u64>,
    /// Commands refused for their session.
    pub stale_sessions: u64,
    /// Stops for no command.
    pub timeouts: u64,
}

impl CommandGate {
    /// Rules with a command timeout of `timeout` s.
    pub fn new(timeout: f64) -> Self {
        Self {
            timeout,
            session: None,
            last: None,
            stopped_from: None,
            stale_sessions: 0,
            timeouts: 0,
        }
    }

    /// A command `c` arrived at `now`.
    pub fn on_command(&mut self, now: f64, c: &Command) -> Verdict {
        if self.session.is_some_and(|s| c.session < s) {
            self.stale_sessions += 1;
            return Verdict::StaleSession;
        }
        self.session = Some(c.session);
        self.last = Some(now);
        match self.stopped_from {
            Some(from) if c.state_sequence < from => Verdict::BeforeStop,
            Some(_) => {
                self.stopped_from = None;
                Verdict::Resume
            }
            None => Verdict::Apply,
        }
    }

    /// At `now`, before the state `next_state` goes out: `Some(silence)` when the robot
    /// stops now, `silence` s after the last command.
    pub fn on_tick(&mut self, now: f64, next_state: u64) -> Option<f64> {
        let last = self.last?;
        if self.stopped_from.is_none() && now - last > self.timeout {
            self.stopped_from = Some(next_state);
            self.timeouts += 1;
            Some(now - last)
        } else {
            None
        }
    }

    /// True while stopped for no command.
    pub fn stopped(&self) -> bool {
        self.stopped_from.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn command(session: u64, state_sequence: u64) -> Command {
        Command {
            session,
            state_sequence,
            ..Command::default()
        }
    }

    #[test]
    fn sessions_and_the_command_timeout() {
        let mut g = CommandGate::new(0.65);
        assert_eq!(g.on_tick(10.0, 0), None, "nothing timed before a command");
        assert_eq!(g.on_command(0.0, &command(5, 0)), Verdict::Apply);
        assert_eq!(g.on_command(0.05, &command(4, 1)), Verdict::StaleSession);
        assert_eq!(g.stale_sessions, 1);
        assert_eq!(g.on_command(0.1, &command(6, 0)), Verdict::Apply);
        assert_eq!(g.on_tick(0.7, 3), None);
        assert_eq!(g.on_tick(0.8, 4), Some(0.8 - 0.1));
        assert!(g.stopped());
        assert_eq!(g.on_tick(0.9, 5), None, "one stop");
        // an answer still queued from before the stop does not restart the wheels
        assert_eq!(g.on_command(0.95, &command(6, 3)), Verdict::BeforeStop);
        assert_eq!(g.on_command(1.0, &command(6, 4)), Verdict::Resume);
        assert!(!g.stopped());
        assert_eq!(g.timeouts, 1);
    }
}
