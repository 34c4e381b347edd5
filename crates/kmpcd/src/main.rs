//! `kmpcd`: the koopman-mpc daemon. Reads one TOML file, waits for robot states on the
//! iceoryx2 bus, answers each with a command, logs everything to MCAP. See docs/bus.md.
use anyhow::Result;
use std::ffi::OsString;
use std::path::PathBuf;

const ABOUT: &str =
    "The koopman-mpc daemon: answers robot states on the iceoryx2 bus with commands";

const LONG_ABOUT: &str = "\
Loads the model, the controller and the reference named in the configuration, then waits for
states on <prefix>/<robot>/state (an event service beside the publish-subscribe one wakes it;
no busy waiting). Each state is validated (non-finite or out-of-order states are rejected and
answered with a hold), the controller steps (solving when the self-trigger fires) and the
command goes out on <prefix>/<robot>/command with the sequence of the state it answers. Without
states for safety.hold_after_periods periods the last safe command is held; after
safety.stop_after seconds, or when the plant's process dies, a stop is commanded. Everything is
logged to MCAP (logging.path). SIGINT or SIGTERM stop it cleanly. `kmpc plant --config FILE`
runs a simulated robot from the same file.";

const USAGE: &str = "Usage: kmpcd --config <FILE> [--log <FILE>] [--check] [--json]";

const OPTIONS: &str = "\
Options:
      --config <FILE>  The configuration (kmpcd.toml: [bus], [model], [controller],
                       [reference], [safety], [logging], [live], [realtime], [plant])
      --log <FILE>     Write the MCAP log here instead of logging.path
      --check          Check the configuration, load the model, and exit
      --json           Print the summary at exit as JSON
  -h, --help           Print help (--help: more, -h: a summary)
  -V, --version        Print version";

/// The command line of kmpcd. (Four options, parsed here: the daemon's crate stays free of
/// the command-line parser that `kmpc` uses.)
#[derive(Debug, PartialEq)]
struct Args {
    config: PathBuf,
    log: Option<PathBuf>,
    check: bool,
    json: bool,
}

/// What the command line asks for.
#[derive(Debug, PartialEq)]
enum Invocation {
    Run(Args),
    /// `-h` (short) or `--help` (long).
    Help {
        long: bool,
    },
    Version,
}

/// Parses the arguments after the program's name. `--opt value` and `--opt=value` both work;
/// an unknown or repeated option, or a missing `--config`, is an error (exit status 2).
fn parse_args(args: impl IntoIterator<Item = OsString>) -> Result<Invocation, String> {
    let mut args = args.into_iter();
    let (mut config, mut log, mut check, mut json) = (None, None, false, false);
    while let Some(arg) = args.next() {
        let text = arg.to_string_lossy().into_owned();
        let (name, inline) = match text.split_once('=') {
            Some((name, _)) if name.starts_with("--") => {
                let value = arg.to_str().map(|t| t[name.len() + 1..].into());
                (name.to_string(), Some(value.unwrap_or_default()))
            }
            _ => (text.clone(), None),
        };
        let mut value = |slot: &mut Option<PathBuf>| -> Result<(), String> {
            if slot.is_some() {
                return Err(format!(
                    "the argument '{name} <FILE>' was given more than once"
                ));
            }
            let v: OsString = match inline.clone() {
                Some(v) => v,
                None => args
                    .next()
                    .ok_or_else(|| format!("a value is required for '{name} <FILE>'"))?,
            };
            if v.is_empty() {
                return Err(format!("a value is required for '{name} <FILE>'"));
            }
            *slot = Some(PathBuf::from(v));
            Ok(())
        };
        match name.as_str() {
            "--config" => value(&mut config)?,
            "--log" => value(&mut log)?,
            "--check" | "--json" if inline.is_some() => {
                return Err(format!("the flag '{name}' takes no value"));
            }
            "--check" => check = true,
            "--json" => json = true,
            "-h" => return Ok(Invocation::Help { long: false }),
            "--help" => return Ok(Invocation::Help { long: true }),
            "-V" | "--version" => return Ok(Invocation::Version),
            _ => return Err(format!("unexpected argument '{text}'")),
        }
    }
    let config = config.ok_or("the required argument '--config <FILE>' was not provided")?;
    Ok(Invocation::Run(Args {
        config,
        log,
        check,
        json,
    }))
}

