//! Binding of the clustering codecs (core `cluster`): a codebook with nearest-centroid
//! assignment, the streaming codec's encoder and decoder (one tick each), and whole-signal runs of
//! the streaming and block codecs.

use std::path::PathBuf;
use std::sync::Arc;

use kinred_core::cluster::{
    self, ClusterDecoder as CoreDecoder, ClusterEncoder as CoreEncoder, ClusterRun, Codebook as CoreCodebook, Receiver,
};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use crate::arrays::{matrix, sample_into, to_matrix, MAX_DOF};
use crate::dicts::py_dict;
use crate::errors::{InputError, IntoPy};
use crate::pickle::{hash_of, FromDocument, Reduced};

/// A validated codebook: K centroids of D values and which clusters' samples are sent. Equal
/// codebooks have the same centroids, flags and names; a codebook pickles as its document.
#[pyclass(module = "kinred_rs._kinred_rs", frozen)]
pub struct Codebook {
    pub(crate) inner: CoreCodebook,
}

#[pymethods]
impl Codebook {
    /// From a (K, D) float64 array of centroids and K sent flags.
    #[new]
    #[pyo3(signature = (centroids, sent, method="", signal=""))]
    fn new(centroids: PyReadonlyArray2<'_, f64>, sent: Vec<bool>, method: &str, signal: &str) -> PyResult<Self> {
        let (c, _, d) = matrix(&centroids, "centroids")?;
        Ok(Codebook { inner: CoreCodebook::new(d, c.to_vec(), sent).py_err()?.named(method, signal) })
    }

    /// Loads a codebook file (docs/weights.md); a malformed one raises WeightsError naming the field.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Codebook { inner: CoreCodebook::load(&path).py_err()? })
    }

    /// Parses a codebook document held in memory; `name` is used in error messages.
    #[staticmethod]
    #[pyo3(signature = (text, name="<string>"))]
    fn from_json(text: &str, name: &str) -> PyResult<Self> {
        Ok(Codebook { inner: CoreCodebook::from_json(text, name).py_err()? })
    }

    /// The codebook document, which `from_json` reads back to an equal codebook.
    fn to_json(&self) -> String {
        self.inner.to_json()
    }
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<FromDocument<'py>> {
        Ok((slf.get_type().getattr("from_json")?, (slf.get().inner.to_json(),)))
    }
    fn __eq__(&self, other: &Codebook) -> bool {
        self.inner == other.inner
    }
    fn __hash__(&self) -> u64 {
        hash_of((self.inner.dim(), self.inner.sent()))
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    #[getter]
    fn num_clusters(&self) -> usize {
        self.inner.num_clusters()
    }
    #[getter]
    fn centroids<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        to_matrix(py, self.inner.centroids().to_vec(), self.inner.num_clusters(), self.inner.dim())
    }
    #[getter]
    fn sent(&self) -> Vec<bool> {
        self.inner.sent().to_vec()
    }
    #[getter]
    fn method(&self) -> &str {
        self.inner.method()
    }
    #[getter]
    fn signal(&self) -> &str {
        self.inner.signal()
    }

    /// The nearest centroid of one sample (a tuple, list or 1-D float64 array of dim values).
    fn assign_one(&self, sample: &Bound<'_, PyAny>) -> PyResult<usize> {
        let mut buf = [0.0; MAX_DOF];
        let n = sample_into(sample, &mut buf)?;
        if n != self.inner.dim() {
            return Err(InputError::new_err(format!(
                "the codebook takes {} values, the sample has {n}",
                self.inner.dim()
            )));
        }
        if buf[..n].iter().any(|v| !v.is_finite()) {
            return Err(InputError::new_err("the sample has a non-finite value"));
        }
        Ok(self.inner.assign_unchecked(&buf[..n]))
    }

    /// The nearest centroid of each row of an (N, dim) float64 array.
    fn assign<'py>(&self, py: Python<'py>, samples: PyReadonlyArray2<'py, f64>) -> PyResult<Bound<'py, PyArray1<u32>>> {
        let (s, _, d) = matrix(&samples, "samples")?;
        if d != self.inner.dim() {
            return Err(InputError::new_err(format!(
                "the codebook takes {} values, the samples have {d}",
                self.inner.dim()
            )));
        }
        let mut out = Vec::new();
        py.detach(|| self.inner.assign_into(s, &mut out)).py_err()?;
        Ok(PyArray1::from_vec(py, out))
    }

    fn __repr__(&self) -> String {
        format!(
            "Codebook(method={:?}, signal={:?}, num_clusters={}, dim={}, sent={})",
            self.inner.method(),
            self.inner.signal(),
            self.inner.num_clusters(),
            self.inner.dim(),
            self.inner.sent().iter().filter(|&&s| s).count()
        )
    }
}

