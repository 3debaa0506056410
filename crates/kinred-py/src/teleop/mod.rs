//! Binding of the closed loop and the UDP ends (core `teleop`), split as the core is: the loop in
//! simulated time (`closed_loop`), many sessions (`sessions`), the two ends over UDP (`udp`);
//! here the codec of one stream as Python hands it over. Whole runs, the GIL released.

pub mod closed_loop;
pub mod sessions;
pub mod udp;

use kinred_core::packet::ReceiverStats;
use kinred_core::teleop::{Hand, StreamCodec};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::cluster::Codebook;
use crate::dicts::py_dict;
use crate::drt::Autoencoder;
use crate::errors::{ConfigError, IntoPy};
use crate::evaluate::{parts_of, CodecSpec, ForceModels};
use crate::lstm::LstmModel;

pub(crate) fn config_err(field: &str, reason: impl std::fmt::Display) -> PyErr {
    ConfigError::new_err(format!("invalid {field}: {reason}"))
}

/// A codec as the Python layer describes it: {"spec": a CodecSpec, its text or JSON form, and the
/// models it needs: "model" (LSTM), "codebook", "autoencoder", "force_models" (the three force models)}.
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct CodecArgs<'py> {
    spec: Bound<'py, PyAny>,
    #[pyo3(default)]
    model: Option<PyRef<'py, LstmModel>>,
    #[pyo3(default)]
    codebook: Option<PyRef<'py, Codebook>>,
    #[pyo3(default)]
    autoencoder: Option<PyRef<'py, Autoencoder>>,
    #[pyo3(default)]
    force_models: Option<ForceModels<'py>>,
}

impl CodecArgs<'_> {
    fn build(&self, which: &'static str) -> PyResult<StreamCodec> {
        let spec = CodecSpec::from_py(&self.spec)?;
        let parts = parts_of(
            self.model.as_ref(),
            self.codebook.as_ref(),
            self.autoencoder.as_ref(),
            self.force_models.as_ref(),
        );
        StreamCodec::from_spec(&spec, &parts, which).py_err()
    }
}

/// A refresh period in ms as whole ticks at `rate_hz` (at least 1).
pub(crate) fn refresh_ticks(refresh_ms: Option<f64>, rate_hz: f64) -> PyResult<Option<u32>> {
    match refresh_ms {
        None => Ok(None),
        Some(ms) if ms.is_finite() && ms > 0.0 => Ok(Some(((ms * rate_hz / 1000.0).round() as u32).max(1))),
        Some(ms) => Err(config_err("refresh", format!("must be a finite number of ms > 0, got {ms}"))),
    }
}

pub(crate) fn hand_of(hand: &str, stiffness: Option<f64>) -> PyResult<Hand> {
    match (hand, stiffness) {
        ("track", _) => Ok(Hand::Track),
        ("impedance", None) => Ok(Hand::DEFAULT_IMPEDANCE),
        ("impedance", Some(k)) => match Hand::DEFAULT_IMPEDANCE {
            Hand::Impedance { mass, damping, .. } => Ok(Hand::Impedance { mass, stiffness: k, damping }),
            Hand::Track => unreachable!(),
        },
        _ => Err(config_err("hand", format!("unknown hand {hand:?} (expected track or impedance)"))),
    }
}

pub(crate) fn receiver_dict<'py>(py: Python<'py>, s: &ReceiverStats) -> PyResult<Bound<'py, PyDict>> {
    let d = py_dict!(py, {
        "accepted" => s.accepted,
        "stale" => s.stale,
        "duplicate" => s.duplicate,
        "malformed" => s.malformed,
        "gaps" => s.gaps,
    });
    Ok(d)
}
