//! Conversions at the boundary: numpy arrays in as slices (no copy), new arrays out of Vecs.

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyList, PyTuple};

use crate::errors::InputError;

/// The largest DoF a per-sample call accepts (the core's limit).
pub const MAX_DOF: usize = kinred_core::samples::MAX_DOF;

/// A C-contiguous float64 (N, D) array viewed as a row-major slice, or a clear error.
pub fn matrix<'a>(a: &'a PyReadonlyArray2<'_, f64>, what: &str) -> PyResult<(&'a [f64], usize, usize)> {
    let shape = a.shape();
    let (n, d) = (shape[0], shape[1]);
    let s = a.as_slice().map_err(|_| {
        PyTypeError::new_err(format!("{what} must be a C-contiguous float64 array (use np.ascontiguousarray)"))
    })?;
    Ok((s, n, d))
}

/// A contiguous float64 1-D array as a slice.
pub fn vector<'a>(a: &'a PyReadonlyArray1<'_, f64>, what: &str) -> PyResult<&'a [f64]> {
    a.as_slice().map_err(|_| PyTypeError::new_err(format!("{what} must be a contiguous float64 array")))
}

/// One sample from a 1-D float64 array, a list or a tuple of floats, copied into `buf`.
/// Returns the number of values. This is the per-tick path: no allocation.
pub fn sample_into(obj: &Bound<'_, PyAny>, buf: &mut [f64; MAX_DOF]) -> PyResult<usize> {
    if let Ok(t) = obj.cast::<PyTuple>() {
        return seq_into(t.len(), |i| t.get_item(i), buf);
    }
    if let Ok(l) = obj.cast::<PyList>() {
        return seq_into(l.len(), |i| l.get_item(i), buf);
    }
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        // Element reads, not `readonly()`: a per-tick borrow-registry round trip would cost
        // more than the deadband decision itself (measured, benches/README.md).
        let n = a.len();
        if n > MAX_DOF {
            return Err(InputError::new_err(format!("sample has {n} values, at most {MAX_DOF} DoF")));
        }
        for (i, slot) in buf.iter_mut().enumerate().take(n) {
            *slot = a.get_owned(i).ok_or_else(|| InputError::new_err("sample could not be read"))?;
        }
        return Ok(n);
    }
    if let Ok(a) = obj.cast::<numpy::PyUntypedArray>() {
        return Err(PyTypeError::new_err(format!("sample must be float64, got {}", a.dtype())));
    }
    Err(PyTypeError::new_err("sample must be a 1-D float64 array, a list or a tuple of floats"))
}

fn seq_into<'py>(
    len: usize,
    get: impl Fn(usize) -> PyResult<Bound<'py, PyAny>>,
    buf: &mut [f64; MAX_DOF],
) -> PyResult<usize> {
    if len > MAX_DOF {
        return Err(InputError::new_err(format!("sample has {len} values, at most {MAX_DOF} DoF")));
    }
    for (i, slot) in buf.iter_mut().enumerate().take(len) {
        *slot = get(i)?.extract::<f64>()?;
    }
    Ok(len)
}

pub fn to_matrix<'py>(py: Python<'py>, data: Vec<f64>, n: usize, d: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, data).reshape([n, d])
}
