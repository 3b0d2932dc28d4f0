//! Rows of Rust structs as Python column dicts (numpy arrays per column, in field order), and
//! JSON values as Python objects.

use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::Serialize;

/// A JSON value as the Python object `json.loads` makes of it.
pub fn json_to_py<'py>(py: Python<'py>, v: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v)
        .map_err(|e| crate::errors::GrainbreakError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// The field names of `T` in declaration order (the CSV header its rows serialise with);
/// `None` for rows that do not flatten to one record.
fn field_order<T: Serialize>(row: &T) -> Option<Vec<String>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.serialize(row).ok()?;
    let bytes = w.into_inner().ok()?;
    let text = String::from_utf8(bytes).ok()?;
    let header = text.lines().next()?;
    Some(
        header
            .split(',')
            .map(|s| s.trim_matches('"').to_string())
            .collect(),
    )
}

/// Columns of `rows`: numbers as float64 (int64 when every value is an integer), booleans as
/// bool arrays, anything else as a list. A missing number (null) is NaN.
pub fn columns<'py, T: Serialize>(py: Python<'py>, rows: &[T]) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let values: Vec<serde_json::Value> = rows
        .iter()
        .map(serde_json::to_value)
        .collect::<Result<_, _>>()
        .map_err(|e| crate::errors::GrainbreakError::new_err(e.to_string()))?;
    let names: Vec<String> = match rows.first().and_then(field_order) {
        Some(n) => n,
        None => match values.first() {
            Some(serde_json::Value::Object(o)) => o.keys().cloned().collect(),
            _ => Vec::new(),
        },
    };
    for name in names {
        let col: Vec<&serde_json::Value> = values
            .iter()
            .map(|v| v.get(&name).unwrap_or(&serde_json::Value::Null))
            .collect();
        let all_int = col.iter().all(|v| v.is_i64() || v.is_u64());
        let all_num = col.iter().all(|v| v.is_number() || v.is_null());
        let all_bool = col.iter().all(|v| v.is_boolean());
        let obj = if all_int && !col.is_empty() {
            let v: Vec<i64> = col.iter().map(|v| v.as_i64().unwrap_or(i64::MAX)).collect();
            v.into_pyarray(py).into_any()
        } else if all_num {
            let v: Vec<f64> = col.iter().map(|v| v.as_f64().unwrap_or(f64::NAN)).collect();
            v.into_pyarray(py).into_any()
        } else if all_bool {
            let v: Vec<bool> = col.iter().map(|v| v.as_bool().unwrap_or(false)).collect();
            v.into_pyarray(py).into_any()
        } else {
            let items: Vec<Bound<'py, PyAny>> = col
                .iter()
                .map(|v| json_to_py(py, v))
                .collect::<PyResult<_>>()?;
            pyo3::types::PyList::new(py, items)?.into_any()
        };
        d.set_item(name, obj)?;
    }
    Ok(d)
}
