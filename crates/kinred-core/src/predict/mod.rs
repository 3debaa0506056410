//! Predictors shared by sender and receiver (eq. 2.3–2.6, Fig. 2.2): both sides feed the same
//! transmitted samples into the same predictor, so both know what the receiver displays.

pub mod folp;
pub mod zoh;

use crate::names::named_enum;
use crate::state::{StateReader, StateWriter};
use crate::Result;

named_enum! {
    /// Which predictor runs between packets.
    #[derive(Default)]
    pub enum PredictorKind("predictor") {
        /// Hold the last received sample (eq. 2.4).
        #[default]
        Zoh = "zoh",
        /// Extrapolate the line through the last two received samples (eq. 2.6).
        Folp = "folp",
    }
}

/// The state of a predictor: the last two received samples and the ticks they arrived at.
#[derive(Debug, Clone)]
pub struct Predictor {
    kind: PredictorKind,
    last: Vec<f64>,
    prev: Vec<f64>,
    t_last: u64,
    t_prev: u64,
    received: u64,
}

impl Predictor {
    pub fn new(kind: PredictorKind, dof: usize) -> Self {
        Predictor { kind, last: vec![0.0; dof], prev: vec![0.0; dof], t_last: 0, t_prev: 0, received: 0 }
    }

    pub fn kind(&self) -> PredictorKind {
        self.kind
    }

    /// Number of samples fed since the last reset.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// Feed a transmitted (sender) or received (receiver) sample that belongs to `tick`.
    /// Ticks must increase; a sample for a tick already seen replaces nothing and is ignored.
    #[inline]
    pub fn update(&mut self, sample: &[f64], tick: u64) {
        if self.received > 0 && tick <= self.t_last {
            return;
        }
        std::mem::swap(&mut self.last, &mut self.prev);
        self.last.copy_from_slice(sample);
        self.t_prev = self.t_last;
        self.t_last = tick;
        self.received += 1;
    }

    /// The prediction for `tick` (≥ the last update's tick). Before any update it is `initial`.
    /// FOLP falls back to ZOH until two samples have arrived.
    #[inline]
    pub fn predict_into(&self, tick: u64, initial: &[f64], out: &mut [f64]) {
        match (self.kind, self.received) {
            (_, 0) => out.copy_from_slice(initial),
            (PredictorKind::Zoh, _) | (PredictorKind::Folp, 1) => zoh::zoh(&self.last, out),
            (PredictorKind::Folp, _) => folp::folp(&self.last, self.t_last, &self.prev, self.t_prev, tick, out),
        }
    }

    pub fn reset(&mut self) {
        self.last.fill(0.0);
        self.prev.fill(0.0);
        self.t_last = 0;
        self.t_prev = 0;
        self.received = 0;
    }

    /// Writes the state into a decoder's record ([`crate::state`]): the kind, the last and the
    /// previous received sample, their ticks and the count.
    pub(crate) fn write_state(&self, w: &mut StateWriter) {
        w.text(self.kind.name());
        w.f64s(&self.last);
        w.f64s(&self.prev);
        w.u64(self.t_last);
        w.u64(self.t_prev);
        w.u64(self.received);
    }

    /// A predictor of this one's kind and DoF with the state [`Predictor::write_state`] wrote,
    /// for a decoder at `tick` (every update came before it).
    pub(crate) fn read_state(&self, r: &mut StateReader<'_>, tick: u64) -> Result<Predictor> {
        let kind: PredictorKind =
            r.text("predictor", 16)?.parse().map_err(|_| r.bad("predictor", "unknown predictor"))?;
        r.expect("predictor", kind, self.kind)?;
        let last = r.f64s("predictor.last", self.last.len())?;
        let prev = r.f64s("predictor.prev", self.prev.len())?;
        let (t_last, t_prev, received) =
            (r.u64("predictor.t_last")?, r.u64("predictor.t_prev")?, r.u64("predictor.received")?);
        // the ticks of the two samples are distinct, increasing and before the decoder's
        let ordered = match received {
            0 => true,
            1 => t_prev <= t_last && t_last < tick,
            _ => t_prev < t_last && t_last < tick,
        };
        if !ordered {
            return Err(r.bad("predictor.t_last", format!("ticks {t_prev}, {t_last} out of order before tick {tick}")));
        }
        Ok(Predictor { kind, last, prev, t_last, t_prev, received })
    }
}
