//! numpy arrays in and out. Volumes are (z, y, x) C-order arrays; the voxel size travels beside
//! them in metres. A C-contiguous array is copied once into the library's buffer; any other
//! memory order is copied once in logical (z, y, x) order, so it is never misread.

use crate::errors::{Failure, Result};
use grainbreak_morph::TriMesh;
use grainbreak_volume::{AnyVolume, Volume};
use numpy::ndarray::{Array2, Array3};
use numpy::{Element, IntoPyArray, PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

fn dtype_name(a: &Bound<'_, PyAny>) -> String {
    a.getattr("dtype")
        .and_then(|d| d.str())
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

fn not_an_array(what: &str, a: &Bound<'_, PyAny>) -> PyErr {
    PyTypeError::new_err(format!(
        "{what}: expected a numpy.ndarray, got {}",
        a.get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_default()
    ))
}

/// The elements of `a` in C order and its shape, if its dtype is `T`.
fn take<T: Element + Copy>(a: &Bound<'_, PyAny>) -> Option<(Vec<T>, Vec<usize>)> {
    let ro = a.extract::<PyReadonlyArrayDyn<'_, T>>().ok()?;
    let shape = ro.shape().to_vec();
    // `as_slice` also succeeds for Fortran order (memory order, not (z, y, x)): only a
    // C-contiguous array is taken as one block.
    let data = match ro.as_slice() {
        Ok(s) if ro.is_c_contiguous() => s.to_vec(),
        _ => ro.as_array().iter().copied().collect(),
    };
    Some((data, shape))
}

fn shape3(what: &str, shape: &[usize]) -> PyResult<[usize; 3]> {
    match shape {
        [z, y, x] => Ok([*z, *y, *x]),
        [y, x] => Ok([1, *y, *x]),
        _ => Err(PyValueError::new_err(format!(
            "{what}: expected a 3D (z, y, x) array (or one 2D slice), got {} dimensions {:?}",
            shape.len(),
            shape
        ))),
    }
}

/// The voxel size (z, y, x) in metres from one number or three, checked.
pub fn spacing(what: &str, s: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let v: [f64; 3] = if let Ok(x) = s.extract::<f64>() {
        [x, x, x]
    } else if let Ok(v) = s.extract::<Vec<f64>>() {
        match v.as_slice() {
            [a, b, c] => [*a, *b, *c],
            _ => {
                return Err(PyValueError::new_err(format!(
                    "{what}: give one voxel size or three (z, y, x), in metres; got {} values",
                    v.len()
                )))
            }
        }
    } else {
        return Err(PyTypeError::new_err(format!(
            "{what}: the voxel size in metres, a number or (z, y, x)"
        )));
    };
    // Micro-CT voxels are nanometres to millimetres; a metre or more is a unit mistake.
    if v.iter().any(|x| !(x.is_finite() && *x > 0.0 && *x < 1.0)) {
        return Err(PyValueError::new_err(format!(
            "{what} = {v:?}: each voxel size must be positive, finite and below 1 m; it is in \
             metres (20 um = 20e-6)"
        )));
    }
    Ok(v)
}

/// A grey volume: u8, u16, u32 or f32 as they are; bool as u8; i8 and i16 (signed CT data)
/// as f32, which holds them exactly. Other dtypes are refused (f64 would lose precision
/// silently in f32; cast it yourself).
pub fn grey_volume(a: &Bound<'_, PyAny>, sp: [f64; 3]) -> PyResult<AnyVolume> {
    const WHAT: &str = "grey";
    if !a.is_instance_of::<numpy::PyUntypedArray>() {
        return Err(not_an_array(WHAT, a));
    }
    fn vol<T: grainbreak_volume::Voxel>(
        d: Vec<T>,
        shape: &[usize],
        sp: [f64; 3],
    ) -> PyResult<Volume<T>> {
        let s = shape3(WHAT, shape)?;
        Volume::new(s, sp, d).map_err(|e| PyValueError::new_err(format!("{WHAT}: {e}")))
    }
    if let Some((d, s)) = take::<u8>(a) {
        return Ok(AnyVolume::U8(vol(d, &s, sp)?));
    }
    if let Some((d, s)) = take::<u16>(a) {
        return Ok(AnyVolume::U16(vol(d, &s, sp)?));
    }
    if let Some((d, s)) = take::<u32>(a) {
        return Ok(AnyVolume::U32(vol(d, &s, sp)?));
    }
    if let Some((d, s)) = take::<f32>(a) {
        return Ok(AnyVolume::F32(vol(d, &s, sp)?));
    }
    if let Some((d, s)) = take::<bool>(a) {
        let d = d.into_iter().map(u8::from).collect();
        return Ok(AnyVolume::U8(vol(d, &s, sp)?));
    }
    if let Some((d, s)) = take::<i16>(a) {
        let d = d.into_iter().map(f32::from).collect();
        return Ok(AnyVolume::F32(vol(d, &s, sp)?));
    }
    if let Some((d, s)) = take::<i8>(a) {
        let d = d.into_iter().map(f32::from).collect();
        return Ok(AnyVolume::F32(vol(d, &s, sp)?));
    }
    Err(PyTypeError::new_err(format!(
        "{WHAT}: dtype {} is not supported; use uint8, uint16, uint32, float32 (or int16, \
         bool), e.g. grey.astype(numpy.float32)",
        dtype_name(a)
    )))
}

/// A label volume (0 = pore): any integer dtype whose values fit in u32; bool as 0/1.
pub fn labels_volume(what: &str, a: &Bound<'_, PyAny>, sp: [f64; 3]) -> PyResult<Volume<u32>> {
    if !a.is_instance_of::<numpy::PyUntypedArray>() {
        return Err(not_an_array(what, a));
    }
    fn conv<T: Copy + TryInto<u32> + std::fmt::Display>(
        what: &str,
        d: Vec<T>,
    ) -> PyResult<Vec<u32>> {
        d.into_iter()
            .map(|v| {
                v.try_into().map_err(|_| {
                    PyValueError::new_err(format!(
                        "{what}: label {v} is outside 0..=4294967295 (labels are non-negative)"
                    ))
                })
            })
            .collect()
    }
    let (d, s): (Vec<u32>, Vec<usize>) = if let Some(x) = take::<u32>(a) {
        x
    } else if let Some((d, s)) = take::<u16>(a) {
        (d.into_iter().map(u32::from).collect(), s)
    } else if let Some((d, s)) = take::<u8>(a) {
        (d.into_iter().map(u32::from).collect(), s)
    } else if let Some((d, s)) = take::<bool>(a) {
        (d.into_iter().map(u32::from).collect(), s)
    } else if let Some((d, s)) = take::<i32>(a) {
        (conv(what, d)?, s)
    } else if let Some((d, s)) = take::<i64>(a) {
        (conv(what, d)?, s)
    } else if let Some((d, s)) = take::<u64>(a) {
        (conv(what, d)?, s)
    } else if let Some((d, s)) = take::<i16>(a) {
        (conv(what, d)?, s)
    } else {
        return Err(PyTypeError::new_err(format!(
            "{what}: labels must be an integer array, got dtype {}",
            dtype_name(a)
        )));
    };
    let s3 = shape3(what, &s)?;
    Volume::new(s3, sp, d).map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}

/// A 1D float array (or sequence) as f64 values, refusing NaN.
pub fn values_1d(what: &str, a: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = if let Some((d, s)) = take::<f64>(a) {
        if s.len() != 1 {
            return Err(PyValueError::new_err(format!(
                "{what}: expected a 1D array, got shape {s:?}"
            )));
        }
        d
    } else if let Some((d, s)) = take::<f32>(a) {
        if s.len() != 1 {
            return Err(PyValueError::new_err(format!(
                "{what}: expected a 1D array, got shape {s:?}"
            )));
        }
        d.into_iter().map(f64::from).collect()
    } else {
        a.extract::<Vec<f64>>().map_err(|_| {
            PyTypeError::new_err(format!(
                "{what}: expected a 1D array or sequence of numbers"
            ))
        })?
    };
    Ok(v)
}

/// A triangle mesh from (n, 3) float vertices in metres and (m, 3) integer faces.
pub fn mesh_in(vertices: &Bound<'_, PyAny>, faces: &Bound<'_, PyAny>) -> PyResult<TriMesh> {
    let (v, vs) = take::<f64>(vertices)
        .or_else(|| take::<f32>(vertices).map(|(d, s)| (d.into_iter().map(f64::from).collect(), s)))
        .ok_or_else(|| {
            PyTypeError::new_err(format!(
                "vertices: expected a float (n, 3) numpy array, got {}",
                if vertices.is_instance_of::<numpy::PyUntypedArray>() {
                    format!("dtype {}", dtype_name(vertices))
                } else {
                    "no array".into()
                }
            ))
        })?;
    if vs.len() != 2 || vs[1] != 3 {
        return Err(PyValueError::new_err(format!(
            "vertices: expected shape (n, 3), got {vs:?}"
        )));
    }
    let f: Vec<i64> = if let Some((d, s)) = take::<i64>(faces) {
        if s.len() != 2 || s[1] != 3 {
            return Err(PyValueError::new_err(format!(
                "faces: expected shape (m, 3), got {s:?}"
            )));
        }
        d
    } else {
        let l = labels_volume("faces", faces, [1.0, 1.0, 1.0]).ok();
        match (
            l,
            faces
                .getattr("shape")
                .and_then(|s| s.extract::<Vec<usize>>()),
        ) {
            (Some(l), Ok(s)) if s.len() == 2 && s[1] == 3 => {
                l.data().iter().map(|&x| i64::from(x)).collect()
            }
            _ => {
                return Err(PyTypeError::new_err(
                    "faces: expected an integer (m, 3) numpy array of vertex indices",
                ))
            }
        }
    };
    let n = v.len() / 3;
    let mut tris = Vec::with_capacity(f.len() / 3);
    for t in f.chunks_exact(3) {
        let mut tri = [0u32; 3];
        for k in 0..3 {
            if t[k] < 0 || t[k] as usize >= n {
                return Err(PyValueError::new_err(format!(
                    "faces: vertex index {} outside 0..{n}",
                    t[k]
                )));
            }
            tri[k] = t[k] as u32;
        }
        tris.push(tri);
    }
    Ok(TriMesh {
        vertices: v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        triangles: tris,
    })
}

/// (vertices (n, 3) float64 metres, faces (m, 3) int64).
pub fn mesh_out<'py>(py: Python<'py>, m: &TriMesh) -> PyResult<Bound<'py, PyAny>> {
    let v: Vec<f64> = m.vertices.iter().flatten().copied().collect();
    let f: Vec<i64> = m
        .triangles
        .iter()
        .flatten()
        .map(|&i| i64::from(i))
        .collect();
    let va = Array2::from_shape_vec((m.vertices.len(), 3), v).map_err(internal)?;
    let fa = Array2::from_shape_vec((m.triangles.len(), 3), f).map_err(internal)?;
    Ok((va.into_pyarray(py), fa.into_pyarray(py))
        .into_pyobject(py)?
        .into_any())
}

/// A (z, y, x) array handed to numpy without a copy.
pub fn volume_out<'py, T: Element>(
    py: Python<'py>,
    shape: [usize; 3],
    data: Vec<T>,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let a = Array3::from_shape_vec((shape[0], shape[1], shape[2]), data).map_err(internal)?;
    Ok(a.into_dyn().into_pyarray(py))
}

fn internal(e: impl std::fmt::Display) -> PyErr {
    crate::errors::GrainbreakError::new_err(format!("internal error: {e}"))
}

/// Shape check of two volumes before a computation (a clear message, not a library panic).
pub fn same_shape(a: [usize; 3], b: [usize; 3], what: &str) -> Result<()> {
    if a != b {
        return Err(Failure::Compute(anyhow::anyhow!(
            "{what}: shapes (z, y, x) {a:?} and {b:?} differ"
        )));
    }
    Ok(())
}
