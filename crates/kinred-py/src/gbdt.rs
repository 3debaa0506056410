//! Binding of the tree-ensemble evaluation (core `gbdt`): a LightGBM regression model loaded
//! from its JSON dump, evaluated with LightGBM's decision semantics.

use std::path::PathBuf;
use std::sync::Arc;

use kinred_core::gbdt::{LightGbmInfo, TreeEnsemble as CoreEnsemble};
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::arrays::{matrix, sample_into, MAX_DOF};
use crate::errors::IntoPy;

/// A validated tree ensemble (a LightGBM `dump_model()` JSON), immutable and shareable.
#[pyclass(module = "kinred_rs._kinred_rs", frozen)]
pub struct TreeEnsemble {
    inner: Arc<CoreEnsemble>,
    info: LightGbmInfo,
}

#[pymethods]
impl TreeEnsemble {
    /// Loads a LightGBM JSON model dump; a malformed one raises WeightsError naming the field.
    #[staticmethod]
    fn load_lightgbm(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let (inner, info) = py.detach(|| CoreEnsemble::load_lightgbm(&path)).py_err()?;
        Ok(TreeEnsemble { inner: Arc::new(inner), info })
    }

    /// Parses a LightGBM JSON model dump held in memory; `name` is used in error messages.
    #[staticmethod]
    #[pyo3(signature = (text, name="<string>"))]
    fn from_lightgbm_json(py: Python<'_>, text: &str, name: &str) -> PyResult<Self> {
        let (inner, info) = py.detach(|| CoreEnsemble::from_lightgbm_json(text, name)).py_err()?;
        Ok(TreeEnsemble { inner: Arc::new(inner), info })
    }

    #[getter]
    fn num_features(&self) -> usize {
        self.inner.num_features()
    }
    #[getter]
    fn num_trees(&self) -> usize {
        self.inner.num_trees()
    }
    #[getter]
    fn num_nodes(&self) -> usize {
        self.inner.num_nodes()
    }
    #[getter]
    fn num_leaves(&self) -> usize {
        self.inner.num_leaves()
    }
    #[getter]
    fn objective(&self) -> &str {
        &self.info.objective
    }
    #[getter]
    fn feature_names(&self) -> Vec<String> {
        self.info.feature_names.clone()
    }

    /// One sample (a tuple, list or 1-D float64 array of num_features values; NaN = missing).
    fn predict_one(&self, sample: &Bound<'_, PyAny>) -> PyResult<f64> {
        if self.inner.num_features() <= MAX_DOF {
            let mut buf = [0.0; MAX_DOF];
            let n = sample_into(sample, &mut buf)?;
            return self.inner.predict(&buf[..n]).py_err();
        }
        let v: Vec<f64> = sample.extract()?;
        self.inner.predict(&v).py_err()
    }

    /// (N, num_features) float64 in; the N predictions out.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        samples: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (s, _, d) = matrix(&samples, "samples")?;
        if d != self.inner.num_features() {
            return Err(crate::errors::InputError::new_err(format!(
                "the model takes {} features, the samples have {d}",
                self.inner.num_features()
            )));
        }
        let mut out = Vec::new();
        py.detach(|| self.inner.predict_into(s, &mut out)).py_err()?;
        Ok(PyArray1::from_vec(py, out))
    }

    fn __repr__(&self) -> String {
        format!(
            "TreeEnsemble(objective={:?}, num_features={}, num_trees={}, num_leaves={})",
            self.info.objective,
            self.inner.num_features(),
            self.inner.num_trees(),
            self.inner.num_leaves()
        )
    }
}
