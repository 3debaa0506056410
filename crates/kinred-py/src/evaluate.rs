//! Binding of the core's codec vocabulary and its one evaluation (core `codec_spec`,
//! `evaluate`): `CodecSpec`, the catalogue, and `evaluate` — one trip through the binding for a
//! codec run and every measure, with the GIL released.

use std::sync::Arc;

use kinred_core::codec_spec::{self as core_spec, CodecSpec as CoreSpec};
use kinred_core::evaluate::{self as core, EvalOptions, Evaluation, Parts, Signal};
use kinred_core::metrics::{HpwParams, WindowSummary};
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use crate::arrays::{matrix, to_matrix};
use crate::cluster::Codebook;
use crate::dicts::py_dict;
use crate::drt::{Autoencoder, Mlp};
use crate::errors::{ConfigError, IntoPy};
use crate::gbdt::TreeEnsemble;
use crate::lstm::LstmModel;

/// Python's json module reading `value` (specs and the catalogue cross as JSON text).
fn to_python(py: Python<'_>, json: String) -> PyResult<Bound<'_, PyAny>> {
    py.import("json")?.call_method1("loads", (json,))
}

/// A codec and its options (`kinred codecs` lists them): `CodecSpec("pd:k=0.05,predictor=folp")`,
/// `CodecSpec({"codec": "pd", "k": 0.05})`, or an older name (`"pd-folp"`). `str()` is the
/// canonical text form, `to_json()` the JSON form; both parse back to an equal spec.
#[pyclass(module = "kinred_rs._kinred_rs", frozen, eq)]
#[derive(Clone, PartialEq)]
pub struct CodecSpec {
    pub(crate) inner: CoreSpec,
}

impl CodecSpec {
    /// A spec from a CodecSpec, its text form or its JSON form (a dict).
    pub(crate) fn from_py(obj: &Bound<'_, PyAny>) -> PyResult<CoreSpec> {
        if let Ok(s) = obj.cast::<CodecSpec>() {
            return Ok(s.get().inner.clone());
        }
        if let Ok(s) = obj.cast::<PyString>() {
            return s.to_str()?.parse().py_err();
        }
        if obj.cast::<PyDict>().is_ok() {
            let text: String = obj.py().import("json")?.call_method1("dumps", (obj,))?.extract()?;
            return text.parse().py_err();
        }
        Err(ConfigError::new_err("invalid codec: expected a CodecSpec, its text form or a dict"))
    }
}

#[pymethods]
impl CodecSpec {
    #[new]
    fn new(spec: &Bound<'_, PyAny>) -> PyResult<Self> {
        Ok(CodecSpec { inner: CodecSpec::from_py(spec)? })
    }

    /// The canonical name (raw, pd, lstm, cluster, pca, sae, umap, predictive).
    #[getter]
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    /// The codec id its packets carry (docs/packet.md).
    #[getter]
    fn packet_id(&self) -> &'static str {
        self.inner.id().name()
    }

    /// Every option in the text form, defaults included (auto, shipped and none as such).
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in self.inner.params() {
            d.set_item(k, v)?;
        }
        Ok(d)
    }

    /// The same codec with options changed: `spec.replace(k=0.05, predictor="folp")`; an option
    /// given as None keeps its value ("auto", "shipped" or "none" set one back to its default).
    #[pyo3(signature = (**options))]
    fn replace(&self, options: Option<&Bound<'_, PyDict>>) -> PyResult<CodecSpec> {
        let mut spec = self.inner.clone();
        for (k, v) in options.into_iter().flatten() {
            if v.is_none() {
                continue;
            }
            let key: String = k.extract()?;
            let text = match v.extract::<bool>() {
                Ok(b) if v.is_instance_of::<pyo3::types::PyBool>() => b.to_string(),
                _ => v.str()?.to_string(),
            };
            spec = spec.with(&key, &text).py_err()?;
        }
        Ok(CodecSpec { inner: spec })
    }

    /// The JSON form: `codec` and every option (None for auto / shipped).
    fn to_json<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.inner.to_json().to_string())
    }

    fn __str__(&self) -> String {
        self.inner.to_string()
    }

    fn __repr__(&self) -> String {
        format!("CodecSpec({:?})", self.inner.to_string())
    }

    fn __hash__(&self) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut h = std::collections::hash_map::DefaultHasher::new();
        self.inner.to_string().hash(&mut h);
        h.finish()
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (String,))> {
        Ok((slf.get_type().into_any(), (slf.get().inner.to_string(),)))
    }
}

