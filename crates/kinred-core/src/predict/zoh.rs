//! Zero-order hold, eq. 2.3–2.4: between packets the receiver holds the last received sample.

/// x̂(t) = x(t'): copy the last received sample.
#[inline]
pub fn zoh(last: &[f64], out: &mut [f64]) {
    out.copy_from_slice(last);
}
