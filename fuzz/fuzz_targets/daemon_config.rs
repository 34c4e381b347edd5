//! kmpcd.toml (`DaemonConfig::from_toml`: parse and validate), which kmpcd, `kmpc plant`,
//! `kmpc bench-bus` and `kmpc replay --verify` read.
#![no_main]
use kmpcd::config::DaemonConfig;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(config) = DaemonConfig::from_toml(text, Path::new("/base")) {
        let _ = config.plant_steps();
        let _ = config.safety.hold_after(config.controller.ts);
    }
});
