//! Time-domain passivity (TDPA) for the delayed, coded channel of the loop (issue 15).
//!
//! The network between the two sides, with its delays, losses and the codecs in it, is a
//! two-port. Energy enters it where a port's power is positive and leaves where it is negative;
//! it is passive iff what has left never exceeds what has entered. Per tick k (energies in J,
//! cumulative from the start, the pairing of force and step explained below):
//!
//! - **OP port** (master): e_m(k) = −f̃_m(k)·(x_m(k) − x_m(k−1)), the work the hand does against
//!   the force f̃_m it is shown while the master moves one tick: exactly minus the work done on
//!   the hand.
//! - **TOP port** (slave): e_s(k) = f_s(k−1)·(x_r(k) − x_r(k−1)), the force the TOP last measured
//!   (and reported) against the step of the reference x_r its controller tracks.
//!
//! Over a transparent channel the OP shows at tick k the TOP's force of tick k−1 and the TOP
//! takes the master's step of tick k, so e_m + e_s = 0 tick by tick, bit for bit: the one tick by
//! which the OP runs ahead (docs/teleop.md) is the terminations', not the channel's, and a
//! zero-delay raw loop is exactly lossless.
//!
//! **Observer** (Hannaford & Ryu 2002 for one port; the two-port of Ryu & Preusche 2007, Artigas,
//! Ryu & Preusche 2010 and Ryu, Artigas & Preusche 2010). Each side splits its port's energy by
//! sign into its input E_in and output E_out, sends E_in with its packets (the energy field of
//! a version-2 packet, [`crate::packet`]), and keeps Ê_peer, the largest E_in it has received
//! from the other side. Its budget is W = Ê_peer − E_out. E_in never decreases and every value
//! received was true when it was sent, so Ê_peer ≤ the peer's E_in now, whatever the delay; if
//! each side keeps W ≥ 0, the two-port's energy E_in,m − E_out,m + E_in,s − E_out,s ≥ 0. A lost
//! packet only leaves an older, smaller Ê (conservative); the next one carries the total. A
//! duplicate or a late packet changes nothing (the maximum is kept).
//!
//! **Controllers.**
//! - **TOP, admittance type.** Knowing f_s(k−1) before it moves the reference, the TOP moves it
//!   back along the force by c·f_s, with c·‖f_s‖² the deficit of W this step would make: the
//!   step's output is then exactly the budget left, and W ≥ 0 holds at every tick, with no
//!   guard (f_s = 0 makes no output). The corrections accumulate into the reference's offset from
//!   the command, the position drift of TDPA; [`TdpaConfig::drift_gain`] pulls the offset back
//!   towards 0 with the step inside what the controller polices, paid only from the surplus
//!   (as Artigas, Ryu & Preusche's drift compensation; the gain is ours).
//! - **OP, impedance type.** The OP cannot know the step its force will produce before the hand
//!   makes it, so its controller works one tick behind its books (Hannaford & Ryu 2002's
//!   sampled form). Once W < 0 it withholds the channel's force (any force shown may do work on
//!   a hand whose next step is known only from its last velocity; a damper f_m − α·v_m along
//!   that velocity leaked energy in our runs, the master being measured to 1 µm) and shows a
//!   damper −α·v_m, α = −W/(T·‖v_m‖²), which draws the deficit from the hand. What the hand puts
//!   in while the OP is in deficit is kept by the OP to cover it (its budget is then
//!   W = Ê_peer + kept − E_out) instead of being reported to the TOP, so the report
//!   E_in − kept never decreases and the two budgets still sum to the two-port's energy (our
//!   arrangement: without it, a deficit could only wait for the TOP's input). The repaying
//!   damper is capped at [`TdpaConfig::max_damping`] (a device's limit). Below 5 mm/s the last
//!   velocity says little of the next step (the master is measured to 1 µm, 5 µm a tick), and
//!   a force shown could only push the hand: in deficit, a (nearly) still hand is shown no
//!   force. The two-port's energy can therefore dip below 0 by the OP's deficit
//!   of the moment: what it let out in the tick before it saw it, and the prediction's error,
//!   repaid from the next tick; the loop reports the deepest dip (`peak_generated_j`).
//!
//! **With the deadband codecs** (Xu, Schuwerk, Cizmeci & Steinbach 2016): the codec sits inside
//! the two-port; each side books what it applied (the decoded force, the recovered command), so
//! the books hold under PD, FOLP, the LSTM and loss. Energy rides on the codec's packets, so
//! between them Ê goes stale and the controllers act conservatively; a side also sends a packet
//! when its input energy has grown by [`TdpaConfig::energy_step_j`] since the last one it sent
//! (the codec's state following, as a refresh). Xu et al.'s energy prediction (a receiver
//! predicting the peer's energy between packets) is not implemented.

