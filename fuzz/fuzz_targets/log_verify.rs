//! `kmpc replay --verify` on a log (`cli::replay::verify` after `read_bytes`): the attached
//! kmpcd.toml and model are parsed and the controller is re-run on the logged states.
#![no_main]
use libfuzzer_sys::fuzz_target;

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
        let _ = kmpc::replay::verify(&log);
    }
);
