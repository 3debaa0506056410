//! Binding of the channel emulator (core `channel`): a channel as Python describes it, and its
//! counters.

use kinred_core::channel::{ChannelConfig, ChannelStats, Loss};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::dicts::py_dict;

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
    pub(crate) fn build(&self) -> ChannelConfig {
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

pub(crate) fn channel_dict<'py>(py: Python<'py>, s: &ChannelStats) -> PyResult<Bound<'py, PyDict>> {
    let d = py_dict!(py, {
        "sent" => s.sent,
        "lost" => s.lost,
        "duplicated" => s.duplicated,
        "delivered" => s.delivered,
    });
    Ok(d)
}
