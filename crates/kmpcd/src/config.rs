//! `kmpcd.toml`: one file configures a whole run — the bus, the model, the controller, the
//! reference, the safety behaviour, the log, and the simulated plant (`kmpc plant` reads the
//! same file). Every table has defaults; unknown keys are errors.
use anyhow::{Context, Result, bail};
use apst_mpc::ControllerConfig;
use kmpc_bus::BusConfig;
use serde::{Deserialize, Serialize};
use sim::{DisturbanceConfig, PlantConfig, ReferenceConfig, ReferenceTrajectory};
use std::path::{Path, PathBuf};

mod ros2;
pub use ros2::{CommandKind, Ros2Config, Ros2LogFrames};

/// Where the prediction model comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// A model file (docs/model-format.md), relative to the configuration file's directory.
    pub path: Option<PathBuf>,
    /// Without `path`, a built-in model (`koopman::BuiltinModel`, the same registry as
    /// `kmpc run --model`): `"default"` (models/default.safetensors, bilinear EDMD with the
    /// input map), `"paper-linear"` (the paper's input-linear model), `"deep-koopman"` or
    /// `"analytic"` (the analytic bilinear model of the nominal robot,
    /// `koopman::analytic::kinematic_bilinear`, with `harmonics` harmonics).
    pub builtin: String,
    /// Heading harmonics of the analytic model (5 gives the paper's `L = 13`).
    pub harmonics: u32,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            path: None,
            builtin: "default".into(),
            harmonics: koopman::builtin::DEFAULT_HARMONICS,
        }
    }
}

/// The reference the daemon tracks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReferenceSection {
    /// The path (`kind = "circle"`, `"double-lane-change"`, `"square"`, `"figure-eight"`,
    /// `"points"`, or `"csv"` with `file = "PATH"`: a CSV of `t,X,Y` points, relative to the
    /// configuration file, read at load as `"points"`), sampled at the controller's `Ts` with
    /// the nominal parameters.
    pub path: ReferenceConfig,
    /// Length of the run (s): the reference is sampled a horizon further (as `kmpc run` does);
    /// past that the last point is held with zero input.
    pub duration: f64,
}

impl Default for ReferenceSection {
    fn default() -> Self {
        Self {
            path: ReferenceConfig::default(),
            duration: 20.0,
        }
    }
}

impl ReferenceSection {
    /// The sampled reference, `x_r, u_r` at `t = k Ts`, a horizon past `duration` — exactly
    /// as `kmpc run` samples it, so that both runs track the same points.
    pub fn trajectory(&self, controller: &ControllerConfig) -> Result<ReferenceTrajectory> {
        Ok(apst_mpc::closed_loop::horizon_extended_reference(
            &self.path,
            controller,
            self.duration,
        )?)
    }
}

/// The daemon's safety behaviour (each fault is logged).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Reject states with a non-finite `X, Y, θ` or time (answered with a hold command).
    pub reject_non_finite: bool,
    /// Reject states whose sequence or time does not increase (answered with a hold command).
    pub reject_out_of_order: bool,
    /// Reject a state whose time, or whose sequence times `Ts`, runs ahead of the last accepted
    /// state's by more than the daemon's own clock did plus this (s): a jump that far is a
    /// fault (a foreign publisher, a corrupted clock), not a new session (answered with a hold
    /// command). A plant that pauses and resumes advances both clocks alike.
    pub max_jump: f64,
    /// Without a state for this many periods `Ts`, the last safe command is held.
    pub hold_after_periods: f64,
    /// Without a state for this long (s), a stop is commanded.
    pub stop_after: f64,
    /// Watch the plant's iceoryx2 node: when it dies, command a stop and wait for it to return.
    pub detect_plant_death: bool,
    /// How often the plant's node is checked (s); also the watchdog's resolution.
    pub check_period: f64,
    /// The robot side's rule (docs/bus.md, "When the controller is gone"): a real-time robot
    /// that has had no command for this long (s) stops (`v = 0`, `δ` held) and stays stopped
    /// until a controller answers a state it sent after stopping. Unset: `stop_after + 3 Ts`,
    /// three periods after the daemon's own stop deadline (0.65 s by default). `kmpc plant`
    /// follows it.
    pub command_timeout: Option<f64>,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            reject_non_finite: true,
            reject_out_of_order: true,
            max_jump: 5.0,
            hold_after_periods: 3.0,
            stop_after: 0.5,
            detect_plant_death: true,
            check_period: 0.02,
            command_timeout: None,
        }
    }
}

