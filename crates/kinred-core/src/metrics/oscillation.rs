//! How much a force buzzes, for the passivity study (issue 15): the RMS of its content above a
//! cutoff (a second-order Butterworth high-pass, per axis, the norm of the filtered vector), and
//! the contact onsets of a measured force (a tick with force after a tick without: a bouncing
//! probe makes many per tap, a stable one one).
//!
//! The filter is the bilinear transform of H(s) = s² / (s² + √2·ω_c·s + ω_c²) with the cutoff
//! pre-warped (ω_c = 2·f_s·tan(π·f_c/f_s)), run forward from rest. A tapping operator's own
//! motion lives below about 10 Hz; a delayed stiff contact that has gone active rings well
//! above 15 Hz, so 15 Hz is the default cutoff of the study.

use crate::samples::check_samples;
use crate::{Error, Result};

/// The biquad's coefficients (b0, b1, b2, a1, a2) of a Butterworth high-pass.
fn highpass(cutoff_hz: f64, rate_hz: f64) -> [f64; 5] {
    let k = (std::f64::consts::PI * cutoff_hz / rate_hz).tan();
    let q = std::f64::consts::SQRT_2;
    let norm = 1.0 / (1.0 + q * k + k * k);
    [norm, -2.0 * norm, norm, 2.0 * (k * k - 1.0) * norm, (1.0 - q * k + k * k) * norm]
}

/// The RMS over the samples of ‖high-pass(x)‖ (row-major N × dof), in x's unit; 0 for no
/// sample.
pub fn highpass_rms(x: &[f64], dof: usize, cutoff_hz: f64, rate_hz: f64) -> Result<f64> {
    let n = check_samples(x, dof, "signal")?;
    if !(cutoff_hz.is_finite() && rate_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < rate_hz / 2.0) {
        return Err(Error::config("cutoff", format!("must be in (0, {} Hz), got {cutoff_hz}", rate_hz / 2.0)));
    }
    if n == 0 {
        return Ok(0.0);
    }
    let [b0, b1, b2, a1, a2] = highpass(cutoff_hz, rate_hz);
    let mut sum = 0.0;
    for a in 0..dof {
        let (mut x1, mut x2, mut y1, mut y2) = (x[a], x[a], 0.0, 0.0); // at rest on the first value
        for i in 0..n {
            let x0 = x[i * dof + a];
            let y0 = b0 * x0 + b1 * x1 + b2 * x2 - a1 * y1 - a2 * y2;
            (x2, x1, y2, y1) = (x1, x0, y1, y0);
            sum += y0 * y0;
        }
    }
    Ok((sum / n as f64).sqrt())
}

/// Ticks at which the normal (last) axis of a measured force becomes non-zero after a tick at
/// which it was zero (the simulator's force sensor reads exactly 0 in free air).
pub fn contact_onsets(force: &[f64], dof: usize) -> Result<usize> {
    check_samples(force, dof, "force")?;
    let mut touching = false;
    let mut onsets = 0;
    for f in force.chunks_exact(dof) {
        let now = f[dof - 1] != 0.0;
        onsets += (now && !touching) as usize;
        touching = now;
    }
    Ok(onsets)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_filter_passes_a_buzz_and_stops_a_slow_press() {
        let rate = 1000.0;
        let n = 4000;
        let sine = |hz: f64| -> Vec<f64> {
            (0..n).map(|i| (2.0 * std::f64::consts::PI * hz * i as f64 / rate).sin()).collect()
        };
        // a unit sine has RMS 1/√2; a Butterworth at its cutoff passes 1/√2 of the amplitude
        let fast = highpass_rms(&sine(100.0), 1, 15.0, rate).unwrap();
        let at = highpass_rms(&sine(15.0), 1, 15.0, rate).unwrap();
        let slow = highpass_rms(&sine(2.0), 1, 15.0, rate).unwrap();
        assert!((fast - 0.5f64.sqrt()).abs() < 0.01, "{fast}");
        assert!((at - 0.5).abs() < 0.02, "{at}");
        assert!(slow < 0.03, "{slow}"); // 40 dB/decade: (2/15)² ≈ 0.018 of the amplitude
                                        // a constant is nothing
        assert!(highpass_rms(&[2.0; 300], 3, 15.0, rate).unwrap() < 1e-12);
        assert!(highpass_rms(&[1.0; 3], 3, 600.0, rate).is_err());
    }

    #[test]
    fn onsets_count_touches() {
        let f = [0.0, 1.0, 2.0, 0.0, 0.0, 3.0, 0.0, 1.0];
        assert_eq!(contact_onsets(&f, 1).unwrap(), 3);
        assert_eq!(contact_onsets(&[0.0, 0.0, 1.0, 5.0, 5.0, 0.0], 3).unwrap(), 1);
    }
}
