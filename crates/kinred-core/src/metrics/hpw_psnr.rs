//! Haptic perceptually weighted PSNR, eq. 3.2–3.4.
//!
//! Over a window of N samples of the reference x and the reconstruction y:
//! MSE = (1/N) Σ ‖x_i − y_i‖² (eq. 3.2); the peak P = ‖x_a − x_b‖ where a and b are the
//! reference samples of largest and smallest norm; the weight (eq. 3.3)
//! w_i = 1 if ‖x_i − y_i‖ ≤ t‖x_i‖, else c·(‖x_i − y_i‖ − t‖x_i‖) + 1; and the per-sample value
//! (eq. 3.4) 10·log10(P² / (MSE·w_i)). The first argument is always the reference.
//!
//! Edge cases, never NaN: MSE = 0 (a perfect reconstruction) gives +∞; a constant reference
//! (P = 0) with any error gives −∞. Values near the f64 limits are rescaled by a power of two
//! before squaring, which leaves P²/MSE unchanged.

use crate::samples::check_samples;
use crate::{Error, Result};

/// Parameters of eq. 3.3: the JND fraction `t` (α in the thesis, 0.1) and the penalty `c` (k).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HpwParams {
    pub t: f64,
    pub c: f64,
    /// Samples per window; `None` = the whole signal is one window (as the thesis's N = 500
    /// windows are whole excerpts).
    pub window: Option<usize>,
}

impl Default for HpwParams {
    fn default() -> Self {
        HpwParams { t: 0.1, c: 1.0, window: None }
    }
}

impl HpwParams {
    pub fn validate(&self) -> Result<()> {
        if !(self.t.is_finite() && self.t >= 0.0) {
            return Err(Error::config("t", format!("must be finite and >= 0, got {}", self.t)));
        }
        if !(self.c.is_finite() && self.c >= 0.0) {
            return Err(Error::config("c", format!("must be finite and >= 0, got {}", self.c)));
        }
        if self.window == Some(0) {
            return Err(Error::config("window", "must be >= 1"));
        }
        Ok(())
    }
}

/// Scale factor (a power of two, so exact) that brings the largest magnitude near 1 when it is
/// far from 1; otherwise 1.
fn scale_for(max_abs: f64) -> f64 {
    if max_abs == 0.0 || (1e-150..=1e150).contains(&max_abs) {
        1.0
    } else {
        2f64.powi(max_abs.log2().floor() as i32)
    }
}

/// ‖x · inv‖ and ‖(x − y) · inv‖. `inv` = 1/s is exact because s is a power of two, so
/// multiplying gives the same bits as dividing by s.
#[inline(always)]
fn norms(x: &[f64], y: &[f64], inv: f64) -> (f64, f64) {
    let (mut nx, mut e) = (0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        let (u, v) = (a * inv, b * inv);
        nx += u * u;
        e += (u - v) * (u - v);
    }
    (nx.sqrt(), e.sqrt())
}

fn window_into(x: &[f64], y: &[f64], dof: usize, p: &HpwParams, out: &mut Vec<f64>) {
    let max_abs = x.iter().chain(y).fold(0.0_f64, |m, v| m.max(v.abs()));
    let s = scale_for(max_abs);
    let inv = 1.0 / s;
    // One pass for the per-sample error and reference norm; the second pass only weighs.
    let start = out.len();
    let mut err = Vec::with_capacity(x.len() / dof);
    let (mut imax, mut imin) = (0, 0);
    let (mut nmax, mut nmin) = (f64::NEG_INFINITY, f64::INFINITY);
    let mut sse = 0.0;
    for (i, (xi, yi)) in x.chunks_exact(dof).zip(y.chunks_exact(dof)).enumerate() {
        let (nx, e) = norms(xi, yi, inv);
        if nx > nmax {
            nmax = nx;
            imax = i;
        }
        if nx < nmin {
            nmin = nx;
            imin = i;
        }
        sse += e * e;
        err.push(e);
        out.push(nx);
    }
    let n = err.len();
    let mse = sse / n as f64;
    let (xa, xb) = (&x[imax * dof..(imax + 1) * dof], &x[imin * dof..(imin + 1) * dof]);
    let peak = norms(xa, xb, inv).1;
    // 10·log10(P²/MSE) in the scaled domain; s cancels.
    let base = if mse == 0.0 {
        f64::INFINITY
    } else if peak == 0.0 {
        f64::NEG_INFINITY
    } else {
        20.0 * peak.log10() - 10.0 * mse.log10()
    };
    for (slot, e) in out[start..].iter_mut().zip(err) {
        if !base.is_finite() {
            *slot = base;
            continue;
        }
        let slack = p.t * *slot;
        let log_w = if e <= slack {
            0.0
        } else {
            // w = c·s·(e − slack) + 1, evaluated in logs when it would overflow
            let excess = p.c * s * (e - slack);
            if excess.is_finite() {
                (excess + 1.0).log10()
            } else {
                p.c.log10() + s.log10() + (e - slack).log10()
            }
        };
        *slot = base - 10.0 * log_w;
    }
}