use crate::{Error, Result};

use super::stream::DOF;

/// Settings of the passivity controllers (the defaults are ours, chosen on the loop study of
/// docs/teleop.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TdpaConfig {
    /// The largest damping the OP's controller applies, N·s/m (a haptic device's limit).
    pub max_damping: f64,
    /// A side also sends when its input energy has grown by this much since its last packet, J.
    pub energy_step_j: f64,
    /// Drift compensation, 1/s: each tick the TOP's reference offset is pulled back by
    /// `drift_gain · T` of itself, inside what the controller polices (0: off).
    pub drift_gain: f64,
}

impl Default for TdpaConfig {
    /// 100 N·s/m at most (within what desktop haptic devices render), an energy packet per
    /// 0.1 mJ, drift compensation at 5 /s (without it, on a delayed stiff contact the reference
    /// drifts millimetres out of the surface and the probe stops touching; docs/teleop.md).
    fn default() -> Self {
        TdpaConfig { max_damping: 100.0, energy_step_j: 1e-4, drift_gain: 5.0 }
    }
}

impl TdpaConfig {
    pub fn validate(&self) -> Result<()> {
        let check = |field: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(Error::config(field, format!("must be finite and >= 0, got {v}")))
            }
        };
        check("tdpa max_damping", self.max_damping)?;
        check("tdpa drift_gain", self.drift_gain)?;
        if !(self.energy_step_j.is_finite() && self.energy_step_j > 0.0) {
            return Err(Error::config(
                "tdpa energy_step_j",
                format!("must be finite and > 0 J, got {}", self.energy_step_j),
            ));
        }
        Ok(())
    }
}

/// Whether the loop's channel is made passive.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Passivity {
    /// No controller acts (the observers still book, for the report).
    #[default]
    Off,
    /// The time-domain passivity approach with these settings.
    Tdpa(TdpaConfig),
}

impl Passivity {
    pub fn tdpa() -> Self {
        Passivity::Tdpa(TdpaConfig::default())
    }
    pub fn is_on(&self) -> bool {
        matches!(self, Passivity::Tdpa(_))
    }
    pub fn validate(&self) -> Result<()> {
        match self {
            Passivity::Off => Ok(()),
            Passivity::Tdpa(c) => c.validate(),
        }
    }
}

impl std::str::FromStr for Passivity {
    type Err = Error;
    fn from_str(s: &str) -> Result<Passivity> {
        match s {
            "none" | "off" => Ok(Passivity::Off),
            "tdpa" => Ok(Passivity::tdpa()),
            _ => Err(Error::config("passivity", format!("unknown passivity {s:?} (expected none or tdpa)"))),
        }
    }
}

/// One side's energy books (the passivity observer), J.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Books {
    /// Energy that entered the channel at this port (sent to the peer).
    pub input: f64,
    /// Energy that left it here.
    pub output: f64,
    /// The controller's share: the applied energy minus what the uncontrolled signal would
    /// have booked, summed (≥ 0 when the controller dissipates).
    pub dissipated: f64,
    /// The largest input energy received from the peer (Ê).
    pub peer_input: f64,
    /// Input energy this side kept to cover its own deficit instead of sending it (the OP's;
    /// 0 at the TOP).
    pub kept: f64,
}

