//! The closed bilateral loop in simulated time: the OP and TOP of [`super::sides`] exchange
//! packets through two seeded channel emulators ([`crate::channel`]), one per direction. One
//! configuration and one seed give one result; the run is as fast as the CPU allows.
//!
//! Order within tick i (t = i·Ts): the OP takes the force packets that have arrived, displays
//! the decoded force, moves the master and sends its position packet; the TOP takes the
//! position packets that have arrived, recovers the command (eq. 2.7), moves the probe, measures
//! the force and sends it. So over a transparent channel the TOP acts on the command of the same
//! tick and the operator feels the force one tick later, exactly as [`run_uncoded`], the loop
//! with no codec, no packets and no channel.

use crate::channel::{Channel, ChannelConfig, ChannelStats};
use crate::metrics::hpw_psnr::{hpw_psnr, hpw_psnr_mean, HpwParams};
use crate::metrics::{contact_onsets, highpass_rms, tracking_error};
use crate::packet::ReceiverStats;
use crate::samples::check_samples;
use crate::sim::MaterialParams;
use crate::{Error, Result};

use super::sides::{Hand, Master, OperatorSide, Plant, Slave, TeleoperatorSide};
use super::stream::{StreamCodec, DOF};
use super::tdpa::Passivity;

/// Everything a closed-loop run needs besides the operator's track.
#[derive(Debug, Clone)]
pub struct LoopConfig {
    /// OP→TOP: position and velocity, the codec deciding on velocity.
    pub position_codec: StreamCodec,
    /// TOP→OP: force.
    pub force_codec: StreamCodec,
    pub forward: ChannelConfig,
    pub backward: ChannelConfig,
    pub hand: Hand,
    pub slave: Slave,
    pub material: MaterialParams,
    /// See [`super::stream::PositionSender::new`]; `f64::INFINITY` is the thesis's scheme.
    pub drift_m: f64,
    /// Both streams send at least every that many ticks (a refresh, for lossy links); None
    /// (the thesis): only when the codec says.
    pub refresh_ticks: Option<u32>,
    /// Loop rate, Hz (the thesis's 1 kHz).
    pub rate_hz: f64,
    /// The time-domain passivity approach on both sides ([`super::tdpa`]), or none.
    pub passivity: Passivity,
}

impl LoopConfig {
    /// Both streams uncoded, transparent channels, the hand a position source, 1 kHz.
    pub fn new(material: MaterialParams) -> Self {
        LoopConfig {
            position_codec: StreamCodec::Raw,
            force_codec: StreamCodec::Raw,
            forward: ChannelConfig::transparent(),
            backward: ChannelConfig::transparent(),
            hand: Hand::Track,
            slave: Slave::default(),
            material,
            drift_m: f64::INFINITY,
            refresh_ticks: None,
            rate_hz: 1000.0,
            passivity: Passivity::Off,
        }
    }

    fn ts(&self) -> Result<f64> {
        if !(self.rate_hz.is_finite() && (100.0..=100_000.0).contains(&self.rate_hz)) {
            return Err(Error::config("rate_hz", format!("must be in [100, 100000] Hz, got {}", self.rate_hz)));
        }
        Ok(1.0 / self.rate_hz)
    }
}

/// Per tick (row-major N × 3) and in total, what the loop did.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopRun {
    /// The master's measured position, m.
    pub master: Vec<f64>,
    /// The command the TOP's controller tracked (after eq. 2.7), m.
    pub command: Vec<f64>,
    /// The TOP probe's position, m.
    pub probe: Vec<f64>,
    /// Force the TOP measured, N.
    pub force: Vec<f64>,
    /// Force displayed to the operator, N.
    pub felt: Vec<f64>,
    /// A position packet left the OP at this tick.
    pub position_flags: Vec<bool>,
    /// A force packet left the TOP at this tick.
    pub force_flags: Vec<bool>,
    /// Timestamp (µs) of the force packet the OP decoded at this tick.
    pub force_decoded: Vec<Option<u64>>,
    /// The passivity observers' books per tick (empty for [`run_uncoded`]).
    pub energy: EnergyLog,
    pub stats: LoopStats,
}

/// Per tick, what the two passivity observers booked and what their controllers did (J, N,
/// m; [`super::tdpa`]). The observers run with or without TDPA; only with it do the
/// controllers act.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EnergyLog {
    /// The force decoder's output at the OP before its controller (N × 3), N.
    pub decoded_force: Vec<f64>,
    /// The OP's books: input, output, the controller's share, the TOP's input as last received.
    pub op_input: Vec<f64>,
    pub op_output: Vec<f64>,
    pub op_dissipated: Vec<f64>,
    pub op_peer: Vec<f64>,
    /// The input energy the OP kept to cover its own deficit (not reported to the TOP).
    pub op_kept: Vec<f64>,
    /// The TOP's books, likewise.
    pub top_input: Vec<f64>,
    pub top_output: Vec<f64>,
    pub top_dissipated: Vec<f64>,
    pub top_peer: Vec<f64>,
    /// The OP's damping, N·s/m, and the TOP's admittance gain, m/N (0 when not acting).
    pub alpha: Vec<f64>,
    pub gain: Vec<f64>,
    /// The TOP reference's offset from the command (the drift, N × 3), m.
    pub drift: Vec<f64>,
}

