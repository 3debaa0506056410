//! Euclidean norms and the deadband comparison, safe for values near the limits of f64.
//!
//! The fast path squares and sums directly. Only when a square overflows or underflows
//! (values beyond about 1e150 or below about 1e-150) does it rescale by the largest
//! magnitude, so a deadband decision on 1e200-sized samples is still exact in sign.

/// Squares below this are too close to underflow to trust; above `BIG` too close to overflow.
pub(crate) const TINY: f64 = 1e-280;
pub(crate) const BIG: f64 = 1e280;

#[inline]
fn sum_sq(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

#[inline]
fn sum_sq_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

#[inline]
fn trusted(s: f64) -> bool {
    s.is_finite() && s < BIG && s > TINY
}

fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0_f64, |m, v| m.max(v.abs()))
}

/// ‖x‖, without overflow for any finite `x` whose norm is representable.
#[inline]
pub fn norm(x: &[f64]) -> f64 {
    let s = sum_sq(x);
    if trusted(s) {
        return s.sqrt();
    }
    let m = max_abs(x);
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    m * x.iter().map(|v| (v / m) * (v / m)).sum::<f64>().sqrt()
}

/// ‖a − b‖; `inf` only when the true distance exceeds f64::MAX.
#[inline]
pub fn dist(a: &[f64], b: &[f64]) -> f64 {
    let s = sum_sq_diff(a, b);
    if trusted(s) {
        return s.sqrt();
    }
    let m = max_abs(a).max(max_abs(b));
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    let r: f64 = a.iter().zip(b).map(|(x, y)| (x / m - y / m) * (x / m - y / m)).sum();
    m * r.sqrt()
}

/// The deadband test `‖x − c‖ > radius(‖m‖)` decided without overflow, where
/// `radius(n) = max(k·n + guard, floor)` and `strict` selects `>` over `>=`.
///
/// `c` is the centre of the deadband (last sent sample or its prediction) and `m` the vector
/// whose magnitude scales it (the centre itself, or the current sample).
#[inline]
pub fn outside_deadband(x: &[f64], c: &[f64], m: &[f64], k: f64, guard: f64, floor: f64, strict: bool) -> bool {
    let d2 = sum_sq_diff(x, c);
    let n2 = sum_sq(m);
    // d2 == 0 with a trusted n2 means x == c exactly: a difference can only underflow when
    // the values themselves are tiny, and then n2 is tiny too.
    if trusted(n2) && (trusted(d2) || d2 == 0.0) {
        let d = d2.sqrt();
        let r = (k * n2.sqrt() + guard).max(floor);
        return if strict { d > r } else { d >= r };
    }
    // Slow path: rescale everything by the largest magnitude involved.
    let s = max_abs(x).max(max_abs(c)).max(max_abs(m));
    if s == 0.0 {
        let r = guard.max(floor);
        return if strict { 0.0 > r } else { 0.0 >= r };
    }
    let d: f64 = x.iter().zip(c).map(|(a, b)| (a / s - b / s) * (a / s - b / s)).sum::<f64>().sqrt();
    let n: f64 = m.iter().map(|v| (v / s) * (v / s)).sum::<f64>().sqrt();
    let r = (k * n + guard / s).max(floor / s);
    if strict {
        d > r
    } else {
        d >= r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn norm_matches_naive_in_range() {
        let x = [3.0, 4.0, 12.0];
        assert_eq!(norm(&x), 13.0);
        assert_eq!(dist(&x, &[0.0, 0.0, 0.0]), 13.0);
    }

    #[test]
    fn norm_near_limits() {
        let big = [1e200, 1e200, 1e200];
        let n = norm(&big);
        assert!((n / (1e200 * 3f64.sqrt()) - 1.0).abs() < 1e-15, "{n}");
        let tiny = [3e-200, 4e-200];
        assert!((norm(&tiny) / 5e-200 - 1.0).abs() < 1e-15);
        let m = [f64::MAX, 0.0];
        assert_eq!(norm(&m), f64::MAX);
        // the true distance exceeds f64::MAX: inf, not NaN
        assert!(dist(&[f64::MAX], &[-f64::MAX]).is_infinite());
    }

    #[test]
    fn deadband_decision_near_limits() {
        let c = [1e300, 1e300, 1e300];
        let inside = [1.05e300, 1e300, 1e300];
        let outside = [1.5e300, 1e300, 1e300];
        assert!(!outside_deadband(&inside, &c, &c, 0.1, 0.0, 0.0, true));
        assert!(outside_deadband(&outside, &c, &c, 0.1, 0.0, 0.0, true));
        let c = [1e-300, 0.0];
        assert!(outside_deadband(&[2e-300, 0.0], &c, &c, 0.1, 0.0, 0.0, true));
        assert!(!outside_deadband(&[1.01e-300, 0.0], &c, &c, 0.1, 0.0, 0.0, true));
        // exactly zero against zero: inside for strict, outside for >= without guard
        let z = [0.0, 0.0];
        assert!(!outside_deadband(&z, &z, &z, 0.1, 0.0, 0.0, true));
        assert!(outside_deadband(&z, &z, &z, 0.1, 0.0, 0.0, false));
        assert!(!outside_deadband(&z, &z, &z, 0.1, 1e-5, 0.0, false));
    }
}
