//! Helpers of the end-to-end tests: the built binaries, one isolated bus per test (its own
//! iceoryx2 prefix and root directory, shared memory removed afterwards), processes that are
//! killed when a test ends, and configuration files.
#![warn(missing_docs)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

/// The directory of the built `kmpc` and `kmpcd`: `KMPC_BIN_DIR`, else the profile directory
/// of this test executable (`target/debug`). The binaries are built once per test run with
/// `cargo build --profile test -p kmpc -p kmpcd` unless `KMPC_BIN_DIR` is set.
pub fn bin_dir() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        if let Some(dir) = std::env::var_os("KMPC_BIN_DIR") {
            return PathBuf::from(dir);
        }
        let exe = std::env::current_exe().expect("test executable path");
        let dir = exe
            .parent()
            .and_then(Path::parent)
            .expect("target/<profile>/deps/<test>")
            .to_path_buf();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let status = Command::new(cargo)
            .args(["build", "--profile", "test", "-p", "kmpc", "-p", "kmpcd"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .expect("run cargo build for kmpc and kmpcd");
        assert!(status.success(), "cargo build -p kmpc -p kmpcd failed");
        for name in ["kmpc", "kmpcd"] {
            assert!(
                dir.join(name).exists(),
                "{} was not built",
                dir.join(name).display()
            );
        }
        dir
    })
    .clone()
}

/// Path of a built binary.
pub fn bin(name: &str) -> PathBuf {
    bin_dir().join(name)
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// One test's bus and files: a temporary directory and a unique iceoryx2 prefix; dropping it
/// removes the shared memory and kills the processes it started.
pub struct Sandbox {
    /// Files of the test (configurations, logs, iceoryx2's root directory).
    pub dir: tempfile::TempDir,
    /// The iceoryx2 global prefix.
    pub prefix: String,
    children: Vec<Child>,
}

impl Sandbox {
    /// A fresh sandbox named after the test.
    pub fn new(name: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let short: String = name
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .take(8)
            .collect();
        let prefix = format!("kt{}{}{}_", short, std::process::id(), n);
        Self {
            dir: tempfile::tempdir().expect("temporary directory"),
            prefix,
            children: Vec::new(),
        }
    }

    /// A path inside the sandbox.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    /// The `[bus]` table of this sandbox.
    pub fn bus_toml(&self) -> String {
        format!(
            "[bus]\nrobot = \"e2e\"\niceoryx_prefix = \"{}\"\nroot_path = \"{}\"\n",
            self.prefix,
            self.path("iceoryx2").display()
        )
    }

    /// Writes `kmpcd.toml` = the bus table + `rest`; returns its path.
    pub fn write_config(&self, name: &str, rest: &str) -> PathBuf {
        let path = self.path(name);
        std::fs::write(&path, format!("{}{}", self.bus_toml(), rest)).expect("write config");
        path
    }

    /// The bus configuration, for a test's own node.
    pub fn bus_config(&self) -> kmpc_bus::BusConfig {
        kmpc_bus::BusConfig {
            robot: "e2e".into(),
            iceoryx_prefix: self.prefix.clone(),
            root_path: Some(self.path("iceoryx2")),
            ..kmpc_bus::BusConfig::default()
        }
    }

    /// Starts `kmpcd --config CONFIG` and waits until it says it is ready; its stderr is
    /// forwarded to this test's stderr.
    pub fn start_daemon(&mut self, config: &Path) -> Proc {
        let mut p = self.spawn(
            Command::new(bin("kmpcd")).arg("--config").arg(config),
            "kmpcd",
        );
        p.wait_for_line("kmpcd: ready", Duration::from_secs(60));
        p
    }

    /// Starts `kmpc plant --config CONFIG EXTRA…` in the background.
    pub fn start_plant(&mut self, config: &Path, extra: &[&str]) -> Proc {
        self.spawn(
            Command::new(bin("kmpc"))
                .arg("plant")
                .arg("--config")
                .arg(config)
                .args(extra),
            "plant",
        )
    }

    /// Starts `cmd` (stdout discarded) as a child of the sandbox; each stderr line goes to this
    /// test's stderr as `[TAG] line` and to the [`Proc`] for [`Proc::wait_for_line`].
    fn spawn(&mut self, cmd: &mut Command, tag: &str) -> Proc {
        let mut child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("start {tag}: {e:?}"));
        let stderr = child.stderr.take().expect("stderr");
        let (tx, rx) = channel();
        let tag = tag.to_string();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                eprintln!("[{tag}] {line}");
                let _ = tx.send(line);
            }
        });
        let pid = child.id();
        self.children.push(child);
        Proc { pid, lines: rx }
    }

    /// Waits for the process `p` to exit (at most `timeout`); returns its exit code.
    pub fn wait(&mut self, p: &Proc, timeout: Duration) -> Option<i32> {
        let i = self.children.iter().position(|c| c.id() == p.pid)?;
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if let Some(status) = self.children[i].try_wait().expect("try_wait") {
                return status.code();
            }
            if std::time::Instant::now() > deadline {
                panic!("process {} did not exit within {timeout:?}", p.pid);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// SIGKILL to `p`, directly (no helper process in between).
    pub fn kill(&mut self, p: &Proc) {
        if let Some(c) = self.children.iter_mut().find(|c| c.id() == p.pid) {
            c.kill().expect("SIGKILL");
        }
    }

    /// Sends a signal (`"INT"`, `"TERM"`, `"KILL"`) to `p`.
    pub fn signal(&self, p: &Proc, signal: &str) {
        let status = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(p.pid.to_string())
            .status()
            .expect("run kill");
        assert!(status.success(), "kill -{signal} {}", p.pid);
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        kmpc_bus::services::remove_shared_memory(&self.prefix);
    }
}

/// A started process and its stderr lines.
pub struct Proc {
    /// Process id.
    pub pid: u32,
    lines: Receiver<String>,
}

impl Proc {
    /// Waits for a stderr line containing `text`; panics after `timeout`.
    pub fn wait_for_line(&mut self, text: &str, timeout: Duration) -> String {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(std::time::Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) if line.contains(text) => return line,
                Ok(_) => {}
                Err(_) => panic!(
                    "no line with {text:?} from process {} within {timeout:?}",
                    self.pid
                ),
            }
        }
    }
}

/// Runs `kmpc ARGS…` to completion; returns (exit code, stdout, stderr).
pub fn kmpc(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(bin("kmpc"))
        .args(args)
        .output()
        .expect("run kmpc");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `kmpc replay LOG --json EXTRA…`; returns the summary and the exit code.
pub fn replay_json(log: &Path, extra: &[&str]) -> (serde_json::Value, i32, String) {
    let mut args = vec!["replay", log.to_str().expect("utf-8 path"), "--json"];
    args.extend_from_slice(extra);
    let (code, out, err) = kmpc(&args);
    let v = serde_json::from_str(&out)
        .unwrap_or_else(|e| panic!("replay --json output ({e}): {out}\n{err}"));
    (v, code, err)
}

/// Shared-memory files of a prefix (to check the cleanup).
pub fn shm_files(prefix: &str) -> usize {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
                .count()
        })
        .unwrap_or(0)
}
