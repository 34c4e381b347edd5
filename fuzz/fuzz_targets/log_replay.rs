//! The MCAP log reader behind `kmpc replay` (`bridge::log::reader::read_bytes`) and the
//! summary it prints (`cli::replay::summarize`, with the provenance and the step records).
#![no_main]
use bridge::cli::replay;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(
    // this build's identity (a controller run on a probe) is computed once per process, on
    // first use: not on the clock of the first input
    init: {
        let _ = bridge::log::BuildIdentity::current();
    },
    |data: &[u8]| {
        let Ok(log) = bridge::log::reader::read_bytes(data) else {
            return;
        };
        let summary = replay::summarize(Path::new("fuzz.mcap"), &log, 5.0);
        let _ = replay::provenance(&log);
        let _ = bridge::log::reader::LogContents::duration(&log);
        let _ = summary.metrics;
    }
);
