//! A robot-side program that depends on `kmpc_bus` alone: a kinematic bicycle (wheelbase
//! 0.3 m) at 20 Hz that publishes its state and applies the daemon's commands. It stands for
//! the robot's own driver; `kmpc plant` is the full simulator.
//!
//! ```sh
//! target/release/kmpcd --config results/bus/kmpcd.toml &   # (scripts/run-all.sh writes it)
//! cargo run --release -p kmpc_bus --example robot -- robot 10
//! ```
//!
//! It publishes state `k` every 50 ms (the plant's node name is the one the daemon accepts,
//! [`BusConfig::plant_node_name`]), then applies the newest command that answers a state it
//! sent (a stop command from the daemon stops it) and prints the final pose.
//!
//! The robot side's safety rule (docs/bus.md, "When the controller is gone"): without a command
//! for `COMMAND_TIMEOUT` (kmpcd's default `safety.command_timeout`: its own stop deadline
//! `stop_after` = 0.5 s plus three periods) it stops, `v = 0` with the steering held, says so,
//! and stays stopped until a command answers a state sent after the stop. The third argument
//! sets the robot's name on the bus (`BusConfig::robot`), the fourth the iceoryx2 prefix, the
//! fifth its root directory (tests: an isolated bus).
use kmpc_bus::messages::STATE_FLAG_LAST;
use kmpc_bus::{Bus, BusConfig, CommandMode, RobotState};
use std::time::{Duration, Instant};

const TS: f64 = 0.05;
const WHEELBASE: f64 = 0.3;
/// Seconds without a command after which the robot stops.
const COMMAND_TIMEOUT: f64 = 0.5 + 3.0 * TS;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let robot = args.next().unwrap_or_else(|| "robot".into());
    let seconds: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10.0);
    let mut config = BusConfig {
        robot,
        ..BusConfig::default()
    };
    if let Some(prefix) = args.next() {
        config.iceoryx_prefix = prefix;
    }
    if let Some(root) = args.next() {
        config.root_path = Some(root.into());
    }
    let bus = Bus::new(&config, &config.plant_node_name())?;
    let states = bus.state_sender()?;
    let commands = bus.command_receiver()?;

    let steps = (seconds / TS).round() as u64;
    let (mut pose, mut input) = ([0.0f64; 3], [0.0f64; 2]);
    let (mut answered, mut stops) = (0u64, 0u64);
    let start = Instant::now();
    // the watchdog: when the last command came; while stopped, the first state sent after it
    let mut last_command: Option<Instant> = None;
    let mut stopped_from: Option<u64> = None;
    let mut timeouts = 0u64;
    for k in 0..=steps {
        states.send(RobotState {
            stamp_ns: start.elapsed().as_nanos() as u64,
            sequence: k,
            time: k as f64 * TS,
            x: pose[0],
            y: pose[1],
            theta: pose[2],
            v: input[0],
            delta: input[1],
            flags: if k == steps { STATE_FLAG_LAST } else { 0 },
        })?;
        // the tick: wait for the next period, then take the newest command
        let next = start + Duration::from_secs_f64((k + 1) as f64 * TS);
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
        while let Some(c) = commands.receive()? {
            last_command = Some(Instant::now());
            if let Some(from) = stopped_from {
                if c.state_sequence < from {
                    continue; // an answer from before the stop
                }
                stopped_from = None;
                println!(
                    "commands again (answering state {}): resuming",
                    c.state_sequence
                );
            }
            match CommandMode::from_u64(c.mode) {
                CommandMode::Stop => {
                    input = [0.0, 0.0];
                    stops += 1;
                }
                _ if c.state_sequence <= k && c.v.is_finite() && c.delta.is_finite() => {
                    input = [c.v, c.delta];
                    answered += u64::from(c.state_sequence == k);
                }
                _ => {}
            }
        }
        if stopped_from.is_none()
            && let Some(t) = last_command
            && t.elapsed().as_secs_f64() > COMMAND_TIMEOUT
        {
            println!(
                "no command for {:.3} s (command timeout {COMMAND_TIMEOUT} s): stopping (v = 0, \
                 δ held at {:.4} rad) until a controller answers again",
                t.elapsed().as_secs_f64(),
                input[1]
            );
            input[0] = 0.0;
            stopped_from = Some(k + 1);
            timeouts += 1;
        }
        // one Euler step of the kinematic bicycle under the applied input
        pose[0] += input[0] * pose[2].cos() * TS;
        pose[1] += input[0] * pose[2].sin() * TS;
        pose[2] += input[0] * input[1].tan() / WHEELBASE * TS;
    }
    println!(
        "{} states sent, {answered} answered in time, {stops} stop commands, {timeouts} stops \
         for no command; final pose X = {:.3} m, Y = {:.3} m, θ = {:.3} rad, v = {} m/s",
        steps + 1,
        pose[0],
        pose[1],
        pose[2],
        input[0]
    );
    Ok(())
}
