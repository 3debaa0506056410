//! Binding of the closed loop in simulated time (core `teleop::closed_loop`).

use kinred_core::sim::Material;
use kinred_core::teleop::{self as core, LoopConfig, LoopRun, Slave};
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{hand_of, receiver_dict, refresh_ticks, CodecArgs};
use crate::arrays::{matrix, to_matrix};
use crate::channel::{channel_dict, ChannelArgs};
use crate::errors::IntoPy;

fn run_dict<'py>(py: Python<'py>, run: LoopRun, lag: usize) -> PyResult<Bound<'py, PyDict>> {
    let m = run.metrics(lag).py_err()?;
    let s = run.stats;
    let n = s.ticks;
    let d = PyDict::new(py);
    d.set_item("master", to_matrix(py, run.master, n, 3)?)?;
    d.set_item("command", to_matrix(py, run.command, n, 3)?)?;
    d.set_item("probe", to_matrix(py, run.probe, n, 3)?)?;
    d.set_item("force", to_matrix(py, run.force, n, 3)?)?;
    d.set_item("felt", to_matrix(py, run.felt, n, 3)?)?;
    d.set_item("position_flags", PyArray1::from_vec(py, run.position_flags))?;
    d.set_item("force_flags", PyArray1::from_vec(py, run.force_flags))?;
    let decoded: Vec<i64> = run.force_decoded.iter().map(|t| t.map_or(-1, |t| t as i64)).collect();
    d.set_item("force_decoded_us", PyArray1::from_vec(py, decoded))?;
    let st = PyDict::new(py);
    st.set_item("ticks", n)?;
    st.set_item("position_sent", s.position_sent)?;
    st.set_item("force_sent", s.force_sent)?;
    st.set_item("position_received", receiver_dict(py, &s.position_received)?)?;
    st.set_item("force_received", receiver_dict(py, &s.force_received)?)?;
    st.set_item("forward", channel_dict(py, &s.forward)?)?;
    st.set_item("backward", channel_dict(py, &s.backward)?)?;
    st.set_item("position_latency_ms", s.position_latency_ms)?;
    st.set_item("force_latency_ms", s.force_latency_ms)?;
    st.set_item("first_command", s.first_command)?;
    d.set_item("stats", st)?;
    let mt = PyDict::new(py);
    mt.set_item("position_rate", m.position_rate)?;
    mt.set_item("force_rate", m.force_rate)?;
    mt.set_item("hpw_psnr", m.hpw_psnr)?;
    mt.set_item("hpw_psnr_aligned", m.hpw_psnr_aligned)?;
    mt.set_item("lag_ticks", lag)?;
    mt.set_item("tracking_rms_mm", m.tracking_rms_mm)?;
    mt.set_item("tracking_max_mm", m.tracking_max_mm)?;
    mt.set_item("finite", m.finite)?;
    d.set_item("metrics", mt)?;
    Ok(d)
}

/// The closed bilateral loop over an operator track ((N, 3) position and velocity), in
/// simulated time; `uncoded=True` runs the reference loop with no codec, packet or channel.
#[pyfunction]
#[pyo3(signature = (position, velocity, *, material, position_codec, force_codec, forward, backward,
    hand="track", hand_stiffness=None, drift_m=f64::INFINITY, refresh_ms=None, rate_hz=1000.0, uncoded=false))]
#[allow(clippy::too_many_arguments)]
pub fn teleop_loop<'py>(
    py: Python<'py>,
    position: PyReadonlyArray2<'_, f64>,
    velocity: PyReadonlyArray2<'_, f64>,
    material: &str,
    position_codec: CodecArgs<'_>,
    force_codec: CodecArgs<'_>,
    forward: ChannelArgs,
    backward: ChannelArgs,
    hand: &str,
    hand_stiffness: Option<f64>,
    drift_m: f64,
    refresh_ms: Option<f64>,
    rate_hz: f64,
    uncoded: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let (x, _, dx) = matrix(&position, "position")?;
    let (v, _, dv) = matrix(&velocity, "velocity")?;
    if dx != 3 || dv != 3 {
        return Err(crate::errors::InputError::new_err("position and velocity must be (N, 3) arrays"));
    }
    let material: Material = material.parse().py_err()?;
    let cfg = LoopConfig {
        position_codec: position_codec.build("position codec")?,
        force_codec: force_codec.build("force codec")?,
        forward: forward.build(),
        backward: backward.build(),
        hand: hand_of(hand, hand_stiffness)?,
        slave: Slave::default(),
        material: material.params(),
        drift_m,
        refresh_ticks: refresh_ticks(refresh_ms, rate_hz)?,
        rate_hz,
    };
    let lag = core::nominal_lag(&cfg);
    let run =
        py.detach(|| if uncoded { core::run_uncoded(&cfg, x, v) } else { core::run_loop(&cfg, x, v) }).py_err()?;
    run_dict(py, run, lag)
}
