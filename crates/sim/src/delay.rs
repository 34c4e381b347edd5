//! The command delay of a real robot (docs/design.md#a-realistic-robot): the command sent at
//! step k becomes the actuators' target at step k + d, `d = 0 ..= 5`.
use crate::invalid::{InvalidValue, check_count};
use crate::{Input, SimError};

/// The longest command delay (steps).
pub const MAX_DELAY: usize = 5;

/// Checks a command delay `d ∈ 0 ..= MAX_DELAY` steps.
pub fn check_delay(field: &str, steps: usize) -> Result<(), SimError> {
    check_count(field, steps, 0, MAX_DELAY).map_err(|e: InvalidValue| e.into())
}

/// A delay line of `d` steps: what is pushed at step k comes out at step k + d. Before the
/// first d commands arrive it gives the robot's initial command (standing still: zero).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandDelay {
    queue: [Input; MAX_DELAY + 1],
    steps: usize,
    head: usize,
}

impl CommandDelay {
    /// A delay of `steps ≤ MAX_DELAY` (clamped), initially full of `initial`.
    pub fn new(steps: usize, initial: Input) -> Self {
        Self {
            queue: [initial; MAX_DELAY + 1],
            steps: steps.min(MAX_DELAY),
            head: 0,
        }
    }

    /// The delay (steps).
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Sends `u` at this step; returns the command that arrives now (sent `d` steps ago).
    pub fn push(&mut self, u: Input) -> Input {
        if self.steps == 0 {
            return u;
        }
        let out = self.queue[self.head];
        self.queue[self.head] = u;
        self.head = (self.head + 1) % self.steps;
        out
    }

    /// The commands in flight, oldest (the next to arrive) first.
    pub fn in_flight(&self) -> impl Iterator<Item = Input> + '_ {
        (0..self.steps).map(move |i| self.queue[(self.head + i) % self.steps])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_delay_queue_by_hand() {
        let u = |k: usize| Input::new(k as f64, -(k as f64));
        let mut none = CommandDelay::new(0, Input::zeros());
        assert_eq!(none.push(u(3)), u(3));
        let mut d = CommandDelay::new(2, Input::zeros());
        assert_eq!(d.push(u(1)), Input::zeros());
        assert_eq!(d.push(u(2)), Input::zeros());
        assert_eq!(d.in_flight().collect::<Vec<_>>(), vec![u(1), u(2)]);
        assert_eq!(d.push(u(3)), u(1));
        assert_eq!(d.push(u(4)), u(2));
        assert_eq!(d.push(u(5)), u(3));
        assert_eq!(d.in_flight().collect::<Vec<_>>(), vec![u(4), u(5)]);
        let mut longest = CommandDelay::new(MAX_DELAY, Input::zeros());
        let out: Vec<Input> = (1..=8).map(|k| longest.push(u(k))).collect();
        assert_eq!(out[MAX_DELAY], u(1));
        assert_eq!(out[7], u(3));
    }

    #[test]
    fn a_delay_out_of_range_names_the_field() {
        let e = check_delay("plant.delay", 6).unwrap_err().to_string();
        assert!(e.contains("plant.delay") && e.contains("0 ..= 5"), "{e}");
        assert!(check_delay("plant.delay", 5).is_ok());
    }
}
