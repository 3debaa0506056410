//! The 1 kHz tail (issue 18): a histogram of per-tick durations in µs, filled by the UDP ends
//! ([`super::udp`]) with each tick's lateness and work time, and read back as percentiles.
//!
//! A mean says little about a real-time loop; what a haptic user feels is the rare tick that
//! starts late, so the figures that matter are p99, p99.9 and the maximum over a run of millions
//! of ticks. Keeping every value would allocate as the run goes (a 10-minute run is 600 000
//! ticks per series); a histogram allocated before the loop costs one increment per tick and
//! nothing else.
//!
//! - **Bins.** Log-linear, as in HDR histograms: one bin per µs below [`EXACT_BELOW`] (128 µs,
//!   where work times and the sleep's usual overshoot live), then 64 bins per octave up to
//!   2^24 µs (16.8 s), so a bin is at most 1/64 (1.6 %) of its values wide; one overflow bin
//!   above, which reaches the exact largest value, kept beside the bins.
//! - **Percentiles.** Nearest rank: the q-quantile is the smallest value with at least
//!   ⌈q·n⌉ of the n values at or below it. From the bins it is the upper edge of the bin that
//!   holds that rank, capped at the exact maximum: never below the true value, and above it by
//!   less than one bin's width (exact below 128 µs).

/// Values below this (µs) each have their own bin.
pub const EXACT_BELOW: u64 = 128;
const SUB_BITS: u32 = 6; // 64 bins per octave
const SUB: u64 = 1 << SUB_BITS;
const FIRST_OCTAVE: u32 = 7; // 2^7 = EXACT_BELOW
const TOP_OCTAVE: u32 = 24; // bins end at 2^24 µs
const BINS: usize = EXACT_BELOW as usize + (TOP_OCTAVE - FIRST_OCTAVE) as usize * SUB as usize;

/// Counts of µs values in log-linear bins, with the exact count, sum and maximum.
#[derive(Debug, Clone, PartialEq)]
pub struct Histogram {
    counts: Vec<u64>, // BINS bins and the overflow bin
    count: u64,
    sum: u128,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    /// An empty histogram; its bins are allocated here, once.
    pub fn new() -> Self {
        Histogram { counts: vec![0; BINS + 1], count: 0, sum: 0, max: 0 }
    }

    fn bin_of(v: u64) -> usize {
        if v < EXACT_BELOW {
            return v as usize;
        }
        let octave = 63 - v.leading_zeros();
        if octave >= TOP_OCTAVE {
            return BINS;
        }
        let shift = octave - SUB_BITS;
        EXACT_BELOW as usize + (octave - FIRST_OCTAVE) as usize * SUB as usize + ((v >> shift) - SUB) as usize
    }

    /// The values bin `b` holds, inclusive (the overflow bin: from 2^24 µs to the maximum).
    fn bounds(&self, b: usize) -> (u64, u64) {
        if b < EXACT_BELOW as usize {
            return (b as u64, b as u64);
        }
        if b == BINS {
            return (1 << TOP_OCTAVE, self.max);
        }
        let i = (b - EXACT_BELOW as usize) as u64;
        let shift = FIRST_OCTAVE + (i / SUB) as u32 - SUB_BITS;
        let lo = (SUB + i % SUB) << shift;
        (lo, lo + (1 << shift) - 1)
    }

    /// One value, µs.
    #[inline]
    pub fn add(&mut self, v: u64) {
        self.counts[Self::bin_of(v)] += 1;
        self.count += 1;
        self.sum += v as u128;
        self.max = self.max.max(v);
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    /// The largest value, exact (0 when empty).
    pub fn max(&self) -> u64 {
        self.max
    }

    /// The mean, µs (NaN when empty).
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            return f64::NAN;
        }
        self.sum as f64 / self.count as f64
    }

    /// The nearest-rank `q`-quantile (`q` in [0, 1]), as the upper edge of its bin capped at the
    /// maximum (see the module doc); None when empty.
    pub fn quantile(&self, q: f64) -> Option<u64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).clamp(1, self.count);
        let mut seen = 0;
        for (b, &c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Some(self.bounds(b).1.min(self.max));
            }
        }
        unreachable!("the bins hold every counted value")
    }

    /// The non-empty bins as (lowest, highest value it holds, count), in order: what a plot needs.
    pub fn bins(&self) -> impl Iterator<Item = (u64, u64, u64)> + '_ {
        self.counts.iter().enumerate().filter(|(_, &c)| c > 0).map(|(b, &c)| {
            let (lo, hi) = self.bounds(b);
            (lo, hi, c)
        })
    }

    /// p50, p99, p99.9 and the maximum, µs (all 0 when empty).
    pub fn summary(&self) -> TailSummary {
        let q = |q| self.quantile(q).unwrap_or(0);
        TailSummary { count: self.count, mean: self.mean(), p50: q(0.5), p99: q(0.99), p999: q(0.999), max: self.max }
    }
}

