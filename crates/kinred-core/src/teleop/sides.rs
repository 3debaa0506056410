//! The two ends of the bilateral loop, one 1 kHz tick at a time, the same code whether the
//! datagrams cross the emulated channel ([`super::closed_loop`]) or a UDP socket
//! ([`super::udp`]).
//!
//! - **Operator side (OP, master).** The hand moves the master device. It is either a pure
//!   position source (the recording's or the simulator's measured track, as the thesis's
//!   open-loop evaluation assumes) or an arm impedance pulled along that track and pushed by the
//!   displayed force: m_h·a = K_h·(x_track − x_h) + B_h·(v_track − v_h) + F_displayed, measured
//!   to 1 µm with eq. 3.1's velocity. The position sender codes (x, v); the force receiver
//!   decodes what the operator feels.
//! - **Teleoperator side (TOP, slave).** The position receiver recovers the command by eq. 2.7;
//!   a PD position controller drives the probe, a point mass pushed by the controller and by
//!   the environment: m·a = K_p·(x_d − x) + K_d·(v_d − v) + F_env (semi-implicit Euler at the
//!   tick). The environment is the simulator's surface ([`crate::sim::env::Surface`]) rendered
//!   at the probe's state; the force sensor reports it to 1 mN, exactly 0 in free air (as the
//!   simulator's recordings do), and the force sender codes it.

use crate::samples::MAX_DOF;
use crate::sim::env::Surface;
use crate::sim::MaterialParams;
use crate::{Error, Result};

use super::stream::{ForceReceiver, ForceSender, PositionReceiver, PositionSender, StreamCodec, DOF};
use super::tdpa::{OpPassivity, OperatorPassivity, Passivity, TeleoperatorPassivity, TopPassivity};

/// How the operator's hand moves the master.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hand {
    /// The master follows the given track exactly (position source).
    Track,
    /// An arm impedance pulled along the track and pushed by the displayed force.
    Impedance { mass: f64, stiffness: f64, damping: f64 },
}

impl Hand {
    /// A hand of 0.3 kg held at 1000 N/m with 20 N·s/m (within the ranges reported for a
    /// relaxed-to-firm grip on a stylus; a choice, see docs/teleop.md).
    pub const DEFAULT_IMPEDANCE: Hand = Hand::Impedance { mass: 0.3, stiffness: 1000.0, damping: 20.0 };
    /// A light grip: 0.2 kg held at 200 N/m with 2 N·s/m, our choice at the soft, lightly damped
    /// end of identified arm models (docs/teleop.md), under which a delayed stiff contact goes
    /// unstable.
    pub const LIGHT_GRIP: Hand = Hand::Impedance { mass: 0.2, stiffness: 200.0, damping: 2.0 };
}

/// The teleoperator's probe and its position controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slave {
    /// kg.
    pub mass: f64,
    /// Controller stiffness K_p, N/m.
    pub kp: f64,
    /// Controller damping K_d, N·s/m.
    pub kd: f64,
}

impl Default for Slave {
    /// 0.1 kg under K_p = 3000 N/m, K_d = 30 N·s/m: damping ratio 0.87, settling in about 20 ms,
    /// stable at 1 kHz against the stiffest material (ω·Ts ≈ 0.2).
    fn default() -> Self {
        Slave { mass: 0.1, kp: 3000.0, kd: 30.0 }
    }
}

fn positive(field: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::config(field, format!("must be finite and > 0, got {v}")))
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::config(field, format!("must be finite and >= 0, got {v}")))
    }
}

impl Slave {
    pub fn validate(&self) -> Result<()> {
        positive("slave mass", self.mass)?;
        non_negative("slave kp", self.kp)?;
        non_negative("slave kd", self.kd)
    }
}

