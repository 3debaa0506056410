//! Portable `ln`, `exp`, `sin`, `cos`, `atan2` and `acos` built only from IEEE-754 + − × ÷ and
//! √, so simulated data is bit-identical on every platform.
//!
//! `f64::ln`, `exp`, `sin`, `cos`, `atan2` and `acos` call the platform's libm, whose last bit
//! differs between glibc, musl, macOS and MSVC (and between their versions). One differing bit
//! in a normal deviate or a joint angle can flip an encoder count of the simulated position, so
//! a seeded dataset would not be the same file everywhere. Basic arithmetic and √ are correctly
//! rounded by IEEE-754 and Rust never fuses a multiply-add on its own, so the series below give
//! the same bits on every target. They are accurate to a few ulp, which is all the simulator
//! needs.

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

/// (−1)^k / (2k + 1)!, k = 0..16: the sine series' coefficients, so that
/// sin θ = θ · Σ c_k θ^{2k}. At |θ| = π the first term left out, π³³/33!, is below 1e-20.
const SIN_COEFFS: [f64; 16] = taylor_coeffs(1);
/// (−1)^k / (2k)!, k = 0..17: the cosine series' coefficients, cos θ = Σ c_k θ^{2k}; at |θ| = π
/// the first term left out, π³⁴/34!, is below 1e-21.
const COS_COEFFS: [f64; 17] = taylor_coeffs(0);
/// (−1)^k / (2k + 1), k = 0..15: the arctangent series' coefficients, atan t = t · Σ c_k t^{2k}.
/// It is only summed for |t| ≤ tan(π/12) = 0.268, where t³¹/31 is below 1e-19 of t.
const ATAN_COEFFS: [f64; 15] = {
    let mut c = [0.0; 15];
    let mut k = 0;
    while k < 15 {
        let v = 1.0 / (2 * k + 1) as f64;
        c[k] = if k % 2 == 0 { v } else { -v };
        k += 1;
    }
    c
};
/// tan(π/12) = 2 − √3, where [`atan`] switches to the π/6 shift.
const TAN_PI_12: f64 = 0.267_949_192_431_122_7;
/// √3, the double nearest it.
const SQRT_3: f64 = 1.732_050_807_568_877_2;

/// (−1)^k / (2k + first)! for k < N, at compile time. The factorial is an exact integer up to
/// 34! < 2^128, so each coefficient is rounded twice (the factorial to f64, then the division).
const fn taylor_coeffs<const N: usize>(first: usize) -> [f64; N] {
    let mut c = [0.0; N];
    let mut k = 0;
    while k < N {
        let n = 2 * k + first;
        let mut fact: u128 = 1;
        let mut i = 2;
        while i <= n {
            fact *= i as u128;
            i += 1;
        }
        let v = 1.0 / fact as f64;
        c[k] = if k % 2 == 0 { v } else { -v };
        k += 1;
    }
    c
}

/// Σ c_k x^k by Horner's rule.
fn horner(coeffs: &[f64], x: f64) -> f64 {
    coeffs.iter().rev().fold(0.0, |acc, &c| acc * x + c)
}

/// sin θ for |θ| ≤ π (the caller guarantees the domain).
pub(crate) fn sin(theta: f64) -> f64 {
    debug_assert!(theta.abs() <= std::f64::consts::PI + 1e-12);
    theta * horner(&SIN_COEFFS, theta * theta)
}

/// cos θ for |θ| ≤ π (the caller guarantees the domain).
pub(crate) fn cos(theta: f64) -> f64 {
    debug_assert!(theta.abs() <= std::f64::consts::PI + 1e-12);
    horner(&COS_COEFFS, theta * theta)
}

/// atan x for finite `x`.
pub(crate) fn atan(x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_6};
    debug_assert!(x.is_finite());
    let a = x.abs();
    // Reduce to [0, 1] by atan a = π/2 − atan(1/a), then to [0, tan(π/12)] by
    // atan a = π/6 + atan((a√3 − 1)/(a + √3)) (the tangent subtraction formula), so that the
    // series converges fast.
    let (a, base, sign) = if a > 1.0 { (1.0 / a, FRAC_PI_2, -1.0) } else { (a, 0.0, 1.0) };
    let (t, shift) = if a > TAN_PI_12 { ((a * SQRT_3 - 1.0) / (a + SQRT_3), FRAC_PI_6) } else { (a, 0.0) };
    let r = base + sign * (shift + t * horner(&ATAN_COEFFS, t * t));
    if x < 0.0 {
        -r
    } else {
        r
    }
}