impl SafetyConfig {
    /// Checks the ranges, naming the bad field.
    pub fn validate(&self, ts: f64) -> Result<()> {
        if !(self.hold_after_periods.is_finite()
            && (1.0..=1000.0).contains(&self.hold_after_periods))
        {
            bail!(
                "invalid `safety.hold_after_periods` = {}: allowed 1 ..= 1000",
                self.hold_after_periods
            );
        }
        if !(self.max_jump.is_finite() && self.max_jump >= ts && self.max_jump <= 1e6) {
            bail!(
                "invalid `safety.max_jump` = {}: allowed Ts ({ts} s) ..= 1e6 s",
                self.max_jump
            );
        }
        let hold = self.hold_after_periods * ts;
        if !(self.stop_after.is_finite() && self.stop_after >= hold && self.stop_after <= 3600.0) {
            bail!(
                "invalid `safety.stop_after` = {}: allowed hold_after_periods · Ts ({hold} s) ..= 3600 s",
                self.stop_after
            );
        }
        if !(self.check_period.is_finite() && (0.001..=1.0).contains(&self.check_period)) {
            bail!(
                "invalid `safety.check_period` = {}: allowed 0.001 ..= 1 s",
                self.check_period
            );
        }
        if let Some(t) = self.command_timeout
            && !(t.is_finite() && t >= ts && t <= 3600.0)
        {
            bail!("invalid `safety.command_timeout` = {t}: allowed Ts ({ts} s) ..= 3600 s");
        }
        Ok(())
    }

    /// The robot side's command timeout (s): `command_timeout`, else `stop_after + 3 Ts`.
    pub fn command_timeout(&self, ts: f64) -> f64 {
        self.command_timeout.unwrap_or(self.stop_after + 3.0 * ts)
    }

    /// The hold timeout `hold_after_periods · Ts` (s).
    pub fn hold_after(&self, ts: f64) -> f64 {
        self.hold_after_periods * ts
    }
}

/// Compression of the MCAP chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LogCompression {
    /// LZ4 frames (fast; read by every MCAP reader).
    Lz4,
    /// Uncompressed chunks.
    None,
}

/// The MCAP log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {
    /// The log file, relative to the configuration file's directory; no log when absent. A
    /// directory, or a path under a file, is refused (`kmpcd --check` too); a file already
    /// there is kept as `<stem>.<n>.<ext>`.
    pub path: Option<PathBuf>,
    /// Records the queue between the control loop and the writer thread holds; when it is
    /// full, records are dropped and counted (the loop never waits on the disk). It must
    /// cover what arrives while the writer sleeps (`drain_period`) and any time the writer is
    /// kept off the CPU: a control step queues 3 to 6 records, so the default 65,536 holds
    /// over 10 s of a 1 kHz loop (a 5-ms drain needs 30 of them), over 9 minutes at
    /// Ts = 50 ms.
    pub queue: usize,
    /// The writer thread sleeps this long (s) between drains of the queue, so that queueing a
    /// record never wakes it (no system call in the control loop). At most `chunk_period`.
    pub drain_period: f64,
    /// Run the writer thread under `SCHED_IDLE` (Linux): any waking control loop or plant
    /// preempts it at once, so its JSON and compression work never delays a command. On a
    /// machine saturated by other normal-priority work it then runs late (the queue absorbs
    /// the backlog; chunks close later than `chunk_period`); set false there.
    pub background: bool,
    /// A chunk is closed (and the file flushed) at least this often (s), of wall-clock time
    /// and of robot time (the states' `time`), so that a crash loses at most this much (and
    /// what was still queued), also in a lock-step run faster than real time.
    pub chunk_period: f64,
    /// A chunk is also closed when it reaches this many bytes.
    pub chunk_size: u64,
    /// Chunk compression.
    pub compression: LogCompression,
    /// Also write the log's states, commands and plans as ROS 2 messages (schema encoding
    /// `ros2msg`, CDR), so that `ros2 bag play` and Foxglove's ROS 2 panels read the log:
    /// `/odom` (`nav_msgs/msg/Odometry`), `/cmd_vel` (`geometry_msgs/msg/Twist`) and
    /// `/kmpc/predicted_path` (`nav_msgs/msg/Path`), in the frames and with the ℓ of the
    /// `[ros2]` table (docs/ros2.md). Off by default: the log is then as without the key.
    pub ros2_schemas: bool,
    /// Split the log into parts: a part is finished (summary written, a complete MCAP) and
    /// the next begun once it holds this many seconds of robot time (the states' `time`) or
    /// of wall-clock time, whichever comes first. Part 1 is `path`, part `n` is
    /// `<stem>.part-<n>.<ext>` beside it; `kmpc replay` given part 1 reads them all. It
    /// bounds the writer's memory, which grows by a chunk index per chunk until the file is
    /// finished (about 0.24 kB per chunk: 1.7 MB per hour at the default `chunk_period`).
    /// Default 3,600 s: the growth stops after the first hour, and a log shorter than an hour
    /// is one file; up to 10⁷ s for fewer parts.
    pub split_after: Option<f64>,
    /// Also split when a part's file reaches this many bytes (checked as each chunk closes,
    /// so a part ends up to a chunk past it). None (the default): no size limit.
    pub split_size: Option<u64>,
}