impl Hand {
    pub fn validate(&self) -> Result<()> {
        if let Hand::Impedance { mass, stiffness, damping } = *self {
            positive("hand mass", mass)?;
            non_negative("hand stiffness", stiffness)?;
            non_negative("hand damping", damping)?;
        }
        Ok(())
    }
}

/// Where the physics of one tick stand: a point mass.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Body {
    pub x: [f64; DOF],
    pub v: [f64; DOF],
}

impl Body {
    /// Semi-implicit Euler: v += Ts·F/m, then x += Ts·v.
    #[inline]
    pub(crate) fn step(&mut self, force: [f64; DOF], mass: f64, ts: f64) {
        for ((v, x), f) in self.v.iter_mut().zip(&mut self.x).zip(force) {
            *v += ts * f / mass;
            *x += ts * *v;
        }
    }
}

/// The master as the hand moves it (shared by the coded and the uncoded loop).
#[derive(Debug, Clone)]
pub(crate) struct Master {
    hand: Hand,
    ts: f64,
    body: Body,
    prev_track: Option<[f64; DOF]>,
    prev_measured: Option<[f64; DOF]>,
}

impl Master {
    pub(crate) fn new(hand: Hand, ts: f64) -> Self {
        Master { hand, ts, body: Body::default(), prev_track: None, prev_measured: None }
    }

    /// One tick: the track's position and velocity, and the force displayed this tick; returns
    /// the master's measured position and velocity.
    #[inline]
    pub(crate) fn tick(
        &mut self,
        track_x: [f64; DOF],
        track_v: [f64; DOF],
        felt: [f64; DOF],
    ) -> ([f64; DOF], [f64; DOF]) {
        match self.hand {
            Hand::Track => (track_x, track_v),
            Hand::Impedance { mass, stiffness, damping } => {
                if self.prev_track.is_none() {
                    self.body.x = track_x;
                }
                self.prev_track = Some(track_x);
                let f = [0, 1, 2].map(|a| {
                    stiffness * (track_x[a] - self.body.x[a]) + damping * (track_v[a] - self.body.v[a]) + felt[a]
                });
                self.body.step(f, mass, self.ts);
                // Measured to 1 µm; velocity by eq. 3.1 (0 on the first tick).
                let x = self.body.x.map(|p| (p * 1e6).round() / 1e6);
                let v = match self.prev_measured {
                    Some(prev) => [0, 1, 2].map(|a| (x[a] - prev[a]) / self.ts),
                    None => [0.0; DOF],
                };
                self.prev_measured = Some(x);
                (x, v)
            }
        }
    }
}

/// The slave probe, its controller and the environment (shared by both loops).
#[derive(Debug, Clone)]
pub(crate) struct Plant {
    slave: Slave,
    ts: f64,
    body: Body,
    surface: Surface,
    started: bool,
}

impl Plant {
    pub(crate) fn new(slave: Slave, material: MaterialParams, ts: f64) -> Self {
        Plant { slave, ts, body: Body::default(), surface: Surface::new(material, 1.0 / ts), started: false }
    }

    /// One tick towards the command (x_d, v_d): returns the probe's position and the measured
    /// force (1 mN, exactly 0 out of contact). Before the first command the probe waits where the
    /// first command will put it.
    #[inline]
    pub(crate) fn tick(&mut self, xd: [f64; DOF], vd: [f64; DOF], commanded: bool) -> ([f64; DOF], [f64; DOF]) {
        if !self.started {
            if !commanded {
                return ([0.0; DOF], [0.0; DOF]);
            }
            self.body.x = xd;
            self.started = true;
        }
        let contact = self.surface.render_measured(self.body.x, self.body.v);
        let Slave { mass, kp, kd } = self.slave;
        let f = [0, 1, 2].map(|a| kp * (xd[a] - self.body.x[a]) + kd * (vd[a] - self.body.v[a]) + contact.force[a]);
        let measured = if contact.force[2] > 0.0 { contact.force.map(|c| (c * 1e3).round() / 1e3) } else { [0.0; DOF] };
        let at = self.body.x;
        self.body.step(f, mass, self.ts);
        (at, measured)
    }
}

