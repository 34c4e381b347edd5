//! Data set files: `DIR/{train,val,test}.npz` and `DIR/far_test.npz`, each with arrays
//! `x` `(N, S+1, 3)`, `u` `(N, S, 2)`, the scalar `dt` and the plant's parameters
//! (`wheelbase`, `rear_axle_distance`, `understeer_gain`, `substeps`, `v_max`, `delta_max`),
//! plus `DIR/dataset.toml` with the full generator configuration.
use crate::npz::{NpyArray, read_npz, read_npz_from, write_npz};
use anyhow::{Context, Result, bail};
use sim::{Dataset, PlantConfig, Split};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// File name of the far-from-origin test set.
pub const FAR_TEST_FILE: &str = "far_test.npz";

/// Path of a split's file in `dir`.
pub fn split_path(dir: &Path, split: Split) -> PathBuf {
    dir.join(format!("{}.npz", split.name()))
}

/// Writes one data set to `path` (atomically), with the parameters of the plant that made it.
pub fn write_dataset(path: &Path, data: &Dataset, seed: u64) -> Result<()> {
    write_dataset_with(path, data, seed, true)
}

/// Writes one data set; `with_plant = false` leaves the plant parameters out (logged data of a
/// real robot, whose parameters nobody knows).
pub fn write_dataset_with(path: &Path, data: &Dataset, seed: u64, with_plant: bool) -> Result<()> {
    let p = &data.plant;
    let all_scalars = [
        ("dt", data.dt),
        ("wheelbase", p.params.wheelbase),
        ("rear_axle_distance", p.params.rear_axle_distance),
        ("understeer_gain", p.params.understeer_gain),
        ("substeps", p.substeps as f64),
        ("v_max", p.limits.v_max),
        ("delta_max", p.limits.delta_max),
        ("seed", seed as f64),
    ];
    let scalars: Vec<(&str, f64)> = all_scalars
        .into_iter()
        .filter(|(name, _)| with_plant || matches!(*name, "dt" | "seed"))
        .collect();
    let x_shape = [data.n, data.steps + 1, 3];
    let u_shape = [data.n, data.steps, 2];
    let mut arrays: Vec<(&str, &[usize], &[f64])> =
        vec![("x", &x_shape, &data.x), ("u", &u_shape, &data.u)];
    let values: Vec<[f64; 1]> = scalars.iter().map(|(_, v)| [*v]).collect();
    for ((name, _), v) in scalars.iter().zip(&values) {
        arrays.push((name, &[], v));
    }
    write_npz(path, &arrays)
}

fn scalar(arrays: &BTreeMap<String, NpyArray>, name: &str, file: &Path) -> Result<Option<f64>> {
    match arrays.get(name) {
        None => Ok(None),
        Some(a) => match a.as_scalar() {
            Some(v) if v.is_finite() => Ok(Some(v)),
            _ => bail!(
                "`{}`: field `{name}` must be a finite scalar (shape {:?})",
                file.display(),
                a.shape
            ),
        },
    }
}

/// Reads a data set file, checking shapes and values; errors name the file and the field.
pub fn read_dataset(path: &Path) -> Result<Dataset> {
    dataset_from_arrays(&read_npz(path)?, path)
}

/// [`read_dataset`] on the bytes of a data set file; `path` (where they came from) is named in
/// errors.
pub fn read_dataset_from_bytes(bytes: &[u8], path: &Path) -> Result<Dataset> {
    let arrays = read_npz_from(std::io::Cursor::new(bytes))
        .with_context(|| format!("cannot read `{}`", path.display()))?;
    dataset_from_arrays(&arrays, path)
}

fn dataset_from_arrays(arrays: &BTreeMap<String, NpyArray>, path: &Path) -> Result<Dataset> {
    let field = |name: &str| {
        arrays
            .get(name)
            .with_context(|| format!("`{}`: missing array `{name}`", path.display()))
    };
    let x = field("x")?;
    let u = field("u")?;
    if x.shape.len() != 3 || x.shape[2] != 3 || x.shape[1] < 2 {
        bail!(
            "`{}`: field `x` must have shape (N, S+1, 3) with S ≥ 1, found {:?}",
            path.display(),
            x.shape
        );
    }
    let (n, steps) = (x.shape[0], x.shape[1] - 1);
    if u.shape != [n, steps, 2] {
        bail!(
            "`{}`: field `u` must have shape ({n}, {steps}, 2) to match `x` {:?}, found {:?}",
            path.display(),
            x.shape,
            u.shape
        );
    }
    let dt = scalar(arrays, "dt", path)?
        .with_context(|| format!("`{}`: missing scalar `dt`", path.display()))?;
    let mut plant = PlantConfig::default();
    if let Some(v) = scalar(arrays, "wheelbase", path)? {
        plant.params.wheelbase = v;
    }
    if let Some(v) = scalar(arrays, "rear_axle_distance", path)? {
        plant.params.rear_axle_distance = v;
    }
    if let Some(v) = scalar(arrays, "understeer_gain", path)? {
        plant.params.understeer_gain = v;
    }
    if let Some(v) = scalar(arrays, "substeps", path)? {
        plant.substeps = v.max(1.0) as usize;
    }
    if let Some(v) = scalar(arrays, "v_max", path)? {
        plant.limits.v_max = v;
    }
    if let Some(v) = scalar(arrays, "delta_max", path)? {
        plant.limits.delta_max = v;
    }
    let data = Dataset {
        n,
        steps,
        dt,
        plant,
        x: x.data.clone(),
        u: u.data.clone(),
    };
    data.validate()
        .with_context(|| format!("`{}`", path.display()))?;
    Ok(data)
}

/// Reads `DIR/<split>.npz`.
pub fn read_split(dir: &Path, split: Split) -> Result<Dataset> {
    read_dataset(&split_path(dir, split))
}

/// Reads `DIR/far_test.npz`.
pub fn read_far_test(dir: &Path) -> Result<Dataset> {
    read_dataset(&dir.join(FAR_TEST_FILE))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim::DatasetConfig;

    #[test]
    fn round_trip_and_shape_errors() {
        let cfg = DatasetConfig {
            trajectories: 7,
            steps: 5,
            ..DatasetConfig::default()
        };
        let data = sim::dataset::generate(&cfg, &|_| {}).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.npz");
        write_dataset(&p, &data, 3).unwrap();
        let back = read_dataset(&p).unwrap();
        assert_eq!(back, data);

        write_npz(
            &p,
            &[
                ("x", &[2, 3, 3], &[0.0; 18]),
                ("u", &[2, 3, 2], &[0.0; 12]),
                ("dt", &[], &[0.1]),
            ],
        )
        .unwrap();
        let e = format!("{:#}", read_dataset(&p).unwrap_err());
        assert!(e.contains("`u`") && e.contains("d.npz"), "{e}");

        let mut x = vec![0.0; 18];
        x[4] = f64::NAN;
        write_npz(
            &p,
            &[
                ("x", &[2, 3, 3], &x),
                ("u", &[2, 2, 2], &[0.0; 8]),
                ("dt", &[], &[0.1]),
            ],
        )
        .unwrap();
        let e = format!("{:#}", read_dataset(&p).unwrap_err());
        assert!(e.contains("non-finite"), "{e}");

        write_npz(
            &p,
            &[("x", &[2, 3, 3], &[0.0; 18]), ("u", &[2, 2, 2], &[0.0; 8])],
        )
        .unwrap();
        let e = format!("{:#}", read_dataset(&p).unwrap_err());
        assert!(e.contains("`dt`"), "{e}");
    }
}