impl Default for LoggingConfig {
    fn default() -> Self {
        Self {
            path: None,
            queue: 65_536,
            drain_period: 0.005,
            background: true,
            chunk_period: 0.5,
            chunk_size: 1 << 20,
            compression: LogCompression::Lz4,
            ros2_schemas: false,
            split_after: Some(3600.0),
            split_size: None,
        }
    }
}

impl LoggingConfig {
    /// Checks the ranges, naming the bad field.
    pub fn validate(&self) -> Result<()> {
        if !(16..=16_777_216).contains(&self.queue) {
            bail!(
                "invalid `logging.queue` = {}: allowed 16 ..= 16777216",
                self.queue
            );
        }
        if !(self.chunk_period.is_finite() && self.chunk_period > 0.0 && self.chunk_period <= 1.0) {
            bail!(
                "invalid `logging.chunk_period` = {}: allowed (0, 1] s",
                self.chunk_period
            );
        }
        if !(self.drain_period.is_finite()
            && (0.0001..=0.1).contains(&self.drain_period)
            && self.drain_period <= self.chunk_period)
        {
            bail!(
                "invalid `logging.drain_period` = {}: allowed 0.0001 ..= min(0.1, chunk_period = {}) s",
                self.drain_period,
                self.chunk_period
            );
        }
        if !(4096..=(1 << 30)).contains(&self.chunk_size) {
            bail!(
                "invalid `logging.chunk_size` = {}: allowed 4096 ..= 1073741824 bytes",
                self.chunk_size
            );
        }
        if let Some(after) = self.split_after
            && !(after.is_finite() && (1.0..=1e7).contains(&after))
        {
            bail!("invalid `logging.split_after` = {after}: allowed 1 ..= 10000000 s");
        }
        if let Some(size) = self.split_size
            && !((1 << 16)..=(1 << 40)).contains(&size)
        {
            bail!("invalid `logging.split_size` = {size}: allowed 65536 ..= 1099511627776 bytes");
        }
        Ok(())
    }
}

/// Scheduling policy of the control loop (Linux `sched(7)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SchedPolicy {
    /// The normal scheduler (`SCHED_OTHER`): nothing is changed.
    Other,
    /// `SCHED_FIFO`: runs before every normal thread, as soon as it wakes.
    Fifo,
    /// `SCHED_RR`: as `fifo`, with a time slice among threads of the same priority.
    Rr,
}

/// Real-time scheduling and core pinning of the control loop's thread (the state → command
/// path), set before the loop starts; the helper threads (the log writer, the plant watch)
/// keep the normal policy, so a loop under `fifo` or `rr` preempts them at once. Setting
/// `fifo` or `rr` needs root, `CAP_SYS_NICE` or an `RLIMIT_RTPRIO` of at least `priority`;
/// without it the daemon refuses to start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeConfig {
    /// `"other"` (default), `"fifo"` or `"rr"`.
    pub policy: SchedPolicy,
    /// Priority under `fifo` or `rr`, 1 ..= 99 (ignored under `other`).
    pub priority: u32,
    /// Pin the control loop to this CPU (0-based; it must be one the process may run on).
    pub cpu: Option<usize>,
}

impl Default for RealtimeConfig {
    fn default() -> Self {
        Self {
            policy: SchedPolicy::Other,
            priority: 50,
            cpu: None,
        }
    }
}

/// The live view (`[live]`): a Foxglove WebSocket server in the daemon that publishes what
/// the log holds (crates/kmpcd/src/live). Off without a `[live]` table; read-only (no client
/// publishing, services or parameters).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiveConfig {
    /// `IP:PORT` to listen on. Loopback by default: only this machine can watch; give another
    /// address (`0.0.0.0:8765`) to be watched from the network (docs/bus.md, trust model).
    /// Port 0 takes a free port (kmpcd prints it).
    pub listen: String,
    /// Records the queue between the control loop and the server's thread holds; when it is
    /// full, records are dropped and counted (the loop never waits on a viewer).
    pub queue: usize,
    /// Plans (a buffer each, allocated at setup) between the loop and the server's thread.
    pub plans: usize,
    /// Messages the server buffers per viewer; a viewer that reads slower loses the oldest.
    /// A control step makes about 7 messages, a solve one more; under `SCHED_IDLE` on a busy
    /// machine the thread runs in bursts, so the default (about 5 MB at most per viewer)
    /// holds over a thousand steps.
    pub backlog: usize,
    /// The server's thread sleeps this long (s) between drains of the queue.
    pub drain_period: f64,
    /// The reference path is published again this often (s), for viewers that join later.
    pub reference_period: f64,
    /// Run the server's thread and its runtime under `SCHED_IDLE` (Linux), like the log writer.
    pub background: bool,
}

impl Default for LiveConfig {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:8765".into(),
            queue: 16_384,
            plans: 256,
            backlog: 8192,
            drain_period: 0.01,
            reference_period: 1.0,
            background: true,
        }
    }
}

