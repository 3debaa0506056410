//! Binding of the two ends of the loop over UDP (core `teleop::udp`).

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use kinred_core::sim::Material;
use kinred_core::teleop::realtime::{Realtime, RealtimeConfig, RealtimeMode, RealtimeState};
use kinred_core::teleop::tail::Histogram;
use kinred_core::teleop::udp::{self, EndConfig, EndReport};
use kinred_core::teleop::Slave;
use numpy::PyReadonlyArray2;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::{books_dict, config_err, hand_of, passivity_of, receiver_dict, refresh_ticks, CodecArgs, TdpaArgs};
use crate::arrays::matrix;
use crate::channel::{channel_dict, ChannelArgs};
use crate::dicts::py_dict;
use crate::errors::IntoPy;

/// A bound UDP socket for one end of the loop (the port is known before the run starts); it
/// cannot be pickled (docs/pickling.md).
#[pyclass(module = "kinred_rs._kinred_rs")]
pub struct UdpEnd {
    socket: Option<UdpSocket>,
    address: SocketAddr,
}

#[pymethods]
impl UdpEnd {
    /// Binds `address` ("127.0.0.1:0" picks a free port).
    #[new]
    fn new(address: &str) -> PyResult<Self> {
        let socket = udp::bind(address).py_err()?;
        let address = socket.local_addr().map_err(|e| PyValueError::new_err(e.to_string()))?;
        Ok(UdpEnd { socket: Some(socket), address })
    }

    /// "host:port" actually bound.
    #[getter]
    fn address(&self) -> String {
        self.address.to_string()
    }

    /// A bound socket belongs to this process: pickling (or copying) an end raises TypeError;
    /// pickle its address and bind a new end from it where it is needed.
    fn __reduce__(&self) -> PyResult<()> {
        Err(PyTypeError::new_err("a UdpEnd holds a bound socket and cannot be pickled; pickle its address"))
    }
}

impl UdpEnd {
    fn take(&mut self) -> PyResult<UdpSocket> {
        self.socket.take().ok_or_else(|| config_err("socket", "this socket already ran an end"))
    }
}

fn end_dict<'py>(py: Python<'py>, r: &EndReport) -> PyResult<Bound<'py, PyDict>> {
    let d = py_dict!(py, {
        "ticks" => r.ticks,
        "sent" => r.sent,
        "channel" => channel_dict(py, &r.channel)?,
        "datagrams_out" => r.datagrams_out,
        "send_errors" => r.send_errors,
        "received" => receiver_dict(py, &r.received)?,
        "foreign" => r.foreign,
        "peer_ended" => r.peer_ended,
        "peer_sent" => r.peer_sent,
    });
    let l = PyDict::new(py);
    for (k, v) in ["mean", "median", "p99", "max"].iter().zip(r.latency_ms) {
        l.set_item(*k, v)?;
    }
    d.set_item("latency_ms", l)?;
    d.set_item("overruns", r.overruns)?;
    d.set_item("max_late_ms", r.max_late_ms)?;
    d.set_item("seconds", r.seconds)?;
    d.set_item("energy", books_dict(py, &r.energy)?)?;
    d.set_item(
        "tail",
        py_dict!(py, {
            "period_us" => r.period_us,
            "overruns" => r.overruns,
            "work_overruns" => r.work_overruns,
            "lateness_us" => histogram_dict(py, &r.lateness_us)?,
            "work_us" => histogram_dict(py, &r.work_us)?,
        }),
    )?;
    d.set_item("spin_us", r.spin_us)?;
    d.set_item("realtime", realtime_dict(py, &r.realtime)?)?;
    Ok(d)
}

fn histogram_dict<'py>(py: Python<'py>, h: &Histogram) -> PyResult<Bound<'py, PyDict>> {
    let s = h.summary();
    let bins: Vec<(u64, u64, u64)> = h.bins().collect();
    Ok(py_dict!(py, {
        "count" => s.count,
        "mean" => s.mean,
        "p50" => s.p50,
        "p99" => s.p99,
        "p99_9" => s.p999,
        "max" => s.max,
        "bins" => bins,
    }))
}

fn realtime_dict<'py>(py: Python<'py>, r: &RealtimeState) -> PyResult<Bound<'py, PyDict>> {
    Ok(py_dict!(py, {
        "mode" => mode_name(r.mode),
        "fifo_priority" => r.fifo_priority,
        "memory_locked" => r.memory_locked,
        "refused" => r.refused.clone(),
    }))
}

const MODES: [(&str, RealtimeMode); 3] =
    [("off", RealtimeMode::Off), ("try", RealtimeMode::Try), ("require", RealtimeMode::Require)];

fn mode_name(m: RealtimeMode) -> &'static str {
    MODES.iter().find(|(_, v)| *v == m).map_or("off", |(k, _)| k)
}

fn realtime_of(mode: &str, priority: i32) -> PyResult<RealtimeConfig> {
    let Some(&(_, mode)) = MODES.iter().find(|(k, _)| *k == mode) else {
        return Err(config_err("realtime", format!("expected off, try or require, got {mode:?}")));
    };
    Ok(RealtimeConfig { mode, priority })
}

