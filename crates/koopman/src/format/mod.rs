//! The model file format `koopman-mpc-model`, version 1 (docs/model-format.md): one
//! safetensors file for every model kind.
//!
//! Tensors (float64, row-major): `a` (`L×L`), `b` (`L×m`), `c` (`3×L`), `n0`, `n1` (`L×L`, bilinear
//! only), and for a deep model `encoder.{l}.weight` (`n_l × n_{l−1}`), `encoder.{l}.bias`,
//! `encoder.input_mean`, `encoder.input_std`, `decoder.{l}.weight`, `decoder.{l}.bias`.
//! `__metadata__` (strings): `format`, `format_version`, `kind`, `structure`, `state_dim`,
//! `input_dim`, `lifted_dim`, `dt`, `input_map` (JSON), `observables` (JSON), `decoder` (JSON or
//! `null`), `provenance` (JSON object of strings).
//!
//! The container is written by hand (it is 8 bytes, a JSON header and raw little-endian data):
//! that keeps the crate free of an extra dependency and lets every error name the field.
mod container;

pub use container::{Container, Tensor};

use crate::observables::EncoderInput;
use crate::{
    Activation, Feature, InputMap, KoopmanError, KoopmanModel, Mlp, ModelKind, Observables,
    Provenance, Structure,
};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

/// The value of `__metadata__.format`.
pub const FORMAT_NAME: &str = "koopman-mpc-model";
/// The version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// `__metadata__.observables`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "kebab-case", deny_unknown_fields)]
enum ObservablesMeta {
    Dictionary {
        features: Vec<Feature>,
    },
    Encoder {
        input: EncoderInput,
        activation: Activation,
        layers: Vec<usize>,
    },
}

/// `__metadata__.decoder` (when not `null`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MlpMeta {
    activation: Activation,
    layers: Vec<usize>,
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> KoopmanError {
    KoopmanError::Format {
        field: field.into(),
        reason: reason.into(),
    }
}

fn matrix_tensor(m: &DMatrix<f64>) -> Tensor {
    // row-major
    let data = (0..m.nrows())
        .flat_map(|i| (0..m.ncols()).map(move |j| (i, j)))
        .map(|(i, j)| m[(i, j)])
        .collect();
    Tensor {
        shape: vec![m.nrows(), m.ncols()],
        data,
    }
}

fn vector_tensor(v: &DVector<f64>) -> Tensor {
    Tensor {
        shape: vec![v.len()],
        data: v.as_slice().to_vec(),
    }
}

fn put_mlp(c: &mut Container, prefix: &str, net: &Mlp) {
    for (l, (w, b)) in net.weights.iter().zip(&net.biases).enumerate() {
        c.tensors
            .insert(format!("{prefix}.{l}.weight"), matrix_tensor(w));
        c.tensors
            .insert(format!("{prefix}.{l}.bias"), vector_tensor(b));
    }
}

/// Serializes a model (any kind) to the bytes of a model file.
pub fn to_bytes(model: &KoopmanModel) -> Vec<u8> {
    let mut c = Container::default();
    let meta = &mut c.metadata;
    meta.insert("format".into(), FORMAT_NAME.into());
    meta.insert("format_version".into(), FORMAT_VERSION.to_string());
    meta.insert("kind".into(), model.kind.name().into());
    meta.insert("structure".into(), model.structure().name().into());
    meta.insert("state_dim".into(), "3".into());
    meta.insert("input_dim".into(), model.input_dim().to_string());
    meta.insert("lifted_dim".into(), model.lifted_dim().to_string());
    // Rust's `Display` for f64 is the shortest string that parses back to the same bits
    meta.insert("dt".into(), model.dt.to_string());
    meta.insert("input_map".into(), json(&model.input_map));
    let obs = match &model.observables {
        Observables::Dictionary(features) => ObservablesMeta::Dictionary {
            features: features.clone(),
        },
        Observables::Encoder { net, input, .. } => ObservablesMeta::Encoder {
            input: *input,
            activation: net.activation,
            layers: net.widths(),
        },
    };
    meta.insert("observables".into(), json(&obs));
    let dec = model.decoder.as_ref().map(|d| MlpMeta {
        activation: d.activation,
        layers: d.widths(),
    });
    meta.insert("decoder".into(), json(&dec));
    meta.insert("provenance".into(), json(&model.provenance));

    c.tensors.insert("a".into(), matrix_tensor(&model.a));
    c.tensors.insert("b".into(), matrix_tensor(&model.b));
    c.tensors.insert("c".into(), matrix_tensor(&model.c));
    for (i, ni) in model.n.iter().enumerate() {
        c.tensors.insert(format!("n{i}"), matrix_tensor(ni));
    }
    if let Observables::Encoder {
        net,
        input_mean,
        input_std,
        ..
    } = &model.observables
    {
        put_mlp(&mut c, "encoder", net);
        c.tensors
            .insert("encoder.input_mean".into(), vector_tensor(input_mean));
        c.tensors
            .insert("encoder.input_std".into(), vector_tensor(input_std));
    }
    if let Some(d) = &model.decoder {
        put_mlp(&mut c, "decoder", d);
    }
    c.to_bytes()
}

fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("metadata serializes")
}

/// Reads the tensors a model file holds, removing each from the container as it is used, so
/// that leftovers can be reported.
struct Reader {
    c: Container,
}

impl Reader {
    fn meta(&self, key: &str) -> Result<&str, KoopmanError> {
        self.c
            .metadata
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| err(format!("__metadata__.{key}"), "missing"))
    }

    fn meta_json<T: serde::de::DeserializeOwned>(&self, key: &str) -> Result<T, KoopmanError> {
        serde_json::from_str(self.meta(key)?)
            .map_err(|e| err(format!("__metadata__.{key}"), format!("invalid: {e}")))
    }

    fn meta_usize(&self, key: &str) -> Result<usize, KoopmanError> {
        let s = self.meta(key)?;
        s.parse().map_err(|_| {
            err(
                format!("__metadata__.{key}"),
                format!("`{s}` is not a non-negative integer"),
            )
        })
    }

    fn matrix(
        &mut self,
        name: &str,
        rows: usize,
        cols: usize,
    ) -> Result<DMatrix<f64>, KoopmanError> {
        let t = self
            .c
            .tensors
            .remove(name)
            .ok_or_else(|| err(name, "missing tensor"))?;
        if t.shape != [rows, cols] {
            return Err(KoopmanError::dimension(
                name,
                format!("[{rows}, {cols}]"),
                format!("{:?}", t.shape),
            ));
        }
        Ok(DMatrix::from_row_slice(rows, cols, &t.data))
    }

    fn vector(&mut self, name: &str, len: usize) -> Result<DVector<f64>, KoopmanError> {
        let t = self
            .c
            .tensors
            .remove(name)
            .ok_or_else(|| err(name, "missing tensor"))?;
        if t.shape != [len] {
            return Err(KoopmanError::dimension(
                name,
                format!("[{len}]"),
                format!("{:?}", t.shape),
            ));
        }
        Ok(DVector::from_vec(t.data))
    }

    fn mlp(&mut self, prefix: &str, meta: &MlpMeta) -> Result<Mlp, KoopmanError> {
        if meta.layers.len() < 2 {
            return Err(err(
                format!("__metadata__.{prefix} layers"),
                format!("{:?}: need an input and at least one layer", meta.layers),
            ));
        }
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for l in 0..meta.layers.len() - 1 {
            let (n_in, n_out) = (meta.layers[l], meta.layers[l + 1]);
            weights.push(self.matrix(&format!("{prefix}.{l}.weight"), n_out, n_in)?);
            biases.push(self.vector(&format!("{prefix}.{l}.bias"), n_out)?);
        }
        Mlp::new(weights, biases, meta.activation, prefix)
    }
}

/// Parses and validates a model file. Every error names the field (and, for numbers, the
/// tensor) at fault; the caller adds the file name.
pub fn from_bytes(bytes: &[u8]) -> Result<KoopmanModel, KoopmanError> {
    let mut r = Reader {
        c: Container::from_bytes(bytes)?,
    };
    r.check_format()?;
    let kind = r.kind()?;
    let structure = r.structure()?;
    let (m, l) = r.dimensions()?;
    let dt = r.dt()?;
    let input_map: InputMap = r.meta_json("input_map")?;
    let obs_meta: ObservablesMeta = r.meta_json("observables")?;
    let dec_meta: Option<MlpMeta> = r.meta_json("decoder")?;
    let provenance: Provenance = r.meta_json("provenance")?;
    let observables = r.observables(obs_meta, l)?;
    let decoder = dec_meta.map(|d| r.mlp("decoder", &d)).transpose()?;
    let a = r.matrix("a", l, l)?;
    let b = r.matrix("b", l, m)?;
    let c = r.matrix("c", 3, l)?;
    let nmat = match structure {
        Structure::Linear => Vec::new(),
        Structure::Bilinear => (0..m)
            .map(|i| r.matrix(&format!("n{i}"), l, l))
            .collect::<Result<_, _>>()?,
    };
    if let Some(name) = r.c.tensors.keys().next() {
        return Err(err(
            name.as_str(),
            format!(
                "unexpected tensor for a {} {} model",
                structure.name(),
                kind.name()
            ),
        ));
    }
    let model = KoopmanModel {
        kind,
        input_map,
        observables,
        a,
        b,
        n: nmat,
        c,
        decoder,
        dt,
        provenance,
    };
    model.validate()?;
    Ok(model)
}

