//! Binding of the core `metrics`: HPW-PSNR (eq. 3.2–3.4), rate (eq. 3.5), bits (eq. 4.11).

use kinred_core::metrics::{self, HpwParams};
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::arrays::{matrix, vector};
use crate::errors::{InputError, IntoPy};

/// Per-sample HPW-PSNR in dB of `reconstruction` against `reference`, both (N, D).
#[pyfunction]
#[pyo3(signature = (reference, reconstruction, t=0.1, c=1.0, window=None))]
pub fn hpw_psnr<'py>(
    py: Python<'py>,
    reference: PyReadonlyArray2<'py, f64>,
    reconstruction: PyReadonlyArray2<'py, f64>,
    t: f64,
    c: f64,
    window: Option<usize>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let (x, n, d) = matrix(&reference, "reference")?;
    let (y, m, e) = matrix(&reconstruction, "reconstruction")?;
    if (n, d) != (m, e) {
        return Err(InputError::new_err(format!("reference is {n}x{d}, reconstruction {m}x{e}")));
    }
    let p = HpwParams { t, c, window };
    let series = py.detach(|| metrics::hpw_psnr(x, y, d, &p)).py_err()?;
    Ok(PyArray1::from_vec(py, series))
}

/// Mean of a per-sample HPW-PSNR series; never NaN (see the core's rules for ±inf).
#[pyfunction]
pub fn hpw_psnr_mean(series: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
    let s = vector(&series, "series")?;
    if s.iter().any(|v| v.is_nan()) {
        return Err(InputError::new_err("series holds NaN"));
    }
    Ok(metrics::hpw_psnr_mean(s))
}

/// Per-window means of a series from `hpw_psnr(..., window=window)` and their summary.
#[pyfunction]
pub fn hpw_psnr_windows<'py>(
    py: Python<'py>,
    series: PyReadonlyArray1<'py, f64>,
    window: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let s = vector(&series, "series")?;
    crate::evaluate::window_dict(py, metrics::window_summary(s, window).py_err()?)
}

/// Fraction of samples transmitted (eq. 3.5).
#[pyfunction]
pub fn transmission_rate(flags: PyReadonlyArray1<'_, bool>) -> PyResult<f64> {
    let f = flags.as_slice().map_err(|_| InputError::new_err("flags must be a contiguous bool array"))?;
    Ok(metrics::transmission_rate(f))
}

/// Bits by eq. 4.11: transmitted samples × DoF × bits per value.
#[pyfunction]
#[pyo3(signature = (transmitted, dof, bits_per_value=8))]
pub fn bits(transmitted: u64, dof: usize, bits_per_value: u32) -> u64 {
    metrics::bits(transmitted, dof, bits_per_value)
}
