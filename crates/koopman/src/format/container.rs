//! The safetensors container, hand-written: `u64` little-endian header length `n`, `n` bytes of
//! JSON header (padded with spaces to a multiple of 8), then the raw tensor bytes.
//!
//! Only `F64` (little-endian IEEE 754 binary64, row-major) is written or read. The header maps
//! each tensor name to `{"dtype", "shape", "data_offsets": [begin, end]}` (offsets relative to
//! the start of the data) and holds `"__metadata__"`, a map of string to string.
use crate::KoopmanError;
use serde_json::{Map, Value};
use std::collections::BTreeMap;

/// Largest header accepted (bytes), as in the reference implementation.
pub const MAX_HEADER: u64 = 100_000_000;

/// One tensor: its shape and values in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Shape, outermost first.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub data: Vec<f64>,
}

/// The metadata and tensors of one file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Container {
    /// `__metadata__`.
    pub metadata: BTreeMap<String, String>,
    /// Tensors by name.
    pub tensors: BTreeMap<String, Tensor>,
}

fn err(field: impl Into<String>, reason: impl Into<String>) -> KoopmanError {
    KoopmanError::Format {
        field: field.into(),
        reason: reason.into(),
    }
}

impl Container {
    /// Serializes: tensors in the order of their names.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut header = Map::new();
        let meta: Map<String, Value> = self
            .metadata
            .iter()
            .map(|(k, v)| (k.clone(), Value::String(v.clone())))
            .collect();
        header.insert("__metadata__".into(), Value::Object(meta));
        let mut offset = 0usize;
        for (name, t) in &self.tensors {
            let end = offset + 8 * t.data.len();
            let mut entry = Map::new();
            entry.insert("dtype".into(), Value::from("F64"));
            entry.insert("shape".into(), Value::from(t.shape.clone()));
            entry.insert("data_offsets".into(), Value::from(vec![offset, end]));
            header.insert(name.clone(), Value::Object(entry));
            offset = end;
        }
        let mut json = serde_json::to_vec(&Value::Object(header)).expect("JSON of strings");
        while !json.len().is_multiple_of(8) {
            json.push(b' ');
        }
        let mut out = Vec::with_capacity(8 + json.len() + offset);
        out.extend_from_slice(&(json.len() as u64).to_le_bytes());
        out.extend_from_slice(&json);
        for t in self.tensors.values() {
            for v in &t.data {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// Parses and checks the container: header length, JSON, dtypes, shapes, offsets (in bounds,
    /// matching the shape, not overlapping, covering the data).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, KoopmanError> {
        if bytes.len() < 8 {
            return Err(err(
                "header length",
                format!(
                    "file is {} bytes, shorter than the 8-byte header length",
                    bytes.len()
                ),
            ));
        }
        let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
        if n > MAX_HEADER {
            return Err(err(
                "header length",
                format!("{n} bytes exceeds the limit of {MAX_HEADER} (not a model file?)"),
            ));
        }
        let n = n as usize;
        if 8 + n > bytes.len() {
            return Err(err(
                "header length",
                format!(
                    "header of {n} bytes but the file has {} after the length (truncated?)",
                    bytes.len() - 8
                ),
            ));
        }
        let header: Value = serde_json::from_slice(&bytes[8..8 + n])
            .map_err(|e| err("header", format!("not valid JSON: {e}")))?;
        let Value::Object(header) = header else {
            return Err(err("header", "not a JSON object"));
        };
        let data = &bytes[8 + n..];
        let mut out = Container::default();
        let mut spans = Vec::new();
        for (name, entry) in &header {
            if name == "__metadata__" {
                let Value::Object(meta) = entry else {
                    return Err(err("__metadata__", "not a JSON object"));
                };
                for (k, v) in meta {
                    let Value::String(s) = v else {
                        return Err(err(format!("__metadata__.{k}"), "not a string"));
                    };
                    out.metadata.insert(k.clone(), s.clone());
                }
                continue;
            }
            let (tensor, span) = parse_tensor(name, entry, data)?;
            spans.push((span, name.clone()));
            out.tensors.insert(name.clone(), tensor);
        }
        spans.sort();
        let mut end = 0;
        for ((b, e), name) in &spans {
            if *b != end {
                return Err(err(
                    format!("{name}.data_offsets"),
                    format!(
                        "starts at {b}, expected {end} (tensors must be contiguous, without overlap)"
                    ),
                ));
            }
            end = *e;
        }
        if end != data.len() {
            return Err(err(
                "data",
                format!(
                    "tensors cover {end} bytes but the file holds {} after the header (truncated or extra data)",
                    data.len()
                ),
            ));
        }
        Ok(out)
    }
}

fn parse_tensor(
    name: &str,
    entry: &Value,
    data: &[u8],
) -> Result<(Tensor, (usize, usize)), KoopmanError> {
    let Value::Object(entry) = entry else {
        return Err(err(name, "tensor entry is not a JSON object"));
    };
    for key in entry.keys() {
        if !matches!(key.as_str(), "dtype" | "shape" | "data_offsets") {
            return Err(err(format!("{name}.{key}"), "unknown key in tensor entry"));
        }
    }
    match entry.get("dtype").and_then(Value::as_str) {
        Some("F64") => {}
        Some(other) => {
            return Err(err(
                format!("{name}.dtype"),
                format!(
                    "{other}, expected F64 (write little-endian float64: numpy `astype('<f8')`)"
                ),
            ));
        }
        None => return Err(err(format!("{name}.dtype"), "missing or not a string")),
    }
    let uints = |key: &str| -> Result<Vec<usize>, KoopmanError> {
        let Some(Value::Array(items)) = entry.get(key) else {
            return Err(err(format!("{name}.{key}"), "missing or not an array"));
        };
        items
            .iter()
            .map(|v| {
                v.as_u64()
                    .and_then(|u| usize::try_from(u).ok())
                    .ok_or_else(|| {
                        err(
                            format!("{name}.{key}"),
                            format!("{v} is not a non-negative integer"),
                        )
                    })
            })
            .collect()
    };
    let shape = uints("shape")?;
    let offsets = uints("data_offsets")?;
    let [begin, end] = offsets[..] else {
        return Err(err(
            format!("{name}.data_offsets"),
            format!("{} values, expected 2", offsets.len()),
        ));
    };
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| err(format!("{name}.shape"), "element count overflows"))?;
    if end < begin || end > data.len() {
        return Err(err(
            format!("{name}.data_offsets"),
            format!(
                "[{begin}, {end}] outside the {} data bytes (truncated?)",
                data.len()
            ),
        ));
    }
    if count.checked_mul(8) != Some(end - begin) {
        return Err(err(
            format!("{name}.data_offsets"),
            format!(
                "{} bytes for shape {shape:?}, expected {count} × 8",
                end - begin
            ),
        ));
    }
    let values = data[begin..end]
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    Ok((
        Tensor {
            shape,
            data: values,
        },
        (begin, end),
    ))
}
