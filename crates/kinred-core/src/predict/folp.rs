//! First-order linear prediction, eq. 2.5–2.6: extrapolate the line through the last two
//! received samples, x̂(t) = x(t') + (x(t') − x(t'')) / (t' − t'') · (t − t').

/// Times are sample ticks, so `t_last > t_prev` always holds for two distinct packets.
#[inline]
pub fn folp(last: &[f64], t_last: u64, prev: &[f64], t_prev: u64, t: u64, out: &mut [f64]) {
    let span = (t_last - t_prev) as f64;
    let ahead = (t - t_last) as f64;
    let f = ahead / span;
    for ((o, &a), &b) in out.iter_mut().zip(last).zip(prev) {
        *o = a + (a - b) * f;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extrapolates_a_line() {
        let mut out = [0.0; 2];
        // points (t=2, [1, 10]) and (t=4, [2, 6]); at t=7: slope [0.5, -2] per tick
        folp(&[2.0, 6.0], 4, &[1.0, 10.0], 2, 7, &mut out);
        assert_eq!(out, [3.5, 0.0]);
    }
}
