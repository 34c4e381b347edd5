//! The CSV reader of `kmpc import` (`kmpc::import::parse_runs`): a robot's log of
//! `t,X,Y,theta,v,delta` (and `trajectory`) rows, read by header name into runs.
#![no_main]
use libfuzzer_sys::fuzz_target;
use std::collections::BTreeMap;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let mut runs = BTreeMap::new();
    if kmpc::import::parse_runs(text, "fuzz.csv", &mut runs).is_ok() {
        for run in runs.values() {
            assert_eq!(run.t.len(), run.x.len());
            assert_eq!(run.t.len(), run.u.len());
            assert!(run.t.windows(2).all(|w| w[0] < w[1]), "times increase");
        }
    }
});
