//! `kmpcd`: the koopman-mpc daemon. Reads one TOML file, waits for robot states on the
//! iceoryx2 bus, answers each with a command, logs everything to MCAP. See docs/bus.md.
use anyhow::Result;
use clap::Parser;
use std::path::PathBuf;

/// The koopman-mpc daemon: tracks a reference with APST-MPC for a robot on the iceoryx2 bus.
#[derive(Debug, Parser)]
#[command(
    name = "kmpcd",
    version,
    about = "The koopman-mpc daemon: answers robot states on the iceoryx2 bus with commands",
    long_about = "Loads the model, the controller and the reference named in the configuration, \
                  then waits for states on <prefix>/<robot>/state (an event service beside the \
                  publish-subscribe one wakes it; no busy waiting). Each state is validated \
                  (non-finite or out-of-order states are rejected and answered with a hold), \
                  the controller steps (solving when the self-trigger fires) and the command \
                  goes out on <prefix>/<robot>/command with the sequence of the state it \
                  answers. Without states for safety.hold_after_periods periods the last safe \
                  command is held; after safety.stop_after seconds, or when the plant's process \
                  dies, a stop is commanded. Everything is logged to MCAP (logging.path). \
                  SIGINT or SIGTERM stop it cleanly. `kmpc plant --config FILE` runs a \
                  simulated robot from the same file."
)]
struct Args {
    /// The configuration (kmpcd.toml: [bus], [model], [controller], [reference], [safety],
    /// [logging], [plant]).
    #[arg(long)]
    config: PathBuf,
    /// Write the MCAP log here instead of logging.path.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Check the configuration, load the model, and exit.
    #[arg(long)]
    check: bool,
    /// Print the summary at exit as JSON.
    #[arg(long)]
    json: bool,
}

fn run(args: &Args) -> Result<()> {
    let (mut config, text) = bridge::daemon::DaemonConfig::load(&args.config)?;
    if let Some(log) = &args.log {
        config.logging.path = Some(log.clone());
    }
    if args.check {
        let (model, _) = bridge::daemon::run::load_model(&config)?;
        bridge::daemon::run::build_tracker(&config, model)?;
        println!("{}: valid", args.config.display());
        return Ok(());
    }
    let summary = bridge::daemon::run(&config, &text)?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        eprintln!(
            "kmpcd: stopped: {} states, {} commands, {} faults, {} log records ({} dropped){}",
            summary.states,
            summary.commands,
            summary.faults,
            summary.log_records,
            summary.log_dropped,
            if summary.log_failed {
                "; writing the log failed: it ends at its last complete chunk"
            } else {
                ""
            }
        );
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("kmpcd: error: {}", chain.join(": "));
            std::process::ExitCode::FAILURE
        }
    }
}