impl Reader {
    /// The format's name and version.
    fn check_format(&self) -> Result<(), KoopmanError> {
        let format = self.meta("format")?;
        if format != FORMAT_NAME {
            return Err(err(
                "__metadata__.format",
                format!("`{format}`, expected `{FORMAT_NAME}`"),
            ));
        }
        let version = self.meta("format_version")?;
        if version != FORMAT_VERSION.to_string() {
            return Err(err(
                "__metadata__.format_version",
                format!(
                    "unsupported version `{version}` (this build reads version {FORMAT_VERSION})"
                ),
            ));
        }
        Ok(())
    }

    fn kind(&self) -> Result<ModelKind, KoopmanError> {
        match self.meta("kind")? {
            "linearized" => Ok(ModelKind::Linearized),
            "edmd" => Ok(ModelKind::Edmd),
            "deep-koopman" => Ok(ModelKind::DeepKoopman),
            other => Err(err(
                "__metadata__.kind",
                format!("`{other}`, expected linearized, edmd or deep-koopman"),
            )),
        }
    }

    fn structure(&self) -> Result<Structure, KoopmanError> {
        let name = self.meta("structure")?;
        name.parse().map_err(|_| {
            err(
                "__metadata__.structure",
                format!("`{name}`, expected {}", Structure::expected()),
            )
        })
    }

    /// The input and lifted dimensions `(m, L)`, after checking the state's (3) and the input's (2).
    fn dimensions(&self) -> Result<(usize, usize), KoopmanError> {
        let n = self.meta_usize("state_dim")?;
        if n != 3 {
            return Err(KoopmanError::dimension("__metadata__.state_dim", 3, n));
        }
        let m = self.meta_usize("input_dim")?;
        if m != 2 {
            return Err(KoopmanError::dimension("__metadata__.input_dim", 2, m));
        }
        let l = self.meta_usize("lifted_dim")?;
        if l == 0 {
            return Err(KoopmanError::dimension("__metadata__.lifted_dim", "≥ 1", 0));
        }
        Ok((m, l))
    }

    fn dt(&self) -> Result<f64, KoopmanError> {
        let dt_text = self.meta("dt")?;
        dt_text
            .parse()
            .map_err(|_| err("__metadata__.dt", format!("`{dt_text}` is not a number")))
    }

    /// The dictionary or the encoder (its network and input normalization), of dimension `l`.
    fn observables(
        &mut self,
        meta: ObservablesMeta,
        l: usize,
    ) -> Result<Observables, KoopmanError> {
        let observables = match meta {
            ObservablesMeta::Dictionary { features } => Observables::Dictionary(features),
            ObservablesMeta::Encoder {
                input,
                activation,
                layers,
            } => {
                let net = self.mlp(
                    "encoder",
                    &MlpMeta {
                        activation,
                        layers: layers.clone(),
                    },
                )?;
                if layers[0] != input.width() {
                    return Err(KoopmanError::dimension(
                        "__metadata__.observables.layers[0] (encoder input)",
                        input.width(),
                        layers[0],
                    ));
                }
                let w = input.width();
                Observables::Encoder {
                    net,
                    input,
                    input_mean: self.vector("encoder.input_mean", w)?,
                    input_std: self.vector("encoder.input_std", w)?,
                }
            }
        };
        if observables.dim() != l {
            return Err(KoopmanError::dimension(
                "__metadata__.lifted_dim (vs. observables)",
                observables.dim(),
                l,
            ));
        }
        Ok(observables)
    }
}

#[cfg(test)]
pub(crate) mod tests;