impl RealtimeConfig {
    /// Checks the ranges, naming the bad field.
    pub fn validate(&self) -> Result<()> {
        if self.policy != SchedPolicy::Other && !(1..=99).contains(&self.priority) {
            bail!(
                "invalid `realtime.priority` = {}: allowed 1 ..= 99",
                self.priority
            );
        }
        if let Some(cpu) = self.cpu
            && cpu >= libc::CPU_SETSIZE as usize
        {
            bail!(
                "invalid `realtime.cpu` = {cpu}: allowed 0 ..= {}",
                libc::CPU_SETSIZE - 1
            );
        }
        Ok(())
    }

    /// True under `fifo` or `rr`.
    pub fn is_realtime(&self) -> bool {
        self.policy != SchedPolicy::Other
    }
}

impl LiveConfig {
    /// The address to listen on.
    pub fn address(&self) -> Result<std::net::SocketAddr> {
        self.listen.parse().with_context(|| {
            format!(
                "invalid `live.listen` = {:?}: allowed IP:PORT (e.g. \"127.0.0.1:8765\")",
                self.listen
            )
        })
    }

    /// Checks the ranges, naming the bad field.
    pub fn validate(&self) -> Result<()> {
        self.address()?;
        if !(16..=16_777_216).contains(&self.queue) {
            bail!(
                "invalid `live.queue` = {}: allowed 16 ..= 16777216",
                self.queue
            );
        }
        if !(1..=4096).contains(&self.plans) {
            bail!("invalid `live.plans` = {}: allowed 1 ..= 4096", self.plans);
        }
        if !(1..=1_048_576).contains(&self.backlog) {
            bail!(
                "invalid `live.backlog` = {}: allowed 1 ..= 1048576",
                self.backlog
            );
        }
        if !(self.drain_period.is_finite() && (0.0001..=0.1).contains(&self.drain_period)) {
            bail!(
                "invalid `live.drain_period` = {}: allowed 0.0001 ..= 0.1 s",
                self.drain_period
            );
        }
        if !(self.reference_period.is_finite() && (0.1..=60.0).contains(&self.reference_period)) {
            bail!(
                "invalid `live.reference_period` = {}: allowed 0.1 ..= 60 s",
                self.reference_period
            );
        }
        Ok(())
    }
}

/// How the simulated plant advances.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PlantMode {
    /// Paced at `Ts` by the wall clock; the latest command is applied at each tick.
    RealTime,
    /// Advances when the command answering the current state arrives (deterministic).
    LockStep,
}

/// The simulated robot of `kmpc plant`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSection {
    /// Real-time or lock-step.
    pub mode: PlantMode,
    /// Run length (s): `round(duration / Ts)` states are published, the last one flagged.
    pub duration: f64,
    /// Initial state `[X, Y, θ]` (the paper starts at the origin, away from the reference).
    pub initial_state: [f64; 3],
    /// The robot's true parameters, limits and RK4 sub-steps.
    pub sim: PlantConfig,
    /// The disturbance scenario (crates/sim).
    pub disturbance: DisturbanceConfig,
    /// Lock-step: give up when no command answers a state for this long (s).
    pub command_timeout: f64,
    /// Wait this long (s) for a subscriber (the daemon) on the state service before the first
    /// state; 0 starts at once.
    pub wait_for_daemon: f64,
}

impl Default for PlantSection {
    fn default() -> Self {
        Self {
            mode: PlantMode::LockStep,
            duration: 20.0,
            initial_state: [0.0; 3],
            sim: PlantConfig::default(),
            disturbance: DisturbanceConfig::default(),
            command_timeout: 5.0,
            wait_for_daemon: 10.0,
        }
    }
}

impl PlantSection {
    /// Checks the ranges, naming the bad field.
    pub fn validate(&self) -> Result<()> {
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 1e6) {
            bail!(
                "invalid `plant.duration` = {}: allowed (0, 1e6] s",
                self.duration
            );
        }
        if self.initial_state.iter().any(|v| !v.is_finite()) {
            bail!(
                "invalid `plant.initial_state` = {:?}: allowed finite numbers",
                self.initial_state
            );
        }
        self.sim.validate().context("invalid `plant.sim`")?;
        self.disturbance
            .validate()
            .context("invalid `plant.disturbance`")?;
        for (name, v) in [
            ("plant.command_timeout", self.command_timeout),
            ("plant.wait_for_daemon", self.wait_for_daemon),
        ] {
            if !(v.is_finite() && (0.0..=3600.0).contains(&v)) {
                bail!("invalid `{name}` = {v}: allowed 0 ..= 3600 s");
            }
        }
        Ok(())
    }
}

/// The daemon's controller without a `[controller]` table: the product default, the same as
/// `kmpc run`'s — self-triggered APST-MPC at ε = 0.6 with the offset-free observer.
pub fn default_controller() -> ControllerConfig {
    ControllerConfig::apst(0.6)
}

