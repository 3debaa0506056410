//! Perceptual misses of a transmit-flag codec: samples it did not send although they had left
//! the deadband of what the receiver showed, ‖x − x̂‖ > k‖x̂‖ (eq. 2.2 read at the receiver). A
//! PD codec has none by construction; a learned one (the LSTM, §2.3) may.

use crate::samples::check_samples;
use crate::{Error, Result};

/// The misses of one run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadbandMisses {
    /// Fraction of all samples that were skipped and outside the deadband.
    pub outside: f64,
    /// The largest ‖x − x̂‖ / ‖x̂‖ among the skipped samples (+∞ for an error on a shown zero;
    /// 0 when every sample was sent).
    pub worst_ratio: f64,
}

/// The misses of `flags` when the receiver showed `shown` for `samples` (row-major N × dof).
pub fn deadband_misses(samples: &[f64], shown: &[f64], dof: usize, flags: &[bool], k: f64) -> Result<DeadbandMisses> {
    let n = check_samples(samples, dof, "samples")?;
    if shown.len() != samples.len() || flags.len() != n {
        return Err(Error::Shape(format!("{n} samples, {} values shown, {} flags", shown.len(), flags.len())));
    }
    let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
    let (mut outside, mut worst) = (0usize, 0.0f64);
    for ((x, y), &sent) in samples.chunks_exact(dof).zip(shown.chunks_exact(dof)).zip(flags) {
        if sent {
            continue;
        }
        let err = norm(&mut x.iter().zip(y).map(|(a, b)| a - b));
        let reference = norm(&mut y.iter().copied());
        outside += (err > k * reference) as usize;
        let ratio = if reference > 0.0 {
            err / reference
        } else if err > 0.0 {
            f64::INFINITY
        } else {
            0.0
        };
        worst = worst.max(ratio);
    }
    Ok(DeadbandMisses { outside: if n == 0 { 0.0 } else { outside as f64 / n as f64 }, worst_ratio: worst })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_skipped_samples_outside_the_deadband() {
        let x = [1.0, 1.05, 1.5, 0.0, 3.0];
        let shown = [1.0, 1.0, 1.0, 0.0, 0.0];
        let flags = [true, false, false, false, false];
        let m = deadband_misses(&x, &shown, 1, &flags, 0.1).unwrap();
        assert_eq!(m.outside, 2.0 / 5.0); // 1.5 against 1.0, and 3.0 against a shown 0
        assert_eq!(m.worst_ratio, f64::INFINITY);
        let m = deadband_misses(&x[..3], &shown[..3], 1, &flags[..3], 0.1).unwrap();
        assert_eq!((m.outside, m.worst_ratio), (1.0 / 3.0, 0.5));
        assert_eq!(deadband_misses(&x, &x, 1, &[true; 5], 0.1).unwrap().worst_ratio, 0.0);
    }
}
