//! Input samples: the DoF limit and the checks every codec runs once on what it is given
//! (shape, finite values), so that the per-sample paths can trust their input.

use crate::{Error, Result};

/// The largest number of degrees of freedom a codec accepts.
pub const MAX_DOF: usize = 7;

/// Checks that a codec's `dof` is 1..=[`MAX_DOF`].
pub(crate) fn check_dof(dof: usize) -> Result<()> {
    if dof == 0 || dof > MAX_DOF {
        return Err(Error::config("dof", format!("must be 1..={MAX_DOF}, got {dof}")));
    }
    Ok(())
}

/// Checks that `sample` has `dof` finite components; `index` names it in the error.
#[inline]
pub(crate) fn check_sample(sample: &[f64], dof: usize, index: usize) -> Result<()> {
    if sample.len() != dof {
        return Err(Error::Shape(format!("sample has {} values, codec has {dof} DoF", sample.len())));
    }
    if sample.iter().any(|v| !v.is_finite()) {
        return Err(Error::NonFinite { what: "sample", index });
    }
    Ok(())
}

/// Checks a row-major N × dof array of finite values; returns N.
pub(crate) fn check_samples(samples: &[f64], dof: usize, what: &'static str) -> Result<usize> {
    if dof == 0 || !samples.len().is_multiple_of(dof) {
        return Err(Error::Shape(format!("{what}: {} values do not form rows of {dof}", samples.len())));
    }
    if !all_finite(samples) {
        let i = samples.iter().position(|v| !v.is_finite()).unwrap_or(0);
        return Err(Error::NonFinite { what, index: i / dof });
    }
    Ok(samples.len() / dof)
}

/// True when no value is NaN or ±inf. `v * 0.0` is 0 for finite v and NaN otherwise; eight
/// independent lanes let the compiler vectorise the scan (a per-value branch does not).
#[inline]
fn all_finite(values: &[f64]) -> bool {
    let mut lanes = [0.0f64; 8];
    let chunks = values.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (l, v) in lanes.iter_mut().zip(c) {
            *l += v * 0.0;
        }
    }
    let tail: f64 = rest.iter().map(|v| v * 0.0).sum();
    (lanes.iter().sum::<f64>() + tail) == 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn all_finite_finds_every_position() {
        let mut v = vec![1.0; 37];
        assert!(all_finite(&v));
        for i in 0..37 {
            for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                v[i] = bad;
                assert!(!all_finite(&v));
                v[i] = 1.0;
            }
        }
        assert!(all_finite(&[f64::MAX, -f64::MAX, 0.0]));
    }

    #[test]
    fn checks_name_the_problem() {
        assert!(check_dof(MAX_DOF).is_ok());
        for dof in [0, MAX_DOF + 1] {
            assert!(matches!(check_dof(dof), Err(Error::Config { field: "dof", .. })));
        }
        assert_eq!(check_samples(&[1.0; 6], 3, "x").unwrap(), 2);
        assert!(matches!(check_samples(&[1.0; 5], 3, "x"), Err(Error::Shape(m)) if m.starts_with("x: 5 values")));
        let bad = [1.0, 2.0, 3.0, 4.0, f64::NAN, 6.0];
        assert!(matches!(check_samples(&bad, 3, "x"), Err(Error::NonFinite { what: "x", index: 1 })));
        assert!(matches!(check_sample(&[1.0], 2, 0), Err(Error::Shape(_))));
        assert!(matches!(check_sample(&[f64::INFINITY], 1, 4), Err(Error::NonFinite { index: 4, .. })));
    }
}
