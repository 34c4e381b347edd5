//! `kmpc reference send PATH.csv`: a new reference path for a running kmpcd, over the bus's
//! `<prefix>/<robot>/reference_path` service (docs/bus.md, "A new reference").
//!
//! The CSV is read by the reader of every CSV reference (`sim::reference::parse_points_csv`:
//! `t,X,Y` rows, a header naming the columns or none) and checked by the daemon's own rules
//! ([`kmpcd::core::reference::check_path`]) on the controller of `--config`, so that a path
//! the daemon would refuse is refused here with the same reason and never sent. The bus has
//! no acknowledgement: the command watches the daemon's reference points
//! (`<prefix>/<robot>/reference`, one per control step) for the path's first point at its
//! time 0, which the daemon publishes at the step of the switch, and says whether it came
//! within `--wait`. A path that the daemon refuses (another configuration than `--config`)
//! is said on kmpcd's stderr (`kmpcd: reference path N refused …`) and in its log
//! (`/reference/update`, a `reference-refused` fault).
use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use kmpc_bus::config::REFERENCE_CLI_KIND;
use kmpc_bus::{PathSender, ReferencePoint};
use kmpcd::config::DaemonConfig;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// `kmpc reference …`.
#[derive(Debug, Subcommand)]
pub enum ReferenceArgs {
    /// Send a new reference path (a CSV of t,X,Y points) to a running kmpcd.
    Send(SendArgs),
}

/// Options of `kmpc reference send`.
#[derive(Debug, Args)]
#[command(
    after_long_help = "Reads PATH.csv as `kmpc run --reference csv:PATH` and \
                  `[reference.path] kind = \"csv\"` do (t,X,Y points; times strictly \
                  increasing), checks it as kmpcd will (at least two points, finite, the \
                  input box of the configuration's controller can follow it) and publishes it \
                  on <prefix>/<robot>/reference_path as the node kmpc-reference/<robot>. \
                  kmpcd switches to it at its next control step, where the path's first point \
                  is; this command waits for that step's reference point (--wait) and says \
                  whether it came. Exit status 1 when the path is refused here, no daemon \
                  listens, or the switch was not seen in time."
)]
pub struct SendArgs {
    /// The path: a CSV of t,X,Y points (at most 1024).
    pub path: PathBuf,
    /// The daemon's configuration (kmpcd.toml: its [bus] and [controller]); the defaults
    /// without it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seconds to wait for the daemon to switch (0: do not wait).
    #[arg(long, default_value_t = 2.0)]
    pub wait: f64,
    /// Print the outcome as JSON.
    #[arg(long)]
    pub json: bool,
}

/// What `kmpc reference send` did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SendOutcome {
    /// Points sent.
    pub points: usize,
    /// The path's sequence number (the daemon's log names it).
    pub sequence: u64,
    /// The service it went to.
    pub service: String,
    /// The step at which the daemon switched to it, when that was seen within the wait.
    pub switched_at_step: Option<u64>,
}

/// Runs `kmpc reference …`.
pub fn run(args: &ReferenceArgs) -> Result<()> {
    match args {
        ReferenceArgs::Send(a) => {
            let config = match &a.config {
                Some(path) => DaemonConfig::load(path)?.0,
                None => DaemonConfig::default(),
            };
            let points = read_path(a)?;
            let outcome = send(&config, &points, Duration::from_secs_f64(a.wait.max(0.0)))?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&outcome)?);
            } else {
                print_outcome(&outcome, a.wait);
            }
            if a.wait > 0.0 && outcome.switched_at_step.is_none() {
                bail!(
                    "kmpcd did not switch to the path within {} s: it refused it (its stderr \
                     and its log's /reference/update say why) or no state arrived",
                    a.wait
                );
            }
            Ok(())
        }
    }
}

/// The CSV's points, refused (with the daemon's reason) when the daemon would refuse them.
fn read_path(a: &SendArgs) -> Result<Vec<[f64; 3]>> {
    let text = std::fs::read_to_string(&a.path)
        .with_context(|| format!("cannot read the reference CSV `{}`", a.path.display()))?;
    sim::reference::parse_points_csv(&text)
        .with_context(|| format!("reference CSV `{}`", a.path.display()))
}

fn print_outcome(o: &SendOutcome, wait: f64) {
    println!(
        "sent reference path {} ({} points) on {:?}",
        o.sequence, o.points, o.service
    );
    match o.switched_at_step {
        Some(k) => println!("kmpcd switched to it at step {k}"),
        None if wait > 0.0 => println!("kmpcd did not switch to it within {wait} s"),
        None => println!("not waiting: kmpcd's stderr and log say whether it took it"),
    }
}

