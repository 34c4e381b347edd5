//! Model files (docs/model-format.md) on disk: the bytes are `koopman::format`'s, this module
//! adds the file I/O, atomic writes and the file name in every error.
use crate::atomic_file::write_atomic;
use anyhow::{Context, Result, bail};
use koopman::KoopmanModel;
use std::path::Path;

/// Reads and validates a model file.
pub fn load(path: &Path) -> Result<KoopmanModel> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read model file `{}`", path.display()))?;
    koopman::format::from_bytes(&bytes)
        .with_context(|| format!("invalid model file `{}`", path.display()))
}

/// The horizon over which [`KoopmanModel::unstable_prediction_warning`] judges a model read outside a
/// controller (`model show`, `model eval`, `eso certify`): the default controller's `N0`.
pub const DEFAULT_HORIZON: usize = 25;

/// Reads the model named on the command line: a built-in model (`default`, `paper-linear`,
/// `deep-koopman`, `analytic`: `koopman::BuiltinModel`, as `kmpc run --model` and kmpcd's
/// `[model] builtin`) or a model file. `ts` is the sample time of the analytic model (the files
/// carry their own). Warns on stderr when the prediction is unstable over `horizon` steps
/// ([`KoopmanModel::unstable_prediction_warning`]). Returns the model and where it came from, in words.
pub fn load_named(name: &Path, ts: f64, horizon: usize) -> Result<(KoopmanModel, String)> {
    let builtin = name
        .to_str()
        .and_then(|n| koopman::BuiltinModel::from_name(n).ok());
    let (model, source) = match builtin {
        Some(b) => {
            let harmonics = koopman::builtin::DEFAULT_HARMONICS;
            let model = b
                .load(ts, harmonics)
                .with_context(|| format!("built-in model `{}`", b.name()))?;
            (model, b.source(harmonics))
        }
        None if !name.exists() && name.extension().is_none() => bail!(
            "`{}` is neither a built-in model ({}) nor a model file",
            name.display(),
            koopman::BuiltinModel::ALL.map(|m| m.name()).join(", ")
        ),
        None => (load(name)?, name.display().to_string()),
    };
    if let Some(w) = model.unstable_prediction_warning(horizon) {
        eprintln!("warning: model `{}`: {w}", name.display());
    }
    Ok((model, source))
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
    fn an_unstable_prediction_is_warned_about_with_its_spectral_radius() {
        assert_eq!(model().unstable_prediction_warning(25), None);
        let mut m = model();
        m.a[(0, 0)] = 1e6;
        let w = m.unstable_prediction_warning(25).unwrap();
        assert_eq!(
            w,
            "its prediction is unstable over the horizon: ρ(A) = 1000000.000000, ρ(A)^25 = 1.000e150 > 10 (expect failed solves and fallbacks; refit or check the file)"
        );
        // a slow drift passes: 1.05^25 ≈ 3.4
        m.a[(0, 0)] = 1.05;
        assert_eq!(m.unstable_prediction_warning(25), None);
    }

    #[test]
    fn built_in_names_and_files_load_alike() {
        for b in koopman::BuiltinModel::ALL {
            let (m, source) = load_named(Path::new(b.name()), 0.05, DEFAULT_HORIZON).unwrap();
            assert_eq!(
                m,
                b.load(0.05, koopman::builtin::DEFAULT_HARMONICS).unwrap()
            );
            assert_eq!(source, b.source(koopman::builtin::DEFAULT_HARMONICS));
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        save(&path, &model()).unwrap();
        assert_eq!(load_named(&path, 0.05, 25).unwrap().0, model());
        let e = format!(
            "{:#}",
            load_named(Path::new("nonesuch"), 0.05, 25).unwrap_err()
        );
        assert_eq!(
            e,
            "`nonesuch` is neither a built-in model (default, paper-linear, deep-koopman, analytic, realistic) nor a model file"
        );
        let e = format!(
            "{:#}",
            load_named(&dir.path().join("m2.safetensors"), 0.05, 25).unwrap_err()
        );
        assert!(e.contains("cannot read model file"), "{e}");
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
