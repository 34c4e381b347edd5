//! `koopman_mpc.KoopmanModel`: every model kind of the `koopman` crate (lift, step, output,
//! decode, rollout), loaded from and saved to the model file format (docs/model-format.md).
use crate::arrays::{Array, Dim, array_arg, to_numpy};
use crate::config::{from_json, parse_config};
use crate::errors::{ModelError, model_err};
use crate::sim_py::input_arg;
use koopman::format::Container;
use koopman::{Feature, InputMap, KoopmanModel, ModelKind, Observables, Provenance};
use nalgebra::{DMatrix, DVector, Vector2};
use numpy::PyArrayDyn;
use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};
use sim::{Input, State};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A lifted prediction model (`koopman::KoopmanModel`).
#[pyclass(module = "koopman_mpc._native", name = "KoopmanModel", frozen)]
pub struct PyKoopmanModel {
    /// The Rust model.
    pub model: KoopmanModel,
}

/// Reads either one vector of `width` (returns batch `None`) or a batch `(N, width)`.
fn batch_arg(obj: &Bound<'_, PyAny>, name: &str, width: usize) -> PyResult<(Array, Option<usize>)> {
    let ndim = obj
        .getattr("ndim")
        .ok()
        .and_then(|n| n.extract::<usize>().ok())
        .unwrap_or_else(|| {
            // a nested list: 2-D when its first element is itself a sequence
            obj.get_item(0)
                .map(|f| if f.extract::<f64>().is_ok() { 1 } else { 2 })
                .unwrap_or(1)
        });
    if ndim == 2 {
        let a = array_arg(obj, name, &[Dim::Any("N"), Dim::Is(width)])?;
        let n = a.shape[0];
        Ok((a, Some(n)))
    } else {
        Ok((array_arg(obj, name, &[Dim::Is(width)])?, None))
    }
}

/// Reads an argument of shape `dims`, with a leading `N` when the other argument was a batch
/// of `N` ([`batch_arg`]'s `Some(N)`).
fn batched_arg(
    obj: &Bound<'_, PyAny>,
    name: &str,
    batch: Option<usize>,
    dims: &[Dim],
) -> PyResult<Array> {
    let shape: Vec<Dim> = batch
        .map(Dim::Is)
        .into_iter()
        .chain(dims.iter().copied())
        .collect();
    array_arg(obj, name, &shape)
}

fn matrix_to_numpy<'py>(
    py: Python<'py>,
    m: &DMatrix<f64>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let data: Vec<f64> = (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| m[(i, j)]))
        .collect();
    to_numpy(py, data, &[m.nrows(), m.ncols()])
}

fn matrix_arg(obj: &Bound<'_, PyAny>, name: &str, rows: Dim, cols: Dim) -> PyResult<DMatrix<f64>> {
    let a = array_arg(obj, name, &[rows, cols])?;
    Ok(DMatrix::from_row_slice(a.shape[0], a.shape[1], &a.data))
}

fn shape_out(batch: Option<usize>, width: usize) -> Vec<usize> {
    match batch {
        Some(n) => vec![n, width],
        None => vec![width],
    }
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, then a rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir)?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

impl PyKoopmanModel {
    fn states(&self, x: &Array, batch: Option<usize>) -> Vec<State> {
        let n = batch.unwrap_or(1);
        (0..n)
            .map(|i| State::new(x.data[3 * i], x.data[3 * i + 1], x.data[3 * i + 2]))
            .collect()
    }

    fn lifted(
        &self,
        obj: &Bound<'_, PyAny>,
        name: &str,
    ) -> PyResult<(Vec<DVector<f64>>, Option<usize>)> {
        let l = self.model.lifted_dim();
        let (z, batch) = batch_arg(obj, name, l)?;
        let n = batch.unwrap_or(1);
        Ok((
            (0..n)
                .map(|i| DVector::from_column_slice(&z.data[i * l..(i + 1) * l]))
                .collect(),
            batch,
        ))
    }

