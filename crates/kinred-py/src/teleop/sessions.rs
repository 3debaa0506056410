//! Binding of the many-sessions runner (core `teleop::sessions`).

use kinred_core::teleop::sessions::{run_sessions as core_sessions, SessionCodec};
use kinred_core::teleop::StreamCodec;
use numpy::PyReadonlyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{config_err, CodecArgs};
use crate::arrays::matrix;
use crate::dicts::py_dict;
use crate::errors::IntoPy;

/// Many sessions of a coded 3-DoF force stream on `threads` threads: {"codec": pd|lstm, "k",
/// "predictor", "model"}; returns the throughput and the sessions one core keeps at 1 kHz.
#[pyfunction]
#[pyo3(signature = (codec, signal, sessions, ticks, threads=1, stride=3))]
pub fn run_sessions<'py>(
    py: Python<'py>,
    codec: CodecArgs<'_>,
    signal: PyReadonlyArray2<'_, f64>,
    sessions: usize,
    ticks: usize,
    threads: usize,
    stride: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let (s, _, d) = matrix(&signal, "signal")?;
    if d != 3 {
        return Err(crate::errors::InputError::new_err("signal must be an (N, 3) array"));
    }
    let c = match codec.build("codec")? {
        StreamCodec::Pd(cfg) => SessionCodec::Pd(cfg),
        StreamCodec::Lstm { model, .. } => SessionCodec::Lstm(model),
        _ => return Err(config_err("codec", "sessions run pd or lstm")),
    };
    let r = py.detach(|| core_sessions(&c, s, sessions, ticks, threads, stride)).py_err()?;
    let out = py_dict!(py, {
        "sessions" => r.sessions,
        "ticks" => r.ticks,
        "threads" => r.threads,
        "stride" => stride,
        "seconds" => r.seconds,
        "session_ticks_per_second" => r.session_ticks_per_second,
        "sessions_per_core" => r.sessions_per_core,
        "packets" => r.packets,
        "accepted" => r.accepted,
        "compact" => r.compact,
        "checksum" => r.checksum,
    });
    Ok(out)
}