/// Per-sample HPW-PSNR series in dB (one value per row). `reference` and `reconstruction` are
/// row-major N × dof, finite, N ≥ 1.
pub fn hpw_psnr(reference: &[f64], reconstruction: &[f64], dof: usize, p: &HpwParams) -> Result<Vec<f64>> {
    p.validate()?;
    let n = check_samples(reference, dof, "reference")?;
    let m = check_samples(reconstruction, dof, "reconstruction")?;
    if n != m {
        return Err(Error::Shape(format!("reference has {n} samples, reconstruction {m}")));
    }
    if n == 0 {
        return Err(Error::Shape("HPW-PSNR of an empty signal".into()));
    }
    let w = p.window.unwrap_or(n) * dof;
    let mut out = Vec::with_capacity(n);
    for (xw, yw) in reference.chunks(w).zip(reconstruction.chunks(w)) {
        window_into(xw, yw, dof, p, &mut out);
    }
    Ok(out)
}

/// The mean of a per-sample series in dB: −∞ if any window had a constant reference with an
/// error (the worst dominates); +∞ if a perfect window is present and none is −∞; otherwise
/// the arithmetic mean. Never NaN.
pub fn hpw_psnr_mean(series: &[f64]) -> f64 {
    if series.is_empty() {
        return f64::NEG_INFINITY;
    }
    if series.contains(&f64::NEG_INFINITY) {
        return f64::NEG_INFINITY;
    }
    series.iter().sum::<f64>() / series.len() as f64
}

/// How a signal scores over consecutive windows of `window` samples (the thesis's §3.3.1
/// figures are over N = 500 or 1000): each window's mean of the per-sample series, and a
/// summary over the windows. The last window holds the remainder when `window` does not divide
/// the length.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowSummary {
    pub window: usize,
    /// Mean dB of each window (±∞ windows included), in time order.
    pub means: Vec<f64>,
    /// Median of `means` (±∞ sort to the ends; with an even count, the mean of the middle two,
    /// or the infinite one if one of them is infinite and the other not of opposite sign).
    pub median: f64,
    /// Mean over the windows with a finite value; −∞ when there is none.
    pub mean_finite: f64,
    /// Windows reconstructed exactly (+∞) and windows with a constant reference and an error (−∞).
    pub perfect: usize,
    pub flat: usize,
}