    /// Rollout of lifted states (`lifted = true`) or decoded states.
    fn rollout_impl<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        lifted: bool,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (x, batch) = batch_arg(x0, "x0", 3)?;
        let n = batch.unwrap_or(1);
        let u = batched_arg(u, "u", batch, &[Dim::Any("S"), Dim::Is(2)])?;
        let steps = u.shape[u.shape.len() - 2];
        let starts = self.states(&x, batch);
        let model = &self.model;
        let l = model.lifted_dim();
        let width = if lifted { l } else { 3 };
        let out = py.detach(|| {
            let mut out = Vec::with_capacity(n * (steps + 1) * width);
            let mut ws = model.workspace();
            let mut z = DVector::zeros(l);
            let mut next = DVector::zeros(l);
            for (i, x0) in starts.iter().enumerate() {
                model.lift_into(x0, &mut ws, &mut z);
                let emit = |z: &DVector<f64>,
                            ws: &mut koopman::model::ModelWorkspace,
                            out: &mut Vec<f64>| {
                    if lifted {
                        out.extend_from_slice(z.as_slice());
                    } else {
                        out.extend_from_slice(model.decode_with(z, ws).as_slice());
                    }
                };
                emit(&z, &mut ws, &mut out);
                for k in 0..steps {
                    let o = (i * steps + k) * 2;
                    let w = model.model_input(&Input::new(u.data[o], u.data[o + 1]));
                    model.step_into(&z, &w, &mut next);
                    std::mem::swap(&mut z, &mut next);
                    emit(&z, &mut ws, &mut out);
                }
            }
            out
        });
        let shape = match batch {
            Some(n) => vec![n, steps + 1, width],
            None => vec![steps + 1, width],
        };
        to_numpy(py, out, &shape)
    }

    fn container(&self) -> PyResult<Container> {
        Container::from_bytes(&koopman::format::to_bytes(&self.model)).map_err(model_err)
    }
}