/// What the OP did in one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpTick {
    /// Force displayed to the operator (the force decoder's output, through the passivity
    /// controller when TDPA is on), N.
    pub felt: [f64; DOF],
    /// The force decoder's output before the controller, N.
    pub decoded_force: [f64; DOF],
    /// The observer's books and the controller's damping after this tick.
    pub passivity: OpPassivity,
    /// The master's measured position, m, and velocity, m/s.
    pub position: [f64; DOF],
    pub velocity: [f64; DOF],
    /// A position packet was sent (appended to the output buffer).
    pub sent: bool,
    /// Timestamp of the force packet decoded this tick.
    pub decoded: Option<u64>,
}

/// The operator side; see the module's documentation.
#[derive(Debug, Clone)]
pub struct OperatorSide {
    master: Master,
    sender: PositionSender,
    receiver: ForceReceiver,
    passivity: OperatorPassivity,
    last: ([f64; DOF], [f64; DOF]),
}

impl OperatorSide {
    /// `refresh`: the position stream sends at least every that many ticks (None: only when
    /// its codec says). `passivity`: the TDPA observer and controller of this end
    /// ([`super::tdpa`]); both ends must agree.
    pub fn new(
        position: &StreamCodec,
        force: &StreamCodec,
        hand: Hand,
        drift_m: f64,
        refresh: Option<u32>,
        passivity: Passivity,
        ts: f64,
    ) -> Result<Self> {
        hand.validate()?;
        Ok(OperatorSide {
            master: Master::new(hand, ts),
            sender: PositionSender::new(position, drift_m, refresh, ts)?,
            receiver: ForceReceiver::new(force, passivity.is_on())?,
            passivity: OperatorPassivity::new(passivity, ts)?,
            last: ([0.0; DOF], [0.0; DOF]),
        })
    }

    /// A datagram from the TOP; returns its timestamp when it is accepted.
    pub fn receive(&mut self, bytes: &[u8]) -> Option<u64> {
        let t = self.receiver.receive(bytes)?;
        if let Some(e) = self.receiver.peer_energy() {
            self.passivity.receive(e);
        }
        Some(t)
    }

    /// One tick: decode the force, move the master along the track (finite values), code its
    /// position; a packet, if any, is appended to `out`. `end` sends the stream's last packet.
    pub fn tick(
        &mut self,
        now_us: u64,
        track_x: [f64; DOF],
        track_v: [f64; DOF],
        end: bool,
        out: &mut Vec<u8>,
    ) -> OpTick {
        // The predictive scheme predicts from the master's state as the operator feels it: the
        // last measured one (this tick's is measured after the force is displayed).
        let (decoded_force, decoded) = self.receiver.tick((&self.last.0, &self.last.1));
        let felt = self.passivity.display(decoded_force, &self.last.1);
        let (position, velocity) = self.master.tick(track_x, track_v, felt);
        self.last = (position, velocity);
        let passivity = self.passivity.book(&decoded_force, &felt, &position);
        let sent = self.sender.push(now_us, &position, &velocity, end, self.passivity.report(), out);
        if sent {
            self.passivity.sent();
        }
        OpTick { felt, decoded_force, passivity, position, velocity, sent, decoded }
    }

    pub fn position_sent(&self) -> u32 {
        self.sender.sent()
    }
    /// The passivity observer's books.
    pub fn books(&self) -> super::tdpa::Books {
        self.passivity.books()
    }
    /// The TOP's last packet has arrived.
    pub fn ended(&self) -> bool {
        self.receiver.ended()
    }
    pub fn force_stats(&self) -> crate::packet::ReceiverStats {
        self.receiver.stats()
    }
    /// The TOP's sent count, once its end packet has arrived.
    pub fn peer_sent(&self) -> Option<u64> {
        self.receiver.peer_sent()
    }
}