impl Books {
    /// The budget W = Ê_peer + kept − E_out (≥ 0: this side has not let out more than it was
    /// sent and kept).
    #[inline]
    pub fn budget(&self) -> f64 {
        self.peer_input + self.kept - self.output
    }

    /// The input energy this side reports to the peer: what entered minus what it kept (never
    /// decreasing).
    #[inline]
    pub fn reported(&self) -> f64 {
        self.input - self.kept
    }

    /// The peer's cumulative input energy from a packet.
    #[inline]
    pub fn receive(&mut self, peer_input: f64) {
        if peer_input > self.peer_input {
            self.peer_input = peer_input;
        }
    }

    /// Books one tick's applied energy `e` (> 0 in, < 0 out) and the controller's share of it.
    #[inline]
    fn book(&mut self, e: f64, raw: f64) {
        if e > 0.0 {
            self.input += e;
        } else {
            self.output -= e;
        }
        self.dissipated += e - raw;
    }
}

#[inline]
fn dot(a: &[f64; DOF], b: &[f64; DOF]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
fn step(now: &[f64; DOF], before: &[f64; DOF]) -> [f64; DOF] {
    [now[0] - before[0], now[1] - before[1], now[2] - before[2]]
}

/// What both sides share: the settings (None: TDPA off, the books still kept), the tick, the
/// books, and the energy last sent (when a packet must go for the energy alone).
#[derive(Debug, Clone)]
struct Observer {
    on: Option<TdpaConfig>,
    ts: f64,
    books: Books,
    reported: f64,
}

impl Observer {
    fn new(passivity: Passivity, ts: f64) -> Result<Self> {
        passivity.validate()?;
        let on = match passivity {
            Passivity::Off => None,
            Passivity::Tdpa(c) => Some(c),
        };
        Ok(Observer { on, ts, books: Books::default(), reported: 0.0 })
    }

    /// The energy field of this side's next packet (None: TDPA off), and whether a packet must
    /// go for the energy alone.
    #[inline]
    fn report(&self) -> (Option<f64>, bool) {
        match self.on {
            None => (None, false),
            Some(c) => {
                let e = self.books.reported();
                (Some(e), e - self.reported >= c.energy_step_j)
            }
        }
    }

    /// A packet with [`Observer::report`]'s energy went.
    #[inline]
    fn sent(&mut self) {
        self.reported = self.books.reported();
    }
}

/// What the OP's observer and controller did in one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct OpPassivity {
    /// The damping applied this tick, N·s/m (0: the controller did not act).
    pub alpha: f64,
    pub books: Books,
}

/// The OP side: the observer of the master port and the impedance-type controller.
#[derive(Debug, Clone)]
pub struct OperatorPassivity {
    obs: Observer,
    last: Option<[f64; DOF]>,
    alpha: f64,
}

/// Below this master speed (5 µm a tick, five steps of the master's 1 µm resolution) the last
/// velocity does not predict the next step, m/s.
const MIN_SPEED: f64 = 5e-3;
/// A deficit of the OP smaller than this is rounding, not energy, J.
const SLACK_J: f64 = 1e-12;

impl OperatorPassivity {
    pub fn new(passivity: Passivity, ts: f64) -> Result<Self> {
        Ok(OperatorPassivity { obs: Observer::new(passivity, ts)?, last: None, alpha: 0.0 })
    }

    /// The peer's input energy from an accepted packet.
    #[inline]
    pub fn receive(&mut self, peer_input: f64) {
        self.obs.books.receive(peer_input);
    }

