//! One direction of the loop as it goes on the wire: a transmit decision (any codec that yields
//! flags: PD with ZOH or FOLP, eq. 2.2–2.6; the LSTM, §2.3; a streaming codebook, §2.5), the
//! packet it produces, and the receiving end: [`PacketReceiver`] (which drops stale, duplicate
//! and corrupt datagrams) in front of the decoder.
//!
//! The OP→TOP stream carries position and velocity together and the trigger looks at velocity
//! (Fig. 2.6); its receiver recovers position by eq. 2.7. The TOP→OP stream carries force and
//! its receiver holds (ZOH) or extrapolates (FOLP) it.

use std::sync::Arc;

use crate::cluster::{ClusterEncoder, Codebook, Receiver};
use crate::codec_spec::{CodecSpec, ForcePredictorKind};
use crate::deadband::{DeadbandConfig, DeadbandDecoder, DeadbandEncoder};
use crate::evaluate::Parts;
use crate::gbdt::TreeEnsemble;
use crate::lstm_codec::LstmEncoder;
use crate::nn::mlp::{Autoencoder, MlpScratch};
use crate::nn::LstmModel;
use crate::packet::{CodecId, PacketReceiver, ReceiverStats, Stream};
use crate::predict::PredictorKind;
use crate::recovery::PositionRecovery;
use crate::samples::MAX_DOF;
use crate::{Error, Result};

/// Degrees of freedom of both streams: x, y, z.
pub const DOF: usize = 3;

/// Which codec decides when a stream sends, and what its receiver does between packets.
#[derive(Debug, Clone)]
pub enum StreamCodec {
    /// Every tick is sent: the uncoded loop, over packets.
    Raw,
    /// The perceptual-deadband codec (eq. 2.2); its predictor (ZOH or FOLP) is the receiver's.
    Pd(DeadbandConfig),
    /// The LSTM transmit-flag codec with a ZOH or FOLP receiver.
    Lstm { model: Arc<LstmModel>, receiver: PredictorKind },
    /// The streaming cluster codec with a hold or FOLP receiver (the centroid receiver needs an
    /// index on every unsent tick, i.e. a packet per tick, and is not offered here).
    Cluster { codebook: Arc<Codebook>, receiver: PredictorKind },
    /// Force only: the stacked autoencoder (§2.4) codes every sample into its latent code, which
    /// crosses instead of the sample; the receiver decodes it (and holds the last decoded
    /// sample on a tick without a packet).
    Autoencoder(Arc<Autoencoder>),
    /// Force only: the predictive scheme (§2.6.2, eq. 2.64–2.66) with one tree ensemble per force
    /// axis on (position, velocity). The TOP predicts from the command it recovered (eq. 2.65)
    /// and sends the true force when the error is noticeable (eq. 2.66); the OP feels its own
    /// prediction from the master's state (eq. 2.64), or the true force on a tick a packet
    /// arrives.
    Predictive { models: Arc<[TreeEnsemble; 3]>, alpha: f64, floor: f64 },
}

impl StreamCodec {
    /// The loop's form of `spec`, with its models from `parts`; `what` names the stream in
    /// errors ("position codec", "force codec"). The LSTM's mode is its model's; the cluster
    /// receiver defaults to hold (the centroid receiver needs an index every tick); the
    /// predictive scheme runs the gbdt predictor, its command being the loop's own OP→TOP stream.
    pub fn from_spec(spec: &CodecSpec, parts: &Parts, what: &'static str) -> Result<StreamCodec> {
        let need = |reason: &str| Error::config(what, format!("{spec}: {reason}"));
        Ok(match spec {
            CodecSpec::Raw => StreamCodec::Raw,
            CodecSpec::Pd(s) => StreamCodec::Pd(s.deadband(DOF)),
            CodecSpec::Lstm(s) => StreamCodec::Lstm {
                model: parts.lstm.clone().ok_or_else(|| need("the lstm codec needs a model"))?,
                receiver: s.receiver,
            },
            CodecSpec::Cluster(s) => {
                let receiver = match s.receiver {
                    None | Some(Receiver::Hold) => PredictorKind::Zoh,
                    Some(Receiver::Folp) => PredictorKind::Folp,
                    Some(Receiver::Centroid) => {
                        return Err(need("the loop runs the cluster codec with the hold or folp receiver"))
                    }
                };
                StreamCodec::Cluster {
                    codebook: parts.codebook.clone().ok_or_else(|| need("the cluster codec needs a codebook"))?,
                    receiver,
                }
            }
            CodecSpec::Sae(_) => StreamCodec::Autoencoder(
                parts.autoencoder.clone().ok_or_else(|| need("the sae codec needs an autoencoder"))?,
            ),
            CodecSpec::Predictive(s) if s.predictor == ForcePredictorKind::Gbdt => StreamCodec::Predictive {
                models: parts.force_models.clone().ok_or_else(|| need("the gbdt codec needs three force models"))?,
                alpha: s.alpha,
                floor: s.floor,
            },
            CodecSpec::Predictive(_) => return Err(need("the loop runs the predictive scheme with predictor=gbdt")),
            CodecSpec::Pca(_) | CodecSpec::Umap { .. } => {
                return Err(need("pca and umap code a whole recording, not a stream"))
            }
        })
    }