#[pymethods]
impl PyKoopmanModel {
    /// Loads and validates a model file (docs/model-format.md).
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let bytes = std::fs::read(&path).map_err(|e| {
            PyOSError::new_err(format!("cannot read model file `{}`: {e}", path.display()))
        })?;
        let model = koopman::format::from_bytes(&bytes).map_err(|e| {
            ModelError::new_err(format!("invalid model file `{}`: {e}", path.display()))
        })?;
        Ok(Self { model })
    }

    /// A built-in model, the same registry as `kmpc run --model` and `kmpcd`'s
    /// `[model] builtin`: `"default"`, `"paper-linear"`, `"deep-koopman"`, `"realistic"` or
    /// `"analytic"` (built at sample time `ts` with `harmonics` heading harmonics).
    #[staticmethod]
    #[pyo3(signature = (name, ts = 0.05, harmonics = koopman::builtin::DEFAULT_HARMONICS))]
    fn builtin(name: &str, ts: f64, harmonics: u32) -> PyResult<Self> {
        let which = koopman::BuiltinModel::from_name(name)
            .map_err(|e| PyValueError::new_err(format!("argument `name`: {e}")))?;
        let model = which
            .load(ts, harmonics)
            .map_err(|e| PyValueError::new_err(format!("built-in model `{name}`: {e}")))?;
        Ok(Self { model })
    }

    /// Parses the bytes of a model file.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        let model = koopman::format::from_bytes(data).map_err(model_err)?;
        Ok(Self { model })
    }

    /// `KoopmanModel.from_matrices(A, B, C, dt, *, N=None, features=None, input_map=None,
    /// kind="edmd", provenance=None)`: a dictionary model from its matrices. `features` is a list
    /// of feature dicts (docs/model-format.md; default: the identity `z = x`), `N` a list of
    /// two `L × L` matrices for a bilinear model, `input_map` a dict (`{"type": "identity"}` or
    /// `{"type": "speed-yaw-rate", "wheelbase": ℓ}`).
    #[staticmethod]
    #[pyo3(signature = (a, b, c, dt, *, n=None, features=None, input_map=None, kind="edmd", provenance=None))]
    #[allow(clippy::too_many_arguments)]
    fn from_matrices(
        a: &Bound<'_, PyAny>,
        b: &Bound<'_, PyAny>,
        c: &Bound<'_, PyAny>,
        dt: f64,
        n: Option<&Bound<'_, PyAny>>,
        features: Option<&Bound<'_, PyAny>>,
        input_map: Option<&Bound<'_, PyAny>>,
        kind: &str,
        provenance: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let observables = match features {
            Some(f) if !f.is_none() => {
                Observables::Dictionary(parse_config::<Vec<Feature>>(f, "features")?)
            }
            _ => Observables::identity(),
        };
        let l = observables.dim();
        let a = matrix_arg(a, "a", Dim::Is(l), Dim::Is(l))?;
        let b = matrix_arg(b, "b", Dim::Is(l), Dim::Is(2))?;
        let c = matrix_arg(c, "c", Dim::Is(3), Dim::Is(l))?;
        let n = match n {
            Some(list) if !list.is_none() => {
                let items: Vec<Bound<'_, PyAny>> = list.try_iter()?.collect::<PyResult<_>>()?;
                if items.len() != 2 {
                    return Err(PyValueError::new_err(format!(
                        "argument `n`: expected 2 matrices (one per input), got {}",
                        items.len()
                    )));
                }
                items
                    .iter()
                    .enumerate()
                    .map(|(i, m)| matrix_arg(m, &format!("n[{i}]"), Dim::Is(l), Dim::Is(l)))
                    .collect::<PyResult<Vec<_>>>()?
            }
            _ => Vec::new(),
        };
        let input_map: InputMap = match input_map {
            Some(m) if !m.is_none() => parse_config(m, "input_map")?,
            _ => InputMap::Identity,
        };
        let kind: ModelKind = serde_json::from_value(serde_json::Value::String(kind.into()))
            .map_err(|_| {
                PyValueError::new_err(format!(
                    "argument `kind`: `{kind}` (allowed: linearized, edmd, deep-koopman)"
                ))
            })?;
        let provenance: Provenance = match provenance {
            Some(p) if !p.is_none() => parse_config(p, "provenance")?,
            _ => Provenance::new(),
        };
        let model = KoopmanModel {
            kind,
            input_map,
            observables,
            a,
            b,
            n,
            c,
            decoder: None,
            dt,
            provenance,
        };
        model.validate().map_err(model_err)?;
        Ok(Self { model })
    }

    /// The bytes of the model file.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &koopman::format::to_bytes(&self.model))
    }

    /// Validates the model and writes it atomically (temporary file + rename).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.model.validate().map_err(model_err)?;
        write_atomic(&path, &koopman::format::to_bytes(&self.model)).map_err(|e| {
            PyOSError::new_err(format!("cannot write model file `{}`: {e}", path.display()))
        })
    }

    /// `z = φ(x)` for a state (3,) or a batch (N, 3): (L,) or (N, L).
    fn lift<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (xa, batch) = batch_arg(x, "x", 3)?;
        let l = self.model.lifted_dim();
        let mut ws = self.model.workspace();
        let mut z = DVector::zeros(l);
        let mut out = Vec::with_capacity(batch.unwrap_or(1) * l);
        for s in self.states(&xa, batch) {
            self.model.lift_into(&s, &mut ws, &mut z);
            out.extend_from_slice(z.as_slice());
        }
        to_numpy(py, out, &shape_out(batch, l))
    }

    /// The model input `w = g(u)` for a physical input `u = [v, δ]` (2,) or (N, 2).
    fn model_input<'py>(
        &self,
        py: Python<'py>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (ua, batch) = batch_arg(u, "u", 2)?;
        let out: Vec<f64> = ua
            .data
            .chunks(2)
            .flat_map(|c| {
                let w = self.model.model_input(&Input::new(c[0], c[1]));
                [w[0], w[1]]
            })
            .collect();
        to_numpy(py, out, &shape_out(batch, 2))
    }

    /// One step `z⁺ = A z + B w (+ Σᵢ wᵢ Nᵢ z)` with `w = g(u)`: `z` (L,) and `u` (2,), or
    /// batches (N, L) and (N, 2). With `model_input=True`, `u` is already `w`.
    #[pyo3(signature = (z, u, model_input=false))]
    fn step<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
        model_input: bool,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (zs, batch) = self.lifted(z, "z")?;
        let n = batch.unwrap_or(1);
        let ua = batched_arg(u, "u", batch, &[Dim::Is(2)])?;
        let l = self.model.lifted_dim();
        let mut out = Vec::with_capacity(n * l);
        let mut next = DVector::zeros(l);
        for (i, zi) in zs.iter().enumerate() {
            let raw = Vector2::new(ua.data[2 * i], ua.data[2 * i + 1]);
            let w = if model_input {
                raw
            } else {
                self.model.model_input(&raw)
            };
            self.model.step_into(zi, &w, &mut next);
            out.extend_from_slice(next.as_slice());
        }
        to_numpy(py, out, &shape_out(batch, l))
    }

    /// `y = C z` for (L,) or (N, L).
    fn output<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (zs, batch) = self.lifted(z, "z")?;
        let out: Vec<f64> = zs
            .iter()
            .flat_map(|z| self.model.output(z).as_slice().to_vec())
            .collect();
        to_numpy(py, out, &shape_out(batch, 3))
    }

    /// `x̂ = decoder(z)` (or `C z` without a decoder) for (L,) or (N, L).
    fn decode<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (zs, batch) = self.lifted(z, "z")?;
        let mut ws = self.model.workspace();
        let out: Vec<f64> = zs
            .iter()
            .flat_map(|z| self.model.decode_with(z, &mut ws).as_slice().to_vec())
            .collect();
        to_numpy(py, out, &shape_out(batch, 3))
    }

    /// Open-loop prediction (eq. 12) from `x0` (3,) under the physical inputs `u` (S, 2):
    /// the decoded states (S+1, 3), the first `decode(lift(x0))`. Batched: `x0` (N, 3) and
    /// `u` (N, S, 2) give (N, S+1, 3).
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.rollout_impl(py, x0, u, false)
    }

    /// Like `rollout`, but returns the lifted states (S+1, L) (or (N, S+1, L)).
    fn rollout_lifted<'py>(
        &self,
        py: Python<'py>,
        x0: &Bound<'py, PyAny>,
        u: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.rollout_impl(py, x0, u, true)
    }

    /// The input matrix at `z`, `B(z) = B + [N₁ z, N₂ z]` (L, 2); `B` for a linear model.
    fn input_matrix_at<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let l = self.model.lifted_dim();
        let za = array_arg(z, "z", &[Dim::Is(l)])?;
        let mut out = DMatrix::zeros(l, 2);
        self.model
            .input_matrix_at(&DVector::from_column_slice(&za.data), &mut out);
        matrix_to_numpy(py, &out)
    }

    /// `u = g⁻¹(w)`, holding `previous_delta` when `|w₁| < speed_epsilon`.
    #[pyo3(signature = (w, previous_delta=0.0, speed_epsilon=1e-3))]
    fn physical_input<'py>(
        &self,
        py: Python<'py>,
        w: &Bound<'py, PyAny>,
        previous_delta: f64,
        speed_epsilon: f64,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let w = input_arg(w, "w")?;
        let u = self
            .model
            .input_map
            .to_physical(&w, previous_delta, speed_epsilon);
        to_numpy(py, u.as_slice().to_vec(), &[2])
    }

    /// `A` (L, L).
    #[getter(A)]
    fn a<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        matrix_to_numpy(py, &self.model.a)
    }

    /// `B` (L, 2).
    #[getter(B)]
    fn b<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        matrix_to_numpy(py, &self.model.b)
    }

    /// `C` (3, L).
    #[getter(C)]
    fn c<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        matrix_to_numpy(py, &self.model.c)
    }

    /// The bilinear terms `[N₁, N₂]` (each (L, L)); empty for a linear model.
    #[getter(N)]
    fn n<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let items = self
            .model
            .n
            .iter()
            .map(|m| matrix_to_numpy(py, m))
            .collect::<PyResult<Vec<_>>>()?;
        PyList::new(py, items)
    }

    /// Sample time (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.model.dt
    }

    /// `"linearized"`, `"edmd"` or `"deep-koopman"`.
    #[getter]
    fn kind(&self) -> &'static str {
        self.model.kind.name()
    }

    /// `"linear"` or `"bilinear"`.
    #[getter]
    fn structure(&self) -> &'static str {
        self.model.structure().name()
    }

    /// Lifted dimension `L`.
    #[getter]
    fn lifted_dim(&self) -> usize {
        self.model.lifted_dim()
    }

    /// True when the model decodes with a network (deep Koopman) rather than `C`.
    #[getter]
    fn has_decoder(&self) -> bool {
        self.model.decoder.is_some()
    }

    /// The input map as a dict.
    #[getter]
    fn input_map<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::config::to_python(py, &self.model.input_map)
    }

    /// How the model was made (dict of strings).
    #[getter]
    fn provenance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::config::to_python(py, &self.model.provenance)
    }

    /// The file's `__metadata__`, JSON values parsed (observables, decoder, input map, …).
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.container()?;
        let d = PyDict::new(py);
        for (k, v) in &c.metadata {
            match serde_json::from_str::<serde_json::Value>(v) {
                Ok(j) if j.is_object() || j.is_null() => d.set_item(k, from_json(py, &j)?)?,
                _ => d.set_item(k, v)?,
            }
        }
        Ok(d)
    }

    /// Every tensor of the model file by name (e.g. `encoder.0.weight`), as arrays.
    fn tensors<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.container()?;
        let d = PyDict::new(py);
        for (k, t) in c.tensors {
            d.set_item(k, to_numpy(py, t.data, &t.shape)?)?;
        }
        Ok(d)
    }

    /// Largest eigenvalue magnitude of `A`.
    #[getter]
    fn spectral_radius(&self) -> f64 {
        self.model.spectral_radius()
    }

    /// `C A` (3, L), for the ESO.
    #[getter(CA)]
    fn ca<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        matrix_to_numpy(py, &self.model.ca())
    }

    /// `C B` (3, 2), for the ESO.
    #[getter(CB)]
    fn cb<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        matrix_to_numpy(py, &self.model.cb())
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.model == other.model
    }

    fn __repr__(&self) -> String {
        format!(
            "KoopmanModel(kind={:?}, structure={:?}, lifted_dim={}, dt={}, decoder={})",
            self.model.kind.name(),
            self.structure(),
            self.model.lifted_dim(),
            self.model.dt,
            self.model.decoder.is_some()
        )
    }
}

/// Registers the model class.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyKoopmanModel>()?;
    Ok(())
}
