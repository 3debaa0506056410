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
use crate::deadband::{DeadbandConfig, DeadbandDecoder, DeadbandEncoder};
use crate::lstm_codec::LstmEncoder;
use crate::nn::LstmModel;
use crate::packet::{write_packet, CodecId, Header, PacketReceiver, ReceiverStats};
use crate::predict::PredictorKind;
use crate::recovery::PositionRecovery;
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
}

impl StreamCodec {
    /// The id written in every packet of this stream.
    pub fn id(&self) -> CodecId {
        match self {
            StreamCodec::Raw => CodecId::Raw,
            StreamCodec::Pd(cfg) if cfg.predictor == PredictorKind::Folp => CodecId::PdFolp,
            StreamCodec::Pd(_) => CodecId::Pd,
            StreamCodec::Lstm { .. } => CodecId::Lstm,
            StreamCodec::Cluster { .. } => CodecId::Cluster,
        }
    }

    /// What the receiver runs between packets.
    pub fn receiver(&self) -> PredictorKind {
        match self {
            StreamCodec::Raw => PredictorKind::Zoh,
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
        }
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
    #[inline]
    fn push(&mut self, x: &[f64]) -> bool {
        match self {
            Trigger::Raw => true,
            Trigger::Pd(e) => e.push_unchecked(x),
            Trigger::Lstm(e) => e.push_unchecked(x),
            Trigger::Cluster(e) => e.push_unchecked(x).0,
        }
    }
}

/// Sender of the TOP→OP force stream.
#[derive(Debug, Clone)]
pub struct ForceSender {
    trigger: Trigger,
    codec: CodecId,
    sequence: u32,
}

impl ForceSender {
    pub fn new(codec: &StreamCodec) -> Result<Self> {
        Ok(ForceSender { trigger: codec.trigger("force codec")?, codec: codec.id(), sequence: 0 })
    }

    /// Packets sent so far.
    pub fn sent(&self) -> u32 {
        self.sequence
    }

    /// One tick (`force` finite, 3 values): appends a packet to `out` and returns true when the
    /// codec sends this sample. `end` sends it regardless, as the stream's last packet.
    pub fn push(&mut self, timestamp_us: u64, force: &[f64; DOF], end: bool, out: &mut Vec<u8>) -> bool {
        if !self.trigger.push(force) && !end {
            return false;
        }
        let header = Header {
            codec: self.codec,
            dof: DOF as u8,
            with_velocity: false,
            end,
            sequence: self.sequence,
            timestamp_us,
        };
        write_packet(&header, force, out).expect("a finite 3-DoF sample always makes a packet");
        self.sequence = self.sequence.wrapping_add(1);
        true
    }
}

/// Receiver of the force stream: the packet check, then a ZOH / FOLP decoder (eq. 2.4 / 2.6).
#[derive(Debug, Clone)]
pub struct ForceReceiver {
    packets: PacketReceiver,
    decoder: DeadbandDecoder,
    pending: Option<([f64; DOF], u64)>,
    ended: bool,
}

impl ForceReceiver {
    pub fn new(codec: &StreamCodec) -> Result<Self> {
        Ok(ForceReceiver {
            packets: PacketReceiver::new(codec.id(), DOF)?,
            decoder: DeadbandDecoder::new(codec.receiver(), DOF)?,
            pending: None,
            ended: false,
        })
    }

    /// A datagram for this stream; it reaches the decoder at the next [`ForceReceiver::tick`]
    /// if it is accepted (the newest accepted one wins when several arrive in one tick).
    /// Returns the accepted packet's timestamp.
    pub fn receive(&mut self, bytes: &[u8]) -> Option<u64> {
        let (h, v) = self.packets.accept_with(bytes, false)?;
        self.pending = Some(([v[0], v[1], v[2]], h.timestamp_us));
        self.ended |= h.end;
        Some(h.timestamp_us)
    }

    /// The sender's last packet has been accepted.
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// One tick: the force to display, and the timestamp of the packet decoded this tick.
    pub fn tick(&mut self) -> ([f64; DOF], Option<u64>) {
        let pending = self.pending.take();
        let out = self.decoder.decode_unchecked(pending.as_ref().map(|(x, _)| &x[..]));
        ([out[0], out[1], out[2]], pending.map(|(_, t)| t))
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
}

impl PositionSender {
    /// `drift_m`: the largest distance, m, the receiver's recovered position may be from the
    /// measured one before a packet goes regardless of the trigger; `f64::INFINITY` is the
    /// thesis's scheme (no bound), 0 makes a k = 0 loop lossless bit for bit.
    pub fn new(codec: &StreamCodec, drift_m: f64, ts: f64) -> Result<Self> {
        if codec.receiver() == PredictorKind::Folp {
            return Err(Error::config(
                "position codec",
                "the OP→TOP receiver is eq. 2.7, which holds velocity: use a ZOH receiver",
            ));
        }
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
        })
    }

    pub fn sent(&self) -> u32 {
        self.sequence
    }

    /// One tick with the measured position and velocity (finite): appends a packet to `out` and
    /// returns true when it is sent. `end` marks the stream's last packet.
    pub fn push(
        &mut self,
        timestamp_us: u64,
        position: &[f64; DOF],
        velocity: &[f64; DOF],
        end: bool,
        out: &mut Vec<u8>,
    ) -> bool {
        // The trigger runs every tick (its state advances); the mirror steps as the receiver does
        // when nothing arrives, and is re-synced below when a packet goes.
        let fired = self.trigger.push(velocity);
        let (x, _) = self.mirror.decode_unchecked(None);
        let drifted = self.drift_m.is_finite() && {
            let d2: f64 = x.iter().zip(position).map(|(a, b)| (a - b) * (a - b)).sum();
            d2.sqrt() > self.drift_m
        };
        if !(fired || drifted || end) {
            return false;
        }
        self.mirror.decode_unchecked(Some((position, velocity)));
        self.payload[..DOF].copy_from_slice(position);
        self.payload[DOF..].copy_from_slice(velocity);
        let header = Header {
            codec: self.codec,
            dof: DOF as u8,
            with_velocity: true,
            end,
            sequence: self.sequence,
            timestamp_us,
        };
        write_packet(&header, &self.payload, out).expect("a finite 3-DoF sample always makes a packet");
        self.sequence = self.sequence.wrapping_add(1);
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
}

impl PositionReceiver {
    pub fn new(codec: &StreamCodec, ts: f64) -> Result<Self> {
        Ok(PositionReceiver {
            packets: PacketReceiver::new(codec.id(), DOF)?,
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
        Some(h.timestamp_us)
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
