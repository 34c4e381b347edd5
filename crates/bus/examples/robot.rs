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
use kmpc_bus::messages::STATE_FLAG_LAST;
use kmpc_bus::{Bus, BusConfig, CommandMode, RobotState};
use std::time::{Duration, Instant};

const TS: f64 = 0.05;
const WHEELBASE: f64 = 0.3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let robot = args.next().unwrap_or_else(|| "robot".into());
    let seconds: f64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(10.0);
    let config = BusConfig {
        robot,
        ..BusConfig::default()
    };
    let bus = Bus::new(&config, &config.plant_node_name())?;
    let states = bus.state_sender()?;
    let commands = bus.command_receiver()?;

    let steps = (seconds / TS).round() as u64;
    let (mut pose, mut input) = ([0.0f64; 3], [0.0f64; 2]);
    let (mut answered, mut stops) = (0u64, 0u64);
    let start = Instant::now();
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
        // one Euler step of the kinematic bicycle under the applied input
        pose[0] += input[0] * pose[2].cos() * TS;
        pose[1] += input[0] * pose[2].sin() * TS;
        pose[2] += input[0] * input[1].tan() / WHEELBASE * TS;
    }
    println!(
        "{} states sent, {answered} answered in time, {stops} stop commands; final pose \
         X = {:.3} m, Y = {:.3} m, θ = {:.3} rad",
        steps + 1,
        pose[0],
        pose[1],
        pose[2]
    );
    Ok(())
}
