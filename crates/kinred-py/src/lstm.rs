//! Binding of the LSTM transmit-flag codec (core `nn` and `lstm_codec`): an immutable model
//! shared by any number of encoders.

use std::path::PathBuf;
use std::sync::Arc;

use kinred_core::lstm_codec;
use kinred_core::nn::weights::LstmModel as CoreModel;
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::arrays::{matrix, sample_into, MAX_DOF};
use crate::errors::IntoPy;
use crate::pickle::{hash_of, FromDocument, Reduced};

/// A validated LSTM model (docs/weights.md), immutable; load once, share among encoders. Equal
/// models have the same document; a model pickles as it.
#[pyclass(module = "kinred_rs._kinred_rs", frozen)]
pub struct LstmModel {
    pub(crate) inner: Arc<CoreModel>,
}

#[pymethods]
impl LstmModel {
    /// Loads and validates a weights file; a malformed one raises WeightsError naming the field.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py.detach(|| CoreModel::load(&path)).py_err()?;
        Ok(LstmModel { inner: Arc::new(inner) })
    }

    /// Parses a weights document held in memory; `name` is used in error messages.
    #[staticmethod]
    #[pyo3(signature = (text, name="<string>"))]
    fn from_json(text: &str, name: &str) -> PyResult<Self> {
        Ok(LstmModel { inner: Arc::new(CoreModel::from_json_str(text, name).py_err()?) })
    }

    /// The weights document, which `from_json` reads back to an equal model.
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<FromDocument<'py>> {
        Ok((slf.get_type().getattr("from_json")?, (slf.get().inner.to_json(),)))
    }

    fn __eq__(&self, other: &LstmModel) -> bool {
        *self.inner == *other.inner
    }

    fn __hash__(&self) -> u64 {
        let m = &self.inner;
        hash_of((m.input_size(), m.hidden_size(), m.num_layers(), m.timestep(), m.mode().name()))
    }

    #[getter]
    fn input_size(&self) -> usize {
        self.inner.input_size()
    }
    #[getter]
    fn hidden_size(&self) -> usize {
        self.inner.hidden_size()
    }
    #[getter]
    fn num_layers(&self) -> usize {
        self.inner.num_layers()
    }
    #[getter]
    fn timestep(&self) -> usize {
        self.inner.timestep()
    }
    #[getter]
    fn mode(&self) -> &'static str {
        self.inner.mode().name()
    }
    #[getter]
    fn signal(&self) -> String {
        self.inner.signal().to_string()
    }
    #[getter]
    fn alpha(&self) -> f64 {
        self.inner.labels().alpha
    }

    fn __repr__(&self) -> String {
        format!(
            "LstmModel(signal={:?}, mode={:?}, input_size={}, hidden_size={}, num_layers={}, timestep={})",
            self.inner.signal(),
            self.inner.mode().name(),
            self.inner.input_size(),
            self.inner.hidden_size(),
            self.inner.num_layers(),
            self.inner.timestep()
        )
    }
}

/// (transmit flags, raw model outputs) of a whole signal.
type FlagsOutputs<'py> = (Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<f64>>);

/// The sending side of the LSTM codec: send iff the model's output > 0 (eq. 3.6); the first
/// sample is always sent.
#[pyclass(module = "kinred_rs._kinred_rs")]
pub struct LstmEncoder {
    inner: lstm_codec::LstmEncoder,
}

#[pymethods]
impl LstmEncoder {
    #[new]
    fn new(model: &LstmModel) -> Self {
        LstmEncoder { inner: lstm_codec::LstmEncoder::new(model.inner.clone()) }
    }

    /// One tick: True when the sample is transmitted.
    fn push(&mut self, sample: &Bound<'_, PyAny>) -> PyResult<bool> {
        let mut buf = [0.0; MAX_DOF];
        let n = sample_into(sample, &mut buf)?;
        self.inner.push(&buf[..n]).py_err()
    }

    /// Many ticks: (N, D) in; (flags, raw model outputs) out.
    fn encode<'py>(&mut self, py: Python<'py>, samples: PyReadonlyArray2<'py, f64>) -> PyResult<FlagsOutputs<'py>> {
        let (s, _, _) = matrix(&samples, "samples")?;
        let (mut flags, mut outputs) = (Vec::new(), Vec::new());
        py.detach(|| self.inner.encode_outputs_into(s, &mut flags, &mut outputs)).py_err()?;
        Ok((PyArray1::from_vec(py, flags), PyArray1::from_vec(py, outputs)))
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The model's raw output at the last tick (send iff > 0, except the always-sent first).
    #[getter]
    fn last_output(&self) -> f64 {
        self.inner.last_output()
    }
    #[getter]
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    #[getter]
    fn seen(&self) -> u64 {
        self.inner.seen()
    }
    #[getter]
    fn sent(&self) -> u64 {
        self.inner.sent()
    }

    /// Pickles as `LstmEncoder(model)` (the model as its document) and its running state.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (LstmModel,)>> {
        let this = slf.borrow();
        let model = LstmModel { inner: this.inner.model().clone() };
        Ok((slf.get_type().into_any(), (model,), PyBytes::new(slf.py(), &this.inner.export_state())))
    }
    /// The running state (docs/pickling.md).
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.export_state())
    }
    /// Continues from the state of an encoder of a model of this mode and these sizes; other
    /// bytes raise ConfigError.
    fn __setstate__(&mut self, state: &[u8]) -> PyResult<()> {
        self.inner.import_state(state).py_err()
    }
}
