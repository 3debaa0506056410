//! Portable `ln`, `exp` and `cos` built only from IEEE-754 + − × ÷, so simulated data is
//! bit-identical on every platform.
//!
//! `f64::ln`, `exp` and `cos` call the platform's libm, whose last bit differs between glibc,
//! musl, macOS and MSVC (and between their versions). One differing bit in a normal deviate can
//! flip a quantisation step of the simulated position, so a seeded dataset would not be the same
//! file everywhere. Basic arithmetic is correctly rounded by IEEE-754 and Rust never fuses a
//! multiply-add on its own, so the series below give the same bits on every target. They are
//! accurate to a few ulp, which is all the simulator needs.

use std::f64::consts::{LN_2, SQRT_2};

/// 1/(2k + 1), k = 0..12: the atanh series' coefficients. Evaluated at compile time, where f64
/// division is the same IEEE operation as at run time; a table instead of twelve divisions per
/// call, since `ln` runs for every normal deviate.
const ATANH_COEFFS: [f64; 12] = [
    1.0,
    1.0 / 3.0,
    1.0 / 5.0,
    1.0 / 7.0,
    1.0 / 9.0,
    1.0 / 11.0,
    1.0 / 13.0,
    1.0 / 15.0,
    1.0 / 17.0,
    1.0 / 19.0,
    1.0 / 21.0,
    1.0 / 23.0,
];

/// Natural logarithm of a positive finite `x` (the caller guarantees the domain).
pub(crate) fn ln(x: f64) -> f64 {
    debug_assert!(x > 0.0 && x.is_finite());
    // Split x = m · 2^e with m in [√½, √2), so that z = (m − 1)/(m + 1) is small.
    let (mut x, mut e) = (x, 0i64);
    if x < f64::MIN_POSITIVE {
        // Subnormal: scale into the normal range first (2^54 is exact).
        x *= 18_014_398_509_481_984.0;
        e -= 54;
    }
    let bits = x.to_bits();
    e += ((bits >> 52) & 0x7ff) as i64 - 1023;
    let mut m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | (1023u64 << 52));
    if m >= SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    // ln m = 2 atanh z = 2 (z + z³/3 + z⁵/5 + …); |z| ≤ 0.1716, so z² ≤ 0.0295 and twelve terms
    // leave a truncation error below 1e-18.
    let z = (m - 1.0) / (m + 1.0);
    let z2 = z * z;
    let mut series = 0.0;
    for &c in ATANH_COEFFS.iter().rev() {
        series = series * z2 + c;
    }
    e as f64 * LN_2 + 2.0 * z * series
}

/// e^x for finite `x` with |x| < 700 (the caller guarantees the domain).
pub(crate) fn exp(x: f64) -> f64 {
    debug_assert!(x.is_finite() && x.abs() < 700.0);
    // e^x = 2^n · e^r with |r| ≤ ln2 / 2; the Taylor series of e^r then converges in 20 terms.
    let n = (x / LN_2).round();
    let r = x - n * LN_2;
    let mut sum = 1.0;
    let mut term = 1.0;
    for k in 1..24 {
        term *= r / k as f64;
        sum += term;
    }
    sum * f64::from_bits(((n as i64 + 1023) as u64) << 52)
}

/// cos θ for |θ| ≤ π (the caller guarantees the domain).
pub(crate) fn cos(theta: f64) -> f64 {
    debug_assert!(theta.abs() <= std::f64::consts::PI + 1e-12);
    // Taylor series; at |θ| = π the 28th term is below 1e-40, so the truncation is negligible.
    let t2 = theta * theta;
    let mut sum = 1.0;
    let mut term = 1.0;
    for k in 1..28 {
        term *= -t2 / ((2 * k - 1) * (2 * k)) as f64;
        sum += term;
    }
    sum
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-300)
    }

    #[test]
    fn ln_matches_std_within_a_few_ulp() {
        let xs = [
            1e-300,
            5e-324,
            2.0f64.powi(-53),
            1e-5,
            0.3,
            0.5,
            std::f64::consts::FRAC_1_SQRT_2,
            SQRT_2,
            0.7,
            1.0,
            1.5,
            2.0,
            10.0,
            1e300,
        ];
        for &x in &xs {
            let (a, b) = (ln(x), x.ln());
            assert!(close(a, b, 4.0 * f64::EPSILON) || (a - b).abs() < 1e-15, "ln({x}) = {a}, std {b}");
        }
        assert_eq!(ln(1.0), 0.0);
    }

    #[test]
    fn exp_and_cos_match_std_within_a_few_ulp() {
        for &x in &[-50.0, -3.3, -0.0628, -1e-6, 0.0, 0.5, 2.0, 40.0] {
            assert!(close(exp(x), f64::exp(x), 8.0 * f64::EPSILON), "exp({x})");
        }
        for &t in &[0.0, 1e-4, 0.05, 0.754, 1.5, 3.0, std::f64::consts::PI] {
            assert!((cos(t) - t.cos()).abs() <= 4.0 * f64::EPSILON, "cos({t})");
        }
    }
}
