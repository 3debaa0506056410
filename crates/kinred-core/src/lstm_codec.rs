//! The LSTM transmit-flag encoder of §2.3: a trained LSTM looks at the recent samples and a
//! sample is sent iff the model's output is > 0 (eq. 3.6); the first sample is always sent, as
//! with PD. The receiver is any hold/extrapolation decoder (ZOH or FOLP, eq. 2.4/2.6), e.g.
//! [`crate::deadband::DeadbandDecoder`].
//!
//! Two modes, fixed by the model file (docs/weights.md):
//! - **window** (the thesis, Table 2.2): the decision at tick t is the LSTM run from a zero
//!   state over the last `timestep` normalised samples (before the window is full, over the
//!   samples seen so far). It is computed as a pipeline of the windows in flight
//!   ([`crate::nn::lstm::WindowPipeline`]): every tick advances all of them by the new sample,
//!   which gives the re-run's output bit for bit at a fraction of its memory traffic.
//! - **streaming**: (h, c) are carried from tick to tick; a decision costs one LSTM step.
//!
//! Everything a tick needs (pipeline, state, scratch) is allocated at construction.

use std::sync::Arc;

use crate::nn::{LstmMode, LstmModel, LstmState, Scratch, WindowPipeline};
use crate::samples::{check_sample, check_samples, MAX_DOF};
use crate::state::{StateReader, StateWriter};
use crate::Result;

/// The kind and version of an [`LstmEncoder`]'s state record ([`crate::state`]).
pub const ENCODER_STATE: (&str, u16) = ("LstmEncoder", 1);

/// The sending side of the LSTM codec: one decision per 1 kHz tick.
#[derive(Debug, Clone)]
pub struct LstmEncoder {
    model: Arc<LstmModel>,
    state: LstmState,
    scratch: Scratch,
    /// Window mode: the windows in flight.
    pipeline: Option<WindowPipeline>,
    /// The normalised current sample.
    current: [f64; MAX_DOF],
    last_output: f64,
    seen: u64,
    sent: u64,
}

impl LstmEncoder {
    /// A fresh encoder for `model` (already validated by its loader).
    pub fn new(model: Arc<LstmModel>) -> Self {
        let pipeline = match model.mode() {
            // the loader checked timestep >= 1
            LstmMode::Window => Some(model.net().new_pipeline(model.timestep()).expect("timestep >= 1")),
            LstmMode::Streaming => None,
        };
        LstmEncoder {
            state: model.new_state(),
            scratch: model.new_scratch(),
            pipeline,
            current: [0.0; MAX_DOF],
            last_output: 0.0,
            seen: 0,
            sent: 0,
            model,
        }
    }

    pub fn model(&self) -> &Arc<LstmModel> {
        &self.model
    }
    pub fn dof(&self) -> usize {
        self.model.input_size()
    }
    pub fn mode(&self) -> LstmMode {
        self.model.mode()
    }

    /// One tick with a checked sample (length D, all finite): true when it is sent.
    pub fn push(&mut self, sample: &[f64]) -> Result<bool> {
        check_sample(sample, self.dof(), self.seen as usize)?;
        Ok(self.push_unchecked(sample))
    }

    /// One tick: true when the model's output is > 0 (eq. 3.6) or this is the first tick.
    /// The caller guarantees `sample.len() == D` and finite values.
    #[inline]
    pub fn push_unchecked(&mut self, sample: &[f64]) -> bool {
        let d = self.model.input_size();
        let out = match self.model.mode() {
            LstmMode::Streaming => {
                let x = &mut self.current[..d];
                self.model.normalise_into(sample, x);
                self.model.step(&mut self.state, x, &mut self.scratch)
            }
            LstmMode::Window => self.window_tick(sample),
        };
        let send = self.seen == 0 || out > 0.0;
        self.last_output = out;
        self.seen += 1;
        self.sent += send as u64;
        send
    }

    /// Advances the windows in flight by the sample; the output of the one ending at it.
    #[inline]
    fn window_tick(&mut self, sample: &[f64]) -> f64 {
        let d = self.model.input_size();
        let x = &mut self.current[..d];
        self.model.normalise_into(sample, x);
        let pipeline = self.pipeline.as_mut().expect("a window encoder has a pipeline");
        self.model.net().pipeline_push(pipeline, x)
    }

    /// The model's raw output at the last tick (0 before the first).
    pub fn last_output(&self) -> f64 {
        self.last_output
    }

    /// Whole signal (row-major N × D): the same decisions as N pushes, appended to `flags`.
    pub fn encode_into(&mut self, samples: &[f64], flags: &mut Vec<bool>) -> Result<()> {
        check_samples(samples, self.dof(), "samples")?;
        flags.reserve(samples.len() / self.dof());
        for x in samples.chunks_exact(self.dof()) {
            flags.push(self.push_unchecked(x));
        }
        Ok(())
    }