    /// The id written in every packet of this stream.
    pub fn id(&self) -> CodecId {
        match self {
            StreamCodec::Raw => CodecId::Raw,
            StreamCodec::Pd(cfg) if cfg.predictor == PredictorKind::Folp => CodecId::PdFolp,
            StreamCodec::Pd(_) => CodecId::Pd,
            StreamCodec::Lstm { .. } => CodecId::Lstm,
            StreamCodec::Cluster { .. } => CodecId::Cluster,
            StreamCodec::Autoencoder(_) => CodecId::Drt,
            StreamCodec::Predictive { .. } => CodecId::Predictive,
        }
    }

    /// What the receiver runs between packets.
    pub fn receiver(&self) -> PredictorKind {
        match self {
            StreamCodec::Raw | StreamCodec::Autoencoder(_) | StreamCodec::Predictive { .. } => PredictorKind::Zoh,
            StreamCodec::Pd(cfg) => cfg.predictor,
            StreamCodec::Lstm { receiver, .. } | StreamCodec::Cluster { receiver, .. } => *receiver,
        }
    }

    /// A short name for reports: raw, pd-zoh, pd-folp, lstm-zoh, cluster-folp, ...
    pub fn name(&self) -> String {
        match self {
            StreamCodec::Raw => "raw".into(),
            StreamCodec::Pd(cfg) => format!("pd-{}", cfg.predictor.name()),
            StreamCodec::Lstm { receiver, .. } => format!("lstm-{}", receiver.name()),
            StreamCodec::Cluster { receiver, .. } => format!("cluster-{}", receiver.name()),
            StreamCodec::Autoencoder(_) => "sae".into(),
            StreamCodec::Predictive { .. } => "gbdt".into(),
        }
    }

    /// Values in this stream's force packets (the latent size for the autoencoder).
    fn force_values(&self) -> usize {
        match self {
            StreamCodec::Autoencoder(ae) => ae.encoder.output_size(),
            _ => DOF,
        }
    }

