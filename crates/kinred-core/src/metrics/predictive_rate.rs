//! Predictive rate, eq. 5.15–5.16: R = N_p / N, where a tick counts (N_p + 1) when what the
//! operator feels is within the force JND of the true force, ‖F̂_n − F_n‖ ≤ α_f ‖F_n‖ (Weber's
//! law; α_f = 0.1 in the thesis). With F_n = 0 only an exact 0 counts, unless an absolute
//! `floor` (0 in the thesis) widens the tolerance to max(α_f ‖F_n‖, floor).

use crate::{Error, Result};

/// The fraction of the `felt` samples (N × `dof`, row-major) within α_f of the `reference`
/// (the true force); an empty signal gives 0.
pub fn predictive_rate(felt: &[f64], reference: &[f64], dof: usize, alpha_f: f64, floor: f64) -> Result<f64> {
    if dof == 0 || felt.len() != reference.len() || !reference.len().is_multiple_of(dof) {
        return Err(Error::Shape(format!(
            "predictive rate: {} felt and {} reference values are not the same whole samples of {dof}",
            felt.len(),
            reference.len()
        )));
    }
    if !(alpha_f.is_finite() && alpha_f >= 0.0) {
        return Err(Error::config("alpha_f", format!("must be a finite number >= 0, got {alpha_f}")));
    }
    if !(floor.is_finite() && floor >= 0.0) {
        return Err(Error::config("floor", format!("must be a finite number >= 0, got {floor}")));
    }
    let n = reference.len() / dof;
    if n == 0 {
        return Ok(0.0);
    }
    let mut hits = 0usize;
    for (p, f) in felt.chunks_exact(dof).zip(reference.chunks_exact(dof)) {
        let err: f64 = p.iter().zip(f).map(|(a, b)| (a - b) * (a - b)).sum();
        let mag: f64 = f.iter().map(|v| v * v).sum();
        // NaN in what is felt never counts
        hits += (err <= (alpha_f * alpha_f * mag).max(floor * floor)) as usize;
    }
    Ok(hits as f64 / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_the_samples_within_the_jnd() {
        // binary-exact values: |0.25| ≤ 0.125 · 2 counts (≤), |0.75| > 0.5 does not, 0 against 0 counts
        let f = [2.0, 0.0, 4.0, 0.0, 0.0, 0.0];
        let p = [2.25, 0.0, 4.75, 0.0, 0.0, 0.0];
        assert_eq!(predictive_rate(&p, &f, 2, 0.125, 0.0).unwrap(), 2.0 / 3.0);
        assert_eq!(predictive_rate(&[], &[], 3, 0.1, 0.0).unwrap(), 0.0);
        assert!(predictive_rate(&p[..4], &f, 2, 0.1, 0.0).is_err());
        assert!(predictive_rate(&[f64::NAN, 0.0], &[1.0, 0.0], 2, 0.1, 0.0).unwrap() == 0.0);
        assert_eq!(predictive_rate(&[0.01, 0.0], &[0.0, 0.0], 2, 0.1, 0.0).unwrap(), 0.0);
        assert_eq!(predictive_rate(&[0.01, 0.0], &[0.0, 0.0], 2, 0.1, 0.02).unwrap(), 1.0);
    }
}