/// The sending side of the streaming codec: `push(sample)` → (sent, cluster) per tick.
#[pyclass(module = "kinred_rs._kinred_rs")]
pub struct ClusterEncoder {
    inner: CoreEncoder,
    dim: usize,
}

#[pymethods]
impl ClusterEncoder {
    #[new]
    #[pyo3(signature = (codebook, receiver="centroid"))]
    fn new(codebook: &Codebook, receiver: &str) -> PyResult<Self> {
        let r: Receiver = receiver.parse().py_err()?;
        Ok(ClusterEncoder { inner: CoreEncoder::new(Arc::new(codebook.inner.clone()), r), dim: codebook.inner.dim() })
    }

    /// One tick: (sent, cluster) for the sample (a tuple, list or 1-D float64 array of dim values).
    fn push(&mut self, sample: &Bound<'_, PyAny>) -> PyResult<(bool, usize)> {
        let mut buf = [0.0; MAX_DOF];
        let n = sample_into(sample, &mut buf)?;
        if n != self.dim {
            return Err(InputError::new_err(format!("the codebook takes {} values, the sample has {n}", self.dim)));
        }
        if buf[..n].iter().any(|v| !v.is_finite()) {
            return Err(InputError::new_err("the sample has a non-finite value"));
        }
        Ok(self.inner.push_unchecked(&buf[..n]))
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Pickles as `ClusterEncoder(codebook, receiver)` (the codebook as its document) and its running
    /// state.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (Codebook, &'static str)>> {
        let this = slf.borrow();
        let args = (Codebook { inner: (**this.inner.codebook()).clone() }, this.inner.receiver().name());
        Ok((slf.get_type().into_any(), args, PyBytes::new(slf.py(), &this.inner.export_state())))
    }
    /// The running state (docs/pickling.md).
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.export_state())
    }
    /// Continues from the state of an encoder of a codebook of this shape and this receiver; other
    /// bytes raise ConfigError.
    fn __setstate__(&mut self, state: &[u8]) -> PyResult<()> {
        self.inner.import_state(state).py_err()
    }
}

/// The receiving side of the streaming codec: `decode(sample=None, cluster=None)` per tick.
#[pyclass(module = "kinred_rs._kinred_rs")]
pub struct ClusterDecoder {
    inner: CoreDecoder,
}

#[pymethods]
impl ClusterDecoder {
    #[new]
    #[pyo3(signature = (codebook, receiver="centroid"))]
    fn new(codebook: &Codebook, receiver: &str) -> PyResult<Self> {
        let r: Receiver = receiver.parse().py_err()?;
        Ok(ClusterDecoder { inner: CoreDecoder::new(Arc::new(codebook.inner.clone()), r) })
    }