impl EnergyLog {
    fn with_capacity(n: usize) -> Self {
        let v = || Vec::with_capacity(n);
        EnergyLog {
            decoded_force: Vec::with_capacity(3 * n),
            op_input: v(),
            op_output: v(),
            op_dissipated: v(),
            op_peer: v(),
            op_kept: v(),
            top_input: v(),
            top_output: v(),
            top_dissipated: v(),
            top_peer: v(),
            alpha: v(),
            gain: v(),
            drift: Vec::with_capacity(3 * n),
        }
    }

    /// The two-port's energy after each tick: what entered minus what left, at both ports
    /// (≥ 0: passive so far).
    pub fn two_port(&self) -> Vec<f64> {
        (0..self.op_input.len())
            .map(|i| self.op_input[i] - self.op_output[i] + self.top_input[i] - self.top_output[i])
            .collect()
    }
}

/// Packet and channel counts of a run.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopStats {
    pub ticks: usize,
    pub position_sent: u64,
    pub force_sent: u64,
    /// What the TOP's and the OP's packet receivers did.
    pub position_received: ReceiverStats,
    pub force_received: ReceiverStats,
    pub forward: ChannelStats,
    pub backward: ChannelStats,
    /// Mean age, ms, of a packet when it is decoded (its channel delay plus the wait for the
    /// receiver's tick); NaN when none was decoded.
    pub position_latency_ms: f64,
    pub force_latency_ms: f64,
    /// The tick at which the TOP decoded its first command (the probe waits until then).
    pub first_command: Option<usize>,
    /// The loop's rate, Hz.
    pub rate_hz: f64,
}

/// The numbers the report shows for a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopMetrics {
    /// Packets per tick, each way.
    pub position_rate: f64,
    pub force_rate: f64,
    /// Mean HPW-PSNR (eq. 3.2–3.4), dB, of the force felt against the force the TOP measured at
    /// the same tick: codec error and loop latency together.
    pub hpw_psnr: f64,
    /// The same with the felt force shifted back by the loop's nominal lag (one tick plus the
    /// backward channel's constant delay): the codec's and the channel's distortion alone.
    pub hpw_psnr_aligned: f64,
    /// RMS and largest distance between the master and the TOP probe at the same tick, mm, from
    /// the TOP's first command on (NaN if it never got one).
    pub tracking_rms_mm: f64,
    pub tracking_max_mm: f64,
    /// Every output value is finite.
    pub finite: bool,
    /// The energy the channel generated: the two-port's net output at the end, J (> 0: it was
    /// active), and the deepest it went below 0 at any tick (0 if never).
    pub channel_energy_j: f64,
    pub peak_generated_j: f64,
    /// Work done on the operator's hand by the force displayed, J (Σ f̃·Δx_master).
    pub hand_work_j: f64,
    /// Work the probe did on the material, J (Σ −F·Δx_probe with F the measured force).
    pub material_work_j: f64,
    /// What the two passivity controllers took out, net, J (0 without TDPA; the drift
    /// compensation, and a damper the hand reverses against within a tick, give a little back).
    pub dissipated_j: f64,
    /// Ticks at which a controller acted, fraction.
    pub controller_duty: f64,
    /// The TOP reference's offset from the command at the end and at most, mm.
    pub drift_final_mm: f64,
    pub drift_max_mm: f64,
    /// RMS of the displayed force's content above 15 Hz, N (see [`crate::metrics::oscillation`]).
    pub oscillation_n: f64,
    /// Contact onsets of the probe (a tick in contact after one in free air).
    pub contacts: usize,
}

fn track_rows(position: &[f64], velocity: &[f64]) -> Result<usize> {
    let n = check_samples(position, DOF, "position")?;
    let nv = check_samples(velocity, DOF, "velocity")?;
    if n != nv {
        return Err(Error::Shape(format!("position has {n} rows, velocity {nv}")));
    }
    if n == 0 {
        return Err(Error::Shape("an empty track".into()));
    }
    Ok(n)
}