fn help(long: bool) -> String {
    if long {
        format!("{ABOUT}\n\n{LONG_ABOUT}\n\n{USAGE}\n\n{OPTIONS}\n")
    } else {
        format!("{ABOUT}\n\n{USAGE}\n\n{OPTIONS}\n")
    }
}

fn run(args: &Args) -> Result<()> {
    let (mut config, text) = kmpcd::DaemonConfig::load(&args.config)?;
    for w in config.warnings()? {
        eprintln!("kmpcd: warning: {w}");
    }
    if let Some(log) = &args.log {
        config.logging.path = Some(log.clone());
    }
    if let Some(path) = config.logging.path.as_ref().filter(|_| args.check) {
        kmpcd::log::rotate::check_path(path)?;
    }
    if args.check {
        let (model, _) = kmpcd::tracker::load_model(&config)?;
        if let Some(w) = kmpcd::tracker::model_warning(&config, &model) {
            eprintln!("{w}");
        }
        kmpcd::tracker::build_tracker(&config, model)?;
        println!("{}: valid", args.config.display());
        return Ok(());
    }
    let summary = kmpcd::run(&config, &text)?;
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
    let args = match parse_args(std::env::args_os().skip(1)) {
        Ok(Invocation::Run(args)) => args,
        Ok(Invocation::Help { long }) => {
            print!("{}", help(long));
            return std::process::ExitCode::SUCCESS;
        }
        Ok(Invocation::Version) => {
            println!("kmpcd {}", env!("CARGO_PKG_VERSION"));
            return std::process::ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("error: {e}\n\n{USAGE}\n\nFor more information, try '--help'.");
            // bad usage, as clap's status for the other binary
            return std::process::ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("kmpcd: error: {}", chain.join(": "));
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Invocation, String> {
        parse_args(args.iter().map(OsString::from))
    }

    #[test]
    fn options_take_their_values_in_both_spellings() {
        let want = Invocation::Run(Args {
            config: "a.toml".into(),
            log: Some("b.mcap".into()),
            check: false,
            json: true,
        });
        assert_eq!(
            parse(&["--config", "a.toml", "--log", "b.mcap", "--json"]),
            Ok(want)
        );
        let Ok(Invocation::Run(args)) = parse(&["--json", "--config=a.toml", "--log=b.mcap"])
        else {
            panic!("parsed")
        };
        assert_eq!(
            (args.config.to_str(), args.log.as_deref()),
            (Some("a.toml"), Some("b.mcap".as_ref()))
        );
        let Ok(Invocation::Run(args)) = parse(&["--check", "--config", "x=y.toml"]) else {
            panic!("parsed")
        };
        assert!(args.check && !args.json && args.config.to_str() == Some("x=y.toml"));
    }

    #[test]
    fn help_and_version_win() {
        assert_eq!(parse(&["--help"]), Ok(Invocation::Help { long: true }));
        assert_eq!(
            parse(&["--config", "a", "-h"]),
            Ok(Invocation::Help { long: false })
        );
        assert_eq!(parse(&["-V"]), Ok(Invocation::Version));
        assert!(help(true).contains("--config <FILE>") && help(true).contains("SIGTERM"));
        assert!(!help(false).contains("SIGTERM"));
    }

    #[test]
    fn bad_command_lines_are_refused_with_the_reason() {
        let err = |a: &[&str]| parse(a).unwrap_err();
        assert!(err(&[]).contains("'--config <FILE>' was not provided"));
        assert!(err(&["--config"]).contains("a value is required for '--config"));
        assert!(err(&["--config="]).contains("a value is required"));
        assert!(err(&["--config", "a", "--config", "b"]).contains("more than once"));
        assert!(err(&["--config", "a", "--verbose"]).contains("unexpected argument '--verbose'"));
        assert!(err(&["--config", "a", "extra"]).contains("unexpected argument 'extra'"));
        assert!(err(&["--config", "a", "--json=1"]).contains("takes no value"));
    }
}