    /// One tick: the sample when it arrived, else the skipped sample's cluster index (the
    /// centroid receiver) or nothing (hold, FOLP); returns what the receiver shows.
    #[pyo3(signature = (sample=None, cluster=None))]
    fn decode<'py>(
        &mut self,
        py: Python<'py>,
        sample: Option<&Bound<'py, PyAny>>,
        cluster: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let out = match sample {
            Some(obj) => {
                let mut buf = [0.0; MAX_DOF];
                let n = sample_into(obj, &mut buf)?;
                self.inner.decode(Some(&buf[..n]), cluster).py_err()?
            }
            None => self.inner.decode(None, cluster).py_err()?,
        };
        Ok(PyArray1::from_slice(py, out))
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    /// Pickles as `ClusterDecoder(codebook, receiver)` (the codebook as its document) and its running
    /// state.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (Codebook, &'static str)>> {
        let this = slf.borrow();
        let args = (Codebook { inner: (**this.inner.codebook()).clone() }, this.inner.receiver().name());
        Ok((slf.get_type().into_any(), args, PyBytes::new(slf.py(), &this.inner.export_state())))
    }
    /// The running state (docs/pickling.md).
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.export_state())
    }
    /// Continues from the state of a decoder of a codebook of this shape and this receiver; other
    /// bytes raise ConfigError.
    fn __setstate__(&mut self, state: &[u8]) -> PyResult<()> {
        self.inner.import_state(state).py_err()
    }
}

/// (flags, clusters, reconstruction, {"bits", "index_bits", "centroids_sent", "packets"}).
type RunOut<'py> =
    (Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<u32>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyDict>);

fn run_out<'py>(py: Python<'py>, run: ClusterRun, n: usize, d: usize, bits_per_value: u32) -> PyResult<RunOut<'py>> {
    let info = py_dict!(py, {
        "bits" => cluster::bits(&run, d, bits_per_value),
        "index_bits" => run.index_bits,
        "centroids_sent" => run.centroids_sent,
        "packets" => run.transmitted() + run.index_packets,
    });
    Ok((
        PyArray1::from_vec(py, run.flags),
        PyArray1::from_vec(py, run.clusters),
        to_matrix(py, run.reconstruction, n, d)?,
        info,
    ))
}

/// Whole signal through the streaming codec (nearest centroid of `codebook` per sample).
#[pyfunction]
#[pyo3(signature = (samples, codebook, receiver="centroid", bits_per_value=8))]
pub fn codebook_codec<'py>(
    py: Python<'py>,
    samples: PyReadonlyArray2<'py, f64>,
    codebook: &Codebook,
    receiver: &str,
    bits_per_value: u32,
) -> PyResult<RunOut<'py>> {
    let (s, n, d) = matrix(&samples, "samples")?;
    if d != codebook.inner.dim() {
        return Err(InputError::new_err(format!(
            "the codebook takes {} values, the samples have {d}",
            codebook.inner.dim()
        )));
    }
    let r: Receiver = receiver.parse().py_err()?;
    let run = py.detach(|| cluster::run_codebook(&codebook.inner, s, r)).py_err()?;
    run_out(py, run, n, d, bits_per_value)
}

/// Cluster labels (int64, as scikit-learn gives them) as the core's indices.
pub fn labels_of(labels: &PyReadonlyArray1<'_, i64>) -> PyResult<Vec<u32>> {
    labels
        .as_array()
        .iter()
        .map(|&l| u32::try_from(l).map_err(|_| InputError::new_err(format!("label {l} is not a cluster index"))))
        .collect()
}

/// Whole signal through the block codec: `labels[i]` is sample i's cluster within its block.
#[pyfunction]
#[pyo3(signature = (samples, labels, block, sent, receiver="centroid", bits_per_value=8))]
pub fn block_cluster_codec<'py>(
    py: Python<'py>,
    samples: PyReadonlyArray2<'py, f64>,
    labels: PyReadonlyArray1<'py, i64>,
    block: usize,
    sent: usize,
    receiver: &str,
    bits_per_value: u32,
) -> PyResult<RunOut<'py>> {
    let (s, n, d) = matrix(&samples, "samples")?;
    let ls = labels_of(&labels)?;
    let r: Receiver = receiver.parse().py_err()?;
    let run = py.detach(|| cluster::run_blocks(s, d, &ls, block, sent, r)).py_err()?;
    run_out(py, run, n, d, bits_per_value)
}
