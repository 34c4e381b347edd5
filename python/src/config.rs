//! Configuration arguments: a Python dict (or TOML text) deserialized into the Rust config
//! structs, so that unknown keys and bad values give the same messages as the CLI's.
use crate::errors::KmpcError;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Number, Value};

/// Converts plain Python data (dict, list, tuple, str, int, float, bool, None) to JSON.
pub fn to_json(obj: &Bound<'_, PyAny>, path: &str) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if obj.is_instance_of::<PyBool>() {
        return Ok(Value::Bool(obj.extract()?));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(v) = obj.extract::<i64>() {
            return Ok(Value::Number(v.into()));
        }
        let v: u64 = obj.extract()?;
        return Ok(Value::Number(v.into()));
    }
    if obj.is_instance_of::<PyFloat>() {
        let v: f64 = obj.extract()?;
        return Number::from_f64(v)
            .map(Value::Number)
            .ok_or_else(|| PyValueError::new_err(format!("`{path}`: non-finite value {v}")));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(Value::String(obj.extract()?));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = Map::new();
        for (k, v) in d.iter() {
            let key: String = k.extract().map_err(|_| {
                PyValueError::new_err(format!("`{path}`: dictionary keys must be strings"))
            })?;
            let sub = if path.is_empty() {
                key.clone()
            } else {
                format!("{path}.{key}")
            };
            map.insert(key, to_json(&v, &sub)?);
        }
        return Ok(Value::Object(map));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() || obj.hasattr("tolist")? {
        let items = if obj.hasattr("tolist")? && !obj.is_instance_of::<PyList>() {
            obj.call_method0("tolist")?
        } else {
            obj.clone()
        };
        if items.is_instance_of::<PyFloat>() || items.is_instance_of::<PyInt>() {
            return to_json(&items, path);
        }
        let mut out = Vec::new();
        for (i, item) in items.try_iter()?.enumerate() {
            out.push(to_json(&item?, &format!("{path}[{i}]"))?);
        }
        return Ok(Value::Array(out));
    }
    Err(PyValueError::new_err(format!(
        "`{path}`: unsupported value of type {}",
        obj.get_type().name()?
    )))
}

/// Converts JSON to Python data (via the `json` module).
pub fn from_json<'py>(py: Python<'py>, value: &Value) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value)
        .map_err(|e| PyValueError::new_err(format!("internal JSON error: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A Rust value as Python data.
pub fn to_python<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let v = serde_json::to_value(value)
        .map_err(|e| PyValueError::new_err(format!("internal JSON error: {e}")))?;
    from_json(py, &v)
}

/// Reads a config argument: `None` gives `T::default()`, a dict is deserialized (missing keys
/// take their defaults where `T` allows it), a string is parsed as TOML.
pub fn config_arg<T: DeserializeOwned + Default>(
    obj: Option<&Bound<'_, PyAny>>,
    name: &str,
) -> PyResult<T> {
    let Some(obj) = obj else {
        return Ok(T::default());
    };
    if obj.is_none() {
        return Ok(T::default());
    }
    parse_config(obj, name)
}

/// Like [`config_arg`] for types without a default (a value is required).
pub fn parse_config<T: DeserializeOwned>(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<T> {
    if let Ok(text) = obj.extract::<String>() {
        return toml::from_str(&text)
            .map_err(|e| KmpcError::new_err(format!("argument `{name}` (TOML): {e}")));
    }
    let value = to_json(obj, name)?;
    serde_json::from_value(value).map_err(|e| KmpcError::new_err(format!("argument `{name}`: {e}")))
}
