//! `kmpcd.toml`: one file configures a whole run — the bus, the model, the controller, the
//! reference, the safety behaviour, the log, and the simulated plant (`kmpc plant` reads the
//! same file). Every table has defaults; unknown keys are errors.
use anyhow::{Context, Result, bail};
use apst_mpc::ControllerConfig;
use kmpc_bus::BusConfig;
use serde::{Deserialize, Serialize};
use sim::{DisturbanceConfig, PlantConfig, ReferenceConfig, ReferenceTrajectory};
use std::path::{Path, PathBuf};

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
    /// `"points"`), sampled at the controller's `Ts` with the nominal parameters.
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
        Ok(())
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
    /// The log file, relative to the configuration file's directory; no log when absent.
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
    /// A chunk is closed (and the file flushed) at least this often (s), so that a crash loses
    /// at most this much.
    pub chunk_period: f64,
    /// A chunk is also closed when it reaches this many bytes.
    pub chunk_size: u64,
    /// Chunk compression.
    pub compression: LogCompression,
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
        }
    }
}

impl DaemonConfig {
    /// Parses a configuration; relative paths are resolved against `base` (the file's
    /// directory).
    pub fn from_toml(text: &str, base: &Path) -> Result<Self> {
        let mut c: DaemonConfig = toml::from_str(text)?;
        for p in [&mut c.model.path, &mut c.logging.path]
            .into_iter()
            .flatten()
        {
            if p.is_relative() {
                *p = base.join(&*p);
            }
        }
        c.validate()?;
        Ok(c)
    }

    /// Reads and validates a configuration file; returns it with its text (logged as is).
    pub fn load(path: &Path) -> Result<(Self, String)> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the configuration `{}`", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        let c = Self::from_toml(&text, base)
            .with_context(|| format!("invalid configuration `{}`", path.display()))?;
        Ok((c, text))
    }

    /// Checks every table, naming the first bad field and its allowed range.
    pub fn validate(&self) -> Result<()> {
        self.bus.validate()?;
        if self.model.path.is_none()
            && let Err(e) = koopman::BuiltinModel::from_name(&self.model.builtin)
        {
            bail!("invalid `model.builtin`: {e} (or give `model.path`)");
        }
        if !(1..=32).contains(&self.model.harmonics) {
            bail!(
                "invalid `model.harmonics` = {}: allowed 1 ..= 32",
                self.model.harmonics
            );
        }
        self.controller
            .validate()
            .map_err(|e| anyhow::anyhow!("invalid `controller`: {e}"))?;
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
        self.realtime.validate()?;
        if let Some(live) = &self.live {
            live.validate()?;
        }
        self.plant.validate()?;
        Ok(())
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
        let c = DaemonConfig::from_toml("[live]\n", Path::new("/")).unwrap();
        let live = c.live.expect("a [live] table turns it on");
        assert_eq!(live.address().unwrap().to_string(), "127.0.0.1:8765");
        assert!(live.address().unwrap().ip().is_loopback());
        let c = DaemonConfig::from_toml("[live]\nlisten = \"0.0.0.0:9000\"\n", Path::new("/"));
        assert_eq!(c.unwrap().live.unwrap().address().unwrap().port(), 9000);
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