/// Every codec with its summary, where it runs, its packet id, its options (values, default,
/// what it does) and its older names.
#[pyfunction]
pub fn codec_catalogue(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    to_python(py, core_spec::catalogue_json().to_string())
}

/// The summary of [`WindowSummary`] as Python sees it (`means` as an array).
pub fn window_dict<'py>(py: Python<'py>, w: WindowSummary) -> PyResult<Bound<'py, PyDict>> {
    let d = py_dict!(py, {
        "window" => w.window,
        "windows" => w.means.len(),
        "median" => w.median,
        "mean_finite" => w.mean_finite,
        "perfect" => w.perfect,
        "flat" => w.flat,
        "means" => PyArray1::from_vec(py, w.means),
    });
    Ok(d)
}

fn evaluation_dict(py: Python<'_>, e: Evaluation) -> PyResult<Bound<'_, PyDict>> {
    let (n, dof) = (e.n, e.dof);
    let d = py_dict!(py, {
        "spec" => CodecSpec { inner: e.spec },
        "n" => n,
        "dof" => dof,
        "flags" => PyArray1::from_vec(py, e.flags),
        "reconstruction" => to_matrix(py, e.reconstruction, n, dof)?,
        "hpw" => PyArray1::from_vec(py, e.hpw),
        "hpw_mean" => e.hpw_mean,
        "hpw_min" => e.hpw_min,
        "windows" => e.windows.map(|w| window_dict(py, w)).transpose()?,
        "transmitted" => e.transmitted,
        "rate" => e.rate,
        "bits" => e.bits,
        "values_per_packet" => e.values_per_packet,
        "packets" => e.packets,
        "tracking_rms" => e.tracking.rms,
        "tracking_max" => e.tracking.max,
        "misses_outside" => e.misses.map(|m| m.outside),
        "misses_worst_ratio" => e.misses.map(|m| m.worst_ratio),
        "lstm_outputs" => e.lstm_outputs.map(|o| PyArray1::from_vec(py, o)),
        "alpha" => e.alpha,
    });
    let drt = match e.drt {
        None => None,
        Some(r) => {
            let x = py_dict!(py, {
                "embedding" => to_matrix(py, r.embedding, n, r.dims)?,
                "dims" => r.dims,
                "bits_eq_4_11" => r.bits_eq_4_11,
                "bits_quantized" => r.bits_quantized,
            });
            Some(x)
        }
    };
    d.set_item("drt", drt)?;
    let predictive = match e.predictive {
        None => None,
        Some(p) => {
            let x = py_dict!(py, {
                "top_prediction" => to_matrix(py, p.top_prediction, n, 3)?,
                "op_prediction" => to_matrix(py, p.op_prediction, n, 3)?,
                "command_flags" => PyArray1::from_vec(py, p.command_flags),
                "predictive_rate" => p.predictive_rate,
                "prediction_rate" => p.prediction_rate,
            });
            Some(x)
        }
    };
    d.set_item("predictive", predictive)?;
    Ok(d)
}

/// The three per-axis force models of the predictive scheme, as Python hands them over.
pub type ForceModels<'py> = (PyRef<'py, TreeEnsemble>, PyRef<'py, TreeEnsemble>, PyRef<'py, TreeEnsemble>);