    /// The force to show, from the decoded force `f` and the master's last measured velocity:
    /// `f` itself while the books are whole (or TDPA is off); in deficit, a damper `−α·v`
    /// (nothing for a still hand).
    #[inline]
    pub fn display(&mut self, f: [f64; DOF], velocity: &[f64; DOF]) -> [f64; DOF] {
        self.alpha = 0.0;
        let Some(cfg) = self.obs.on else { return f };
        let w = self.obs.books.budget();
        if w >= -SLACK_J {
            return f;
        }
        let v2 = dot(velocity, velocity);
        if v2 < MIN_SPEED * MIN_SPEED {
            // a (nearly) still hand: whatever force is shown could only push it and do work on
            // it; show none until the books are whole again
            self.alpha = f64::INFINITY;
            return [0.0; DOF];
        }
        // In deficit: let nothing more out and draw the deficit from the hand. The hand's next
        // step is known only roughly (from the last velocity), and any force shown may do work
        // on it, so the channel's force is withheld and the hand meets only a damper, whose
        // work is negative unless the hand reverses within the tick. What the hand puts in is
        // kept by the OP (see `book`).
        self.alpha = (-w / (self.obs.ts * v2)).min(cfg.max_damping);
        let a = self.alpha;
        [-a * velocity[0], -a * velocity[1], -a * velocity[2]]
    }

    /// After the master moved to `position` under `shown` (the decoded force was `raw`): books
    /// the tick. Returns what this tick did.
    #[inline]
    pub fn book(&mut self, raw: &[f64; DOF], shown: &[f64; DOF], position: &[f64; DOF]) -> OpPassivity {
        if let Some(last) = self.last {
            let d = step(position, &last);
            let e = -dot(shown, &d);
            let books = &mut self.obs.books;
            books.book(e, -dot(raw, &d));
            // In deficit, what the hand puts in is kept here to cover it, not sent to the peer.
            let w = books.budget();
            if self.obs.on.is_some() && e > 0.0 && w < 0.0 {
                books.kept += e.min(-w);
            }
        }
        self.last = Some(*position);
        OpPassivity { alpha: self.alpha, books: self.obs.books }
    }

    /// The energy field of this side's next packet (None: TDPA off), and whether a packet must
    /// go for the energy alone.
    #[inline]
    pub fn report(&self) -> (Option<f64>, bool) {
        self.obs.report()
    }

    /// A packet with [`OperatorPassivity::report`]'s energy went.
    #[inline]
    pub fn sent(&mut self) {
        self.obs.sent();
    }

    pub fn books(&self) -> Books {
        self.obs.books
    }
}

/// What the TOP's observer and controller did in one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TopPassivity {
    /// The admittance correction this tick, m/N (0: the controller did not act).
    pub gain: f64,
    /// The reference's offset from the command (the drift), m.
    pub offset: [f64; DOF],
    pub books: Books,
}

/// The TOP side: the observer of the slave port and the admittance-type controller.
#[derive(Debug, Clone)]
pub struct TeleoperatorPassivity {
    obs: Observer,
    /// The reference of the last tick.
    last: Option<[f64; DOF]>,
    offset: [f64; DOF],
}

impl TeleoperatorPassivity {
    pub fn new(passivity: Passivity, ts: f64) -> Result<Self> {
        Ok(TeleoperatorPassivity { obs: Observer::new(passivity, ts)?, last: None, offset: [0.0; DOF] })
    }

    #[inline]
    pub fn receive(&mut self, peer_input: f64) {
        self.obs.books.receive(peer_input);
    }