/// The whole of `kmpcd.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaemonConfig {
    /// Service names and QoS.
    pub bus: BusConfig,
    /// The prediction model.
    pub model: ModelConfig,
    /// The controller (apst_mpc), including `ts`. Without a `[controller]` table (nor any
    /// `[controller.…]` one): [`default_controller`], self-triggered APST-MPC. A table sets
    /// the whole controller: the keys it names over [`ControllerConfig::default`], which is the
    /// periodic MPC unless `schedule = "self-triggered"`.
    #[serde(default = "default_controller")]
    pub controller: ControllerConfig,
    /// The tracked reference.
    pub reference: ReferenceSection,
    /// Safety behaviour.
    pub safety: SafetyConfig,
    /// The MCAP log.
    pub logging: LoggingConfig,
    /// Real-time scheduling and pinning of the control loop.
    pub realtime: RealtimeConfig,
    /// The live view; off without a `[live]` table.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveConfig>,
    /// The simulated plant (`kmpc plant`).
    pub plant: PlantSection,
    /// The ROS 2 bridge (`kmpc-ros2`, crates/ros2); the daemon's log takes its frames and ℓ
    /// (`[logging] ros2_schemas`). Without the table, the bridge runs on the defaults.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ros2: Option<Ros2Config>,
}

/// The largest CSV reference file read (64 MiB: a million points).
const MAX_CSV_BYTES: u64 = 64 << 20;

/// `[reference.path] kind = "csv", file = "…"`: the file (relative to `base`) is read as points
/// by `sim::reference::parse_points_csv` (the rules of `kmpc run --reference csv:PATH`) and the
/// table written back as `kind = "points"`, so that the configuration, and the log that
/// carries it, hold the points themselves (`kmpc replay --verify` needs no file). `None` when
/// there is no CSV reference (or the text is not TOML: the typed parse reports that).
fn inline_csv_reference(text: &str, base: &Path) -> Result<Option<String>> {
    let Ok(mut doc) = toml::from_str::<toml::Table>(text) else {
        return Ok(None);
    };
    let Some(path) = doc
        .get_mut("reference")
        .and_then(|r| r.get_mut("path"))
        .and_then(|p| p.as_table_mut())
    else {
        return Ok(None);
    };
    if path.get("kind").and_then(|k| k.as_str()) != Some("csv") {
        return Ok(None);
    }
    if let Some(k) = path.keys().find(|k| *k != "kind" && *k != "file") {
        bail!("invalid `reference.path.{k}`: kind = \"csv\" takes only `file`");
    }
    let Some(file) = path.get("file").and_then(|f| f.as_str()) else {
        bail!(
            "invalid `reference.path`: kind = \"csv\" needs `file = \"PATH\"` (a CSV of t,X,Y points)"
        );
    };
    let file = base.join(file);
    // a regular file of a sane size: not a device, a directory or a fuzzer's /dev/zero
    if let Ok(meta) = std::fs::metadata(&file)
        && !(meta.is_file() && meta.len() <= MAX_CSV_BYTES)
    {
        bail!(
            "invalid `reference.path.file`: `{}` is not a file of at most {MAX_CSV_BYTES} bytes",
            file.display()
        );
    }
    let csv = std::fs::read_to_string(&file).with_context(|| {
        format!(
            "invalid `reference.path.file`: cannot read `{}`",
            file.display()
        )
    })?;
    let points = sim::reference::parse_points_csv(&csv)
        .with_context(|| format!("invalid `reference.path.file` `{}`", file.display()))?;
    path.clear();
    path.insert("kind".into(), "points".into());
    path.insert(
        "points".into(),
        toml::Value::Array(
            points
                .iter()
                .map(|p| toml::Value::Array(p.iter().map(|v| toml::Value::Float(*v)).collect()))
                .collect(),
        ),
    );
    Ok(Some(toml::to_string(&doc)?))
}

impl Default for DaemonConfig {
    fn default() -> Self {
        Self {
            bus: BusConfig::default(),
            model: ModelConfig::default(),
            controller: default_controller(),
            reference: ReferenceSection::default(),
            safety: SafetyConfig::default(),
            logging: LoggingConfig::default(),
            realtime: RealtimeConfig::default(),
            live: None,
            plant: PlantSection::default(),
            ros2: None,
        }
    }
}

impl DaemonConfig {
    /// Parses a configuration; relative paths are resolved against `base` (the file's
    /// directory).
    pub fn from_toml(text: &str, base: &Path) -> Result<Self> {
        Ok(Self::from_toml_resolved(text, base)?.0)
    }

    /// [`DaemonConfig::from_toml`], with the text rewritten when a CSV reference was read into
    /// it ([`inline_csv_reference`]'s).
    fn from_toml_resolved(text: &str, base: &Path) -> Result<(Self, Option<String>)> {
        let resolved = inline_csv_reference(text, base)?;
        let mut c: DaemonConfig = toml::from_str(resolved.as_deref().unwrap_or(text))?;
        for p in [&mut c.model.path, &mut c.logging.path]
            .into_iter()
            .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        c.validate()?;
        Ok((c, resolved))
    }