    /// As [`LstmEncoder::encode_into`], also appending the model's raw output of every tick.
    pub fn encode_outputs_into(
        &mut self,
        samples: &[f64],
        flags: &mut Vec<bool>,
        outputs: &mut Vec<f64>,
    ) -> Result<()> {
        let n = check_samples(samples, self.dof(), "samples")?;
        flags.reserve(n);
        outputs.reserve(n);
        for x in samples.chunks_exact(self.dof()) {
            flags.push(self.push_unchecked(x));
            outputs.push(self.last_output);
        }
        Ok(())
    }

    /// Ticks pushed and samples sent since construction or the last reset.
    pub fn seen(&self) -> u64 {
        self.seen
    }
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// The running state as a record ([`crate::state`], [`ENCODER_STATE`]): the model's mode and
    /// sizes (checked on import), the ticks seen, the samples sent, the last output, then
    /// (streaming) every layer's h and c or (window) the windows in flight.
    pub fn export_state(&self) -> Vec<u8> {
        let m = &self.model;
        let mut w = StateWriter::new(ENCODER_STATE.0, ENCODER_STATE.1);
        w.text(m.mode().name());
        for n in [m.input_size(), m.hidden_size(), m.num_layers(), m.timestep()] {
            w.u64(n as u64);
        }
        w.u64(self.seen);
        w.u64(self.sent);
        w.f64(self.last_output);
        match &self.pipeline {
            Some(p) => p.write_state(&mut w),
            None => self.state.write_state(&mut w),
        }
        w.finish()
    }

    /// Continues from a state [`LstmEncoder::export_state`] wrote for an encoder of a model of
    /// this mode and these sizes (the same model, for the same decisions): the next push
    /// decides as the exporting encoder's next push would, bit for bit on the same CPU. Another
    /// record is an [`Error::Config`](crate::Error::Config) on `state`, and this encoder is
    /// unchanged.
    pub fn import_state(&mut self, bytes: &[u8]) -> Result<()> {
        let m = self.model.clone();
        let mut r = StateReader::new(bytes, ENCODER_STATE.0, &[ENCODER_STATE.1])?;
        let mode: LstmMode = r.text("mode", 16)?.parse().map_err(|e| r.bad("mode", e))?;
        r.expect("mode", mode, m.mode())?;
        let sizes = [r.u64("input_size")?, r.u64("hidden_size")?, r.u64("num_layers")?, r.u64("timestep")?];
        let want = [m.input_size(), m.hidden_size(), m.num_layers(), m.timestep()].map(|n| n as u64);
        r.expect("sizes (input, hidden, layers, timestep)", sizes, want)?;
        let (seen, sent, last_output) = (r.u64("seen")?, r.u64("sent")?, r.f64("last_output")?);
        if sent > seen || (seen > 0 && sent == 0) {
            return Err(r.bad("sent", format!("{sent} sent of {seen} seen (the first is always sent)")));
        }
        let (state, pipeline) = match &self.pipeline {
            Some(p) => {
                let p = p.read_state(&mut r)?;
                if p.ticks() != seen {
                    return Err(r.bad("pipeline.tick", format!("{} windows begun, {seen} ticks seen", p.ticks())));
                }
                (self.state.clone(), Some(p))
            }
            None => (self.state.read_state(&mut r)?, None),
        };
        r.finish()?;
        (self.state, self.pipeline, self.seen, self.sent, self.last_output) =
            (state, pipeline, seen, sent, last_output);
        Ok(())
    }

