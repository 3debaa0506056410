//! Maps the core's error enum onto Python exceptions: a small hierarchy under `KinredError`
//! (itself a `ValueError`), plus the builtins a Python user expects for files.

use kinred_core::Error;
use pyo3::create_exception;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyValueError};
use pyo3::prelude::*;

create_exception!(_kinred_rs, KinredError, PyValueError, "Base class of kinred's errors (a ValueError).");
create_exception!(_kinred_rs, ConfigError, KinredError, "A configuration value is out of range.");
create_exception!(_kinred_rs, InputError, KinredError, "An input array has the wrong shape or a non-finite value.");
create_exception!(
    _kinred_rs,
    RecordingError,
    KinredError,
    "A recording file is malformed; the message names file, line and problem."
);

create_exception!(
    _kinred_rs,
    WeightsError,
    KinredError,
    "A weights file is malformed; the message names file, field and problem."
);

create_exception!(
    _kinred_rs,
    PacketError,
    KinredError,
    "A datagram is not a well-formed packet; the message names the field that is wrong."
);

pub fn to_py(e: Error) -> PyErr {
    let msg = e.to_string();
    match e {
        Error::Config { .. } => ConfigError::new_err(msg),
        Error::Shape(_) | Error::NonFinite { .. } => InputError::new_err(msg),
        Error::Recording { .. } => RecordingError::new_err(msg),
        Error::Weights { .. } => WeightsError::new_err(msg),
        Error::Packet { .. } => PacketError::new_err(msg),
        Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
        Error::Io { .. } => PyOSError::new_err(msg),
        _ => KinredError::new_err(msg),
    }
}

/// `?`-friendly conversion of core results.
pub trait IntoPy<T> {
    fn py_err(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for Result<T, Error> {
    fn py_err(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("KinredError", py.get_type::<KinredError>())?;
    m.add("ConfigError", py.get_type::<ConfigError>())?;
    m.add("InputError", py.get_type::<InputError>())?;
    m.add("RecordingError", py.get_type::<RecordingError>())?;
    m.add("WeightsError", py.get_type::<WeightsError>())?;
    m.add("PacketError", py.get_type::<PacketError>())?;
    Ok(())
}
