//! Quality and cost measures of a codec: HPW-PSNR (eq. 3.2–3.4), transmission rate (eq. 3.5)
//! and bits (eq. 4.11), predictive rate (eq. 5.15–5.16), the tracking error and the
//! perceptual misses of a transmit-flag codec; for the loop's passivity study, how much a force
//! oscillates.

pub mod deadband_misses;
pub mod hpw_psnr;
pub mod oscillation;
pub mod predictive_rate;
pub mod rate;
pub mod tracking;

pub use deadband_misses::{deadband_misses, DeadbandMisses};
pub use hpw_psnr::{hpw_psnr, hpw_psnr_mean, window_summary, HpwParams, WindowSummary};
pub use oscillation::{contact_onsets, highpass_rms};
pub use predictive_rate::predictive_rate;
pub use rate::{bits, transmission_rate};
pub use tracking::{tracking_error, TrackingError};
