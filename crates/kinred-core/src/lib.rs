//! kinred-core: kinesthetic data reduction for bilateral teleoperation (Deng 2023), in pure Rust.
//!
//! Every algorithm that runs per sample lives here: the perceptual-deadband codecs (eq. 2.1–2.2)
//! with ZOH / FOLP prediction (eq. 2.3–2.6), velocity-assisted position recovery (eq. 2.7),
//! HPW-PSNR and the rate/bits metrics (eq. 3.2–3.5, 4.11), the recording formats and the
//! probe-on-material simulator, the LSTM transmit-flag codec (§2.3; `nn`, `lstm_codec`) and
//! tree-ensemble evaluation of LightGBM models (§2.6; `gbdt`), the clustering and
//! dimensionality-reduction codecs (`cluster`, `drt`), and the closed teleoperation loop with its
//! packet format, channel emulator, UDP ends and many-sessions run (`packet`, `channel`,
//! `teleop`). Every codec is named once ([`codec_spec::CodecSpec`]) and evaluated by one call
//! ([`evaluate::evaluate`]). Every model writes its weights document back and every streaming
//! object exports and imports its running state ([`state`]), which is how they pickle. The Python
//! binding (`kinred-py`) is a thin shell over this crate.
//!
//! `unsafe` is written in three places only. [`isa`]'s `dispatch!` macro, the one way a kernel runs
//! with AVX2 / AVX-512 (the LSTM, the dense networks, nearest-centroid assignment, the tree walk),
//! calls the code compiled for an instruction set only after [`isa::Isa::detect`] found it on the
//! CPU; the `unsafe` blocks it expands into those modules are its text. And `gbdt::fast`, the
//! AVX-512 tree walk, loads and gathers with `std::arch` at indices checked when its layout was
//! built. And `teleop::realtime` calls the C library (`pthread_setschedparam`, `mlockall`,
//! `getrlimit`) with plain values and pointers to locals, for the UDP ends' opt-in real-time
//! scheduling.
#![deny(unsafe_code)]

pub mod channel;
pub mod cluster;
pub mod codec_spec;
pub mod deadband;
pub mod drt;
pub mod error;
pub mod evaluate;
pub mod gbdt;
pub mod isa;
pub mod lstm_codec;
pub mod metrics;
mod names;
pub mod nn;
pub mod norm;
pub mod packet;
pub mod predict;
pub mod predictive_scheme;
pub mod recording;
pub mod recovery;
pub mod samples;
pub mod sim;
pub mod state;
pub mod teleop;
pub mod weights;

pub use error::{Error, Result};

/// The shipped models, where the package keeps them (`python/kinred_rs/models/`, the one place
/// the wheel, these tests and the benches read): the path of `name` there, for the core's tests.
#[cfg(test)]
pub(crate) fn shipped_model(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/kinred_rs/models").join(name)
}
