//! A seeded network channel emulator (issue 7; Linux netem is not available here): constant
//! delay, Gaussian jitter, Bernoulli or Gilbert–Elliott loss, reordering, duplication and a
//! bandwidth cap, applied to datagrams in simulated time. One seed, one result.
//!
//! A datagram sent at time t (µs) is, in this order:
//! 1. lost with the loss model's probability (Gilbert–Elliott: a two-state Markov chain
//!    stepped once per datagram, each state with its own loss probability);
//! 2. serialised onto the link: it starts when the link is free and occupies it for
//!    8·bytes / bandwidth (no cap: 0);
//! 3. delayed by `delay + jitter·N(0, 1)` (never below 0), plus `reorder_gap` with probability
//!    `reorder` (so later datagrams overtake it);
//! 4. duplicated with probability `duplicate` (the copy takes its own jitter).
//!
//! [`Channel::deliver`] hands out, in arrival order, every datagram due by a given time.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::sim::rng::Rng;
use crate::{Error, Result};

/// How datagrams are lost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Loss {
    None,
    /// Each datagram independently with probability p.
    Bernoulli(f64),
    /// The Gilbert–Elliott model: good → bad with `p_gb`, bad → good with `p_bg` per datagram;
    /// a datagram is lost with `loss_good` or `loss_bad` in the state it meets.
    GilbertElliott {
        p_gb: f64,
        p_bg: f64,
        loss_good: f64,
        loss_bad: f64,
    },
}

impl Loss {
    /// The long-run loss rate.
    pub fn mean_rate(&self) -> f64 {
        match *self {
            Loss::None => 0.0,
            Loss::Bernoulli(p) => p,
            Loss::GilbertElliott { p_gb, p_bg, loss_good, loss_bad } => {
                let bad = if p_gb + p_bg > 0.0 { p_gb / (p_gb + p_bg) } else { 0.0 };
                bad * loss_bad + (1.0 - bad) * loss_good
            }
        }
    }
}

/// The channel's settings (times in milliseconds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelConfig {
    pub delay_ms: f64,
    pub jitter_ms: f64,
    pub loss: Loss,
    pub reorder: f64,
    pub reorder_gap_ms: f64,
    pub duplicate: f64,
    /// Link rate in bits per second; None: no cap.
    pub bandwidth_bps: Option<f64>,
    pub seed: u64,
}

impl ChannelConfig {
    /// A transparent channel: every datagram arrives at once, in order, once.
    pub fn transparent() -> Self {
        ChannelConfig {
            delay_ms: 0.0,
            jitter_ms: 0.0,
            loss: Loss::None,
            reorder: 0.0,
            reorder_gap_ms: 2.0,
            duplicate: 0.0,
            bandwidth_bps: None,
            seed: 0,
        }
    }

    fn check(&self) -> Result<()> {
        let prob = |p: f64| (0.0..=1.0).contains(&p);
        let time = |t: f64| t.is_finite() && t >= 0.0;
        if !time(self.delay_ms) || !time(self.jitter_ms) || !time(self.reorder_gap_ms) {
            return Err(Error::config("delay", "delay, jitter and reorder gap must be finite and ≥ 0"));
        }
        if !prob(self.reorder) || !prob(self.duplicate) {
            return Err(Error::config("probability", "reorder and duplicate must be in [0, 1]"));
        }
        let ok = match self.loss {
            Loss::None => true,
            Loss::Bernoulli(p) => prob(p),
            Loss::GilbertElliott { p_gb, p_bg, loss_good, loss_bad } => {
                prob(p_gb) && prob(p_bg) && prob(loss_good) && prob(loss_bad)
            }
        };
        if !ok {
            return Err(Error::config("loss", "loss probabilities must be in [0, 1]"));
        }
        if let Some(b) = self.bandwidth_bps {
            if !(b.is_finite() && b > 0.0) {
                return Err(Error::config("bandwidth", "must be finite and > 0 bits per second"));
            }
        }
        Ok(())
    }
}

/// What the channel did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ChannelStats {
    pub sent: u64,
    pub lost: u64,
    pub duplicated: u64,
    pub delivered: u64,
}

/// The emulator; see the module's documentation.
#[derive(Debug)]
pub struct Channel {
    cfg: ChannelConfig,
    rng: Rng,
    bad: bool,
    link_free_us: f64,
    order: u64,
    queue: BinaryHeap<Reverse<(u64, u64, Vec<u8>)>>,
    stats: ChannelStats,
}

impl Channel {
    pub fn new(cfg: ChannelConfig) -> Result<Self> {
        cfg.check()?;
        Ok(Channel {
            rng: Rng::stream(cfg.seed, 0x6368_616e), // "chan"
            cfg,
            bad: false,
            link_free_us: 0.0,
            order: 0,
            queue: BinaryHeap::new(),
            stats: ChannelStats::default(),
        })
    }

    pub fn stats(&self) -> ChannelStats {
        self.stats
    }

    /// Datagrams in flight.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }

