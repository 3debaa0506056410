//! Neural-network inference for the learned codecs: the LSTM of the transmit-flag codec (§2.3,
//! eq. 2.11–2.16) and the loader of its weights file (`docs/weights.md`).
//!
//! Training happens in torch (`training/`); this module only runs the trained model. The loader
//! turns the exporter's JSON into a checked [`LstmModel`]; [`LstmNet`] holds the weights in the
//! layout the per-tick kernel wants and evaluates one time step without allocating.

pub mod lstm;
pub mod mlp;
pub mod weights;

pub use lstm::{LstmBatch, LstmNet, LstmState, Scratch, TorchLstmLayer, WindowPipeline};
pub use weights::{Golden, Labels, LstmMode, LstmModel, GOLDEN_KIND, LSTM_FORMAT_VERSION, LSTM_KIND};