    fn check_force_only(&self, what: &'static str) -> Result<()> {
        match self {
            StreamCodec::Autoencoder(ae) if ae.encoder.input_size() != DOF || ae.encoder.output_size() > MAX_DOF => {
                return Err(Error::config(
                    what,
                    format!(
                        "the autoencoder maps {} → {}; the force stream needs 3 → at most {MAX_DOF}",
                        ae.encoder.input_size(),
                        ae.encoder.output_size()
                    ),
                ));
            }
            StreamCodec::Predictive { models, alpha, floor } => {
                if models.iter().any(|m| m.num_features() != 2 * DOF) {
                    return Err(Error::config(what, "the force models take 6 features (position, velocity)"));
                }
                if !(alpha.is_finite() && *alpha >= 0.0 && floor.is_finite() && *floor >= 0.0) {
                    return Err(Error::config(
                        what,
                        format!("alpha_f and floor must be finite and >= 0, got {alpha}, {floor}"),
                    ));
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn trigger(&self, what: &'static str) -> Result<Trigger> {
        Ok(match self {
            StreamCodec::Raw => Trigger::Raw,
            StreamCodec::Pd(cfg) => {
                if cfg.dof != DOF {
                    return Err(Error::config(what, format!("the PD codec has {} DoF, the stream {DOF}", cfg.dof)));
                }
                Trigger::Pd(Box::new(DeadbandEncoder::new(*cfg)?))
            }
            StreamCodec::Lstm { model, .. } => {
                if model.input_size() != DOF {
                    return Err(Error::config(
                        what,
                        format!("the LSTM takes {} inputs, the stream has {DOF}", model.input_size()),
                    ));
                }
                Trigger::Lstm(Box::new(LstmEncoder::new(model.clone())))
            }
            StreamCodec::Cluster { codebook, receiver } => {
                if codebook.dim() != DOF {
                    return Err(Error::config(
                        what,
                        format!("the codebook's samples have {} values, the stream {DOF}", codebook.dim()),
                    ));
                }
                let r = if *receiver == PredictorKind::Folp { Receiver::Folp } else { Receiver::Hold };
                Trigger::Cluster(ClusterEncoder::new(codebook.clone(), r))
            }
            StreamCodec::Autoencoder(_) | StreamCodec::Predictive { .. } => {
                if what == "position codec" {
                    return Err(Error::config(what, "the autoencoder and the predictive scheme code force only"));
                }
                Trigger::Raw // decided in the force sender
            }
        })
    }
}

/// The transmit decision of one stream.
#[derive(Debug, Clone)]
enum Trigger {
    Raw,
    Pd(Box<DeadbandEncoder>),
    Lstm(Box<LstmEncoder>),
    Cluster(ClusterEncoder),
}

impl Trigger {
    /// One tick; `force`: send whatever the codec says (a refresh), the codec's state following.
    #[inline]
    fn push(&mut self, x: &[f64], force: bool) -> bool {
        match self {
            Trigger::Raw => true,
            Trigger::Pd(e) if force => {
                e.push_forced_unchecked(x);
                true
            }
            Trigger::Pd(e) => e.push_unchecked(x),
            Trigger::Lstm(e) => e.push_unchecked(x) || force,
            Trigger::Cluster(e) => e.push_unchecked(x).0 || force,
        }
    }
}

/// The refresh rule: a packet at least every `every` ticks (None: only when the codec says).
#[derive(Debug, Clone, Copy, Default)]
struct Refresh {
    every: Option<u32>,
    since: u32,
}

impl Refresh {
    fn new(every: Option<u32>) -> Result<Self> {
        if every == Some(0) {
            return Err(Error::config("refresh", "must be at least 1 tick"));
        }
        Ok(Refresh { every, since: 0 })
    }
    /// Whether this tick must send.
    #[inline]
    fn due(&self) -> bool {
        self.every.is_some_and(|e| self.since + 1 >= e)
    }
    #[inline]
    fn tick(&mut self, sent: bool) {
        self.since = if sent { 0 } else { self.since.saturating_add(1) };
    }
}

/// How a force stream codes a sample beyond the transmit decision.
#[derive(Debug, Clone)]
enum ForceCoding {
    /// The sample itself crosses.
    Sample,
    /// Its latent code crosses; the receiver decodes it.
    Latent { ae: Arc<Autoencoder>, enc: MlpScratch, dec: MlpScratch, code: [f64; MAX_DOF], out: [f64; DOF] },
    /// The predictive scheme: the sample crosses when the prediction is noticeably wrong.
    Predictive { models: Arc<[TreeEnsemble; 3]>, alpha: f64, floor: f64 },
}

impl ForceCoding {
    fn of(codec: &StreamCodec) -> ForceCoding {
        match codec {
            StreamCodec::Autoencoder(ae) => ForceCoding::Latent {
                enc: ae.encoder.new_scratch(),
                dec: ae.decoder.new_scratch(),
                ae: ae.clone(),
                code: [0.0; MAX_DOF],
                out: [0.0; DOF],
            },
            StreamCodec::Predictive { models, alpha, floor } => {
                ForceCoding::Predictive { models: models.clone(), alpha: *alpha, floor: *floor }
            }
            _ => ForceCoding::Sample,
        }
    }
}

/// The force predictor's features: position then velocity.
fn features(x: &[f64; DOF], v: &[f64; DOF]) -> [f64; 2 * DOF] {
    [x[0], x[1], x[2], v[0], v[1], v[2]]
}

fn predict(models: &[TreeEnsemble; 3], f: &[f64; 2 * DOF]) -> [f64; DOF] {
    std::array::from_fn(|a| models[a].predict_unchecked(f))
}

/// Sender of the TOP→OP force stream.
#[derive(Debug, Clone)]
pub struct ForceSender {
    trigger: Trigger,
    coding: ForceCoding,
    codec: CodecId,
    sequence: u32,
    refresh: Refresh,
}

impl ForceSender {
    /// `refresh`: send at least every that many ticks (None: only when the codec says).
    pub fn new(codec: &StreamCodec, refresh: Option<u32>) -> Result<Self> {
        codec.check_force_only("force codec")?;
        Ok(ForceSender {
            trigger: codec.trigger("force codec")?,
            coding: ForceCoding::of(codec),
            codec: codec.id(),
            sequence: 0,
            refresh: Refresh::new(refresh)?,
        })
    }

    /// Packets sent so far.
    pub fn sent(&self) -> u32 {
        self.sequence
    }

    /// One tick (`force` finite, 3 values; `command` the TOP's recovered position and velocity,
    /// which the predictive scheme predicts from): appends a packet to `out` and returns true
    /// when the codec sends this sample. `end` sends it regardless, as the stream's last packet.
    /// `energy`: the energy field of the packet (TDPA) and whether it must go for it alone.
    pub fn push(
        &mut self,
        timestamp_us: u64,
        force: &[f64; DOF],
        command: (&[f64; DOF], &[f64; DOF]),
        end: bool,
        energy: (Option<f64>, bool),
        out: &mut Vec<u8>,
    ) -> bool {
        let due = self.refresh.due() || end || energy.1;
        let fired = match &self.coding {
            ForceCoding::Predictive { models, alpha, floor } => {
                let p = predict(models, &features(command.0, command.1));
                crate::predictive_scheme::noticeable(force, &p, *alpha, *floor) || due
            }
            _ => self.trigger.push(force, due),
        };
        self.refresh.tick(fired);
        if !fired {
            return false;
        }
        let payload: &[f64] = match &mut self.coding {
            ForceCoding::Latent { ae, enc, code, .. } => {
                let d = ae.encoder.output_size();
                ae.encoder.forward(force, enc, &mut code[..d]);
                &code[..d]
            }
            _ => force,
        };
        let stream =
            Stream { codec: self.codec, dof: payload.len() as u8, with_velocity: Some(false), with_energy: None };
        stream
            .write_next(&mut self.sequence, timestamp_us, end, payload, energy.0, out)
            .expect("a finite sample or code makes a packet");
        true
    }
}

/// Receiver of the force stream: the packet check, then a ZOH / FOLP decoder (eq. 2.4 / 2.6),
/// the autoencoder's decoder, or the predictive scheme's own prediction.
#[derive(Debug, Clone)]
pub struct ForceReceiver {
    packets: PacketReceiver,
    decoder: DeadbandDecoder,
    coding: ForceCoding,
    pending: Option<([f64; MAX_DOF], u64)>,
    ended: bool,
    peer_energy: Option<f64>,
}

impl ForceReceiver {
    /// `energy`: the stream's packets carry the energy field (TDPA at both ends); a packet that
    /// does not match is refused as malformed, its reason in the stats' `mismatch`.
    pub fn new(codec: &StreamCodec, energy: bool) -> Result<Self> {
        codec.check_force_only("force codec")?;
        Ok(ForceReceiver {
            packets: PacketReceiver::new(codec.id(), codec.force_values())?.with_energy(energy),
            peer_energy: None,
            decoder: DeadbandDecoder::new(codec.receiver(), DOF)?,
            coding: ForceCoding::of(codec),
            pending: None,
            ended: false,
        })
    }

    /// A datagram for this stream; it reaches the decoder at the next [`ForceReceiver::tick`]
    /// if it is accepted (the newest accepted one wins when several arrive in one tick).
    /// Returns the accepted packet's timestamp.
    pub fn receive(&mut self, bytes: &[u8]) -> Option<u64> {
        let (h, v) = self.packets.accept_with(bytes, false)?;
        let mut p = [0.0; MAX_DOF];
        p[..v.len()].copy_from_slice(v);
        self.pending = Some((p, h.timestamp_us));
        self.ended |= h.end;
        self.peer_energy = h.energy.or(self.peer_energy);
        Some(h.timestamp_us)
    }

    /// The energy field of the newest accepted packet (the sender's cumulative input energy).
    pub fn peer_energy(&self) -> Option<f64> {
        self.peer_energy
    }

    /// The sender's last packet has been accepted.
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// One tick: the force to display, and the timestamp of the packet decoded this tick.
    /// `master` is the OP's own position and velocity, which the predictive scheme predicts from.
    pub fn tick(&mut self, master: (&[f64; DOF], &[f64; DOF])) -> ([f64; DOF], Option<u64>) {
        let pending = self.pending.take();
        let stamp = pending.as_ref().map(|(_, t)| *t);
        let shown = match &mut self.coding {
            ForceCoding::Sample => {
                let out = self.decoder.decode_unchecked(pending.as_ref().map(|(x, _)| &x[..DOF]));
                [out[0], out[1], out[2]]
            }
            ForceCoding::Latent { ae, dec, out, .. } => {
                if let Some((code, _)) = &pending {
                    let d = ae.decoder.input_size();
                    ae.decoder.forward(&code[..d], dec, out);
                }
                *out
            }
            ForceCoding::Predictive { models, .. } => match &pending {
                Some((f, _)) => [f[0], f[1], f[2]],
                None => predict(models, &features(master.0, master.1)),
            },
        };
        (shown, stamp)
    }

    pub fn stats(&self) -> ReceiverStats {
        self.packets.stats()
    }

    /// How many packets the sender sent, once its end packet (the newest) has been accepted.
    pub fn peer_sent(&self) -> Option<u64> {
        if self.ended {
            self.packets.last_sequence().map(|s| s as u64 + 1)
        } else {
            None
        }
    }
}

/// The OP→TOP stream takes flag codecs with a ZOH receiver (eq. 2.7 holds velocity).
fn check_position(codec: &StreamCodec) -> Result<()> {
    if matches!(codec, StreamCodec::Autoencoder(_) | StreamCodec::Predictive { .. }) {
        return Err(Error::config("position codec", "the autoencoder and the predictive scheme code force only"));
    }
    if codec.receiver() == PredictorKind::Folp {
        return Err(Error::config(
            "position codec",
            "the OP→TOP receiver is eq. 2.7, which holds velocity: use a ZOH receiver",
        ));
    }
    Ok(())
}

/// Sender of the OP→TOP stream: position and velocity in one packet, sent when the trigger
/// fires on velocity (Fig. 2.6), or, with a drift bound, when the receiver's eq. 2.7 position
/// (mirrored here, loss-free) has drifted more than that from the measured one.
#[derive(Debug, Clone)]
pub struct PositionSender {
    trigger: Trigger,
    codec: CodecId,
    mirror: PositionRecovery,
    drift_m: f64,
    sequence: u32,
    payload: [f64; 2 * DOF],
    refresh: Refresh,
}

impl PositionSender {
    /// `drift_m`: the largest distance, m, the receiver's recovered position may be from the
    /// measured one before a packet goes regardless of the trigger; `f64::INFINITY` is the
    /// thesis's scheme (no bound), 0 makes a k = 0 loop lossless bit for bit.
    pub fn new(codec: &StreamCodec, drift_m: f64, refresh: Option<u32>, ts: f64) -> Result<Self> {
        check_position(codec)?;
        if drift_m.is_nan() || drift_m < 0.0 {
            return Err(Error::config("drift", format!("must be >= 0 m (inf: no bound), got {drift_m}")));
        }
        Ok(PositionSender {
            trigger: codec.trigger("position codec")?,
            codec: codec.id(),
            mirror: PositionRecovery::new(DOF, ts)?,
            drift_m,
            sequence: 0,
            payload: [0.0; 2 * DOF],
            refresh: Refresh::new(refresh)?,
        })
    }

    pub fn sent(&self) -> u32 {
        self.sequence
    }

    /// One tick with the measured position and velocity (finite): appends a packet to `out` and
    /// returns true when it is sent. `end` marks the stream's last packet.
    /// `energy`: the energy field of the packet (TDPA) and whether it must go for it alone.
    pub fn push(
        &mut self,
        timestamp_us: u64,
        position: &[f64; DOF],
        velocity: &[f64; DOF],
        end: bool,
        energy: (Option<f64>, bool),
        out: &mut Vec<u8>,
    ) -> bool {
        // The trigger runs every tick (its state advances); the mirror steps as the receiver does
        // when nothing arrives, and is re-synced below when a packet goes.
        let due = self.refresh.due() || end || energy.1;
        let fired = self.trigger.push(velocity, due);
        let (x, _) = self.mirror.decode_unchecked(None);
        let drifted = self.drift_m.is_finite() && {
            let d2: f64 = x.iter().zip(position).map(|(a, b)| (a - b) * (a - b)).sum();
            d2.sqrt() > self.drift_m
        };
        let send = fired || drifted;
        self.refresh.tick(send);
        if !send {
            return false;
        }
        self.mirror.decode_unchecked(Some((position, velocity)));
        self.payload[..DOF].copy_from_slice(position);
        self.payload[DOF..].copy_from_slice(velocity);
        let stream = Stream { codec: self.codec, dof: DOF as u8, with_velocity: Some(true), with_energy: None };
        stream
            .write_next(&mut self.sequence, timestamp_us, end, &self.payload, energy.0, out)
            .expect("a finite sample makes a packet");
        true
    }
}

/// Receiver of the OP→TOP stream: the packet check, then eq. 2.7.
#[derive(Debug, Clone)]
pub struct PositionReceiver {
    packets: PacketReceiver,
    recovery: PositionRecovery,
    pending: Option<([f64; 2 * DOF], u64)>,
    ended: bool,
    peer_energy: Option<f64>,
}

impl PositionReceiver {
    /// `energy`: as for [`ForceReceiver::new`].
    pub fn new(codec: &StreamCodec, ts: f64, energy: bool) -> Result<Self> {
        check_position(codec)?;
        Ok(PositionReceiver {
            packets: PacketReceiver::new(codec.id(), DOF)?.with_energy(energy),
            peer_energy: None,
            recovery: PositionRecovery::new(DOF, ts)?,
            pending: None,
            ended: false,
        })
    }

    /// A datagram for this stream (see [`ForceReceiver::receive`]). A packet without velocity
    /// is not this stream's and counts as malformed.
    pub fn receive(&mut self, bytes: &[u8]) -> Option<u64> {
        let (h, v) = self.packets.accept_with(bytes, true)?;
        let mut p = [0.0; 2 * DOF];
        p.copy_from_slice(v);
        self.pending = Some((p, h.timestamp_us));
        self.ended |= h.end;
        self.peer_energy = h.energy.or(self.peer_energy);
        Some(h.timestamp_us)
    }

    /// The energy field of the newest accepted packet (the sender's cumulative input energy).
    pub fn peer_energy(&self) -> Option<f64> {
        self.peer_energy
    }

    /// The sender's last packet has been accepted.
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// One tick: the commanded position and velocity, and the timestamp of the packet decoded
    /// this tick.
    pub fn tick(&mut self) -> ([f64; DOF], [f64; DOF], Option<u64>) {
        let pending = self.pending.take();
        let (x, v) = match &pending {
            Some((p, _)) => self.recovery.decode_unchecked(Some((&p[..DOF], &p[DOF..]))),
            None => self.recovery.decode_unchecked(None),
        };
        ([x[0], x[1], x[2]], [v[0], v[1], v[2]], pending.map(|(_, t)| t))
    }

    pub fn stats(&self) -> ReceiverStats {
        self.packets.stats()
    }

    /// How many packets the sender sent, once its end packet (the newest) has been accepted.
    pub fn peer_sent(&self) -> Option<u64> {
        if self.ended {
            self.packets.last_sequence().map(|s| s as u64 + 1)
        } else {
            None
        }
    }
}