    /// Sends a datagram at time `now_us`.
    pub fn send(&mut self, now_us: u64, bytes: &[u8]) {
        self.stats.sent += 1;
        let lost = match self.cfg.loss {
            Loss::None => false,
            Loss::Bernoulli(p) => self.rng.chance(p),
            Loss::GilbertElliott { p_gb, p_bg, loss_good, loss_bad } => {
                self.bad = if self.bad { !self.rng.chance(p_bg) } else { self.rng.chance(p_gb) };
                self.rng.chance(if self.bad { loss_bad } else { loss_good })
            }
        };
        if lost {
            self.stats.lost += 1;
            return;
        }
        let start = self.link_free_us.max(now_us as f64);
        let on_link = self.cfg.bandwidth_bps.map_or(0.0, |b| 8.0 * bytes.len() as f64 / b * 1e6);
        self.link_free_us = start + on_link;
        let copies = if self.rng.chance(self.cfg.duplicate) { 2 } else { 1 };
        self.stats.duplicated += copies - 1;
        for _ in 0..copies {
            let mut delay = self.cfg.delay_ms + self.cfg.jitter_ms * self.rng.normal();
            if self.rng.chance(self.cfg.reorder) {
                delay += self.cfg.reorder_gap_ms;
            }
            let arrival = (self.link_free_us + 1e3 * delay.max(0.0)).round() as u64;
            self.order += 1;
            self.queue.push(Reverse((arrival, self.order, bytes.to_vec())));
        }
    }

    /// Appends to `out`, in arrival order, every datagram that has arrived by `now_us`.
    pub fn deliver(&mut self, now_us: u64, out: &mut Vec<Vec<u8>>) {
        while let Some(Reverse((t, _, _))) = self.queue.peek() {
            if *t > now_us {
                break;
            }
            let Reverse((_, _, bytes)) = self.queue.pop().expect("peeked");
            self.stats.delivered += 1;
            out.push(bytes);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(cfg: ChannelConfig, n: u64) -> (Channel, Vec<(u64, u64)>) {
        let mut ch = Channel::new(cfg).unwrap();
        let mut got = Vec::new();
        let mut out = Vec::new();
        for t in 0..n + 1000 {
            if t < n {
                ch.send(t * 1000, &t.to_le_bytes());
            }
            out.clear();
            ch.deliver(t * 1000, &mut out);
            got.extend(out.iter().map(|b| (t, u64::from_le_bytes(b[..8].try_into().unwrap()))));
        }
        (ch, got)
    }

    #[test]
    fn transparent_delivers_everything_at_once_in_order() {
        let (ch, got) = run(ChannelConfig::transparent(), 500);
        assert_eq!(got, (0..500).map(|t| (t, t)).collect::<Vec<_>>());
        assert_eq!(ch.stats(), ChannelStats { sent: 500, lost: 0, duplicated: 0, delivered: 500 });
    }

    #[test]
    fn constant_delay_shifts_every_arrival() {
        let (_, got) = run(ChannelConfig { delay_ms: 20.0, ..ChannelConfig::transparent() }, 300);
        assert!(got.iter().all(|&(t, s)| t == s + 20));
    }

    #[test]
    fn loss_rates_match_their_models() {
        let n = 200_000;
        let (ch, _) = run(ChannelConfig { loss: Loss::Bernoulli(0.2), ..ChannelConfig::transparent() }, n);
        let rate = ch.stats().lost as f64 / n as f64;
        assert!((rate - 0.2).abs() < 0.005, "{rate}");
        let ge = Loss::GilbertElliott { p_gb: 0.01, p_bg: 0.1, loss_good: 0.01, loss_bad: 0.5 };
        let (ch, got) = run(ChannelConfig { loss: ge, ..ChannelConfig::transparent() }, n);
        let rate = ch.stats().lost as f64 / n as f64;
        assert!((rate - ge.mean_rate()).abs() < 0.01, "{rate} vs {}", ge.mean_rate());
        // bursts: losses cluster more than independent ones would
        let kept: std::collections::HashSet<u64> = got.iter().map(|g| g.1).collect();
        let both = (1..n).filter(|i| !kept.contains(i) && !kept.contains(&(i - 1))).count() as f64 / n as f64;
        assert!(both > 2.0 * rate * rate, "{both}");
    }

    #[test]
    fn jitter_reorders_duplicates_copy_bandwidth_serialises_and_seeds_repeat() {
        let cfg =
            ChannelConfig { delay_ms: 10.0, jitter_ms: 3.0, duplicate: 0.1, seed: 7, ..ChannelConfig::transparent() };
        let (ch, got) = run(cfg, 5000);
        let inversions = got.windows(2).filter(|w| w[1].1 < w[0].1).count();
        assert!(inversions > 100, "{inversions}");
        assert_eq!(ch.stats().delivered, 5000 + ch.stats().duplicated);
        assert!((ch.stats().duplicated as f64 / 5000.0 - 0.1).abs() < 0.02);
        let (_, again) = run(cfg, 5000);
        assert_eq!(got, again);
        let (_, other) = run(ChannelConfig { seed: 8, ..cfg }, 5000);
        assert_ne!(got, other);
        // 8 bytes at 32 kbit/s take 2 ms: one datagram per ms queues up, arriving every 2 ms
        let (_, got) = run(ChannelConfig { bandwidth_bps: Some(32_000.0), ..ChannelConfig::transparent() }, 100);
        assert!(got.windows(2).all(|w| w[1].0 - w[0].0 == 2 || w[1].0 - w[0].0 == 1 && w[1].1 == w[0].1 + 1));
        assert_eq!(got.last().unwrap().0, 200);
        assert!(Channel::new(ChannelConfig { loss: Loss::Bernoulli(1.5), ..ChannelConfig::transparent() }).is_err());
        assert!(Channel::new(ChannelConfig { delay_ms: -1.0, ..ChannelConfig::transparent() }).is_err());
        assert!(Channel::new(ChannelConfig { bandwidth_bps: Some(0.0), ..ChannelConfig::transparent() }).is_err());
    }
}