/// Asks for SCHED_FIFO at `priority` and locked memory on this thread and gives them back at
/// once: the lines of what was refused (empty when both were granted), so a caller can warn
/// before a run rather than after it.
#[pyfunction]
#[pyo3(signature = (priority=RealtimeConfig::DEFAULT_PRIORITY))]
pub fn realtime_refusals(priority: i32) -> PyResult<Vec<String>> {
    let rt = Realtime::enter(&RealtimeConfig { mode: RealtimeMode::Try, priority }).py_err()?;
    Ok(rt.state().refused.clone())
}

#[allow(clippy::too_many_arguments)]
fn end_config(
    position_codec: &CodecArgs<'_>,
    force_codec: &CodecArgs<'_>,
    channel: &ChannelArgs,
    rate_hz: f64,
    linger_s: f64,
    refresh_ms: Option<f64>,
    passivity: &str,
    tdpa: Option<TdpaArgs>,
    spin_us: f64,
    realtime: RealtimeConfig,
) -> PyResult<EndConfig> {
    if !(linger_s.is_finite() && linger_s > 0.0) {
        return Err(config_err("linger", format!("must be finite and > 0 s, got {linger_s}")));
    }
    Ok(EndConfig {
        position_codec: position_codec.build("position codec")?,
        force_codec: force_codec.build("force codec")?,
        channel: channel.build(),
        rate_hz,
        linger: Duration::from_secs_f64(linger_s),
        refresh_ticks: refresh_ticks(refresh_ms, rate_hz)?,
        passivity: passivity_of(passivity, tdpa)?,
        spin_us,
        realtime,
    })
}

/// The teleoperator end on `end`'s socket: waits up to `linger_s` for the operator, runs until
/// its end packet (at most `max_seconds`), returns what it did. The GIL is released.
#[pyfunction]
#[pyo3(signature = (end, *, material, position_codec, force_codec, channel, rate_hz=1000.0, linger_s=10.0, max_seconds=3600.0, refresh_ms=None, passivity="none", tdpa=None, spin_us=0.0, realtime="off", realtime_priority=RealtimeConfig::DEFAULT_PRIORITY))]
#[allow(clippy::too_many_arguments)]
pub fn serve_top<'py>(
    py: Python<'py>,
    end: &Bound<'py, UdpEnd>,
    material: &str,
    position_codec: CodecArgs<'_>,
    force_codec: CodecArgs<'_>,
    channel: ChannelArgs,
    rate_hz: f64,
    linger_s: f64,
    max_seconds: f64,
    refresh_ms: Option<f64>,
    passivity: &str,
    tdpa: Option<TdpaArgs>,
    spin_us: f64,
    realtime: &str,
    realtime_priority: i32,
) -> PyResult<Bound<'py, PyDict>> {
    let material: Material = material.parse().py_err()?;
    let realtime = realtime_of(realtime, realtime_priority)?;
    let cfg = end_config(
        &position_codec,
        &force_codec,
        &channel,
        rate_hz,
        linger_s,
        refresh_ms,
        passivity,
        tdpa,
        spin_us,
        realtime,
    )?;
    let socket = end.borrow_mut().take()?; // the borrow ends here: the run holds only the socket
    let r = py.detach(|| udp::serve_top(socket, &cfg, Slave::default(), material.params(), max_seconds)).py_err()?;
    end_dict(py, &r)
}

/// The operator end on `end`'s socket, sending to `peer` ("host:port"), following the (N, 3)
/// track at `rate_hz` in real time. The GIL is released.
#[pyfunction]
#[pyo3(signature = (end, peer, position, velocity, *, position_codec, force_codec, channel, hand="track",
    hand_stiffness=None, drift_m=f64::INFINITY, rate_hz=1000.0, linger_s=2.0, refresh_ms=None, passivity="none",
    tdpa=None, spin_us=0.0, realtime="off", realtime_priority=RealtimeConfig::DEFAULT_PRIORITY))]
#[allow(clippy::too_many_arguments)]
pub fn run_op<'py>(
    py: Python<'py>,
    end: &Bound<'py, UdpEnd>,
    peer: &str,
    position: PyReadonlyArray2<'_, f64>,
    velocity: PyReadonlyArray2<'_, f64>,
    position_codec: CodecArgs<'_>,
    force_codec: CodecArgs<'_>,
    channel: ChannelArgs,
    hand: &str,
    hand_stiffness: Option<f64>,
    drift_m: f64,
    rate_hz: f64,
    linger_s: f64,
    refresh_ms: Option<f64>,
    passivity: &str,
    tdpa: Option<TdpaArgs>,
    spin_us: f64,
    realtime: &str,
    realtime_priority: i32,
) -> PyResult<Bound<'py, PyDict>> {
    let peer: SocketAddr = peer.parse().map_err(|e| config_err("peer", format!("{peer:?}: {e}")))?;
    let (x, _, dx) = matrix(&position, "position")?;
    let (v, _, dv) = matrix(&velocity, "velocity")?;
    if dx != 3 || dv != 3 {
        return Err(crate::errors::InputError::new_err("position and velocity must be (N, 3) arrays"));
    }
    let realtime = realtime_of(realtime, realtime_priority)?;
    let cfg = end_config(
        &position_codec,
        &force_codec,
        &channel,
        rate_hz,
        linger_s,
        refresh_ms,
        passivity,
        tdpa,
        spin_us,
        realtime,
    )?;
    let hand = hand_of(hand, hand_stiffness)?;
    let socket = end.borrow_mut().take()?;
    let r = py.detach(|| udp::run_op(socket, peer, &cfg, hand, drift_m, x, v)).py_err()?;
    end_dict(py, &r)
}
