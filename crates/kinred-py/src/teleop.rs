//! Binding of the closed loop, the packet format and the UDP ends (core `teleop`, `packet`):
//! whole runs in one call each, with the GIL released while they run.

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use kinred_core::channel::{ChannelConfig, ChannelStats, Loss};
use kinred_core::packet::{self, Header, ReceiverStats};
use kinred_core::sim::Material;
use kinred_core::teleop::sessions::{run_sessions as core_sessions, SessionCodec};
use kinred_core::teleop::udp::{self, EndConfig, EndReport};
use kinred_core::teleop::{self as core, Hand, LoopConfig, LoopRun, Slave, StreamCodec};
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};

use crate::arrays::{matrix, to_matrix};
use crate::cluster::Codebook;
use crate::drt::Autoencoder;
use crate::errors::{ConfigError, IntoPy};
use crate::evaluate::{parts_of, CodecSpec, ForceModels};
use crate::lstm::LstmModel;

fn config_err(field: &str, reason: impl std::fmt::Display) -> PyErr {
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
        let parts =
            parts_of(self.model.as_ref(), self.codebook.as_ref(), self.autoencoder.as_ref(), self.force_models.as_ref());
        StreamCodec::from_spec(&spec, &parts, which).py_err()
    }
}

/// A channel as the Python layer describes it (see kinred_rs.teleop.Channel).
#[derive(FromPyObject)]
#[pyo3(from_item_all)]
pub struct ChannelArgs {
    #[pyo3(default)]
    delay_ms: f64,
    #[pyo3(default)]
    jitter_ms: f64,
    #[pyo3(default)]
    loss: f64,
    /// Gilbert–Elliott (p_gb, p_bg, loss_good, loss_bad); overrides `loss`.
    #[pyo3(default)]
    gilbert: Option<(f64, f64, f64, f64)>,
    #[pyo3(default)]
    reorder: f64,
    #[pyo3(default = 2.0)]
    reorder_gap_ms: f64,
    #[pyo3(default)]
    duplicate: f64,
    #[pyo3(default)]
    bandwidth_bps: Option<f64>,
    seed: u64,
}

impl ChannelArgs {
    fn build(&self) -> ChannelConfig {
        let loss = match self.gilbert {
            Some((p_gb, p_bg, loss_good, loss_bad)) => Loss::GilbertElliott { p_gb, p_bg, loss_good, loss_bad },
            None if self.loss > 0.0 => Loss::Bernoulli(self.loss),
            None => Loss::None,
        };
        ChannelConfig {
            delay_ms: self.delay_ms,
            jitter_ms: self.jitter_ms,
            loss,
            reorder: self.reorder,
            reorder_gap_ms: self.reorder_gap_ms,
            duplicate: self.duplicate,
            bandwidth_bps: self.bandwidth_bps,
            seed: self.seed,
        }
    }
}

/// A refresh period in ms as whole ticks at `rate_hz` (at least 1).
fn refresh_ticks(refresh_ms: Option<f64>, rate_hz: f64) -> PyResult<Option<u32>> {
    match refresh_ms {
        None => Ok(None),
        Some(ms) if ms.is_finite() && ms > 0.0 => Ok(Some(((ms * rate_hz / 1000.0).round() as u32).max(1))),
        Some(ms) => Err(config_err("refresh", format!("must be a finite number of ms > 0, got {ms}"))),
    }
}

fn hand_of(hand: &str, stiffness: Option<f64>) -> PyResult<Hand> {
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

fn receiver_dict<'py>(py: Python<'py>, s: &ReceiverStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("accepted", s.accepted)?;
    d.set_item("stale", s.stale)?;
    d.set_item("duplicate", s.duplicate)?;
    d.set_item("malformed", s.malformed)?;
    d.set_item("gaps", s.gaps)?;
    Ok(d)
}