fn row(v: &[f64], i: usize) -> [f64; DOF] {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

fn mean_ms(sum_us: u64, count: u64) -> f64 {
    if count == 0 {
        f64::NAN
    } else {
        sum_us as f64 / count as f64 / 1e3
    }
}

/// The closed loop over the operator's track (`position`, `velocity`: row-major N × 3, finite,
/// e.g. a recording's MP and MV columns).
pub fn run_loop(cfg: &LoopConfig, position: &[f64], velocity: &[f64]) -> Result<LoopRun> {
    let n = track_rows(position, velocity)?;
    let ts = cfg.ts()?;
    let mut op = OperatorSide::new(
        &cfg.position_codec,
        &cfg.force_codec,
        cfg.hand,
        cfg.drift_m,
        cfg.refresh_ticks,
        cfg.passivity,
        ts,
    )?;
    let mut top = TeleoperatorSide::new(
        &cfg.position_codec,
        &cfg.force_codec,
        cfg.slave,
        cfg.material,
        cfg.refresh_ticks,
        cfg.passivity,
        ts,
    )?;
    let mut forward = Channel::new(cfg.forward)?;
    let mut backward = Channel::new(cfg.backward)?;
    let mut run = LoopRun::with_capacity(n);
    run.energy = EnergyLog::with_capacity(n);
    let (mut packet, mut arrived) = (Vec::with_capacity(64), Vec::new());
    let (mut pos_age, mut pos_count, mut force_age, mut force_count) = (0u64, 0u64, 0u64, 0u64);
    let tick_us = 1e6 * ts;
    let mut first_command = None;
    for i in 0..n {
        let now = (i as f64 * tick_us).round() as u64;
        backward.deliver(now, &mut arrived);
        for d in arrived.drain(..) {
            op.receive(&d);
        }
        packet.clear();
        let o = op.tick(now, row(position, i), row(velocity, i), false, &mut packet);
        if o.sent {
            forward.send(now, &packet);
        }
        if let Some(t) = o.decoded {
            force_age += now - t;
            force_count += 1;
        }
        forward.deliver(now, &mut arrived);
        for d in arrived.drain(..) {
            top.receive(&d);
        }
        packet.clear();
        let t = top.tick(now, false, &mut packet);
        if t.sent {
            backward.send(now, &packet);
        }
        if let Some(s) = t.decoded {
            first_command.get_or_insert(i);
            pos_age += now - s;
            pos_count += 1;
        }
        run.master.extend(o.position);
        run.command.extend(t.command);
        run.probe.extend(t.probe);
        run.force.extend(t.force);
        run.felt.extend(o.felt);
        run.position_flags.push(o.sent);
        run.force_flags.push(t.sent);
        run.force_decoded.push(o.decoded);
        let e = &mut run.energy;
        e.decoded_force.extend(o.decoded_force);
        let (a, b) = (o.passivity.books, t.passivity.books);
        e.op_input.push(a.input);
        e.op_output.push(a.output);
        e.op_dissipated.push(a.dissipated);
        e.op_peer.push(a.peer_input);
        e.op_kept.push(a.kept);
        e.top_input.push(b.input);
        e.top_output.push(b.output);
        e.top_dissipated.push(b.dissipated);
        e.top_peer.push(b.peer_input);
        e.alpha.push(o.passivity.alpha);
        e.gain.push(t.passivity.gain);
        e.drift.extend(t.passivity.offset);
    }
    run.stats = LoopStats {
        ticks: n,
        position_sent: op.position_sent() as u64,
        force_sent: top.force_sent() as u64,
        position_received: top.position_stats(),
        force_received: op.force_stats(),
        forward: forward.stats(),
        backward: backward.stats(),
        position_latency_ms: mean_ms(pos_age, pos_count),
        force_latency_ms: mean_ms(force_age, force_count),
        first_command,
        rate_hz: cfg.rate_hz,
    };
    Ok(run)
}

/// The loop with no codec, no packets and no channel: the TOP acts on the master's sample of
/// the same tick and the operator feels the force of the previous tick. Written apart from
/// [`run_loop`] (only the physics is shared) so that each checks the other.
pub fn run_uncoded(cfg: &LoopConfig, position: &[f64], velocity: &[f64]) -> Result<LoopRun> {
    let n = track_rows(position, velocity)?;
    let ts = cfg.ts()?;
    cfg.hand.validate()?;
    cfg.slave.validate()?;
    let mut master = Master::new(cfg.hand, ts);
    let mut plant = Plant::new(cfg.slave, cfg.material, ts);
    let mut run = LoopRun::with_capacity(n);
    let mut last_force = [0.0; DOF];
    for i in 0..n {
        let (x, v) = master.tick(row(position, i), row(velocity, i), last_force);
        let (probe, force) = plant.tick(x, v, true);
        run.master.extend(x);
        run.command.extend(x);
        run.probe.extend(probe);
        run.force.extend(force);
        run.felt.extend(last_force);
        run.position_flags.push(true);
        run.force_flags.push(true);
        run.force_decoded.push(i.checked_sub(1).map(|j| (j as f64 * 1e6 * ts).round() as u64));
        last_force = force;
    }
    run.stats = LoopStats {
        ticks: n,
        position_sent: n as u64,
        force_sent: n as u64,
        first_command: Some(0),
        rate_hz: cfg.rate_hz,
        ..LoopStats::default()
    };
    Ok(run)
}

impl LoopRun {
    fn with_capacity(n: usize) -> Self {
        LoopRun {
            master: Vec::with_capacity(3 * n),
            command: Vec::with_capacity(3 * n),
            probe: Vec::with_capacity(3 * n),
            force: Vec::with_capacity(3 * n),
            felt: Vec::with_capacity(3 * n),
            position_flags: Vec::with_capacity(n),
            force_flags: Vec::with_capacity(n),
            force_decoded: Vec::with_capacity(n),
            energy: EnergyLog::default(),
            stats: LoopStats::default(),
        }
    }

    /// Rates, HPW-PSNR and tracking error; `lag_ticks` is the shift of `hpw_psnr_aligned`
    /// (see [`nominal_lag`]).
    pub fn metrics(&self, lag_ticks: usize) -> Result<LoopMetrics> {
        let n = self.stats.ticks;
        let finite = [&self.master, &self.command, &self.probe, &self.force, &self.felt]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()));
        let p = HpwParams::default();
        let (hpw, aligned) = if finite {
            let hpw = hpw_psnr_mean(&hpw_psnr(&self.force, &self.felt, DOF, &p)?);
            let aligned = if lag_ticks < n {
                let m = n - lag_ticks;
                hpw_psnr_mean(&hpw_psnr(&self.force[..3 * m], &self.felt[3 * lag_ticks..], DOF, &p)?)
            } else {
                f64::NAN
            };
            (hpw, aligned)
        } else {
            (f64::NAN, f64::NAN)
        };
        let first = self.stats.first_command.unwrap_or(n);
        let tracking = tracking_error(&self.master, &self.probe, DOF, first)?;
        let work = |f: &[f64], x: &[f64], shift: usize| -> f64 {
            // Σ_i f_{i−shift}·(x_i − x_{i−1}) over the rows
            (1..n)
                .filter(|&i| i >= shift)
                .map(|i| (0..DOF).map(|a| f[3 * (i - shift) + a] * (x[3 * i + a] - x[3 * (i - 1) + a])).sum::<f64>())
                .sum()
        };
        let hand_work_j = work(&self.felt, &self.master, 0);
        let material_work_j = -work(&self.force, &self.probe, 1);
        let e = &self.energy;
        let logged = e.op_input.len() == n && n > 0;
        let (channel_energy_j, peak_generated_j, dissipated_j, controller_duty, drift_final_mm, drift_max_mm) =
            if logged {
                let two_port = e.two_port();
                let deepest = two_port.iter().fold(0.0f64, |m, &v| m.min(v));
                let acted = e.alpha.iter().zip(&e.gain).filter(|(a, g)| **a > 0.0 || **g > 0.0).count();
                let norm = |i: usize| (0..DOF).map(|a| e.drift[3 * i + a].powi(2)).sum::<f64>().sqrt();
                (
                    -two_port[n - 1],
                    -deepest,
                    e.op_dissipated[n - 1] + e.top_dissipated[n - 1],
                    acted as f64 / n as f64,
                    1e3 * norm(n - 1),
                    1e3 * (0..n).map(norm).fold(0.0, f64::max),
                )
            } else {
                (f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN)
            };
        let oscillation_n =
            if finite { highpass_rms(&self.felt, DOF, OSCILLATION_CUTOFF_HZ, 1.0 / self.ts())? } else { f64::NAN };
        Ok(LoopMetrics {
            position_rate: self.stats.position_sent as f64 / n as f64,
            force_rate: self.stats.force_sent as f64 / n as f64,
            hpw_psnr: hpw,
            hpw_psnr_aligned: aligned,
            tracking_rms_mm: 1e3 * tracking.rms,
            tracking_max_mm: 1e3 * tracking.max,
            finite,
            channel_energy_j,
            peak_generated_j,
            hand_work_j,
            material_work_j,
            dissipated_j,
            controller_duty,
            drift_final_mm,
            drift_max_mm,
            oscillation_n,
            contacts: contact_onsets(&self.force, DOF)?,
        })
    }

    /// The tick, s (from the stats' rate).
    fn ts(&self) -> f64 {
        1.0 / self.stats.rate_hz
    }
}

