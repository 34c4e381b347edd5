//! Who wrote a log ([`BuildIdentity`], recorded as the metadata record [`BUILD_METADATA`]):
//! the package version, a git-free build identity and a fingerprint of the controller, so
//! that `kmpc replay --verify` can tell a log written by another controller (which cannot
//! reproduce bit for bit) from a real mismatch.
use anyhow::Result;
use std::collections::BTreeMap;
use std::path::Path;

/// Name of the metadata record in which the writer records its [`BuildIdentity`].
pub const BUILD_METADATA: &str = "kmpc.build";

/// Who wrote a log, and who reads it: the same program computes the same commands from the
/// same log only when its controller is the same, which a version number alone cannot tell
/// (a development build keeps its version across controller changes). So besides the version
/// the writer records a fingerprint of the controller:
///
/// * `controller_defaults`: a hash of the serialized default [`apst_mpc::ControllerConfig`]
///   (a new option or a changed default changes it);
/// * `controller_behaviour`: a hash of what the controller computes on a fixed probe: the
///   daemon's default configuration, periodic and self-triggered, with the built-in default
///   model, fed 12 fixed states each; every report but its timings (the fields `--verify`
///   compares) goes into the hash, so a change in the code that changes any command changes
///   it, also without a new default, and so does a build or a machine that rounds
///   differently;
/// * `controller`: the fingerprint, a hash of the two.
///
/// Hashes are FNV-1a, 64 bits, in hex; nothing here comes from git.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct BuildIdentity {
    /// The package version (`CARGO_PKG_VERSION`).
    pub version: String,
    /// The build: version, profile (`release` or `debug`), architecture and OS.
    pub build: String,
    /// Hash of the serialized default controller configuration.
    pub controller_defaults: String,
    /// Hash of the controller's reports on the probe (or `error: …` if it failed).
    pub controller_behaviour: String,
    /// The controller fingerprint: hash of the defaults and the behaviour.
    pub controller: String,
}

/// FNV-1a, 64 bits.
fn fnv1a(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// The probe of [`BuildIdentity::controller_behaviour`]: the reports' hash.
fn controller_probe() -> Result<u64> {
    use crate::config::DaemonConfig;
    use crate::tracker::{build_tracker, load_model};
    let mut h = FNV_OFFSET;
    for text in ["", "[controller]\nschedule = \"self-triggered\"\n"] {
        let config = DaemonConfig::from_toml(text, Path::new("/"))?;
        let (model, _) = load_model(&config)?;
        let mut tracker = build_tracker(&config, model)?;
        let ts = config.controller.ts;
        // off the reference, then moved by the commands (unicycle with a 0.3 m wheelbase):
        // states the controller has to work on, independent of the simulator's code
        let (mut x, mut y, mut theta) = (-0.2, 0.3, 0.1);
        for k in 0..12 {
            let report = tracker
                .step(k, &sim::State::new(x, y, theta))?
                .without_timing();
            h = fnv1a(&serde_json::to_vec(&report)?, h);
            let [v, delta] = report.u;
            x += v * theta.cos() * ts;
            y += v * theta.sin() * ts;
            theta += v * delta.tan() / 0.3 * ts;
        }
    }
    Ok(h)
}

impl BuildIdentity {
    /// The identity of this program (computed once: the probe takes a few milliseconds).
    pub fn current() -> &'static BuildIdentity {
        static CURRENT: std::sync::OnceLock<BuildIdentity> = std::sync::OnceLock::new();
        CURRENT.get_or_init(|| {
            let version = env!("CARGO_PKG_VERSION").to_string();
            let profile = if cfg!(debug_assertions) {
                "debug"
            } else {
                "release"
            };
            let build = format!(
                "kmpc {version} {profile} {}-{}",
                std::env::consts::ARCH,
                std::env::consts::OS
            );
            let defaults = serde_json::to_vec(&apst_mpc::ControllerConfig::default())
                .map(|b| fnv1a(&b, FNV_OFFSET))
                .unwrap_or(0);
            let (behaviour, behaviour_hash) = match controller_probe() {
                Ok(h) => (format!("{h:016x}"), h),
                Err(e) => (format!("error: {e:#}"), 0),
            };
            let controller = fnv1a(
                &behaviour_hash.to_le_bytes(),
                fnv1a(&defaults.to_le_bytes(), FNV_OFFSET),
            );
            BuildIdentity {
                version,
                build,
                controller_defaults: format!("{defaults:016x}"),
                controller_behaviour: behaviour,
                controller: format!("{controller:016x}"),
            }
        })
    }

    /// As the key-value pairs of the [`BUILD_METADATA`] record.
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        BTreeMap::from([
            ("version".to_string(), self.version.clone()),
            ("build".to_string(), self.build.clone()),
            (
                "controller_defaults".to_string(),
                self.controller_defaults.clone(),
            ),
            (
                "controller_behaviour".to_string(),
                self.controller_behaviour.clone(),
            ),
            ("controller".to_string(), self.controller.clone()),
        ])
    }

    /// From a [`BUILD_METADATA`] record; `None` without a version or a fingerprint (missing
    /// other fields read as empty).
    pub fn from_metadata(m: &BTreeMap<String, String>) -> Option<Self> {
        let get = |k: &str| m.get(k).cloned().unwrap_or_default();
        (m.contains_key("version") && m.contains_key("controller")).then(|| Self {
            version: get("version"),
            build: get("build"),
            controller_defaults: get("controller_defaults"),
            controller_behaviour: get("controller_behaviour"),
            controller: get("controller"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::LoggingConfig;
    use crate::log::{LogHeader, LogWriter, read};
    use std::time::Instant;

    #[test]
    fn the_build_identity_is_recorded_and_its_probe_is_deterministic() {
        let t = Instant::now();
        let id = BuildIdentity::current();
        eprintln!("{id:?} in {:?}", t.elapsed());
        assert!(!id.controller_behaviour.starts_with("error"), "{id:?}");
        assert_eq!(
            format!("{:016x}", controller_probe().unwrap()),
            id.controller_behaviour
        );
        assert_eq!(
            BuildIdentity::from_metadata(&id.to_metadata()).as_ref(),
            Some(id)
        );
        assert_eq!(BuildIdentity::from_metadata(&BTreeMap::new()), None);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("id.mcap");
        let w = LogWriter::start(&path, &LoggingConfig::default(), LogHeader::default()).unwrap();
        w.finish().unwrap();
        assert_eq!(
            read(&path).unwrap().metadata[BUILD_METADATA],
            id.to_metadata()
        );
    }
}
