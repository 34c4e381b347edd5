//! `kmpc-ros2`: the bridge between a ROS 2 robot and `kmpcd`, on `ros2-client` (RustDDS,
//! native Rust, no ROS 2 install). A robot-side program on the bus like `kmpc plant`: it
//! turns `nav_msgs/Odometry` into the robot's state on the bus, and the daemon's commands into
//! `geometry_msgs/Twist`, `TwistStamped` or `ackermann_msgs/AckermannDriveStamped`; the
//! daemon's status goes out as `diagnostic_msgs/DiagnosticArray`, its plans as `nav_msgs/Path`,
//! and a `nav_msgs/Path` in becomes the daemon's reference. See docs/ros2.md.
mod bridge;
mod convert;
mod diagnostics;
mod gate;
mod msgs;

use anyhow::{Context, Result, bail};
use std::path::PathBuf;

const HELP: &str = "\
kmpc-ros2: the bridge between a ROS 2 robot and kmpcd (no ROS 2 install needed)

usage: kmpc-ros2 --config kmpcd.toml [--check] [--json]

Reads the run's configuration (the file kmpcd reads): [bus], controller.ts,
safety.command_timeout and the [ros2] table (domain_id, node_name, odom_topic,
command_topic, command = \"twist\" | \"twist-stamped\" | \"ackermann\", path_topic,
predicted_path_topic, diagnostics_topic, odom_frame, base_frame, wheelbase,
path_speed). Joins the bus as the robot (node kmpc-plant/<robot>) and DDS domain
domain_id as a ROS 2 node:

  odom_topic (nav_msgs/msg/Odometry, best effort)  -> the robot's state on the bus
  the daemon's commands                              -> command_topic (reliable)
  the daemon's status                                -> diagnostics_topic (1 Hz)
  the daemon's plan of each solve                    -> predicted_path_topic (nav_msgs/msg/Path)
  path_topic (nav_msgs/msg/Path)                     -> checked, sent to kmpcd (reference_path)

Twist: linear.x = v, angular.z = v tan(delta) / wheelbase. Without a command for
safety.command_timeout the robot is sent a stop (v = 0, steering held) until kmpcd
answers again. Bad messages are counted and reported, never fatal. SIGINT/SIGTERM end
it; --json prints a summary (counts, odometry -> command latency) at the end.
--check validates the configuration and exits.";

struct Args {
    config: PathBuf,
    check: bool,
    json: bool,
}

fn parse_args() -> Result<Option<Args>> {
    let mut config = None;
    let (mut check, mut json) = (false, false);
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--config" => {
                config = Some(PathBuf::from(args.next().context("--config needs a file")?))
            }
            "--check" => check = true,
            "--json" => json = true,
            "-h" | "--help" => return Ok(None),
            other => bail!("unknown argument {other:?} (see --help)"),
        }
    }
    let config = config.context("--config FILE is required (see --help)")?;
    Ok(Some(Args {
        config,
        check,
        json,
    }))
}

fn run() -> Result<()> {
    let Some(args) = parse_args()? else {
        println!("{HELP}");
        return Ok(());
    };
    let (daemon, _) = kmpcd::config::DaemonConfig::load(&args.config)?;
    if args.check {
        println!("configuration `{}` is valid", args.config.display());
        return Ok(());
    }
    let ts = daemon.controller.ts;
    let timeout = daemon.safety.command_timeout(ts);
    let ros = daemon.ros2.clone().unwrap_or_default();
    let summary = bridge::run(&daemon.bus, ts, timeout, ros)?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        eprintln!("kmpc-ros2: done: {summary:?}");
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("kmpc-ros2: error: {}", chain.join(": "));
            std::process::ExitCode::FAILURE
        }
    }
}
