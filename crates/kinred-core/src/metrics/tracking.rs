//! How far what the receiver shows strays from the signal it stands for: the RMS and the largest
//! Euclidean distance per sample (the position tracking error of the closed loop, and of
//! position coded alone or recovered by eq. 2.7).

use crate::samples::check_samples;
use crate::{Error, Result};

/// RMS and largest ‖a_i − b_i‖ over the samples, in the signal's unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingError {
    pub rms: f64,
    pub max: f64,
}

/// The tracking error of `shown` against `reference` (row-major N × dof) over the samples from
/// `from` on; NaN for both when no sample is left.
pub fn tracking_error(reference: &[f64], shown: &[f64], dof: usize, from: usize) -> Result<TrackingError> {
    let n = check_samples(reference, dof, "reference")?;
    if shown.len() != reference.len() {
        return Err(Error::Shape(format!("{} values shown for {} in the reference", shown.len(), reference.len())));
    }
    let (mut sum, mut max) = (0.0f64, 0.0f64);
    for (a, b) in reference.chunks_exact(dof).zip(shown.chunks_exact(dof)).skip(from) {
        let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
        sum += d2;
        max = max.max(d2.sqrt());
    }
    if from >= n {
        return Ok(TrackingError { rms: f64::NAN, max: f64::NAN });
    }
    Ok(TrackingError { rms: (sum / (n - from) as f64).sqrt(), max })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_and_max() {
        let a = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0];
        let b = [0.0, 0.0, 1.0, 1.0, 2.0, 5.0];
        let e = tracking_error(&a, &b, 2, 0).unwrap();
        assert_eq!((e.rms, e.max), ((9.0f64 / 3.0).sqrt(), 3.0));
        let e = tracking_error(&a, &b, 2, 2).unwrap();
        assert_eq!((e.rms, e.max), (3.0, 3.0));
        assert!(tracking_error(&a, &b, 2, 3).unwrap().rms.is_nan());
        assert!(tracking_error(&a, &b[..4], 2, 0).is_err());
    }
}