/// A histogram's figures, µs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TailSummary {
    pub count: u64,
    pub mean: f64,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Nearest rank on the sorted values, written out: the ⌈q·n⌉-th smallest.
    fn sorted_quantile(sorted: &[u64], q: f64) -> u64 {
        let n = sorted.len();
        let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
        sorted[rank - 1]
    }

    /// A seeded xorshift, so each case is the same values every run.
    fn values(seed: u64, n: usize, f: impl Fn(u64) -> u64) -> Vec<u64> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                f(s)
            })
            .collect()
    }

    fn check(vals: &[u64]) {
        let mut h = Histogram::new();
        for &v in vals {
            h.add(v);
        }
        let mut sorted = vals.to_vec();
        sorted.sort_unstable();
        assert_eq!(h.count(), vals.len() as u64);
        assert_eq!(h.max(), *sorted.last().unwrap());
        let mean = vals.iter().map(|&v| v as f64).sum::<f64>() / vals.len() as f64;
        assert!((h.mean() - mean).abs() <= 1e-9 * mean.max(1.0));
        for q in [0.0, 0.001, 0.1, 0.5, 0.9, 0.99, 0.999, 0.9999, 1.0] {
            let exact = sorted_quantile(&sorted, q);
            let got = h.quantile(q).unwrap();
            // never below; above by less than a bin: exact below 128 µs, else < 1/64 of the value
            assert!(got >= exact, "q {q}: {got} < {exact}");
            if exact < EXACT_BELOW {
                assert_eq!(got, exact, "q {q}");
            } else if exact >= 1 << TOP_OCTAVE {
                assert!(got <= h.max(), "q {q}: the overflow bin reaches the maximum");
            } else {
                assert!(((got - exact) as f64) < exact as f64 / 64.0, "q {q}: {got} vs {exact}");
            }
        }
        assert_eq!(h.quantile(1.0), Some(h.max()));
        let total: u64 = h.bins().map(|(_, _, c)| c).sum();
        assert_eq!(total, h.count());
        for (lo, hi, c) in h.bins() {
            let inside = sorted.iter().filter(|&&v| lo <= v && v <= hi).count() as u64;
            assert_eq!(inside, c, "bin [{lo}, {hi}]");
        }
    }

    #[test]
    fn percentiles_match_a_sort_of_the_same_values() {
        // small values (all exact), a sleep-like spread, a heavy tail reaching the overflow bin
        check(&values(1, 10_000, |s| s % 100));
        check(&values(2, 50_000, |s| 40 + s % 80 + if s % 1000 == 0 { s % 20_000 } else { 0 }));
        check(&values(3, 20_000, |s| 1u64 << (s % 30)));
        check(&values(4, 7, |s| s % 5_000_000));
        check(&[0]);
        check(&[u64::MAX / 2, 3]);
    }

    #[test]
    fn bins_tile_the_range_without_gaps() {
        let h = Histogram::new();
        let mut next = 0;
        for b in 0..BINS {
            let (lo, hi) = h.bounds(b);
            assert_eq!(lo, next, "bin {b}");
            assert!(hi >= lo && (hi - lo + 1) as f64 <= (lo as f64 / 64.0).max(1.0), "bin {b}: [{lo}, {hi}]");
            assert_eq!((Histogram::bin_of(lo), Histogram::bin_of(hi)), (b, b));
            next = hi + 1;
        }
        assert_eq!(next, 1 << TOP_OCTAVE);
        assert_eq!(Histogram::bin_of(next), BINS);
    }

    #[test]
    fn empty_histogram() {
        let h = Histogram::new();
        assert_eq!(h.quantile(0.5), None);
        assert!(h.mean().is_nan());
        assert_eq!(h.bins().count(), 0);
        assert_eq!(h.summary().p99, 0);
    }
}
