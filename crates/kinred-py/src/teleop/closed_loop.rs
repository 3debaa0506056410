//! Binding of the closed loop in simulated time (core `teleop::closed_loop`).

use kinred_core::sim::Material;
use kinred_core::teleop::{self as core, LoopConfig, LoopRun, Slave};
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{hand_of, passivity_of, receiver_dict, refresh_ticks, CodecArgs, TdpaArgs};
use crate::arrays::{matrix, to_matrix};
use crate::channel::{channel_dict, ChannelArgs};
use crate::dicts::py_dict;
use crate::errors::IntoPy;

fn run_dict<'py>(py: Python<'py>, run: LoopRun, lag: usize) -> PyResult<Bound<'py, PyDict>> {
    let m = run.metrics(lag).py_err()?;
    let s = run.stats;
    let n = s.ticks;
    let d = py_dict!(py, {
        "master" => to_matrix(py, run.master, n, 3)?,
        "command" => to_matrix(py, run.command, n, 3)?,
        "probe" => to_matrix(py, run.probe, n, 3)?,
        "force" => to_matrix(py, run.force, n, 3)?,
        "felt" => to_matrix(py, run.felt, n, 3)?,
        "position_flags" => PyArray1::from_vec(py, run.position_flags),
        "force_flags" => PyArray1::from_vec(py, run.force_flags),
    });
    let decoded: Vec<i64> = run.force_decoded.iter().map(|t| t.map_or(-1, |t| t as i64)).collect();
    d.set_item("force_decoded_us", PyArray1::from_vec(py, decoded))?;
    let e = run.energy;
    if e.op_input.len() == n {
        let two_port = e.two_port();
        let log = py_dict!(py, {
            "decoded_force" => to_matrix(py, e.decoded_force, n, 3)?,
            "op_input" => PyArray1::from_vec(py, e.op_input),
            "op_output" => PyArray1::from_vec(py, e.op_output),
            "op_dissipated" => PyArray1::from_vec(py, e.op_dissipated),
            "op_peer" => PyArray1::from_vec(py, e.op_peer),
            "op_kept" => PyArray1::from_vec(py, e.op_kept),
            "top_input" => PyArray1::from_vec(py, e.top_input),
            "top_output" => PyArray1::from_vec(py, e.top_output),
            "top_dissipated" => PyArray1::from_vec(py, e.top_dissipated),
            "top_peer" => PyArray1::from_vec(py, e.top_peer),
            "alpha" => PyArray1::from_vec(py, e.alpha),
            "gain" => PyArray1::from_vec(py, e.gain),
            "drift" => to_matrix(py, e.drift, n, 3)?,
            "two_port" => PyArray1::from_vec(py, two_port),
        });
        d.set_item("energy", log)?;
    }
    let st = py_dict!(py, {
        "ticks" => n,
        "position_sent" => s.position_sent,
        "force_sent" => s.force_sent,
        "position_received" => receiver_dict(py, &s.position_received)?,
        "force_received" => receiver_dict(py, &s.force_received)?,
        "forward" => channel_dict(py, &s.forward)?,
        "backward" => channel_dict(py, &s.backward)?,
        "position_latency_ms" => s.position_latency_ms,
        "force_latency_ms" => s.force_latency_ms,
        "first_command" => s.first_command,
    });
    d.set_item("stats", st)?;
    let mt = py_dict!(py, {
        "position_rate" => m.position_rate,
        "force_rate" => m.force_rate,
        "hpw_psnr" => m.hpw_psnr,
        "hpw_psnr_aligned" => m.hpw_psnr_aligned,
        "lag_ticks" => lag,
        "tracking_rms_mm" => m.tracking_rms_mm,
        "tracking_max_mm" => m.tracking_max_mm,
        "finite" => m.finite,
        "channel_energy_j" => m.channel_energy_j,
        "peak_generated_j" => m.peak_generated_j,
        "hand_work_j" => m.hand_work_j,
        "material_work_j" => m.material_work_j,
        "dissipated_j" => m.dissipated_j,
        "controller_duty" => m.controller_duty,
        "drift_final_mm" => m.drift_final_mm,
        "drift_max_mm" => m.drift_max_mm,
        "oscillation_n" => m.oscillation_n,
        "contacts" => m.contacts,
    });
    d.set_item("metrics", mt)?;
    Ok(d)
}

/// The closed bilateral loop over an operator track ((N, 3) position and velocity), in
/// simulated time; `uncoded=True` runs the reference loop with no codec, packet or channel.
#[pyfunction]
#[pyo3(signature = (position, velocity, *, material, position_codec, force_codec, forward, backward,
    hand="track", hand_stiffness=None, drift_m=f64::INFINITY, refresh_ms=None, rate_hz=1000.0, uncoded=false,
    passivity="none", tdpa=None))]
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
    passivity: &str,
    tdpa: Option<TdpaArgs>,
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
        passivity: passivity_of(passivity, tdpa)?,
    };
    let lag = core::nominal_lag(&cfg);
    let run =
        py.detach(|| if uncoded { core::run_uncoded(&cfg, x, v) } else { core::run_loop(&cfg, x, v) }).py_err()?;
    run_dict(py, run, lag)
}
