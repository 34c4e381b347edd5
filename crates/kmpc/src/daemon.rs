//! The kmpcd that `kmpc bench-bus` and `kmpc soak` start: the binary beside this executable,
//! on a configuration file of their own, its stderr in a file, stopped with SIGINT (as Ctrl-C
//! would) when done or dropped.
use anyhow::{Context, Result, bail};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// What kmpcd prints on stderr once its control loop runs.
const READY: &str = "kmpcd: ready";

/// How long a dropped daemon has to exit after SIGINT before it is killed.
const EXIT_GRACE: Duration = Duration::from_secs(10);

/// A running kmpcd, stopped with SIGINT (then SIGKILL after [`EXIT_GRACE`]) when dropped.
pub struct Daemon {
    child: Option<Child>,
    stderr: PathBuf,
}

/// The kmpcd binary beside this executable.
pub fn kmpcd_path() -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let kmpcd = exe.with_file_name("kmpcd");
    if !kmpcd.is_file() {
        bail!(
            "kmpcd is not built next to {} (cargo build -p kmpc -p kmpcd)",
            exe.display()
        );
    }
    Ok(kmpcd)
}

impl Daemon {
    /// Starts `kmpcd --config CONFIG` with its stderr written to `stderr`; with `json`, also
    /// `--json` with its stdout kept for [`Daemon::stop`] (its summary).
    pub fn start(config: &Path, stderr: &Path, json: bool) -> Result<Self> {
        let kmpcd = kmpcd_path()?;
        let mut cmd = std::process::Command::new(&kmpcd);
        cmd.arg("--config").arg(config);
        if json {
            cmd.arg("--json").stdout(Stdio::piped());
        } else {
            cmd.stdout(Stdio::null());
        }
        let err = std::fs::File::create(stderr)
            .with_context(|| format!("cannot create {}", stderr.display()))?;
        let child = cmd
            .stderr(err)
            .spawn()
            .with_context(|| format!("cannot start {}", kmpcd.display()))?;
        Ok(Self {
            child: Some(child),
            stderr: stderr.to_path_buf(),
        })
    }

    /// Its process id.
    pub fn pid(&self) -> i32 {
        self.child.as_ref().map_or(0, |c| c.id() as i32)
    }

    /// What it has written on stderr so far.
    pub fn stderr_text(&self) -> String {
        std::fs::read_to_string(&self.stderr).unwrap_or_default()
    }

    /// Its exit status if it has exited.
    pub fn exited(&mut self) -> Result<Option<ExitStatus>> {
        match &mut self.child {
            Some(c) => Ok(c.try_wait()?),
            None => bail!("kmpcd was already stopped"),
        }
    }

    /// Waits until its control loop runs (it says so on stderr); an error if it exits first or
    /// is not ready within `timeout`. States sent before that would be answered late.
    pub fn wait_ready(&mut self, timeout: Duration) -> Result<()> {
        let until = Instant::now() + timeout;
        loop {
            let text = self.stderr_text();
            if text.contains(READY) {
                return Ok(());
            }
            if let Some(status) = self.exited()? {
                bail!("kmpcd exited at start ({status}): {text}");
            }
            if Instant::now() > until {
                bail!(
                    "kmpcd did not get ready within {} s: {text}",
                    timeout.as_secs()
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Stops it with SIGINT and waits; its exit status and what it wrote on stdout (its
    /// summary, when started with `json`).
    pub fn stop(mut self) -> Result<(ExitStatus, String)> {
        let mut child = self.child.take().context("kmpcd was already stopped")?;
        interrupt(&child);
        let mut out = String::new();
        if let Some(mut stdout) = child.stdout.take() {
            stdout.read_to_string(&mut out)?;
        }
        Ok((child.wait()?, out))
    }
}

/// SIGINT to `child`, which has not been waited for (its pid is still its own).
fn interrupt(child: &Child) {
    // SAFETY: kill(2) on our own child's pid, which stays reserved until we wait for it.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let Some(mut child) = self.child.take() else {
            return;
        };
        interrupt(&child);
        let until = Instant::now() + EXIT_GRACE;
        while Instant::now() < until {
            if let Ok(Some(_)) = child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
}
