//! The other TOML configurations, parsed and validated: `kmpc dataset --config`
//! (`sim::DatasetConfig`) and the ones the Python package accepts as TOML text (training:
//! `EdmdConfig`; the plant, disturbance, bicycle, observer and closed-loop run configs). The
//! first byte picks the type, the rest is the text.
#![no_main]
use libfuzzer_sys::fuzz_target;

fn parse<T: serde::de::DeserializeOwned>(text: &str) -> Option<T> {
    toml::from_str(text).ok()
}

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    match which % 8 {
        0 => {
            if let Some(c) = parse::<sim::DatasetConfig>(text) {
                let _ = c.validate();
            }
        }
        1 => {
            if let Some(c) = parse::<koopman::edmd::EdmdConfig>(text) {
                let _ = c.validate();
            }
        }
        2 => {
            if let Some(c) = parse::<sim::PlantConfig>(text) {
                let _ = c.validate();
            }
        }
        3 => {
            if let Some(c) = parse::<sim::DisturbanceConfig>(text) {
                let _ = c.validate();
            }
        }
        4 => {
            if let Some(c) = parse::<sim::BicycleParams>(text) {
                let _ = c.validate("params");
            }
        }
        5 => {
            if let Some(c) = parse::<eso::EsoConfig>(text) {
                let _ = c.validate();
            }
        }
        6 => {
            let _ = parse::<apst_mpc::RunConfig>(text);
        }
        _ => {
            if let Some(c) = parse::<sim::FarTestConfig>(text) {
                let _ = c.validate();
            }
        }
    }
});