/// Checks `points` by the daemon's rules for `config`'s controller, publishes them, and waits
/// up to `wait` for the daemon's reference point at the path's first point (module docs).
pub fn send(config: &DaemonConfig, points: &[[f64; 3]], wait: Duration) -> Result<SendOutcome> {
    kmpcd::core::reference::check_path(points, &config.controller)
        .map_err(|why| anyhow::anyhow!("kmpcd would refuse this path: {why}"))?;
    let mut sender = PathSender::new(&config.bus, REFERENCE_CLI_KIND)?;
    // subscribed before sending, so that the switch's point cannot be missed
    let references = sender.bus().reference_receiver()?;
    let sequence = sender.send(kmpcd::log::writer::wall_ns(), points)?;
    let first = points[0];
    let is_switch = |r: &ReferencePoint| {
        r.time == 0.0 && (r.x - first[1]).abs() <= 1e-9 && (r.y - first[2]).abs() <= 1e-9
    };
    let deadline = Instant::now() + wait;
    let mut switched_at_step = None;
    while switched_at_step.is_none() && Instant::now() < deadline {
        while let Some(r) = references.receive()? {
            if is_switch(&r) {
                switched_at_step = Some(r.sequence);
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(SendOutcome {
        points: points.len(),
        sequence,
        service: config.bus.service_name(kmpc_bus::services::REFERENCE_PATH),
        switched_at_step,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use kmpc_bus::Bus;
    use kmpc_bus::services::remove_shared_memory;

    fn config(prefix: &str, root: &std::path::Path) -> DaemonConfig {
        DaemonConfig {
            bus: kmpc_bus::BusConfig {
                robot: "send".into(),
                iceoryx_prefix: prefix.into(),
                root_path: Some(root.to_path_buf()),
                ..kmpc_bus::BusConfig::default()
            },
            ..DaemonConfig::default()
        }
    }

    const PATH: [[f64; 3]; 3] = [[0.0, 1.0, 2.0], [2.0, 1.5, 2.0], [4.0, 2.0, 2.0]];

    /// A stand-in for the daemon's side of the bus: it takes one path and publishes the
    /// reference point of the switch (or, with `switch` false, an unrelated one).
    #[test]
    fn a_path_is_sent_and_the_switch_seen_or_its_absence_reported() {
        let prefix = format!("kmpcrefsend{}_", std::process::id());
        let dir = tempfile::tempdir().unwrap();
        let config = config(&prefix, &dir.path().join("iceoryx2"));
        for switch in [true, false] {
            let (ready, is_ready) = std::sync::mpsc::channel();
            let bus = config.bus.clone();
            let stand_in = std::thread::spawn(move || {
                // (iceoryx2's ports stay on the thread that made them)
                let daemon = Bus::new(&bus, &bus.daemon_node_name()).unwrap();
                let paths = daemon.reference_path_receiver().unwrap();
                let points = daemon.reference_sender().unwrap();
                ready.send(()).unwrap();
                let deadline = Instant::now() + Duration::from_secs(10);
                while Instant::now() < deadline {
                    if let Some((p, _)) = paths.receive_from().unwrap() {
                        let first = p.points[0];
                        // the reference points keep coming, one per step
                        for k in 40..400u64 {
                            let (x, y) = if switch && k >= 42 {
                                (first.x, first.y)
                            } else {
                                (9.0, 9.0)
                            };
                            let time = if k >= 42 { (k - 42) as f64 * 0.05 } else { 3.0 };
                            let r = ReferencePoint {
                                sequence: k,
                                time,
                                x,
                                y,
                                ..ReferencePoint::default()
                            };
                            points.send(r).unwrap();
                            std::thread::sleep(Duration::from_millis(2));
                        }
                        return p.to_points().unwrap();
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                panic!("no path arrived");
            });
            is_ready.recv().unwrap();
            let outcome = send(&config, &PATH, Duration::from_millis(600)).unwrap();
            assert_eq!(stand_in.join().unwrap(), PATH);
            assert_eq!(outcome.points, 3);
            assert_eq!(outcome.service, "kmpc/send/reference_path");
            assert_eq!(outcome.switched_at_step, switch.then_some(42));
        }
        // no daemon: nothing subscribes, nothing is sent
        let e = send(&config, &PATH, Duration::ZERO).unwrap_err();
        assert!(format!("{e:#}").contains("is kmpcd running"), "{e:#}");
        remove_shared_memory(&prefix);
    }

    #[test]
    fn a_path_the_daemon_would_refuse_is_refused_here_with_its_reason() {
        let dir = tempfile::tempdir().unwrap();
        let config = config("kmpcrefsendno_", &dir.path().join("iceoryx2"));
        let fast = [[0.0, 0.0, 0.0], [1.0, 50.0, 0.0]];
        let e = send(&config, &fast, Duration::ZERO).unwrap_err();
        assert!(
            format!("{e:#}").contains("kmpcd would refuse this path: the input box"),
            "{e:#}"
        );
        let csv = dir.path().join("bad.csv");
        std::fs::write(&csv, "t,X,Y\n0,0,0\n0,1,0\n").unwrap();
        let args = SendArgs {
            path: csv,
            config: None,
            wait: 0.0,
            json: false,
        };
        let e = read_path(&args).unwrap_err();
        assert!(format!("{e:#}").contains("line 3"), "{e:#}");
        assert_eq!(
            remove_shared_memory("kmpcrefsendno_"),
            0,
            "nothing was opened"
        );
    }
}
