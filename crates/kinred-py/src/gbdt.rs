//! Binding of the tree-ensemble evaluation (core `gbdt`): a LightGBM regression model loaded
//! from its JSON dump, evaluated with LightGBM's decision semantics, the force model's manifest
//! naming three of them, and the predictive scheme they drive (eq. 2.64–2.66) with its
//! predictive rate (eq. 5.15–5.16).

use std::path::PathBuf;
use std::sync::Arc;

use kinred_core::gbdt::{ForceModel, LightGbmInfo, TreeEnsemble as CoreEnsemble};
use kinred_core::predictive_scheme::{self as scheme, ForcePredictor};
use numpy::{PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::arrays::{matrix, sample_into, to_matrix, MAX_DOF};
use crate::errors::{ConfigError, IntoPy};
use crate::pickle::{hash_of, FromDocument};

/// A validated tree ensemble (a LightGBM `dump_model()` JSON), immutable and shareable; it
/// pickles as a dump of its trees and metadata.
#[pyclass(module = "kinred_rs._kinred_rs", frozen)]
pub struct TreeEnsemble {
    pub(crate) inner: Arc<CoreEnsemble>,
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
    /// Whether predictions run the AVX-512 kernels (else the portable walk; same results).
    #[getter]
    fn uses_avx512(&self) -> bool {
        self.inner.uses_avx512()
    }

    /// The instruction set of the kernels its predictions run: "avx512", "avx2+fma", or
    /// "baseline" for the portable walk (CPUs without AVX2, models beyond the compact layout's
    /// 16 features, `portable()`).
    #[getter]
    fn isa(&self) -> &'static str {
        self.inner.isa().name()
    }

    /// The same model evaluated with the kernels of `isa` ("baseline" is the portable walk;
    /// every kernel gives the same bits; for comparisons and benchmarks). ConfigError for a name
    /// that is not an instruction set or one this CPU cannot run.
    fn with_isa(&self, isa: &str) -> PyResult<Self> {
        let isa: kinred_core::isa::Isa = isa.parse().py_err()?;
        let inner = (*self.inner).clone().with_isa(isa).py_err()?;
        Ok(TreeEnsemble { inner: Arc::new(inner), info: self.info.clone() })
    }

    /// The same model evaluated by the portable walk only (bit-identical results; for
    /// comparisons and benchmarks).
    fn portable(&self) -> Self {
        TreeEnsemble { inner: Arc::new((*self.inner).clone().portable()), info: self.info.clone() }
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

    /// This ensemble with the trees of `delta` appended (a model update that shipped only the
    /// new trees); the metadata stays this one's.
    fn extended(&self, delta: &TreeEnsemble) -> PyResult<Self> {
        let inner = self.inner.extended(&delta.inner).py_err()?;
        Ok(TreeEnsemble { inner: Arc::new(inner), info: self.info.clone() })
    }

    /// A LightGBM JSON dump of these trees and this metadata, which `from_lightgbm_json` reads
    /// back to an equal ensemble with the same predictions (only the fields kinred reads).
    fn to_lightgbm_json(&self) -> String {
        self.inner.to_lightgbm_json(&self.info)
    }

    /// Pickles as `TreeEnsemble.from_lightgbm_json(to_lightgbm_json())` (a `portable()` or
    /// `with_isa` copy unpickles with the loading CPU's default kernels: the same predictions).
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<FromDocument<'py>> {
        Ok((slf.get_type().getattr("from_lightgbm_json")?, (slf.get().to_lightgbm_json(),)))
    }

    /// The same trees, splits and leaves (not the metadata).
    fn __eq__(&self, other: &TreeEnsemble) -> bool {
        *self.inner == *other.inner
    }

    fn __hash__(&self) -> u64 {
        hash_of((self.inner.num_features(), self.inner.num_trees(), self.inner.num_nodes(), self.inner.num_leaves()))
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

/// Reads a force-model manifest (`kind = "kinred.gbdt.force"`) and the three LightGBM dumps it
/// names: (the F_x, F_y and F_z ensembles, the manifest's `trainer` dict). A malformed file
/// raises WeightsError naming the file and field; a missing one FileNotFoundError.
#[pyfunction]
pub fn load_force_model(
    py: Python<'_>,
    path: PathBuf,
) -> PyResult<(TreeEnsemble, TreeEnsemble, TreeEnsemble, Py<PyAny>)> {
    let ForceModel { models: [x, y, z], infos: [ix, iy, iz], trainer, .. } =
        py.detach(|| ForceModel::load(&path)).py_err()?;
    let trainer = py.import("json")?.call_method1("loads", (serde_json::Value::Object(trainer).to_string(),))?;
    let ensemble = |inner, info| TreeEnsemble { inner: Arc::new(inner), info };
    Ok((ensemble(x, ix), ensemble(y, iy), ensemble(z, iz), trainer.unbind()))
}

/// (updates, felt, TOP prediction, OP prediction) of a predictive-scheme run.
type PredictiveOut<'py> =
    (Bound<'py, PyArray1<bool>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

/// The predictive scheme of eq. 2.64–2.66 over N ticks (core `predictive_scheme`): the OP's true
/// features and the TOP's reconstructed ones (N × 6: position, velocity), the true force
/// (N × 3); predictor "gbdt" (with one model per force axis), "zoh" or "folp".
#[pyfunction]
#[pyo3(signature = (force, op_features, top_features, predictor, alpha_f=0.1, models=None, floor=0.0))]
#[allow(clippy::too_many_arguments)] // a Python signature: keyword arguments with defaults
pub fn predictive_scheme<'py>(
    py: Python<'py>,
    force: PyReadonlyArray2<'py, f64>,
    op_features: PyReadonlyArray2<'py, f64>,
    top_features: PyReadonlyArray2<'py, f64>,
    predictor: &str,
    alpha_f: f64,
    models: Option<Vec<PyRef<'py, TreeEnsemble>>>,
    floor: f64,
) -> PyResult<PredictiveOut<'py>> {
    let (f, n, d) = matrix(&force, "force")?;
    if d != scheme::AXES {
        return Err(crate::errors::InputError::new_err(format!("force must be (N, 3), got (N, {d})")));
    }
    let (xo, _, _) = matrix(&op_features, "op_features")?;
    let (xt, _, _) = matrix(&top_features, "top_features")?;
    let held: Vec<Arc<CoreEnsemble>> = models.iter().flatten().map(|m| m.inner.clone()).collect();
    let kind = match (predictor, held.len()) {
        ("gbdt", 3) => ForcePredictor::Gbdt([&*held[0], &*held[1], &*held[2]]),
        ("gbdt", k) => {
            return Err(ConfigError::new_err(format!("predictor 'gbdt' needs models: one per force axis (3), got {k}")))
        }
        ("zoh", _) => ForcePredictor::Zoh,
        ("folp", _) => ForcePredictor::Folp,
        (other, _) => {
            return Err(ConfigError::new_err(format!("unknown predictor {other:?} (expected gbdt, zoh or folp)")))
        }
    };
    let run = py.detach(|| scheme::run_predictive(kind, alpha_f, floor, xo, xt, f)).py_err()?;
    Ok((
        PyArray1::from_vec(py, run.updates),
        to_matrix(py, run.felt, n, 3)?,
        to_matrix(py, run.top_prediction, n, 3)?,
        to_matrix(py, run.op_prediction, n, 3)?,
    ))
}

/// Eq. 5.15–5.16: the fraction of samples of `felt` within alpha_f of `reference` (both (N, D)).
#[pyfunction]
#[pyo3(signature = (felt, reference, alpha_f=0.1, floor=0.0))]
pub fn predictive_rate(
    felt: PyReadonlyArray2<'_, f64>,
    reference: PyReadonlyArray2<'_, f64>,
    alpha_f: f64,
    floor: f64,
) -> PyResult<f64> {
    let (p, n, d) = matrix(&felt, "felt")?;
    let (r, n2, d2) = matrix(&reference, "reference")?;
    if (n, d) != (n2, d2) {
        return Err(crate::errors::InputError::new_err(format!(
            "felt is ({n}, {d}), reference ({n2}, {d2}): the same shape is needed"
        )));
    }
    kinred_core::metrics::predictive_rate(p, r, d, alpha_f, floor).py_err()
}