fn channel_dict<'py>(py: Python<'py>, s: &ChannelStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("sent", s.sent)?;
    d.set_item("lost", s.lost)?;
    d.set_item("duplicated", s.duplicated)?;
    d.set_item("delivered", s.delivered)?;
    Ok(d)
}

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
    let out = PyDict::new(py);
    out.set_item("sessions", r.sessions)?;
    out.set_item("ticks", r.ticks)?;
    out.set_item("threads", r.threads)?;
    out.set_item("stride", stride)?;
    out.set_item("seconds", r.seconds)?;
    out.set_item("session_ticks_per_second", r.session_ticks_per_second)?;
    out.set_item("sessions_per_core", r.sessions_per_core)?;
    out.set_item("packets", r.packets)?;
    out.set_item("accepted", r.accepted)?;
    out.set_item("compact", r.compact)?;
    out.set_item("checksum", r.checksum)?;
    Ok(out)
}

/// One packet's bytes (docs/packet.md).
#[pyfunction]
#[pyo3(signature = (codec, sequence, timestamp_us, values, *, dof=3, with_velocity=false, end=false))]
#[allow(clippy::too_many_arguments)]
pub fn write_packet<'py>(
    py: Python<'py>,
    codec: &str,
    sequence: u32,
    timestamp_us: u64,
    values: Vec<f64>,
    dof: u8,
    with_velocity: bool,
    end: bool,
) -> PyResult<Bound<'py, PyBytes>> {
    let h = Header { codec: codec.parse().py_err()?, dof, with_velocity, end, sequence, timestamp_us };
    let mut out = Vec::new();
    packet::write_packet(&h, &values, &mut out).py_err()?;
    Ok(PyBytes::new(py, &out))
}

/// A packet's header fields (docs/packet.md).
#[pyclass(module = "kinred_rs._kinred_rs", frozen, get_all, eq)]
#[derive(PartialEq)]
pub struct PacketHeader {
    codec: &'static str,
    dof: u8,
    with_velocity: bool,
    end: bool,
    sequence: u32,
    timestamp_us: u64,
}

#[pymethods]
impl PacketHeader {
    fn __repr__(&self) -> String {
        format!(
            "PacketHeader(codec={:?}, dof={}, with_velocity={}, end={}, sequence={}, timestamp_us={})",
            self.codec,
            self.dof,
            if self.with_velocity { "True" } else { "False" },
            if self.end { "True" } else { "False" },
            self.sequence,
            self.timestamp_us
        )
    }
}

fn header_of(h: &Header) -> PacketHeader {
    PacketHeader {
        codec: h.codec.name(),
        dof: h.dof,
        with_velocity: h.with_velocity,
        end: h.end,
        sequence: h.sequence,
        timestamp_us: h.timestamp_us,
    }
}

/// A packet's header and payload as Python sees them.
type Parsed<'py> = (PacketHeader, Bound<'py, PyTuple>);

/// Parses one datagram: (header, values as a tuple of floats); a malformed one raises
/// PacketError naming the field.
#[pyfunction]
pub fn read_packet<'py>(py: Python<'py>, data: &[u8]) -> PyResult<Parsed<'py>> {
    let mut values = [0.0; packet::MAX_VALUES];
    let h = packet::read_packet(data, &mut values).py_err()?;
    Ok((header_of(&h), PyTuple::new(py, &values[..h.values()])?))
}

/// The defensive receiving end of one stream: drops malformed, stale and duplicate datagrams and
/// counts them.
#[pyclass(module = "kinred_rs._kinred_rs")]
pub struct PacketReceiver {
    inner: packet::PacketReceiver,
}

#[pymethods]
impl PacketReceiver {
    #[new]
    #[pyo3(signature = (codec, dof=3))]
    fn new(codec: &str, dof: usize) -> PyResult<Self> {
        Ok(PacketReceiver { inner: packet::PacketReceiver::new(codec.parse().py_err()?, dof).py_err()? })
    }

