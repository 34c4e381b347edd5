//! `--config FILE` of `kmpc run` and `kmpc experiment`: a TOML overlay of a controller's
//! configuration, whose keys replace those of a preset (tables merge key by key), checked as
//! a whole file ([`apst_mpc::ControllerConfig`] or [`apst_mpc::nmpc::NmpcConfig`], unknown
//! keys refused).
use anyhow::{Context, Result};
use apst_mpc::ControllerConfig;
use apst_mpc::nmpc::NmpcConfig;
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::path::Path;

fn merge(base: &mut toml::Value, overlay: toml::Value) {
    match (base, overlay) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_table() && v.is_table() => merge(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// `base` with the keys of the TOML text `text` (the file `name`) on top (tables merged key
/// by key), not yet validated.
fn overlay<T: Serialize + DeserializeOwned>(base: &T, text: &str, name: &str) -> Result<T> {
    let overlay: toml::Value =
        toml::from_str(text).with_context(|| format!("`{name}` is not valid TOML"))?;
    let mut value = toml::Value::try_from(base).context("serializing the preset")?;
    merge(&mut value, overlay);
    value
        .try_into()
        .with_context(|| format!("controller configuration `{name}`"))
}

fn read_overlay(path: &Path) -> Result<String> {
    std::fs::read_to_string(path)
        .with_context(|| format!("cannot read controller configuration `{}`", path.display()))
}

/// `base` with the keys of the TOML file at `path` on top (tables merged key by key).
pub fn overlay_config(base: &ControllerConfig, path: &Path) -> Result<ControllerConfig> {
    overlay_config_str(base, &read_overlay(path)?, &path.display().to_string())
}

/// [`overlay_config`] on the text of an overlay file; `name` (the file) is named in errors.
pub fn overlay_config_str(
    base: &ControllerConfig,
    text: &str,
    name: &str,
) -> Result<ControllerConfig> {
    let config = overlay(base, text, name)?;
    config
        .validate()
        .with_context(|| format!("controller configuration `{name}`"))?;
    Ok(config)
}

/// [`overlay_config`] for the physics NMPC's [`NmpcConfig`].
pub fn overlay_nmpc_config(base: &NmpcConfig, path: &Path) -> Result<NmpcConfig> {
    overlay_nmpc_config_str(base, &read_overlay(path)?, &path.display().to_string())
}

/// [`overlay_nmpc_config`] on the text of an overlay file; `name` is named in errors.
pub fn overlay_nmpc_config_str(base: &NmpcConfig, text: &str, name: &str) -> Result<NmpcConfig> {
    let config = overlay(base, text, name)?;
    config
        .validate()
        .with_context(|| format!("NMPC configuration `{name}`"))?;
    Ok(config)
}
