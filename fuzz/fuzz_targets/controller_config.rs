//! The controller overlays of `kmpc run --config` and `kmpc experiment` (on each preset:
//! `overlay_config_str`, `overlay_nmpc_config_str`, both validated) and a whole
//! `ControllerConfig` as TOML.
#![no_main]
use apst_mpc::ControllerConfig;
use apst_mpc::nmpc::NmpcConfig;
use kmpc::overlay::{overlay_config_str, overlay_nmpc_config_str};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    for base in [ControllerConfig::mpc(), ControllerConfig::apst(0.6)] {
        let _ = overlay_config_str(&base, text, "fuzz.toml");
    }
    let _ = overlay_nmpc_config_str(&NmpcConfig::default(), text, "fuzz.toml");
    if let Ok(c) = toml::from_str::<ControllerConfig>(text) {
        let _ = c.validate();
    }
});
