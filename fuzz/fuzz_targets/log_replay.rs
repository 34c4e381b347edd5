//! The MCAP log reader behind `kmpc replay` (`kmpcd::log::reader::read_bytes`: its own walk
//! of the framing and chunk decoding, with the resync after damage) and the summary it prints
//! (`cli::replay::summarize`, with the provenance and the step records).
#![no_main]
use kmpc::replay;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(
    // this build's identity (a controller run on a probe) is computed once per process, on
    // first use: not on the clock of the first input
    init: {
        let _ = kmpcd::log::BuildIdentity::current();
    },
    |data: &[u8]| {
        let Ok(log) = kmpcd::log::reader::read_bytes(data) else {
            return;
        };
        let summary = replay::summarize(Path::new("fuzz.mcap"), &log, 5.0);
        let _ = replay::provenance(&log);
        let _ = kmpcd::log::reader::LogContents::duration(&log);
        // the gaps the reader skipped, as replay reports them
        for gap in &log.gaps {
            let _ = gap.describe();
        }
        let _ = summary.metrics;
    }
);
