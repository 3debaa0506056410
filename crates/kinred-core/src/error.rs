//! The one error type of the core: every variant names the field, file line or sample that went wrong.

use std::fmt;

/// Where in a file a recording error was found. `line` is 1-based; 0 means the file as a whole.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    pub path: String,
    pub line: usize,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.path)
        } else {
            write!(f, "{}:{}", self.path, self.line)
        }
    }
}

#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value is out of range (k < 0, dof = 0, seconds <= 0, ...).
    #[error("invalid {field}: {reason}")]
    Config { field: &'static str, reason: String },

    /// Input arrays with the wrong length or shape.
    #[error("shape mismatch: {0}")]
    Shape(String),

    /// A NaN or infinite value in an input signal; `index` is the 0-based sample (row).
    #[error("non-finite value in {what} at sample {index}")]
    NonFinite { what: &'static str, index: usize },

    /// A recording that cannot be read: the message names the file, the line and the problem.
    #[error("{at}: {reason}")]
    Recording { at: Location, reason: String },

    /// A weights file is malformed: wrong kind or version, a missing field, a wrong shape, a
    /// non-finite value, or truncated JSON. `field` is the JSON path, e.g. `layers[1].weight_hh`.
    #[error("{path}: {field}: {reason}")]
    Weights { path: String, field: String, reason: String },

    /// A datagram that is not a well-formed packet (`crate::packet`): `field` is the part that is
    /// wrong (magic, version, codec, dof, flags, length, crc, payload).
    #[error("bad packet: {field}: {reason}")]
    Packet { field: String, reason: String },

    /// The operating system refused to read or write a file.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

impl Error {
    pub(crate) fn config(field: &'static str, reason: impl Into<String>) -> Self {
        Error::Config { field, reason: reason.into() }
    }

    pub(crate) fn weights(path: &str, field: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::Weights { path: path.to_string(), field: field.into(), reason: reason.into() }
    }

    pub(crate) fn recording(path: &str, line: usize, reason: impl Into<String>) -> Self {
        Error::Recording { at: Location { path: path.to_string(), line }, reason: reason.into() }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