    /// Back to a fresh encoder, keeping the allocations.
    pub fn reset(&mut self) {
        self.state.reset();
        if let Some(p) = self.pipeline.as_mut() {
            p.reset();
        }
        self.current = [0.0; MAX_DOF];
        self.last_output = 0.0;
        self.seen = 0;
        self.sent = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::weights::tests::model_json;
    use crate::Error;

    fn model(d: usize, h: usize, layers: usize, mode: &str, timestep: usize) -> Arc<LstmModel> {
        Arc::new(LstmModel::from_json_str(&model_json(d, h, layers, mode, timestep).to_string(), "m.json").unwrap())
    }

    fn signal(n: usize, d: usize) -> Vec<f64> {
        (0..n * d).map(|i| ((i / d) as f64 * 0.07 * (1 + i % d) as f64).sin() * (1.0 + (i % d) as f64)).collect()
    }

    /// Runs a fresh state over `rows` (raw samples) and returns the last output.
    fn fresh_run(m: &LstmModel, rows: &[f64]) -> f64 {
        let d = m.input_size();
        let mut st = m.new_state();
        let mut sc = m.new_scratch();
        let mut x = vec![0.0; d];
        let mut out = f64::NAN;
        for r in rows.chunks(d) {
            m.normalise_into(r, &mut x);
            out = m.step(&mut st, &x, &mut sc);
        }
        out
    }

    #[test]
    fn window_mode_reruns_the_last_timestep_samples() {
        // T = 7 over 40 samples: the pipeline wraps several times, and 7 does not divide 40
        let (d, t) = (3, 7);
        let m = model(d, 5, 2, "window", t);
        let x = signal(40, d);
        let mut enc = LstmEncoder::new(m.clone());
        for i in 0..40 {
            enc.push(&x[i * d..(i + 1) * d]).unwrap();
            let from = (i + 1).saturating_sub(t);
            let want = fresh_run(&m, &x[from * d..(i + 1) * d]);
            assert_eq!(enc.last_output(), want, "tick {i}");
        }
    }

    #[test]
    fn streaming_mode_carries_the_state() {
        let d = 2;
        let m = model(d, 6, 2, "streaming", 50);
        let x = signal(120, d);
        let mut enc = LstmEncoder::new(m.clone());
        let (mut flags, mut outs) = (Vec::new(), Vec::new());
        enc.encode_outputs_into(&x, &mut flags, &mut outs).unwrap();
        for i in 0..120 {
            // streaming over the whole prefix from a zero state, not over a window
            assert_eq!(outs[i], fresh_run(&m, &x[..(i + 1) * d]), "tick {i}");
        }
        // and it is not window mode: a run over the last 10 samples only differs (over 50 or
        // more, these small weights forget the older ones to the last f32 bit)
        assert_ne!(outs[119], fresh_run(&m, &x[110 * d..120 * d]));
    }

    #[test]
    fn window_equals_fresh_streaming_over_the_last_t() {
        let d = 1;
        let t = 12;
        let w = LstmModel::from_json_str(&model_json(d, 4, 1, "window", t).to_string(), "w.json").unwrap();
        let s = LstmModel::from_json_str(&model_json(d, 4, 1, "streaming", t).to_string(), "s.json").unwrap();
        let x = signal(50, d);
        let mut enc_w = LstmEncoder::new(Arc::new(w));
        for i in 0..50 {
            enc_w.push(&x[i..i + 1]).unwrap();
            let mut enc_s = LstmEncoder::new(Arc::new(s.clone()));
            let from = (i + 1).saturating_sub(t);
            let mut f = Vec::new();
            let mut o = Vec::new();
            enc_s.encode_outputs_into(&x[from..i + 1], &mut f, &mut o).unwrap();
            assert_eq!(enc_w.last_output(), *o.last().unwrap(), "tick {i}");
        }
    }

    #[test]
    fn flags_follow_the_sign_and_the_first_is_sent() {
        for mode in ["window", "streaming"] {
            let m = model(3, 8, 2, mode, 10);
            let x = signal(200, 3);
            let mut enc = LstmEncoder::new(m);
            let (mut flags, mut outs) = (Vec::new(), Vec::new());
            enc.encode_outputs_into(&x, &mut flags, &mut outs).unwrap();
            assert!(flags[0]);
            for i in 1..200 {
                assert_eq!(flags[i], outs[i] > 0.0, "{mode} tick {i}");
            }
            assert_eq!(enc.sent() as usize, flags.iter().filter(|f| **f).count());
            assert_eq!(enc.seen(), 200);
            // a model whose output is always ≤ 0 still sends the first sample
            let mut v = model_json(1, 2, 1, mode, 5);
            v["head"]["weight"] = serde_json::json!([[0.0, 0.0]]);
            v["head"]["bias"] = serde_json::json!([-1.0]);
            let mut quiet = LstmEncoder::new(Arc::new(LstmModel::from_json_str(&v.to_string(), "q").unwrap()));
            let f: Vec<bool> = (0..20).map(|i| quiet.push(&[i as f64]).unwrap()).collect();
            assert_eq!(f.iter().filter(|s| **s).count(), 1);
            assert!(f[0]);
            assert_eq!(quiet.last_output(), -1.0);
        }
    }

    #[test]
    fn push_equals_encode_into_in_any_chunking() {
        for mode in ["window", "streaming"] {
            let m = model(3, 5, 2, mode, 9);
            let x = signal(150, 3);
            let mut a = LstmEncoder::new(m.clone());
            let pushed: Vec<bool> = x.chunks(3).map(|s| a.push(s).unwrap()).collect();
            let mut b = LstmEncoder::new(m.clone());
            let mut whole = Vec::new();
            b.encode_into(&x, &mut whole).unwrap();
            let mut c = LstmEncoder::new(m);
            let mut chunked = Vec::new();
            for part in x.chunks(3 * 11) {
                c.encode_into(part, &mut chunked).unwrap();
            }
            assert_eq!(pushed, whole, "{mode}");
            assert_eq!(pushed, chunked, "{mode}");
            assert_eq!(a.last_output(), c.last_output());
        }
    }

    #[test]
    fn reset_equals_fresh() {
        for mode in ["window", "streaming"] {
            let m = model(2, 4, 2, mode, 6);
            let x = signal(80, 2);
            let mut enc = LstmEncoder::new(m.clone());
            let (mut f1, mut o1) = (Vec::new(), Vec::new());
            enc.encode_outputs_into(&x, &mut f1, &mut o1).unwrap();
            enc.reset();
            assert_eq!((enc.seen(), enc.sent(), enc.last_output()), (0, 0, 0.0));
            let (mut f2, mut o2) = (Vec::new(), Vec::new());
            enc.encode_outputs_into(&x, &mut f2, &mut o2).unwrap();
            assert_eq!(f1, f2, "{mode}");
            assert_eq!(o1, o2, "{mode}");
        }
    }

    #[test]
    fn rejects_bad_samples() {
        let mut enc = LstmEncoder::new(model(3, 4, 1, "window", 5));
        assert!(matches!(enc.push(&[1.0, 2.0]), Err(Error::Shape(_))));
        assert!(matches!(enc.push(&[1.0, f64::INFINITY, 2.0]), Err(Error::NonFinite { index: 0, .. })));
        let mut f = Vec::new();
        assert!(matches!(enc.encode_into(&[1.0, 2.0, 3.0, 4.0], &mut f), Err(Error::Shape(_))));
        assert!(matches!(
            enc.encode_into(&[1.0, 2.0, 3.0, 4.0, f64::NAN, 6.0], &mut f),
            Err(Error::NonFinite { index: 1, .. })
        ));
        // nothing was consumed by the rejected calls
        assert_eq!(enc.seen(), 0);
        assert!(f.is_empty());
    }

    #[test]
    fn model_is_send_sync_and_encoder_send() {
        fn send_sync<T: Send + Sync>() {}
        fn send<T: Send>() {}
        send_sync::<LstmModel>();
        send_sync::<Arc<LstmModel>>();
        send::<LstmEncoder>();
    }

    #[test]
    fn an_imported_state_continues_as_the_exporting_encoder() {
        use crate::state::assert_refused;
        for (mode, t) in [("streaming", 20), ("window", 7)] {
            let m = model(3, 5, 2, mode, t);
            let x = signal(60, 3);
            let (head, tail) = x.split_at(3 * 23);
            let mut a = LstmEncoder::new(m.clone());
            let mut flags = Vec::new();
            a.encode_into(head, &mut flags).unwrap();
            let mut b = LstmEncoder::new(m.clone());
            b.import_state(&a.export_state()).unwrap();
            assert_eq!(b.export_state(), a.export_state());
            for r in tail.chunks(3) {
                assert_eq!(a.push(r).unwrap(), b.push(r).unwrap());
                assert_eq!(a.last_output().to_bits(), b.last_output().to_bits(), "{mode}");
            }
            assert_eq!((a.seen(), a.sent()), (b.seen(), b.sent()));
            let st = a.export_state();
            assert_refused(LstmEncoder::new(model(3, 4, 2, mode, t)).import_state(&st), "sizes");
            let other = if mode == "window" { "streaming" } else { "window" };
            assert_refused(LstmEncoder::new(model(3, 5, 2, other, t)).import_state(&st), "mode");
            let mut fresh = LstmEncoder::new(m);
            assert_refused(fresh.import_state(&st[..st.len() - 3]), "truncated");
            assert_eq!(fresh.seen(), 0);
        }
    }

    #[test]
    fn a_shipped_model_written_back_decides_the_same_bit_for_bit() {
        for name in ["lstm_velocity_window.json", "lstm_force_streaming.json"] {
            let m = Arc::new(LstmModel::load(crate::shipped_model(name)).unwrap());
            let back = Arc::new(LstmModel::from_json_str(&m.to_json(), name).unwrap());
            assert_eq!(back, m);
            assert_eq!(back.to_json(), m.to_json());
            let x = signal(300, m.input_size());
            let (mut fa, mut oa, mut fb, mut ob) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            LstmEncoder::new(m).encode_outputs_into(&x, &mut fa, &mut oa).unwrap();
            LstmEncoder::new(back).encode_outputs_into(&x, &mut fb, &mut ob).unwrap();
            assert_eq!(fa, fb);
            assert_eq!(
                oa.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                ob.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
        }
    }
}
