//! `kmpc`: the koopman-mpc command line.
use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = bridge::cli::Cli::parse();
    match bridge::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // one line: the error and its causes
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            std::process::ExitCode::FAILURE
        }
    }
}