    /// The reference the controller tracks, from the recovered command (x_d, v_d) and the force
    /// measured last tick: (x_d + offset, v_d + the offset's change per second); books the tick.
    #[inline]
    pub fn reference(
        &mut self,
        command: &[f64; DOF],
        velocity: &[f64; DOF],
        force: &[f64; DOF],
    ) -> ([f64; DOF], [f64; DOF], TopPassivity) {
        let Some(last) = self.last else {
            self.last = Some(*command);
            return (*command, *velocity, TopPassivity { gain: 0.0, offset: self.offset, books: self.obs.books });
        };
        let before = self.offset;
        let mut gain = 0.0;
        let ts = self.obs.ts;
        if let Some(cfg) = self.obs.on {
            // drift compensation first, so that the controller polices it
            let pull = (cfg.drift_gain * ts).min(1.0);
            for o in &mut self.offset {
                *o -= pull * *o;
            }
        }
        let moved = |offset: &[f64; DOF]| {
            if offset.iter().all(|&o| o == 0.0) {
                *command // untouched (a −0.0 stays −0.0)
            } else {
                [command[0] + offset[0], command[1] + offset[1], command[2] + offset[2]]
            }
        };
        let mut x = moved(&self.offset);
        let raw = dot(force, &step(&x, &last));
        if self.obs.on.is_some() {
            // the output this step would make against what came in, summed as the peer sums its
            // input (so that over a transparent channel the two are equal bit for bit)
            let b = &self.obs.books;
            let w = b.peer_input - (b.output + (-raw).max(0.0)); // kept = 0 here
            let f2 = dot(force, force);
            if w < 0.0 && f2 > 0.0 {
                gain = -w / f2;
                for a in 0..DOF {
                    self.offset[a] += gain * force[a];
                    x[a] = command[a] + self.offset[a];
                }
            }
        }
        let e = dot(force, &step(&x, &last));
        // the controller's share, against the step the command alone would have made
        let uncontrolled = dot(force, &step(&moved(&before), &last));
        self.obs.books.book(e, uncontrolled);
        self.last = Some(x);
        let v = if self.offset == before {
            *velocity
        } else {
            [
                velocity[0] + (self.offset[0] - before[0]) / ts,
                velocity[1] + (self.offset[1] - before[1]) / ts,
                velocity[2] + (self.offset[2] - before[2]) / ts,
            ]
        };
        (x, v, TopPassivity { gain, offset: self.offset, books: self.obs.books })
    }

    /// As [`OperatorPassivity::report`] (the TOP keeps nothing: it reports its whole input).
    #[inline]
    pub fn report(&self) -> (Option<f64>, bool) {
        self.obs.report()
    }

    #[inline]
    pub fn sent(&mut self) {
        self.obs.sent();
    }

