//! Model files (docs/model-format.md) on disk: the bytes are `koopman::format`'s, this module
//! adds the file I/O, atomic writes and the file name in every error.
use crate::atomic_file::write_atomic;
use anyhow::{Context, Result};
use koopman::KoopmanModel;
use std::path::Path;

/// Reads and validates a model file.
pub fn load(path: &Path) -> Result<KoopmanModel> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read model file `{}`", path.display()))?;
    koopman::format::from_bytes(&bytes)
        .with_context(|| format!("invalid model file `{}`", path.display()))
}

/// Validates `model` and writes it atomically (a reader never sees half a file).
pub fn save(path: &Path, model: &KoopmanModel) -> Result<()> {
    model
        .validate()
        .with_context(|| format!("refusing to write an invalid model to `{}`", path.display()))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the directory of `{}`", path.display()))?;
    }
    write_atomic(path, &koopman::format::to_bytes(model))
}

#[cfg(test)]
mod tests {
    use super::*;
    use koopman::{InputMap, ModelKind, Observables, Provenance};
    use nalgebra::DMatrix;

    fn model() -> KoopmanModel {
        KoopmanModel {
            kind: ModelKind::Edmd,
            input_map: InputMap::Identity,
            observables: Observables::identity(),
            a: DMatrix::identity(3, 3),
            b: DMatrix::from_element(3, 2, 0.25),
            n: Vec::new(),
            c: DMatrix::identity(3, 3),
            decoder: None,
            dt: 0.05,
            provenance: Provenance::new(),
        }
    }

    #[test]
    fn save_then_load_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/m.safetensors");
        save(&path, &model()).unwrap();
        assert_eq!(load(&path).unwrap(), model());
    }

    #[test]
    fn errors_name_the_file_and_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.safetensors");
        let e = format!("{:#}", load(&missing).unwrap_err());
        assert!(e.contains("missing.safetensors"), "{e}");

        let path = dir.path().join("t.safetensors");
        save(&path, &model()).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
        let e = format!("{:#}", load(&path).unwrap_err());
        assert!(
            e.contains("t.safetensors") && e.contains("truncated"),
            "{e}"
        );

        let mut bad = model();
        bad.b[(0, 0)] = f64::NAN;
        let e = format!("{:#}", save(&path, &bad).unwrap_err());
        assert!(e.contains("t.safetensors") && e.contains("`B`"), "{e}");
    }
}
