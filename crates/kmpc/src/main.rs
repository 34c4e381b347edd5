//! `kmpc`: the koopman-mpc command line.
use clap::Parser;

fn main() -> std::process::ExitCode {
    restore_default_sigpipe();
    let cli = kmpc::Cli::parse();
    match kmpc::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            // one line: the error and its causes
            let chain: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", chain.join(": "));
            if kmpcd::log::is_not_an_mcap_log(&e) {
                // bad input, like a bad command line (clap's status)
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}

/// Rust ignores SIGPIPE, so `kmpc ... | head` would panic on the closed pipe; a command-line
/// tool should just stop, as with the default disposition.
fn restore_default_sigpipe() {
    // SAFETY: setting a signal's disposition to its default at start-up, before any thread.
    #[allow(unsafe_code)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