/// The cutoff of [`LoopMetrics::oscillation_n`], Hz.
pub const OSCILLATION_CUTOFF_HZ: f64 = 15.0;

/// The felt force's lag behind the TOP's in ticks when nothing is lost: one tick (the OP runs
/// first) plus the backward channel's constant delay.
pub fn nominal_lag(cfg: &LoopConfig) -> usize {
    1 + (cfg.backward.delay_ms * 1e-3 * cfg.rate_hz).round() as usize
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::channel::Loss;
    use crate::deadband::DeadbandConfig;
    use crate::nn::LstmModel;
    use crate::predict::PredictorKind;
    use crate::sim::{simulate, Material, Motion, SimConfig};

    fn track(material: Material, motion: Motion, seconds: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let out = simulate(&SimConfig::new(material, motion, seconds, seed)).unwrap();
        (out.position, out.velocity)
    }

    fn pd(k: f64, predictor: PredictorKind) -> StreamCodec {
        StreamCodec::Pd(DeadbandConfig { predictor, ..DeadbandConfig::new(k, 3) })
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn assert_same_physics(a: &LoopRun, b: &LoopRun) {
        for (what, x, y) in [
            ("master", &a.master, &b.master),
            ("command", &a.command, &b.command),
            ("probe", &a.probe, &b.probe),
            ("force", &a.force, &b.force),
            ("felt", &a.felt, &b.felt),
        ] {
            if let Some(i) = bits(x).iter().zip(bits(y)).position(|(p, q)| *p != q) {
                panic!("{what} differs first at value {i}: {} against {}", x[i], y[i]);
            }
            assert_eq!(x.len(), y.len(), "{what}");
        }
    }

    #[test]
    fn a_transparent_channel_at_k_zero_is_the_uncoded_loop_exactly() {
        for (material, motion) in [(Material::Marble, Motion::Tap), (Material::Foam, Motion::Drag)] {
            let (x, v) = track(material, motion, 6.0, 3);
            for hand in [Hand::Track, Hand::DEFAULT_IMPEDANCE] {
                let base = LoopConfig { hand, ..LoopConfig::new(material.params()) };
                let uncoded = run_uncoded(&base, &x, &v).unwrap();
                assert!(uncoded.force.iter().any(|&f| f > 0.5), "the probe touches");
                assert_same_physics(&run_loop(&base, &x, &v).unwrap(), &uncoded);
                let k0 = LoopConfig {
                    position_codec: pd(0.0, PredictorKind::Zoh),
                    force_codec: pd(0.0, PredictorKind::Zoh),
                    drift_m: 0.0,
                    ..base.clone()
                };
                let run = run_loop(&k0, &x, &v).unwrap();
                assert_same_physics(&run, &uncoded);
                assert!(run.stats.force_sent < run.stats.ticks as u64, "k = 0 still skips repeated samples");
                // The thesis's scheme (no drift bound): eq. 2.7 re-adds the held velocity, which
                // matches the track to rounding only.
                let thesis = LoopConfig { drift_m: f64::INFINITY, ..k0 };
                let run = run_loop(&thesis, &x, &v).unwrap();
                let worst = run.command.iter().zip(&uncoded.command).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
                assert!(worst < 1e-12, "eq. 2.7 drifted {worst} m at k = 0");
            }
        }
    }

    #[test]
    fn a_loss_free_pd_loop_keeps_every_received_sample_in_its_deadband() {
        let (x, v) = track(Material::Wood, Motion::Drag, 8.0, 1);
        let k = 0.1;
        let cfg = LoopConfig {
            position_codec: pd(k, PredictorKind::Zoh),
            force_codec: pd(k, PredictorKind::Zoh),
            ..LoopConfig::new(Material::Wood.params())
        };
        let run = run_loop(&cfg, &x, &v).unwrap();
        let m = run.metrics(nominal_lag(&cfg)).unwrap();
        assert!(m.force_rate < 0.5 && m.position_rate < 0.9, "{m:?}");
        let norm = |a: &[f64]| a.iter().map(|x| x * x).sum::<f64>().sqrt();
        for i in 1..run.stats.ticks {
            // What the operator feels at tick i stands for the TOP's force of tick i − 1.
            let (top, felt) = (&run.force[3 * (i - 1)..3 * i], &run.felt[3 * i..3 * i + 3]);
            let err: Vec<f64> = top.iter().zip(felt).map(|(a, b)| a - b).collect();
            assert!(norm(&err) <= k * norm(felt), "force at {i}: {top:?} felt as {felt:?}");
        }
        let run2 = run_loop(&cfg, &x, &v).unwrap();
        assert_eq!(run2, run, "one configuration, one result");
    }

    #[test]
    fn pd_command_velocity_stays_in_the_deadband() {
        // The TOP side alone, fed the OP side's packets directly, to see the command velocity.
        let (x, v) = track(Material::Ceramic, Motion::Drag, 4.0, 2);
        let k = 0.1;
        let codec = pd(k, PredictorKind::Zoh);
        let mut op =
            OperatorSide::new(&codec, &StreamCodec::Raw, Hand::Track, f64::INFINITY, None, Passivity::Off, 1e-3)
                .unwrap();
        let mut top = TeleoperatorSide::new(
            &codec,
            &StreamCodec::Raw,
            Slave::default(),
            Material::Ceramic.params(),
            None,
            Passivity::Off,
            1e-3,
        )
        .unwrap();
        let mut buf = Vec::new();
        for i in 0..x.len() / 3 {
            buf.clear();
            let o = op.tick(i as u64 * 1000, row(&x, i), row(&v, i), false, &mut buf);
            if o.sent {
                top.receive(&buf);
            }
            let t = top.tick(i as u64 * 1000, false, &mut Vec::new());
            let err: f64 = (0..3).map(|a| (o.velocity[a] - t.command_velocity[a]).powi(2)).sum::<f64>().sqrt();
            let held: f64 = t.command_velocity.iter().map(|c| c * c).sum::<f64>().sqrt();
            assert!(err <= k * held, "tick {i}");
        }
    }

    #[test]
    fn heavy_loss_reordering_and_duplicates_stay_finite_and_resync() {
        let (x, v) = track(Material::Marble, Motion::Tap, 10.0, 5);
        let bad = |seed| ChannelConfig {
            delay_ms: 20.0,
            jitter_ms: 5.0,
            loss: Loss::Bernoulli(0.2),
            reorder: 0.2,
            reorder_gap_ms: 4.0,
            duplicate: 0.1,
            bandwidth_bps: None,
            seed,
        };
        for (codec, hand) in [
            (StreamCodec::Raw, Hand::Track),
            (pd(0.1, PredictorKind::Zoh), Hand::DEFAULT_IMPEDANCE),
            (pd(0.1, PredictorKind::Folp), Hand::Track),
        ] {
            let position_codec = if matches!(&codec, StreamCodec::Pd(c) if c.predictor == PredictorKind::Folp) {
                pd(0.1, PredictorKind::Zoh)
            } else {
                codec.clone()
            };
            let cfg = LoopConfig {
                position_codec,
                force_codec: codec,
                forward: bad(1),
                backward: bad(2),
                hand,
                ..LoopConfig::new(Material::Marble.params())
            };
            let run = run_loop(&cfg, &x, &v).unwrap();
            let m = run.metrics(nominal_lag(&cfg)).unwrap();
            assert!(m.finite && m.hpw_psnr.is_finite(), "{m:?}");
            let s = run.stats;
            for (rx, ch, sent) in
                [(s.position_received, s.forward, s.position_sent), (s.force_received, s.backward, s.force_sent)]
            {
                assert!(rx.stale > 0 && rx.duplicate > 0 && rx.gaps > 0, "{rx:?}");
                assert_eq!(rx.malformed, 0);
                assert_eq!(ch.sent, sent);
                assert_eq!(rx.accepted + rx.stale + rx.duplicate, ch.delivered);
                // sent = delivered − duplicated + lost + still in flight at the end
                assert!(ch.delivered - ch.duplicated + ch.lost <= ch.sent);
                assert!((ch.lost as f64 / ch.sent as f64 - 0.2).abs() < 0.05, "{ch:?}");
            }
            // Resync: on every tick a force packet is decoded, the operator feels exactly the
            // TOP's force of the tick it was sent.
            let mut decoded = 0;
            for (i, t) in run.force_decoded.iter().enumerate() {
                if let Some(t) = t {
                    let j = (*t / 1000) as usize;
                    assert!(j < i);
                    assert_eq!(&run.felt[3 * i..3 * i + 3], &run.force[3 * j..3 * j + 3], "tick {i} from {j}");
                    decoded += 1;
                }
            }
            assert!(decoded > 0);
        }
    }

    #[test]
    fn garbage_datagrams_are_counted_and_change_nothing() {
        let (x, v) = track(Material::Foam, Motion::Tap, 2.0, 0);
        let codec = pd(0.1, PredictorKind::Zoh);
        let make = || {
            OperatorSide::new(&codec, &codec, Hand::DEFAULT_IMPEDANCE, f64::INFINITY, None, Passivity::Off, 1e-3)
                .unwrap()
        };
        let (mut clean, mut noisy) = (make(), make());
        let mut state: u64 = 7;
        let mut junk = |len: usize| -> Vec<u8> {
            (0..len)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    state as u8
                })
                .collect()
        };
        let mut a = Vec::new();
        let mut b = Vec::new();
        let mut fed = 0;
        for i in 0..x.len() / 3 {
            for len in [0, 5, 22, 46, 200] {
                let mut g = junk(len);
                if len >= 2 {
                    g[0] = b'K';
                    g[1] = b'R';
                }
                noisy.receive(&g);
                fed += 1;
            }
            let t = i as u64 * 1000;
            let oa = clean.tick(t, row(&x, i), row(&v, i), false, &mut a);
            let ob = noisy.tick(t, row(&x, i), row(&v, i), false, &mut b);
            assert_eq!(oa, ob);
        }
        assert_eq!(a, b);
        assert_eq!(noisy.force_stats().malformed, fed);
    }

    fn model(name: &str) -> Arc<LstmModel> {
        Arc::new(LstmModel::load(crate::shipped_model(name)).unwrap())
    }

    #[test]
    fn the_lstm_codec_plugs_into_both_directions() {
        let (x, v) = track(Material::Marble, Motion::Tap, 3.0, 9);
        let cfg = LoopConfig {
            position_codec: StreamCodec::Lstm {
                model: model("lstm_velocity_streaming.json"),
                receiver: PredictorKind::Zoh,
            },
            force_codec: StreamCodec::Lstm { model: model("lstm_force_streaming.json"), receiver: PredictorKind::Zoh },
            ..LoopConfig::new(Material::Marble.params())
        };
        let run = run_loop(&cfg, &x, &v).unwrap();
        let m = run.metrics(nominal_lag(&cfg)).unwrap();
        assert!(m.finite && m.force_rate > 0.0 && m.force_rate < 1.0 && m.position_rate < 1.0, "{m:?}");
        assert!(m.hpw_psnr_aligned > 10.0, "{m:?}");
    }

    #[test]
    fn a_refresh_bounds_the_silence_and_rescues_folp_under_loss() {
        let (x, v) = track(Material::Marble, Motion::Tap, 20.0, 0);
        let lossy = |seed| ChannelConfig { loss: Loss::Bernoulli(0.05), seed, ..ChannelConfig::transparent() };
        let base = LoopConfig {
            position_codec: pd(0.1, PredictorKind::Zoh),
            force_codec: pd(0.1, PredictorKind::Folp),
            forward: lossy(1),
            backward: lossy(2),
            ..LoopConfig::new(Material::Marble.params())
        };
        let refreshed = LoopConfig { refresh_ticks: Some(20), ..base.clone() };
        let (a, b) = (run_loop(&base, &x, &v).unwrap(), run_loop(&refreshed, &x, &v).unwrap());
        let longest = |flags: &[bool]| {
            let (mut run, mut worst) = (0, 0);
            for &f in flags {
                run = if f { 0 } else { run + 1 };
                worst = worst.max(run);
            }
            worst
        };
        assert!(longest(&a.force_flags) > 200, "without a refresh PD is silent at rest");
        assert!(longest(&b.force_flags) < 20 && longest(&b.position_flags) < 20);
        let (ma, mb) = (a.metrics(1).unwrap(), b.metrics(1).unwrap());
        assert!(mb.hpw_psnr > ma.hpw_psnr + 10.0, "{ma:?} {mb:?}");
        assert!(mb.force_rate < 0.15, "{mb:?}");
        let bad = LoopConfig { refresh_ticks: Some(0), ..base };
        assert!(matches!(run_loop(&bad, &x, &v), Err(Error::Config { field: "refresh", .. })));
    }

    #[test]
    fn the_autoencoder_codes_force_every_tick_and_the_op_decodes_it() {
        use crate::nn::mlp::Autoencoder;
        let (x, v) = track(Material::Foam, Motion::Tap, 3.0, 2);
        let ae = Arc::new(Autoencoder::load(crate::shipped_model("sae_force.json")).unwrap());
        let cfg = LoopConfig {
            position_codec: pd(0.1, PredictorKind::Zoh),
            force_codec: StreamCodec::Autoencoder(ae.clone()),
            ..LoopConfig::new(Material::Foam.params())
        };
        let run = run_loop(&cfg, &x, &v).unwrap();
        assert_eq!(run.stats.force_sent, run.stats.ticks as u64 - run.stats.first_command.unwrap() as u64);
        // the OP feels decode(encode(F)) of the previous tick, computed here independently
        let (mut se, mut sd) = (ae.encoder.new_scratch(), ae.decoder.new_scratch());
        let d = ae.encoder.output_size();
        for i in 1..run.stats.ticks {
            let mut code = vec![0.0; d];
            let mut back = [0.0; 3];
            ae.encoder.forward(&run.force[3 * (i - 1)..3 * i], &mut se, &mut code);
            ae.decoder.forward(&code, &mut sd, &mut back);
            assert_eq!(&run.felt[3 * i..3 * i + 3], &back, "tick {i}");
        }
        let bad = LoopConfig { position_codec: StreamCodec::Autoencoder(ae), ..cfg };
        assert!(matches!(run_loop(&bad, &x, &v), Err(Error::Config { field: "position codec", .. })));
    }

    #[test]
    fn the_predictive_scheme_in_the_loop_is_the_open_loop_scheme_on_the_loops_signals() {
        use crate::gbdt::ForceModel;
        use crate::predictive_scheme::{run_predictive, ForcePredictor};
        let (x, v) = track(Material::Marble, Motion::Tap, 4.0, 5);
        let models = Arc::new(ForceModel::load(crate::shipped_model("gbdt_force.json")).unwrap().models);
        let cfg = LoopConfig {
            position_codec: pd(0.1, PredictorKind::Zoh),
            force_codec: StreamCodec::Predictive { models: models.clone(), alpha: 0.1, floor: 0.05 },
            ..LoopConfig::new(Material::Marble.params())
        };
        let run = run_loop(&cfg, &x, &v).unwrap();
        let n = run.stats.ticks;
        // Zero delay: the OP feels at tick i what the scheme (issue 4) gives for tick i − 1 with
        // the OP's features = the master at i − 1, the TOP's = the command at i − 1.
        let feats = |p: &[f64], q: &[f64]| -> Vec<f64> {
            (0..n).flat_map(|i| [&p[3 * i..3 * i + 3], &q[3 * i..3 * i + 3]].concat()).collect()
        };
        let cmd_v: Vec<f64> = {
            // the command velocity is the held master velocity of the last packet: rebuild it
            let mut out = vec![0.0; 3 * n];
            let mut held = [0.0; 3];
            for i in 0..n {
                if run.position_flags[i] {
                    held.copy_from_slice(&v[3 * i..3 * i + 3]); // the hand is the track: master v = v
                }
                out[3 * i..3 * i + 3].copy_from_slice(&held);
            }
            out
        };
        let m = [&models[0], &models[1], &models[2]];
        let open = run_predictive(
            ForcePredictor::Gbdt(m),
            0.1,
            0.05,
            &feats(&run.master, &v),
            &feats(&run.command, &cmd_v),
            &run.force,
        )
        .unwrap();
        assert_eq!(&run.felt[3..], &open.felt[..3 * (n - 1)]);
        assert_eq!(run.force_flags, open.updates);
        assert!(run.stats.force_sent > 0 && (run.stats.force_sent as usize) < n);
    }

    /// The force codecs the loop runs, each with its position codec.
    fn every_codec() -> Vec<(&'static str, StreamCodec, StreamCodec)> {
        use crate::gbdt::ForceModel;
        use crate::nn::mlp::Autoencoder;
        let ae = Arc::new(Autoencoder::load(crate::shipped_model("sae_force.json")).unwrap());
        let models = Arc::new(ForceModel::load(crate::shipped_model("gbdt_force.json")).unwrap().models);
        let zoh = pd(0.1, PredictorKind::Zoh);
        vec![
            ("raw", StreamCodec::Raw, StreamCodec::Raw),
            ("pd-zoh", zoh.clone(), zoh.clone()),
            ("pd-folp", zoh.clone(), pd(0.1, PredictorKind::Folp)),
            (
                "lstm",
                zoh.clone(),
                StreamCodec::Lstm { model: model("lstm_force_streaming.json"), receiver: PredictorKind::Zoh },
            ),
            ("sae", zoh.clone(), StreamCodec::Autoencoder(ae)),
            ("gbdt", zoh, StreamCodec::Predictive { models, alpha: 0.1, floor: 0.05 }),
        ]
    }

    #[test]
    fn tdpa_over_a_transparent_raw_channel_never_acts_and_changes_nothing() {
        // Every tick sent, no delay: what enters at one port leaves at the other on the same
        // tick, bit for bit, so the controllers never act. (Under PD the energy rides on the
        // codec's packets, and between them the books are stale even without delay: there TDPA
        // may act; docs/teleop.md.)
        for (material, motion) in [(Material::Marble, Motion::Tap), (Material::Foam, Motion::Drag)] {
            let (x, v) = track(material, motion, 6.0, 3);
            for hand in [Hand::Track, Hand::DEFAULT_IMPEDANCE, Hand::LIGHT_GRIP] {
                let base = LoopConfig { hand, ..LoopConfig::new(material.params()) };
                let off = run_loop(&base, &x, &v).unwrap();
                let on = run_loop(&LoopConfig { passivity: Passivity::tdpa(), ..base.clone() }, &x, &v).unwrap();
                assert_same_physics(&on, &off);
                assert_same_physics(&on, &run_uncoded(&base, &x, &v).unwrap());
                let e = &on.energy;
                assert!(e.alpha.iter().chain(&e.gain).all(|&g| g == 0.0), "a controller acted");
                assert!(e.op_input == e.top_output && e.op_output == e.top_input);
                assert!(e.op_input.last().unwrap() + e.op_output.last().unwrap() > 1e-4, "energy flowed");
            }
        }
    }

    #[test]
    fn tdpa_keeps_a_delayed_lossy_loop_passive_for_every_codec() {
        let (x, v) = track(Material::Marble, Motion::Tap, 10.0, 5);
        let bad = |seed| ChannelConfig {
            delay_ms: 100.0,
            jitter_ms: 2.0,
            loss: Loss::Bernoulli(0.1),
            reorder: 0.1,
            reorder_gap_ms: 4.0,
            duplicate: 0.1,
            bandwidth_bps: None,
            seed,
        };
        for (name, position_codec, force_codec) in every_codec() {
            let cfg = LoopConfig {
                position_codec,
                force_codec,
                forward: bad(1),
                backward: bad(2),
                hand: Hand::LIGHT_GRIP,
                ..LoopConfig::new(Material::Marble.params())
            };
            let off = run_loop(&cfg, &x, &v).unwrap();
            let on = run_loop(&LoopConfig { passivity: Passivity::tdpa(), ..cfg }, &x, &v).unwrap();
            let (m_off, m_on) = (off.metrics(1).unwrap(), on.metrics(1).unwrap());
            assert!(m_off.channel_energy_j > 0.01, "{name}: without TDPA the channel is active: {m_off:?}");
            let e = &on.energy;
            let deepest = e.two_port().iter().fold(0.0f64, |m, &v| m.min(v));
            assert!(deepest >= -2e-3, "{name}: the two-port went to {deepest} J");
            eprintln!("{name}: deepest {deepest:.2e} J, without TDPA {:.3} J generated", m_off.channel_energy_j);
            assert!(m_on.channel_energy_j <= 2e-3 && m_on.finite, "{name}: {m_on:?}");
            for i in 0..e.top_input.len() {
                // the TOP's controller is exact: W_s ≥ 0 at every tick; Ê never decreases
                assert!(e.top_peer[i] - e.top_output[i] >= -1e-12, "{name}: tick {i}");
                if i > 0 {
                    assert!(e.top_peer[i] >= e.top_peer[i - 1] && e.op_peer[i] >= e.op_peer[i - 1], "{name}: {i}");
                }
                // what the OP reported never exceeds what entered there
                assert!(e.top_peer[i] <= e.op_input[i] - e.op_kept[i] + 1e-15, "{name}: {i}");
            }
            // the probe stops bouncing (the felt force may still buzz: the OP's controller
            // switches the force on and off, docs/teleop.md)
            assert!(m_on.contacts < m_off.contacts, "{name}: {m_off:?}\n{m_on:?}");
        }
    }

    #[test]
    fn ends_that_disagree_on_passivity_refuse_each_others_packets_and_say_why() {
        let codec = pd(0.1, PredictorKind::Zoh);
        let mut op =
            OperatorSide::new(&codec, &codec, Hand::Track, f64::INFINITY, None, Passivity::tdpa(), 1e-3).unwrap();
        let mut top = TeleoperatorSide::new(
            &codec,
            &codec,
            Slave::default(),
            Material::Marble.params(),
            None,
            Passivity::Off,
            1e-3,
        )
        .unwrap();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let o = op.tick(0, [0.0, 0.0, 0.01], [0.0, 0.0, -0.1], false, &mut a);
        assert!(o.sent);
        assert_eq!(top.receive(&a), None);
        let s = top.position_stats();
        assert_eq!(s.malformed, 1);
        assert!(s.mismatch.unwrap().contains("passivity tdpa"), "{s:?}");
        // and the other way round
        let mut top_on = TeleoperatorSide::new(
            &codec,
            &codec,
            Slave::default(),
            Material::Marble.params(),
            None,
            Passivity::tdpa(),
            1e-3,
        )
        .unwrap();
        assert!(top_on.receive(&a).is_some());
        let t = top_on.tick(0, false, &mut b);
        assert!(t.sent);
        let mut op_off =
            OperatorSide::new(&codec, &codec, Hand::Track, f64::INFINITY, None, Passivity::Off, 1e-3).unwrap();
        assert_eq!(op_off.receive(&b), None);
        assert!(op_off.force_stats().mismatch.unwrap().contains("without passivity"));
        assert!(op.receive(&b).is_some());
    }

    #[test]
    fn bad_configurations_are_refused() {
        let (x, v) = track(Material::Marble, Motion::Tap, 0.1, 0);
        let base = LoopConfig::new(Material::Marble.params());
        let field = |cfg: &LoopConfig| match run_loop(cfg, &x, &v) {
            Err(Error::Config { field, .. }) => field,
            other => panic!("expected a config error, got {other:?}"),
        };
        assert_eq!(
            field(&LoopConfig { position_codec: pd(0.1, PredictorKind::Folp), ..base.clone() }),
            "position codec"
        );
        let five = StreamCodec::Pd(DeadbandConfig::new(0.1, 5));
        assert_eq!(field(&LoopConfig { force_codec: five, ..base.clone() }), "force codec");
        assert_eq!(field(&LoopConfig { drift_m: -1.0, ..base.clone() }), "drift");
        assert_eq!(field(&LoopConfig { slave: Slave { mass: 0.0, ..Slave::default() }, ..base.clone() }), "slave mass");
        let hand = Hand::Impedance { mass: 0.3, stiffness: f64::NAN, damping: 1.0 };
        assert_eq!(field(&LoopConfig { hand, ..base.clone() }), "hand stiffness");
        assert_eq!(field(&LoopConfig { rate_hz: 10.0, ..base.clone() }), "rate_hz");
        assert!(matches!(run_loop(&base, &x[3..], &v), Err(Error::Shape(_))));
        let mut nan = x.clone();
        nan[4] = f64::NAN;
        assert!(matches!(run_loop(&base, &nan, &v), Err(Error::NonFinite { .. })));
    }
}
