//! Transmission rate, eq. 3.5 (R = N_transmitted / N), and bits, eq. 4.11 (N_b = 8·N_t).

/// Fraction of samples transmitted, in [0, 1]. An empty signal transmits nothing: 0.
pub fn transmission_rate(flags: &[bool]) -> f64 {
    if flags.is_empty() {
        return 0.0;
    }
    flags.iter().filter(|&&f| f).count() as f64 / flags.len() as f64
}

/// Bits on the wire by eq. 4.11: every transmitted value (one per DoF of a sent sample) costs
/// `bits_per_value` bits (8 in the thesis). Packet headers are not counted here.
pub fn bits(transmitted: u64, dof: usize, bits_per_value: u32) -> u64 {
    transmitted * dof as u64 * bits_per_value as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_and_bits() {
        assert_eq!(transmission_rate(&[true, false, false, true]), 0.5);
        assert_eq!(transmission_rate(&[]), 0.0);
        assert_eq!(bits(10, 3, 8), 240);
    }
}
