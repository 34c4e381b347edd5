//! # kmpc — the koopman-mpc command line
//!
//! The top of the crate graph: the `kmpc` subcommands (one module each), their plots
//! ([`plot`]) and the file formats of data sets and models ([`npz`], [`dataset_files`],
//! [`model_file`], [`atomic_file`]). It uses the daemon's crate ([`kmpcd`]) for the plant,
//! the soak, `bench-bus` and `replay`, and the bus ([`kmpc_bus`]); nothing depends on it. The
//! only crate of the workspace with `clap` and `plotters`.
#![warn(missing_docs)]
use clap::{Parser, Subcommand};

pub mod atomic_file;
pub mod dataset_files;
pub mod model_file;
pub mod npz;
pub mod plot;

pub mod bench;
pub mod bench_bus;
pub mod bench_qps;
pub mod bench_viewer;
pub mod daemon;
pub mod dataset;
pub mod eso;
pub mod experiment;
pub mod import;
pub mod latency;
pub mod model;
pub mod overlay;
pub mod panels;
pub mod plant;
pub mod plant_summary;
pub mod reference_send;
pub mod replay;
pub mod robot_log_args;
pub mod rosbag;
pub mod run;
pub mod scenario;
pub mod scenario_args;
pub mod simulate;
pub mod soak;
pub mod verify;

/// koopman-mpc: learn a lifted (Koopman) model of a wheeled robot from data and track a
/// trajectory with it (ESO + self-triggered adaptive-horizon MPC).
#[derive(Debug, Parser)]
#[command(name = "kmpc", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate the paper's data set (train/val/test .npz files readable by numpy.load).
    Dataset(dataset::DatasetArgs),
    /// Extended state observer: gains, stability and ISS bound for a model (`kmpc eso certify`).
    Eso(eso::EsoArgs),
    /// Drive the simulated robot open loop with a reference's feed-forward input; write a CSV.
    Simulate(simulate::SimulateArgs),
    /// Run the simulated robot on the bus, beside kmpcd (real-time or lock-step).
    Plant(plant::PlantArgs),
    /// Closed-loop tracking on the simulated robot: MPC, APST-MPC or ESO-APST-MPC.
    Run(run::RunArgs),
    /// Time the controller: one N = 25 solve, the 20 s periodic-MPC circle.
    Bench(bench::BenchArgs),
    /// Reproduce the paper's closed-loop study (§5.2, Tables 4–5): `kmpc experiment paper`.
    #[command(subcommand)]
    Experiment(experiment::ExperimentArgs),
    /// Summarize a kmpcd log (MCAP); export CSV, or re-run the controller to verify it.
    Replay(replay::ReplayArgs),
    /// Send a running kmpcd a new reference path: `kmpc reference send path.csv`.
    #[command(subcommand)]
    Reference(reference_send::ReferenceArgs),
    /// Benchmark the bus: kmpcd's state-to-command latency, MCAP logging at 1 kHz.
    BenchBus(bench_bus::BenchBusArgs),
    /// Soak: the real-time plant and kmpcd with logging under CPU hogs; missed deadlines.
    Soak(soak::SoakArgs),
    /// Turn logs of your own robot (CSV of states and inputs) into a data set.
    Import(import::ImportArgs),
    /// Fit, evaluate (Table 3) and inspect lifted models: `kmpc model fit|eval|show`.
    #[command(subcommand)]
    Model(model::ModelArgs),
}

/// Runs one parsed command line.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Dataset(args) => dataset::run(&args),
        Command::Eso(args) => eso::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Plant(args) => plant::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Reference(args) => reference_send::run(&args),
        Command::BenchBus(args) => bench_bus::run(&args),
        Command::Soak(args) => soak::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Experiment(args) => experiment::run(&args),
        Command::Bench(args) => bench::run(&args),
        Command::Import(args) => import::run(&args),
        Command::Model(args) => model::run(&args),
    }
}
