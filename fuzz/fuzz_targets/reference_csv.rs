//! The reference CSV of `--reference csv:PATH` (`sim::reference::parse_points_csv`), then
//! what `kmpc simulate`/`run` do with it: validate the points, build the splines and sample
//! them (at most 20 s at 50 ms).
#![no_main]
use libfuzzer_sys::fuzz_target;
use sim::{BicycleParams, InputLimits, ReferenceConfig};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(points) = sim::reference::parse_points_csv(text) else {
        return;
    };
    let config = ReferenceConfig::Points { points };
    if config.validate().is_err() {
        return;
    }
    let reference = config.build().expect("validated");
    let _ = reference.sample(
        0.05,
        20.0,
        &BicycleParams::nominal(),
        &InputLimits::default(),
    );
});
