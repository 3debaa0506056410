//! Binding of the closed loop and the UDP ends (core `teleop`), split as the core is: the loop in
//! simulated time (`closed_loop`), many sessions (`sessions`), the two ends over UDP (`udp`);
//! here the codec of one stream as Python hands it over. Whole runs, the GIL released.

pub mod closed_loop;
pub mod sessions;
pub mod udp;

use kinred_core::packet::ReceiverStats;
use kinred_core::teleop::tdpa::Books;
use kinred_core::teleop::{Hand, Passivity, StreamCodec, TdpaConfig};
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
    let preset = match hand {
        "track" => return Ok(Hand::Track),
        "impedance" => Hand::DEFAULT_IMPEDANCE,
        "light" => Hand::LIGHT_GRIP,
        _ => return Err(config_err("hand", format!("unknown hand {hand:?} (expected track, impedance or light)"))),
    };
    match (preset, stiffness) {
        (Hand::Impedance { mass, damping, .. }, Some(k)) => Ok(Hand::Impedance { mass, stiffness: k, damping }),
        (preset, _) => Ok(preset),
    }
}

/// The TDPA settings as Python hands them over (`kinred_rs.teleop.Tdpa.to_dict()`: every key
/// present, None for the default; docs/teleop.md).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct TdpaArgs {
    max_damping: Option<f64>,
    energy_step_j: Option<f64>,
    drift_gain: Option<f64>,
}

/// "none" or "tdpa", with its settings.
pub(crate) fn passivity_of(name: &str, tdpa: Option<TdpaArgs>) -> PyResult<Passivity> {
    let p: Passivity = name.parse().py_err()?;
    let p = match (p, tdpa) {
        (Passivity::Tdpa(d), Some(a)) => Passivity::Tdpa(TdpaConfig {
            max_damping: a.max_damping.unwrap_or(d.max_damping),
            energy_step_j: a.energy_step_j.unwrap_or(d.energy_step_j),
            drift_gain: a.drift_gain.unwrap_or(d.drift_gain),
        }),
        (p, _) => p,
    };
    p.validate().py_err()?;
    Ok(p)
}

pub(crate) fn books_dict<'py>(py: Python<'py>, b: &Books) -> PyResult<Bound<'py, PyDict>> {
    let d = py_dict!(py, {
        "input_j" => b.input,
        "output_j" => b.output,
        "dissipated_j" => b.dissipated,
        "peer_input_j" => b.peer_input,
    });
    Ok(d)
}

pub(crate) fn receiver_dict<'py>(py: Python<'py>, s: &ReceiverStats) -> PyResult<Bound<'py, PyDict>> {
    let d = py_dict!(py, {
        "accepted" => s.accepted,
        "stale" => s.stale,
        "duplicate" => s.duplicate,
        "malformed" => s.malformed,
        "gaps" => s.gaps,
        "mismatch" => s.mismatch,
    });
    Ok(d)
}