    pub fn books(&self) -> Books {
        self.obs.books
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rng(mut s: u64) -> impl FnMut() -> f64 {
        move || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
    }

    #[test]
    fn the_top_controller_keeps_its_budget_at_every_tick_whatever_it_is_sent() {
        // Random forces, commands and peer energies arriving late and out of order: W ≥ 0 at
        // every tick, Ê never decreases, and with TDPA off nothing is changed.
        let mut r = rng(11);
        let mut on = TeleoperatorPassivity::new(Passivity::tdpa(), 1e-3).unwrap();
        let mut off = TeleoperatorPassivity::new(Passivity::Off, 1e-3).unwrap();
        let (mut peer, mut seen) = (0.0, 0.0f64);
        let mut x = [0.0; DOF];
        let mut acted = 0;
        for k in 0..100_000 {
            for a in &mut x {
                *a += 1e-4 * r();
            }
            let f = if r() > -0.2 { [r(), r(), 2.0 * r()] } else { [0.0; DOF] };
            peer += 1e-5 * r().abs();
            if r() > 0.7 {
                let late = peer * (0.5 + 0.5 * r().abs());
                on.receive(late);
                seen = seen.max(late);
            }
            let (xr, _, p) = on.reference(&x, &[0.0; DOF], &f);
            assert!(p.books.budget() >= -1e-12, "tick {k}: {p:?}");
            assert_eq!(p.books.peer_input, seen);
            acted += (p.gain > 0.0) as usize;
            let (xo, vo, _) = off.reference(&x, &[1.0; DOF], &f);
            assert_eq!((xo, vo), (x, [1.0; DOF]));
            assert!(xr.iter().all(|v| v.is_finite()));
        }
        assert!(acted > 1000, "the controller acted {acted} times");
    }

    #[test]
    fn in_deficit_the_op_withholds_the_force_and_repays_from_the_hand() {
        let cfg = TdpaConfig { max_damping: 50.0, ..TdpaConfig::default() };
        let mut op = OperatorPassivity::new(Passivity::Tdpa(cfg), 1e-3).unwrap();
        // the hand moves at 0.1 m/s along x, pushed along x by 1 N while nothing came in: a
        // deficit of the tick's output, 1e-4 J
        op.book(&[0.0; DOF], &[0.0; DOF], &[0.0; DOF]);
        let f = [1.0, 0.5, 0.0];
        op.book(&f, &f, &[1e-4, 0.0, 0.0]);
        assert!((op.books().budget() + 1e-4).abs() < 1e-18);
        // next tick: the force is withheld and a damper α = 1e-4 / (1e-3 · 0.01) = 10 N·s/m
        // draws the deficit from the hand, which the OP keeps: W = 0, nothing reported
        let v = [0.1, 0.0, 0.0];
        let shown = op.display(f, &v);
        assert!((shown[0] + 1.0).abs() < 1e-12 && shown[1] == 0.0 && shown[2] == 0.0, "{shown:?}");
        let p = op.book(&f, &shown, &[2e-4, 0.0, 0.0]);
        assert!((p.alpha - 10.0).abs() < 1e-9, "{p:?}");
        assert!(p.books.budget().abs() < 1e-15 && p.books.reported().abs() < 1e-15, "{p:?}");
        assert!((p.books.kept - 1e-4).abs() < 1e-15 && (p.books.dissipated - 2e-4).abs() < 1e-15, "{p:?}");
        // solvent again: the controller stops
        assert_eq!(op.display(f, &v), f);
        // the damper is capped; a (nearly) still hand in deficit is shown nothing
        op.book(&[100.0, 0.0, 0.0], &[100.0, 0.0, 0.0], &[4e-4, 0.0, 0.0]);
        let shown = op.display([100.0, 0.0, 0.0], &v);
        assert_eq!(op.alpha, 50.0);
        assert!((shown[0] + 5.0).abs() < 1e-12, "{shown:?}");
        assert_eq!(op.display(f, &[1e-3, 0.0, 0.0]), [0.0; DOF]);
        // off: never
        let mut off = OperatorPassivity::new(Passivity::Off, 1e-3).unwrap();
        off.book(&[0.0; DOF], &[0.0; DOF], &[0.0; DOF]);
        off.book(&f, &f, &[1e-4, 0.0, 0.0]);
        assert_eq!(off.display(f, &v), f);
        assert_eq!(off.report(), (None, false));
    }

    #[test]
    fn energy_reports_are_due_by_the_step() {
        let mut op = OperatorPassivity::new(Passivity::tdpa(), 1e-3).unwrap();
        op.book(&[0.0; DOF], &[0.0; DOF], &[0.0; DOF]);
        op.book(&[-1.0, 0.0, 0.0], &[-1.0, 0.0, 0.0], &[0.5e-4, 0.0, 0.0]);
        assert_eq!(op.report(), (Some(0.5e-4), false));
        op.book(&[-1.0, 0.0, 0.0], &[-1.0, 0.0, 0.0], &[1.0e-4, 0.0, 0.0]);
        assert_eq!(op.report(), (Some(1e-4), true));
        op.sent();
        assert_eq!(op.report(), (Some(1e-4), false));
    }

    #[test]
    fn bad_settings_are_refused() {
        for cfg in [
            TdpaConfig { max_damping: -1.0, ..TdpaConfig::default() },
            TdpaConfig { energy_step_j: 0.0, ..TdpaConfig::default() },
            TdpaConfig { drift_gain: f64::NAN, ..TdpaConfig::default() },
        ] {
            assert!(matches!(OperatorPassivity::new(Passivity::Tdpa(cfg), 1e-3), Err(Error::Config { .. })));
        }
        assert!("tdpa".parse::<Passivity>().unwrap().is_on());
        assert!("bogus".parse::<Passivity>().is_err());
    }
}