    /// (header, values) when the datagram is accepted, None when it is dropped (counted).
    fn accept<'py>(&mut self, py: Python<'py>, data: &[u8]) -> PyResult<Option<Parsed<'py>>> {
        match self.inner.accept(data) {
            Some((h, v)) => Ok(Some((header_of(&h), PyTuple::new(py, v)?))),
            None => Ok(None),
        }
    }

    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        receiver_dict(py, &self.inner.stats())
    }
}

/// A bound UDP socket for one end of the loop (the port is known before the run starts).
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
}

impl UdpEnd {
    fn take(&mut self) -> PyResult<UdpSocket> {
        self.socket.take().ok_or_else(|| config_err("socket", "this socket already ran an end"))
    }
}

fn end_dict<'py>(py: Python<'py>, r: &EndReport) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("ticks", r.ticks)?;
    d.set_item("sent", r.sent)?;
    d.set_item("channel", channel_dict(py, &r.channel)?)?;
    d.set_item("datagrams_out", r.datagrams_out)?;
    d.set_item("send_errors", r.send_errors)?;
    d.set_item("received", receiver_dict(py, &r.received)?)?;
    d.set_item("foreign", r.foreign)?;
    d.set_item("peer_ended", r.peer_ended)?;
    d.set_item("peer_sent", r.peer_sent)?;
    let l = PyDict::new(py);
    for (k, v) in ["mean", "median", "p99", "max"].iter().zip(r.latency_ms) {
        l.set_item(*k, v)?;
    }
    d.set_item("latency_ms", l)?;
    d.set_item("overruns", r.overruns)?;
    d.set_item("max_late_ms", r.max_late_ms)?;
    d.set_item("seconds", r.seconds)?;
    Ok(d)
}

fn end_config(
    position_codec: &CodecArgs<'_>,
    force_codec: &CodecArgs<'_>,
    channel: &ChannelArgs,
    rate_hz: f64,
    linger_s: f64,
    refresh_ms: Option<f64>,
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
    })
}

/// The teleoperator end on `end`'s socket: waits up to `linger_s` for the operator, runs until
/// its end packet (at most `max_seconds`), returns what it did. The GIL is released.
#[pyfunction]
#[pyo3(signature = (end, *, material, position_codec, force_codec, channel, rate_hz=1000.0, linger_s=10.0, max_seconds=3600.0, refresh_ms=None))]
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
) -> PyResult<Bound<'py, PyDict>> {
    let material: Material = material.parse().py_err()?;
    let cfg = end_config(&position_codec, &force_codec, &channel, rate_hz, linger_s, refresh_ms)?;
    let socket = end.borrow_mut().take()?; // the borrow ends here: the run holds only the socket
    let r = py.detach(|| udp::serve_top(socket, &cfg, Slave::default(), material.params(), max_seconds)).py_err()?;
    end_dict(py, &r)
}

/// The operator end on `end`'s socket, sending to `peer` ("host:port"), following the (N, 3)
/// track at `rate_hz` in real time. The GIL is released.
#[pyfunction]
#[pyo3(signature = (end, peer, position, velocity, *, position_codec, force_codec, channel, hand="track",
    hand_stiffness=None, drift_m=f64::INFINITY, rate_hz=1000.0, linger_s=2.0, refresh_ms=None))]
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
) -> PyResult<Bound<'py, PyDict>> {
    let peer: SocketAddr = peer.parse().map_err(|e| config_err("peer", format!("{peer:?}: {e}")))?;
    let (x, _, dx) = matrix(&position, "position")?;
    let (v, _, dv) = matrix(&velocity, "velocity")?;
    if dx != 3 || dv != 3 {
        return Err(crate::errors::InputError::new_err("position and velocity must be (N, 3) arrays"));
    }
    let cfg = end_config(&position_codec, &force_codec, &channel, rate_hz, linger_s, refresh_ms)?;
    let hand = hand_of(hand, hand_stiffness)?;
    let socket = end.borrow_mut().take()?;
    let r = py.detach(|| udp::run_op(socket, peer, &cfg, hand, drift_m, x, v)).py_err()?;
    end_dict(py, &r)
}
