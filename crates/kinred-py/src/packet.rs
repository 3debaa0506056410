//! Binding of the packet format and its defensive receiver (core `packet`, docs/packet.md).

use kinred_core::packet::{self, Header};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyTuple};

use crate::errors::IntoPy;
use crate::pickle::Reduced;
use crate::teleop::receiver_dict;

/// One packet's bytes (docs/packet.md).
#[pyfunction]
#[pyo3(signature = (codec, sequence, timestamp_us, values, *, dof=3, with_velocity=false, end=false, energy=None))]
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
    energy: Option<f64>,
) -> PyResult<Bound<'py, PyBytes>> {
    let h = Header { codec: codec.parse().py_err()?, dof, with_velocity, end, sequence, timestamp_us, energy };
    let mut out = Vec::new();
    packet::write_packet(&h, &values, &mut out).py_err()?;
    Ok(PyBytes::new(py, &out))
}

/// A packet's header fields (docs/packet.md); equal by its fields, it pickles by them.
#[pyclass(module = "kinred_rs._kinred_rs", frozen, get_all, eq)]
#[derive(PartialEq)]
pub struct PacketHeader {
    codec: &'static str,
    dof: u8,
    with_velocity: bool,
    end: bool,
    sequence: u32,
    timestamp_us: u64,
    /// The sender's cumulative input energy, J (a version-2 packet), or None.
    energy: Option<f64>,
}

/// A header's fields, in the constructor's order.
type HeaderFields = (&'static str, u8, bool, bool, u32, u64, Option<f64>);

#[pymethods]
impl PacketHeader {
    /// A header of these fields (as `read_packet` gives them); an unknown codec id name raises
    /// ConfigError.
    #[new]
    #[pyo3(signature = (codec, dof, with_velocity, end, sequence, timestamp_us, energy=None))]
    fn new(
        codec: &str,
        dof: u8,
        with_velocity: bool,
        end: bool,
        sequence: u32,
        timestamp_us: u64,
        energy: Option<f64>,
    ) -> PyResult<Self> {
        let codec = codec.parse::<packet::CodecId>().py_err()?.name();
        Ok(PacketHeader { codec, dof, with_velocity, end, sequence, timestamp_us, energy })
    }

    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> (Bound<'py, PyAny>, HeaderFields) {
        let h = slf.get();
        (slf.get_type().into_any(), (h.codec, h.dof, h.with_velocity, h.end, h.sequence, h.timestamp_us, h.energy))
    }

    fn __repr__(&self) -> String {
        format!(
            "PacketHeader(codec={:?}, dof={}, with_velocity={}, end={}, sequence={}, timestamp_us={}, energy={})",
            self.codec,
            self.dof,
            if self.with_velocity { "True" } else { "False" },
            if self.end { "True" } else { "False" },
            self.sequence,
            self.timestamp_us,
            self.energy.map_or("None".to_string(), |e| format!("{e:?}"))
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
        energy: h.energy,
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

    /// Pickles as `PacketReceiver(codec, dof)` and its running state: the sequence window and
    /// the counts.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Reduced<'py, (&'static str, usize)>> {
        let this = slf.borrow();
        let args = (this.inner.codec().name(), this.inner.dof());
        Ok((slf.get_type().into_any(), args, PyBytes::new(slf.py(), &this.inner.export_state())))
    }
    /// The running state (docs/pickling.md).
    fn __getstate__<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.export_state())
    }
    /// Continues from the state of a receiver of this codec and DoF; other bytes raise
    /// ConfigError.
    fn __setstate__(&mut self, state: &[u8]) -> PyResult<()> {
        self.inner.import_state(state).py_err()
    }
}