    /// Reads and validates a configuration file; returns it with its text (logged as is; with
    /// a CSV reference, the text with the CSV's points in place of the file's name).
    pub fn load(path: &Path) -> Result<(Self, String)> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the configuration `{}`", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let (c, resolved) = Self::from_toml_resolved(&text, base)
            .with_context(|| format!("invalid configuration `{}`", path.display()))?;
        Ok((c, resolved.unwrap_or(text)))
    }

    /// What the configuration asks for that the robot cannot give: where the reference needs
    /// more speed or steering than the controller's input box (with the time and the value).
    pub fn warnings(&self) -> Result<Vec<String>> {
        Ok(self.reference.path.build()?.input_box_warnings(
            self.controller.ts,
            self.reference.duration,
            &sim::BicycleParams::nominal(),
            &self.controller.limits,
        )?)
    }

    /// Checks every table, naming the first bad field and its allowed range.
    pub fn validate(&self) -> Result<()> {
        self.bus.validate()?;
        if self.model.path.is_none()
            && let Err(e) = koopman::BuiltinModel::from_name(&self.model.builtin)
        {
            let allowed = match e {
                koopman::KoopmanError::InvalidConfig { allowed, .. } => allowed,
                e => e.to_string(),
            };
            bail!(
                "invalid `model.builtin` = `{}`: allowed {allowed} (or give `model.path`)",
                self.model.builtin
            );
        }
        if !(1..=32).contains(&self.model.harmonics) {
            bail!(
                "invalid `model.harmonics` = {}: allowed 1 ..= 32",
                self.model.harmonics
            );
        }
        self.controller
            .validate()
            .map_err(|e| match e.in_table("controller") {
                e @ apst_mpc::MpcError::InvalidConfig { .. } => anyhow::anyhow!("{e}"),
                e => anyhow::anyhow!("invalid `controller`: {e}"),
            })?;
        self.reference
            .path
            .validate()
            .context("invalid `reference.path`")?;
        if !(self.reference.duration.is_finite()
            && self.reference.duration > 0.0
            && self.reference.duration <= 1e6)
        {
            bail!(
                "invalid `reference.duration` = {}: allowed (0, 1e6] s",
                self.reference.duration
            );
        }
        self.safety.validate(self.controller.ts)?;
        self.logging.validate()?;
        if let Some(ros2) = &self.ros2 {
            ros2.validate()?;
        }
        self.realtime.validate()?;
        if let Some(live) = &self.live {
            live.validate()?;
            if !cfg!(feature = "live") {
                bail!(
                    "a `[live]` table, but this kmpcd was built without the live view \
                     (cargo feature `live`, on by default; `scripts/run-all.sh` builds without \
                     it): build it with `cargo build --release -p kmpcd`"
                );
            }
        }
        self.plant.validate()?;
        Ok(())
    }

    /// What the log's ROS 2 channels take from the `[ros2]` table (its defaults without one),
    /// with `[logging] ros2_schemas`; `None` without.
    pub fn ros2_log_frames(&self) -> Option<Ros2LogFrames> {
        self.logging
            .ros2_schemas
            .then(|| self.ros2.clone().unwrap_or_default().log_frames())
    }

    /// Number of states the plant publishes: `round(duration / Ts)`.
    pub fn plant_steps(&self) -> usize {
        (self.plant.duration / self.controller.ts).round().max(1.0) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() {
        let c = DaemonConfig::default();
        c.validate().unwrap();
        let text = toml::to_string(&c).unwrap();
        let back = DaemonConfig::from_toml(&text, Path::new("/")).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn without_a_controller_table_the_daemon_runs_the_product_default() {
        let c = DaemonConfig::from_toml("[bus]\nrobot = \"r\"\n", Path::new("/")).unwrap();
        assert_eq!(c.controller, ControllerConfig::apst(0.6));
        assert_eq!(c.controller.schedule, apst_mpc::Schedule::SelfTriggered);
        assert_eq!(DaemonConfig::default().controller, default_controller());
        // a table names the whole controller: its keys over the periodic MPC's defaults
        let c = DaemonConfig::from_toml("[controller.solver]\ntime_limit = 60.0\n", Path::new("/"))
            .unwrap();
        assert_eq!(c.controller.schedule, apst_mpc::Schedule::Periodic);
        let text = "[controller]\nschedule = \"self-triggered\"\n";
        let c = DaemonConfig::from_toml(text, Path::new("/")).unwrap();
        assert_eq!(c.controller, default_controller());
    }

    #[test]
    fn partial_files_fill_in_defaults_and_resolve_paths() {
        let c = DaemonConfig::from_toml(
            "[bus]\nrobot = \"r2\"\n[logging]\npath = \"out/run.mcap\"\n[plant]\nmode = \"real-time\"\n",
            Path::new("/cfg"),
        )
        .unwrap();
        assert_eq!(c.bus.robot, "r2");
        assert_eq!(
            c.logging.path.as_deref(),
            Some(Path::new("/cfg/out/run.mcap"))
        );
        assert_eq!(c.plant.mode, PlantMode::RealTime);
        assert_eq!(c.plant_steps(), 400);
        assert_eq!(c.live, None, "the live view is off by default");
    }

    #[test]
    #[cfg(feature = "live")]
    fn a_live_table_turns_the_view_on() {
        let c = DaemonConfig::from_toml("[live]\n", Path::new("/")).unwrap();
        let live = c.live.expect("a [live] table turns it on");
        assert_eq!(live.address().unwrap().to_string(), "127.0.0.1:8765");
        assert!(live.address().unwrap().ip().is_loopback());
        let c = DaemonConfig::from_toml("[live]\nlisten = \"0.0.0.0:9000\"\n", Path::new("/"));
        assert_eq!(c.unwrap().live.unwrap().address().unwrap().port(), 9000);
    }

    #[test]
    #[cfg(not(feature = "live"))]
    fn a_live_table_is_refused_without_the_live_feature() {
        let e = DaemonConfig::from_toml("[live]\n", Path::new("/")).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a `[live]` table, but this kmpcd was built without the live view (cargo feature \
             `live`, on by default; `scripts/run-all.sh` builds without it): build it with \
             `cargo build --release -p kmpcd`"
        );
    }

    #[test]
    fn a_csv_reference_is_read_into_points_that_the_logged_text_carries() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("path.csv"), "X,Y,t\n0,0,0\n1,0,1\n2,1,2\n").unwrap();
        let path = dir.path().join("kmpcd.toml");
        std::fs::write(
            &path,
            "# a comment\n[reference.path]\nkind = \"csv\"\nfile = \"path.csv\"\n",
        )
        .unwrap();
        let (c, text) = DaemonConfig::load(&path).unwrap();
        let points = vec![[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 1.0]];
        assert_eq!(
            c.reference.path,
            ReferenceConfig::Points {
                points: points.clone()
            }
        );
        // the text to log holds the points: it loads without the file
        let again = DaemonConfig::from_toml(&text, Path::new("/nonexistent")).unwrap();
        assert_eq!(again.reference.path, ReferenceConfig::Points { points });

        let e = |toml: &str| {
            std::fs::write(&path, toml).unwrap();
            let chain: Vec<String> = DaemonConfig::load(&path)
                .unwrap_err()
                .chain()
                .map(|c| c.to_string())
                .collect();
            chain[1..].join(": ")
        };
        assert_eq!(
            e("[reference.path]\nkind = \"csv\"\nfile = \"missing.csv\"\n"),
            format!(
                "invalid `reference.path.file`: cannot read `{}`: No such file or directory (os error 2)",
                dir.path().join("missing.csv").display()
            )
        );
        assert_eq!(
            e("[reference.path]\nkind = \"csv\"\n"),
            "invalid `reference.path`: kind = \"csv\" needs `file = \"PATH\"` (a CSV of t,X,Y points)"
        );
        assert_eq!(
            e("[reference.path]\nkind = \"csv\"\nfile = \"path.csv\"\nspeed = 2\n"),
            "invalid `reference.path.speed`: kind = \"csv\" takes only `file`"
        );
        std::fs::write(dir.path().join("bad.csv"), "t,X,Y\n0,0,0\n1,1,0\n1,2,0\n").unwrap();
        assert_eq!(
            e("[reference.path]\nkind = \"csv\"\nfile = \"bad.csv\"\n"),
            format!(
                "invalid `reference.path.file` `{}`: reference points, line 4: time 1 does not increase (previous 1)",
                dir.path().join("bad.csv").display()
            )
        );
        // a path too fast for the input box is warned about with the time and the value
        std::fs::write(dir.path().join("fast.csv"), "t,X,Y\n0,0,0\n1,100,0\n").unwrap();
        std::fs::write(
            &path,
            "[reference.path]\nkind = \"csv\"\nfile = \"fast.csv\"\n",
        )
        .unwrap();
        let (c, _) = DaemonConfig::load(&path).unwrap();
        assert_eq!(
            c.warnings().unwrap(),
            vec![
                "the reference asks for more speed than v_max = 1.5 m/s from t = 0.00 s, up to \
                 100.000 m/s at t = 0.00 s: the speed is clamped and the robot falls behind"
                    .to_string()
            ]
        );
    }

    #[test]
    fn a_nested_field_is_named_once_and_the_command_timeout_defaults_past_the_stop() {
        let e = |toml: &str| {
            format!(
                "{:#}",
                DaemonConfig::from_toml(toml, Path::new("/")).unwrap_err()
            )
        };
        assert_eq!(
            e("[controller.limits]\nv_max = -1\n"),
            "invalid `controller.limits.v_max` = -1: allowed (0, 10]"
        );
        assert_eq!(
            e("[model]\nbuiltin = \"magic\"\n"),
            "invalid `model.builtin` = `magic`: allowed default, paper-linear, deep-koopman, analytic, realistic (or give `model.path`)"
        );
        assert_eq!(
            e("[safety]\ncommand_timeout = 0.01\n"),
            "invalid `safety.command_timeout` = 0.01: allowed Ts (0.05 s) ..= 3600 s"
        );
        let c = DaemonConfig::default();
        assert!((c.safety.command_timeout(c.controller.ts) - 0.65).abs() < 1e-12);
        let c = DaemonConfig::from_toml("[safety]\ncommand_timeout = 2\n", Path::new("/")).unwrap();
        assert_eq!(c.safety.command_timeout(0.05), 2.0);
    }

    #[test]
    fn the_log_s_ros2_frames_come_from_the_ros2_table_where_it_has_them() {
        let frames = |toml: &str| {
            DaemonConfig::from_toml(toml, Path::new("/"))
                .unwrap()
                .ros2_log_frames()
        };
        assert_eq!(frames(""), None, "off by default");
        assert_eq!(
            frames("[logging]\nros2_schemas = true\n"),
            Some(Ros2LogFrames::default())
        );
        let f = frames(
            "[logging]\nros2_schemas = true\n[ros2]\nodom_frame = \"map\"\nwheelbase = 1\n\
             domain_id = 3\n",
        )
        .unwrap();
        assert_eq!(
            (f.odom_frame.as_str(), f.base_frame.as_str()),
            ("map", "base_link")
        );
        assert_eq!(f.wheelbase, 1.0);
        assert_eq!(
            frames("[ros2]\nwheelbase = 2\n"),
            None,
            "off without ros2_schemas"
        );
        // the table is the bridge's too: checked whether or not the log uses it
        let e = DaemonConfig::from_toml("[ros2]\nwheelbase = -1\n", Path::new("/"));
        assert!(format!("{:#}", e.unwrap_err()).contains("ros2.wheelbase"));
        let e = DaemonConfig::from_toml("[logging]\nros2_schemas = 1\n", Path::new("/"));
        assert!(e.is_err());
    }

    #[test]
    fn bad_values_name_the_field() {
        let cases = [
            ("[safety]\nstop_after = 0.01\n", "safety.stop_after"),
            (
                "[safety]\nhold_after_periods = 0\n",
                "safety.hold_after_periods",
            ),
            ("[safety]\ncheck_period = 5.0\n", "safety.check_period"),
            ("[logging]\nchunk_period = 2.0\n", "logging.chunk_period"),
            ("[logging]\nqueue = 1\n", "logging.queue"),
            ("[logging]\nsplit_after = 0.5\n", "logging.split_after"),
            ("[logging]\nsplit_after = nan\n", "logging.split_after"),
            ("[logging]\nsplit_size = 1000\n", "logging.split_size"),
            ("[logging]\ndrain_period = 0.0\n", "logging.drain_period"),
            (
                "[logging]\nchunk_period = 0.01\ndrain_period = 0.02\n",
                "logging.drain_period",
            ),
            ("[plant]\nduration = -1.0\n", "plant.duration"),
            (
                "[plant]\ninitial_state = [0.0, nan, 0.0]\n",
                "plant.initial_state",
            ),
            ("[model]\nbuiltin = \"magic\"\n", "model.builtin"),
            ("[reference]\nduration = 0.0\n", "reference.duration"),
            ("[controller]\nhorizon = 0\n", "horizon"),
            ("[bus]\nrobot = \"\"\n", "bus.robot"),
            (
                "[realtime]\npolicy = \"fifo\"\npriority = 0\n",
                "realtime.priority",
            ),
            ("[realtime]\ncpu = 5000\n", "realtime.cpu"),
            ("[live]\nlisten = \"localhost\"\n", "live.listen"),
            ("[live]\nqueue = 0\n", "live.queue"),
            ("[live]\nbacklog = 0\n", "live.backlog"),
            ("[live]\ndrain_period = 1.0\n", "live.drain_period"),
            ("[live]\nreference_period = 0.0\n", "live.reference_period"),
            ("[live]\nplans = 0\n", "live.plans"),
            (
                "[logging]\nros2_schemas = true\n[ros2]\nwheelbase = 0\n",
                "ros2.wheelbase",
            ),
            (
                "[logging]\nros2_schemas = true\n[ros2]\nodom_frame = \"a b\"\n",
                "ros2.odom_frame",
            ),
            // a type error is serde's, as in every table: the line, the key and the type
            (
                "[logging]\nros2_schemas = true\n[ros2]\nbase_frame = 3\n",
                "base_frame = 3",
            ),
        ];
        for (text, field) in cases {
            let e = format!(
                "{:#}",
                DaemonConfig::from_toml(text, Path::new("/")).unwrap_err()
            );
            assert!(e.contains(field), "{text:?}: {e} should name {field}");
        }
        let e = format!(
            "{:#}",
            DaemonConfig::from_toml("[safety]\nstopp = 1\n", Path::new("/")).unwrap_err()
        );
        assert!(e.contains("stopp"), "{e}");
    }
}