/// The models a spec needs (core [`Parts`]), from the binding's objects.
pub fn parts_of(
    model: Option<&PyRef<'_, LstmModel>>,
    codebook: Option<&PyRef<'_, Codebook>>,
    autoencoder: Option<&PyRef<'_, Autoencoder>>,
    force_models: Option<&ForceModels<'_>>,
) -> Parts {
    Parts {
        lstm: model.map(|m| m.inner.clone()),
        codebook: codebook.map(|b| Arc::new(b.inner.clone())),
        autoencoder: autoencoder.map(|a| Arc::new(a.inner.clone())),
        force_models: force_models
            .map(|(x, y, z)| Arc::new([(*x.inner).clone(), (*y.inner).clone(), (*z.inner).clone()])),
        ..Parts::default()
    }
}

/// One codec over one signal and every measure (core `evaluate`): `spec` a CodecSpec, its text
/// or JSON form; `samples` (N, D); `velocity` / `position` what travels beside them (eq. 2.7's
/// recovery, the predictive scheme); `model`, `codebook`, `autoencoder`, `force_models` the models;
/// `labels`, `pca_means` + `pca_bases`, `embedding` + `decoder` what was fitted
/// outside the core (block clustering, PCA, UMAP).
#[pyfunction]
#[pyo3(signature = (spec, samples, *, velocity=None, position=None, ts=1e-3, t=0.1, c=1.0, window=None,
    summary_window=None, bits_per_value=8, model=None, codebook=None, autoencoder=None, force_models=None, labels=None, pca_means=None, pca_bases=None,
    embedding=None, decoder=None))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate<'py>(
    py: Python<'py>,
    spec: &Bound<'py, PyAny>,
    samples: PyReadonlyArray2<'py, f64>,
    velocity: Option<PyReadonlyArray2<'py, f64>>,
    position: Option<PyReadonlyArray2<'py, f64>>,
    ts: f64,
    t: f64,
    c: f64,
    window: Option<usize>,
    summary_window: Option<usize>,
    bits_per_value: u32,
    model: Option<PyRef<'py, LstmModel>>,
    codebook: Option<PyRef<'py, Codebook>>,
    autoencoder: Option<PyRef<'py, Autoencoder>>,
    force_models: Option<ForceModels<'py>>,
    labels: Option<PyReadonlyArray1<'py, i64>>,
    pca_means: Option<PyReadonlyArray2<'py, f64>>,
    pca_bases: Option<PyReadonlyArray3<'py, f64>>,
    embedding: Option<PyReadonlyArray2<'py, f64>>,
    decoder: Option<PyRef<'py, Mlp>>,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = CodecSpec::from_py(spec)?;
    let (x, _, dof) = matrix(&samples, "samples")?;
    let v = velocity.as_ref().map(|a| matrix(a, "velocity")).transpose()?.map(|m| m.0);
    let p = position.as_ref().map(|a| matrix(a, "position")).transpose()?.map(|m| m.0);
    let mut parts = parts_of(model.as_ref(), codebook.as_ref(), autoencoder.as_ref(), force_models.as_ref());
    if let Some(l) = &labels {
        parts.labels = Some(crate::cluster::labels_of(l)?);
    }
    if let (Some(m), Some(b)) = (&pca_means, &pca_bases) {
        parts.pca = Some(crate::drt::bases_of(m, b)?);
    }
    if let Some(e) = &embedding {
        parts.embedding = Some(matrix(e, "embedding")?.0.to_vec());
    }
    parts.decoder = decoder.map(|d| Arc::new(d.inner.clone()));
    let opts = EvalOptions { hpw: HpwParams { t, c, window }, summary_window, bits_per_value };
    let signal = Signal { samples: x, dof, velocity: v, position: p, ts };
    let e = py.detach(|| core::evaluate(&spec, &signal, &parts, &opts)).py_err()?;
    evaluation_dict(py, e)
}