/// What the TOP did in one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopTick {
    /// The reference the controller tracked: the command after eq. 2.7, moved by the passivity
    /// controller when TDPA is on, m and m/s.
    pub command: [f64; DOF],
    pub command_velocity: [f64; DOF],
    /// The observer's books, the controller's gain and the reference's drift after this tick.
    pub passivity: TopPassivity,
    /// The probe's position, m, and the measured force, N.
    pub probe: [f64; DOF],
    pub force: [f64; DOF],
    /// A force packet was sent (appended to the output buffer).
    pub sent: bool,
    /// Timestamp of the position packet decoded this tick.
    pub decoded: Option<u64>,
}

/// The teleoperator side; see the module's documentation.
#[derive(Debug, Clone)]
pub struct TeleoperatorSide {
    receiver: PositionReceiver,
    plant: Plant,
    sender: ForceSender,
    passivity: TeleoperatorPassivity,
    /// The force measured last tick (the one the passivity books pair with this tick's step).
    force: [f64; DOF],
    commanded: bool,
}

impl TeleoperatorSide {
    /// `refresh`: the force stream sends at least every that many ticks (None: only when its
    /// codec says). `passivity`: as for [`OperatorSide::new`].
    pub fn new(
        position: &StreamCodec,
        force: &StreamCodec,
        slave: Slave,
        material: MaterialParams,
        refresh: Option<u32>,
        passivity: Passivity,
        ts: f64,
    ) -> Result<Self> {
        slave.validate()?;
        Ok(TeleoperatorSide {
            receiver: PositionReceiver::new(position, ts, passivity.is_on())?,
            plant: Plant::new(slave, material, ts),
            sender: ForceSender::new(force, refresh)?,
            passivity: TeleoperatorPassivity::new(passivity, ts)?,
            force: [0.0; DOF],
            commanded: false,
        })
    }

    /// A datagram from the OP; returns its timestamp when it is accepted.
    pub fn receive(&mut self, bytes: &[u8]) -> Option<u64> {
        let t = self.receiver.receive(bytes)?;
        if let Some(e) = self.receiver.peer_energy() {
            self.passivity.receive(e);
        }
        Some(t)
    }

    /// The OP's last packet has arrived.
    pub fn ended(&self) -> bool {
        self.receiver.ended()
    }

    /// One tick: recover the command, move the probe, measure and code the force; a packet, if
    /// any, is appended to `out`. `end` sends the stream's last packet.
    pub fn tick(&mut self, now_us: u64, end: bool, out: &mut Vec<u8>) -> TopTick {
        let (recovered, recovered_velocity, decoded) = self.receiver.tick();
        self.commanded |= decoded.is_some();
        let (command, command_velocity, passivity) = if self.commanded {
            self.passivity.reference(&recovered, &recovered_velocity, &self.force)
        } else {
            (recovered, recovered_velocity, TopPassivity::default())
        };
        let (probe, force) = self.plant.tick(command, command_velocity, self.commanded);
        self.force = force;
        let sent = (self.commanded || end)
            && self.sender.push(now_us, &force, (&recovered, &recovered_velocity), end, self.passivity.report(), out);
        if sent {
            self.passivity.sent();
        }
        TopTick { command, command_velocity, passivity, probe, force, sent, decoded }
    }

    pub fn force_sent(&self) -> u32 {
        self.sender.sent()
    }
    /// The passivity observer's books.
    pub fn books(&self) -> super::tdpa::Books {
        self.passivity.books()
    }
    pub fn position_stats(&self) -> crate::packet::ReceiverStats {
        self.receiver.stats()
    }
    /// The OP's sent count, once its end packet has arrived.
    pub fn peer_sent(&self) -> Option<u64> {
        self.receiver.peer_sent()
    }
}

const _: () = assert!(DOF <= MAX_DOF);