/// The per-window means of a series from [`hpw_psnr`] computed with `window`, and their
/// summary. Within a window the series is either all finite or all one infinity, so a
/// window's mean is never NaN.
pub fn window_summary(series: &[f64], window: usize) -> Result<WindowSummary> {
    if window == 0 {
        return Err(Error::config("window", "must be >= 1"));
    }
    if series.is_empty() {
        return Err(Error::Shape("HPW-PSNR of an empty signal".into()));
    }
    if let Some(index) = series.iter().position(|v| v.is_nan()) {
        return Err(Error::NonFinite { what: "series", index });
    }
    let means: Vec<f64> = series.chunks(window).map(hpw_psnr_mean).collect();
    let mut sorted = means.clone();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let n = sorted.len();
    let median = if n % 2 == 1 {
        sorted[n / 2]
    } else {
        let (a, b) = (sorted[n / 2 - 1], sorted[n / 2]);
        if a == f64::NEG_INFINITY && b == f64::INFINITY {
            // an even split between the two degenerate kinds: no middle value; the worse one
            f64::NEG_INFINITY
        } else {
            0.5 * a + 0.5 * b
        }
    };
    let finite: Vec<f64> = means.iter().copied().filter(|v| v.is_finite()).collect();
    let mean_finite =
        if finite.is_empty() { f64::NEG_INFINITY } else { finite.iter().sum::<f64>() / finite.len() as f64 };
    let perfect = means.iter().filter(|v| **v == f64::INFINITY).count();
    let flat = means.iter().filter(|v| **v == f64::NEG_INFINITY).count();
    Ok(WindowSummary { window, means, median, mean_finite, perfect, flat })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[[f64; 2]], y: &[[f64; 2]], t: f64, c: f64) -> Vec<f64> {
        let nrm = |a: [f64; 2]| (a[0] * a[0] + a[1] * a[1]).sqrt();
        let sub = |a: [f64; 2], b: [f64; 2]| [a[0] - b[0], a[1] - b[1]];
        let n = x.len() as f64;
        let mse: f64 = x.iter().zip(y).map(|(a, b)| nrm(sub(*a, *b)).powi(2)).sum::<f64>() / n;
        let a = (0..x.len()).max_by(|&i, &j| nrm(x[i]).partial_cmp(&nrm(x[j])).unwrap()).unwrap();
        let b = (0..x.len()).min_by(|&i, &j| nrm(x[i]).partial_cmp(&nrm(x[j])).unwrap()).unwrap();
        let p = nrm(sub(x[a], x[b]));
        x.iter()
            .zip(y)
            .map(|(xi, yi)| {
                let e = nrm(sub(*xi, *yi));
                let w = if e <= t * nrm(*xi) { 1.0 } else { c * (e - t * nrm(*xi)) + 1.0 };
                10.0 * (p * p / (mse * w)).log10()
            })
            .collect()
    }

    #[test]
    fn matches_the_equations() {
        let x: Vec<[f64; 2]> = (0..50).map(|i| [(i as f64 * 0.2).sin(), (i as f64 * 0.1).cos() * 3.0]).collect();
        let y: Vec<[f64; 2]> = x.iter().enumerate().map(|(i, v)| [v[0] + 0.05 * (i % 5) as f64, v[1] * 0.9]).collect();
        let xs: Vec<f64> = x.iter().flatten().copied().collect();
        let ys: Vec<f64> = y.iter().flatten().copied().collect();
        let got = hpw_psnr(&xs, &ys, 2, &HpwParams { t: 0.1, c: 0.7, window: None }).unwrap();
        let want = naive(&x, &y, 0.1, 0.7);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-9, "{g} {w}");
        }
    }

    #[test]
    fn perfect_and_constant() {
        let x = [1.0, 2.0, 3.0];
        let s = hpw_psnr(&x, &x, 1, &HpwParams::default()).unwrap();
        assert!(s.iter().all(|v| *v == f64::INFINITY));
        assert_eq!(hpw_psnr_mean(&s), f64::INFINITY);
        let c = [2.0, 2.0, 2.0];
        let s = hpw_psnr(&c, &[2.0, 2.1, 2.0], 1, &HpwParams::default()).unwrap();
        assert!(s.iter().all(|v| *v == f64::NEG_INFINITY));
        let z = [0.0; 6];
        let s = hpw_psnr(&z, &z, 3, &HpwParams::default()).unwrap();
        assert!(s.iter().all(|v| *v == f64::INFINITY));
    }

    #[test]
    fn scale_invariant_near_limits() {
        let x = [1.0, 2.0, 3.0, -1.0];
        let y = [1.1, 1.9, 3.0, -1.2];
        let p = HpwParams { t: 0.1, c: 0.0, window: None }; // c = 0: weights are 1, PSNR scale-free
        let a = hpw_psnr(&x, &y, 1, &p).unwrap();
        let big: Vec<f64> = x.iter().map(|v| v * 1e300).collect();
        let bigy: Vec<f64> = y.iter().map(|v| v * 1e300).collect();
        let b = hpw_psnr(&big, &bigy, 1, &p).unwrap();
        for (u, v) in a.iter().zip(&b) {
            assert!((u - v).abs() < 1e-9);
        }
        let p1 = HpwParams::default();
        let c = hpw_psnr(&big, &bigy, 1, &p1).unwrap();
        assert!(c.iter().all(|v| !v.is_nan()));
    }

    #[test]
    fn window_summary_by_hand() {
        // four windows of two: means 10, +inf, 30, -inf
        let s = [9.0, 11.0, f64::INFINITY, f64::INFINITY, 30.0, 30.0, f64::NEG_INFINITY, f64::NEG_INFINITY];
        let w = window_summary(&s, 2).unwrap();
        assert_eq!(w.means, vec![10.0, f64::INFINITY, 30.0, f64::NEG_INFINITY]);
        assert_eq!(w.median, 20.0); // sorted: -inf, 10, 30, +inf
        assert_eq!(w.mean_finite, 20.0);
        assert_eq!((w.perfect, w.flat), (1, 1));
        // a remainder window, an odd count, a majority of perfect windows
        let s = [1.0, 3.0, f64::INFINITY, f64::INFINITY, f64::INFINITY];
        let w = window_summary(&s, 2).unwrap();
        assert_eq!(w.means, vec![2.0, f64::INFINITY, f64::INFINITY]);
        assert_eq!(w.median, f64::INFINITY);
        assert_eq!(w.mean_finite, 2.0);
        let w = window_summary(&[f64::NEG_INFINITY, f64::INFINITY], 1).unwrap();
        assert_eq!(w.median, f64::NEG_INFINITY);
        assert_eq!(w.mean_finite, f64::NEG_INFINITY);
        assert!(window_summary(&s, 0).is_err());
        assert!(window_summary(&[], 5).is_err());
        assert!(window_summary(&[f64::NAN], 5).is_err());
    }

    #[test]
    fn windows_are_independent() {
        let x: Vec<f64> = (0..20).map(|i| (i as f64).sin() + 2.0).collect();
        let y: Vec<f64> = x.iter().map(|v| v * 1.05).collect();
        let p = HpwParams { window: Some(10), ..HpwParams::default() };
        let s = hpw_psnr(&x, &y, 1, &p).unwrap();
        let first = hpw_psnr(&x[..10], &y[..10], 1, &HpwParams::default()).unwrap();
        assert_eq!(&s[..10], &first[..]);
    }
}