/// The angle of the point (x, y) in (−π, π], as `f64::atan2(y, x)`, for finite arguments;
/// atan2(0, 0) = 0.
pub(crate) fn atan2(y: f64, x: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    debug_assert!(x.is_finite() && y.is_finite());
    if x == 0.0 && y == 0.0 {
        return 0.0;
    }
    // The quotient of the smaller over the larger magnitude is in [−1, 1] and never overflows.
    if y.abs() <= x.abs() {
        let r = atan(y / x);
        if x > 0.0 {
            r
        } else if y >= 0.0 {
            r + PI
        } else {
            r - PI
        }
    } else if y > 0.0 {
        FRAC_PI_2 - atan(x / y)
    } else {
        -FRAC_PI_2 - atan(x / y)
    }
}

/// acos x for x in [−1, 1] (the caller guarantees the domain), as atan2(√(1 − x²), x) with
/// 1 − x² formed as (1 − x)(1 + x), which keeps its precision near |x| = 1.
pub(crate) fn acos(x: f64) -> f64 {
    debug_assert!((-1.0..=1.0).contains(&x));
    atan2(((1.0 - x) * (1.0 + x)).sqrt(), x)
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

    /// Evenly spaced points of [lo, hi], both ends included.
    fn grid(lo: f64, hi: f64, n: usize) -> impl Iterator<Item = f64> {
        (0..=n).map(move |i| lo + (hi - lo) * i as f64 / n as f64)
    }

    #[test]
    fn sin_and_cos_match_std() {
        use std::f64::consts::{FRAC_PI_2, PI};
        // Relative to the value away from its zeros (the kinematics stays within |θ| < 1)...
        for t in grid(-FRAC_PI_2, FRAC_PI_2, 20_000).chain([1e-300, 1e-9, -3e-5]) {
            assert!(close(sin(t), t.sin(), 1e-15), "sin({t}) = {}, std {}", sin(t), t.sin());
        }
        for t in grid(-1.2, 1.2, 20_000) {
            assert!(close(cos(t), t.cos(), 1e-15), "cos({t}) = {}, std {}", cos(t), t.cos());
        }
        // ...and absolutely over the whole domain.
        for t in grid(-PI, PI, 20_000) {
            assert!((sin(t) - t.sin()).abs() <= 4.0 * f64::EPSILON, "sin({t})");
            assert!((cos(t) - t.cos()).abs() <= 4.0 * f64::EPSILON, "cos({t})");
        }
        assert_eq!(sin(0.0), 0.0);
        assert_eq!(cos(0.0), 1.0);
    }

    #[test]
    fn atan_atan2_and_acos_match_std() {
        use std::f64::consts::{FRAC_PI_2, PI};
        for x in grid(-4.0, 4.0, 40_000).chain([1e-300, -1e-8, TAN_PI_12, 1.0, -1.0, 1e8, -1e300, 1e300]) {
            assert!(close(atan(x), x.atan(), 1e-15), "atan({x}) = {}, std {}", atan(x), x.atan());
        }
        // Every quadrant and octant boundary, and points on a circle.
        for a in grid(-PI, PI, 10_000) {
            for r in [1e-6, 0.133, 1.0, 250.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let (got, want) = (atan2(y, x), y.atan2(x));
                assert!(close(got, want, 1e-15) || (got - want).abs() < 1e-16, "atan2({y}, {x}) = {got}, std {want}");
            }
        }
        for (y, x) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0), (1.0, 1.0), (-1.0, -1.0), (2.0, -1.0)] {
            assert!(close(atan2(y, x), f64::atan2(y, x), 1e-15), "atan2({y}, {x})");
        }
        assert_eq!(atan2(0.0, 0.0), 0.0);
        assert_eq!(atan2(0.0, -1.0), PI);
        assert_eq!(atan2(1.0, 0.0), FRAC_PI_2);
        for x in grid(-1.0, 1.0, 20_000) {
            assert!(close(acos(x), x.acos(), 1e-15), "acos({x}) = {}, std {}", acos(x), x.acos());
        }
        assert_eq!(acos(1.0), 0.0);
        assert_eq!(acos(-1.0), PI);
    }
}
