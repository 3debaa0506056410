//! One evaluation of a codec over a whole signal: the spec ([`CodecSpec`]) runs sender and
//! loss-free receiver, then every measure is taken — HPW-PSNR per sample, its mean and window
//! summary (eq. 3.2–3.4), rate (eq. 3.5), bits (eq. 4.11, or what the codec really sends),
//! packets, the tracking error, the perceptual misses of a flag codec, and for the predictive
//! scheme (eq. 2.64–2.66) its updates and predictive rates (eq. 5.15–5.16).
//!
//! What a codec needs beyond its options comes in [`Parts`]: the models (LSTM, codebook,
//! autoencoder, force models) and what was fitted outside the core (scikit-learn's cluster
//! labels, PCA's bases, umap-learn's embedding and its reconstruction network).

pub mod runs;

use std::sync::Arc;

pub use runs::{reconstruct, run_deadband, run_position_velocity, CodecRun};

use crate::cluster::{self, Codebook, Receiver};
use crate::codec_spec::{CodecSpec, ForcePredictorKind, Recovery};
use crate::deadband::DeadbandConfig;
use crate::drt::{run_networks, run_pca, DrtRun};
use crate::gbdt::TreeEnsemble;
use crate::lstm_codec::LstmEncoder;
use crate::metrics::{
    bits, deadband_misses, hpw_psnr, hpw_psnr_mean, predictive_rate, tracking_error, transmission_rate, window_summary,
    DeadbandMisses, HpwParams, TrackingError, WindowSummary,
};
use crate::nn::mlp::{Autoencoder, Mlp};
use crate::nn::LstmModel;
use crate::predict::PredictorKind;
use crate::predictive_scheme::{run_predictive, ForcePredictor, AXES, FEATURES};
use crate::samples::check_samples;
use crate::{Error, Result};

/// The signal a codec codes, and what travels beside it.
#[derive(Debug, Clone, Copy)]
pub struct Signal<'a> {
    /// Row-major N × `dof`: the coded signal (force for the predictive scheme).
    pub samples: &'a [f64],
    pub dof: usize,
    /// Velocity, N × `dof`: beside position for eq. 2.7's recovery; N × 3 beside force for the
    /// predictive scheme.
    pub velocity: Option<&'a [f64]>,
    /// Position, N × 3, beside force for the predictive scheme.
    pub position: Option<&'a [f64]>,
    /// The sampling interval, s.
    pub ts: f64,
}

/// What a codec needs beyond its options.
#[derive(Debug, Clone, Default)]
pub struct Parts {
    pub lstm: Option<Arc<LstmModel>>,
    /// The streaming cluster codec's codebook.
    pub codebook: Option<Arc<Codebook>>,
    pub autoencoder: Option<Arc<Autoencoder>>,
    /// The predictive scheme's three per-axis force models (gbdt).
    pub force_models: Option<Arc<[TreeEnsemble; AXES]>>,
    /// The block cluster codec: each sample's cluster in its block, from the clustering fitted
    /// on that block.
    pub labels: Option<Vec<u32>>,
    /// PCA: each block's (mean, basis D × d row-major).
    pub pca: Option<Vec<(Vec<f64>, Vec<f64>)>>,
    /// UMAP: the embedding of the samples (N × d) and the reconstruction network.
    pub embedding: Option<Vec<f64>>,
    pub decoder: Option<Arc<Mlp>>,
}

/// How the measures are taken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// Eq. 3.3's t and c, and the window of the per-sample series (None: the whole signal).
    pub hpw: HpwParams,
    /// The window of [`Evaluation::windows`] (None: `hpw.window`, if any).
    pub summary_window: Option<usize>,
    /// Bits per transmitted value (8 in the thesis, eq. 4.11).
    pub bits_per_value: u32,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions { hpw: HpwParams::default(), summary_window: None, bits_per_value: 8 }
    }
}

/// The dimensionality-reduction codecs' own numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct DrtNumbers {
    /// N × `dims`: what crossed the network.
    pub embedding: Vec<f64>,
    pub dims: usize,
    pub bits_eq_4_11: u64,
    pub bits_quantized: u64,
}

/// The predictive scheme's own numbers (the flags are its updates, the reconstruction what the
/// operator feels).
#[derive(Debug, Clone, PartialEq)]
pub struct PredictiveNumbers {
    /// The TOP's prediction F″ and the OP's F′ (N × 3).
    pub top_prediction: Vec<f64>,
    pub op_prediction: Vec<f64>,
    /// The command's transmit flags (PD on velocity, eq. 2.7 recovery).
    pub command_flags: Vec<bool>,
    /// Eq. 5.15–5.16 of the felt force, and of the OP's prediction alone.
    pub predictive_rate: f64,
    pub prediction_rate: f64,
}

/// Everything one codec did to one signal.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub spec: CodecSpec,
    pub n: usize,
    pub dof: usize,
    /// One per sample: the sample crossed (the predictive scheme: an update).
    pub flags: Vec<bool>,
    /// N × dof: what the receiver showed.
    pub reconstruction: Vec<f64>,
    /// HPW-PSNR per sample (eq. 3.4), with `hpw.window`.
    pub hpw: Vec<f64>,
    pub hpw_mean: f64,
    pub hpw_min: f64,
    /// Over windows of `summary_window` (or `hpw.window`) samples.
    pub windows: Option<WindowSummary>,
    pub transmitted: usize,
    /// Eq. 3.5.
    pub rate: f64,
    /// What the codec sends: eq. 4.11 for the flag codecs, centroids and indices for
    /// clustering, the embedding (and bases) for dimensionality reduction.
    pub bits: u64,
    /// Values in a packet (2·dof when velocity travels with position; the embedding's width).
    pub values_per_packet: usize,
    /// Ticks with a packet, when that differs from `transmitted` (clustering's centroid
    /// receiver sends an index for a skipped sample).
    pub packets: Option<usize>,
    /// RMS and largest ‖x − x̂‖.
    pub tracking: TrackingError,
    /// Skipped samples outside the deadband of what was shown (PD and the LSTM, at their k/α).
    pub misses: Option<DeadbandMisses>,
    /// The LSTM's raw output per tick.
    pub lstm_outputs: Option<Vec<f64>>,
    /// The LSTM model's α (it may differ from the spec's when a model file is given).
    pub alpha: Option<f64>,
    pub drt: Option<DrtNumbers>,
    pub predictive: Option<PredictiveNumbers>,
}

fn missing(what: &'static str, reason: &str) -> Error {
    Error::config(what, reason.to_string())
}

/// What a codec run gives before the measures.
struct Run {
    flags: Vec<bool>,
    reconstruction: Vec<f64>,
    bits: Option<u64>,
    values_per_packet: usize,
    packets: Option<usize>,
    misses_k: Option<f64>,
    lstm_outputs: Option<Vec<f64>>,
    alpha: Option<f64>,
    drt: Option<DrtNumbers>,
    predictive: Option<PredictiveNumbers>,
}

impl Run {
    fn flags(flags: Vec<bool>, reconstruction: Vec<f64>, dof: usize) -> Run {
        Run {
            flags,
            reconstruction,
            bits: None,
            values_per_packet: dof,
            packets: None,
            misses_k: None,
            lstm_outputs: None,
            alpha: None,
            drt: None,
            predictive: None,
        }
    }

    fn drt(r: DrtRun, n: usize, dims: usize, quantize: bool) -> Run {
        let bits = if quantize { r.bits_quantized } else { r.bits_eq_4_11 };
        let mut run = Run::flags(vec![true; n], r.reconstruction, dims);
        run.bits = Some(bits);
        run.drt = Some(DrtNumbers {
            embedding: r.embedding,
            dims,
            bits_eq_4_11: r.bits_eq_4_11,
            bits_quantized: r.bits_quantized,
        });
        run
    }
}

/// Runs `spec` over `signal` with `parts` and takes every measure.
pub fn evaluate(spec: &CodecSpec, signal: &Signal<'_>, parts: &Parts, opts: &EvalOptions) -> Result<Evaluation> {
    let dof = signal.dof;
    let x = signal.samples;
    let n = check_samples(x, dof, "samples")?;
    if n == 0 {
        return Err(Error::Shape("the signal is empty".into()));
    }
    opts.hpw.validate()?;
    let run = run_codec(spec, signal, parts, n, opts.bits_per_value)?;
    let hpw = hpw_psnr(x, &run.reconstruction, dof, &opts.hpw)?;
    let windows = match opts.summary_window.or(opts.hpw.window) {
        None => None,
        Some(w) if Some(w) == opts.hpw.window => Some(window_summary(&hpw, w)?),
        Some(w) => {
            let series = hpw_psnr(x, &run.reconstruction, dof, &HpwParams { window: Some(w), ..opts.hpw })?;
            Some(window_summary(&series, w)?)
        }
    };
    let transmitted = run.flags.iter().filter(|f| **f).count();
    let misses = run.misses_k.map(|k| deadband_misses(x, &run.reconstruction, dof, &run.flags, k)).transpose()?;
    Ok(Evaluation {
        spec: spec.clone(),
        n,
        dof,
        rate: transmission_rate(&run.flags),
        bits: run.bits.unwrap_or_else(|| bits(transmitted as u64, run.values_per_packet, opts.bits_per_value)),
        hpw_mean: hpw_psnr_mean(&hpw),
        hpw_min: hpw.iter().copied().fold(f64::INFINITY, f64::min),
        tracking: tracking_error(x, &run.reconstruction, dof, 0)?,
        transmitted,
        misses,
        windows,
        hpw,
        flags: run.flags,
        reconstruction: run.reconstruction,
        values_per_packet: run.values_per_packet,
        packets: run.packets,
        lstm_outputs: run.lstm_outputs,
        alpha: run.alpha,
        drt: run.drt,
        predictive: run.predictive,
    })
}

fn run_codec(spec: &CodecSpec, signal: &Signal<'_>, parts: &Parts, n: usize, bits_per_value: u32) -> Result<Run> {
    let (x, dof) = (signal.samples, signal.dof);
    Ok(match spec {
        CodecSpec::Raw => Run::flags(vec![true; n], x.to_vec(), dof),
        CodecSpec::Pd(s) if s.recovery == Recovery::Velocity => {
            let v = signal.velocity.ok_or_else(|| missing("recovery", "recovery=velocity needs the velocity"))?;
            let r = run_position_velocity(&s.deadband(dof), x, v, signal.ts)?;
            // position and velocity travel together: 2·dof values a packet
            Run::flags(r.flags, r.reconstruction, 2 * dof)
        }
        CodecSpec::Pd(s) => {
            let r = run_deadband(&s.deadband(dof), x)?;
            let mut run = Run::flags(r.flags, r.reconstruction, dof);
            run.misses_k = Some(s.k);
            run
        }
        CodecSpec::Lstm(s) => {
            let model = parts.lstm.clone().ok_or_else(|| missing("codec", "the lstm codec needs a model"))?;
            if model.input_size() != dof {
                return Err(Error::config(
                    "codec",
                    format!("the model takes {}-DoF samples, the signal has {dof}", model.input_size()),
                ));
            }
            let alpha = model.labels().alpha;
            let mut flags = Vec::with_capacity(n);
            let mut outputs = Vec::with_capacity(n);
            LstmEncoder::new(model).encode_outputs_into(x, &mut flags, &mut outputs)?;
            let recon = reconstruct(x, dof, &flags, s.receiver)?;
            let mut run = Run::flags(flags, recon, dof);
            run.misses_k = Some(alpha);
            run.alpha = Some(alpha);
            run.lstm_outputs = Some(outputs);
            run
        }
        CodecSpec::Cluster(s) => {
            let receiver = s.receiver.unwrap_or(Receiver::Centroid);
            let r = match (&parts.codebook, &parts.labels) {
                (Some(book), _) => {
                    if book.dim() != dof {
                        return Err(Error::config(
                            "codec",
                            format!("the codebook takes {}-D samples, the signal has {dof}", book.dim()),
                        ));
                    }
                    cluster::run_codebook(book, x, receiver)?
                }
                (None, Some(labels)) => {
                    let sent = s.sent.ok_or_else(|| missing("sent", "the block cluster codec needs sent"))?;
                    cluster::run_blocks(x, dof, labels, s.block, sent, receiver)?
                }
                (None, None) => return Err(missing("codec", "the cluster codec needs a codebook or block labels")),
            };
            let b = cluster::bits(&r, dof, bits_per_value);
            let packets = r.transmitted() + r.index_packets;
            let mut run = Run::flags(r.flags, r.reconstruction, dof);
            run.bits = Some(b);
            run.packets = Some(packets);
            run
        }
        CodecSpec::Pca(e) => {
            let bases = parts.pca.as_ref().ok_or_else(|| missing("codec", "the pca codec needs its fitted bases"))?;
            let d = bases.first().map_or(0, |(_, p)| p.len() / dof.max(1));
            Run::drt(run_pca(x, dof, d, e.block, bases, e.quantize)?, n, d, e.quantize)
        }
        CodecSpec::Sae(s) => {
            let ae =
                parts.autoencoder.as_ref().ok_or_else(|| missing("codec", "the sae codec needs an autoencoder"))?;
            if ae.encoder.input_size() != dof {
                return Err(Error::config(
                    "codec",
                    format!("the autoencoder takes {}-D samples, got {dof}", ae.encoder.input_size()),
                ));
            }
            let d = ae.encoder.output_size();
            Run::drt(run_networks(x, Some(&ae.encoder), &ae.decoder, s.block, s.quantize)?, n, d, s.quantize)
        }
        CodecSpec::Umap { embedding: e, .. } => {
            let (y, dec) = match (&parts.embedding, &parts.decoder) {
                (Some(y), Some(dec)) => (y, dec),
                _ => return Err(missing("codec", "the umap codec needs its embedding and reconstruction network")),
            };
            let d = dec.input_size();
            if y.len() != n * d || dec.output_size() != dof {
                return Err(Error::Shape(format!(
                    "an embedding of {} values and a {d} → {} network for {n} samples of {dof}",
                    y.len(),
                    dec.output_size()
                )));
            }
            Run::drt(run_networks(y, None, dec, e.block, e.quantize)?, n, d, e.quantize)
        }
        CodecSpec::Predictive(s) => predictive(s, signal, parts, n)?,
    })
}

/// The predictive scheme over a recording: the command crosses by PD on velocity with eq. 2.7
/// recovery (deadband `k_command`), the TOP predicts from what it recovered, the OP from its own
/// state; an update sends the true force (eq. 2.66).
fn predictive(s: &crate::codec_spec::PredictiveSpec, signal: &Signal<'_>, parts: &Parts, n: usize) -> Result<Run> {
    let need = || missing("codec", "the predictive scheme needs position, velocity and 3-axis force");
    let (p, v) = (signal.position.ok_or_else(need)?, signal.velocity.ok_or_else(need)?);
    if signal.dof != AXES || p.len() != n * AXES || v.len() != n * AXES {
        return Err(need());
    }
    let command = run_position_velocity(&DeadbandConfig::new(s.k_command, AXES), p, v, signal.ts)?;
    let v_rec = reconstruct(v, AXES, &command.flags, PredictorKind::Zoh)?;
    let features = |p: &[f64], v: &[f64]| -> Vec<f64> {
        p.chunks_exact(AXES).zip(v.chunks_exact(AXES)).flat_map(|(a, b)| a.iter().chain(b).copied()).collect()
    };
    let op = features(p, v);
    let top = features(&command.reconstruction, &v_rec);
    debug_assert_eq!(op.len(), n * FEATURES);
    let models = parts.force_models.as_deref();
    let kind = match (s.predictor, models) {
        (ForcePredictorKind::Gbdt, Some([a, b, c])) => ForcePredictor::Gbdt([a, b, c]),
        (ForcePredictorKind::Gbdt, None) => return Err(missing("codec", "predictor=gbdt needs the force models")),
        (ForcePredictorKind::Zoh, _) => ForcePredictor::Zoh,
        (ForcePredictorKind::Folp, _) => ForcePredictor::Folp,
    };
    let force = signal.samples;
    let r = run_predictive(kind, s.alpha, s.floor, &op, &top, force)?;
    let numbers = PredictiveNumbers {
        predictive_rate: predictive_rate(&r.felt, force, AXES, s.alpha, s.floor)?,
        prediction_rate: predictive_rate(&r.op_prediction, force, AXES, s.alpha, s.floor)?,
        top_prediction: r.top_prediction,
        op_prediction: r.op_prediction,
        command_flags: command.flags,
    };
    let mut run = Run::flags(r.updates, r.felt, AXES);
    run.predictive = Some(numbers);
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{simulate, Material, Motion, SimConfig};

    fn foam() -> crate::sim::SimOutput {
        simulate(&SimConfig::new(Material::Foam, Motion::Tap, 3.0, 2)).unwrap()
    }

    fn eval(spec: &str, s: &Signal<'_>, parts: &Parts, opts: &EvalOptions) -> Evaluation {
        evaluate(&spec.parse().unwrap(), s, parts, opts).unwrap()
    }

    #[test]
    fn pd_measures_are_the_metrics_of_its_run() {
        let sim = foam();
        let s = Signal { samples: &sim.force, dof: 3, velocity: None, position: None, ts: 1e-3 };
        let opts = EvalOptions { summary_window: Some(500), ..EvalOptions::default() };
        let e = eval("pd:k=0.05,predictor=folp", &s, &Parts::default(), &opts);
        let cfg = DeadbandConfig { predictor: PredictorKind::Folp, ..DeadbandConfig::new(0.05, 3) };
        let r = run_deadband(&cfg, &sim.force).unwrap();
        assert_eq!((e.flags.clone(), e.reconstruction.clone()), (r.flags.clone(), r.reconstruction.clone()));
        let hpw = hpw_psnr(&sim.force, &r.reconstruction, 3, &HpwParams::default()).unwrap();
        assert_eq!(e.hpw, hpw);
        assert_eq!(e.hpw_mean.to_bits(), hpw_psnr_mean(&hpw).to_bits());
        assert_eq!(e.rate, transmission_rate(&r.flags));
        assert_eq!(e.bits, 8 * 3 * r.transmitted() as u64);
        let w = hpw_psnr(&sim.force, &r.reconstruction, 3, &HpwParams { window: Some(500), ..HpwParams::default() });
        assert_eq!(e.windows, Some(window_summary(&w.unwrap(), 500).unwrap()));
        // PD never skips a sample outside its own deadband... of its reference (ZOH); with FOLP
        // the receiver shows the prediction, and the deadband is centred there too
        assert_eq!(e.misses.unwrap().outside, 0.0);
    }

    #[test]
    fn raw_is_perfect_and_recovery_sends_velocity_too() {
        let sim = foam();
        let s = Signal { samples: &sim.position, dof: 3, velocity: Some(&sim.velocity), position: None, ts: 1e-3 };
        let raw = eval("raw", &s, &Parts::default(), &EvalOptions::default());
        assert_eq!((raw.rate, raw.hpw_mean, raw.tracking.max), (1.0, f64::INFINITY, 0.0));
        let e = eval("pd:recovery=velocity", &s, &Parts::default(), &EvalOptions::default());
        let r = run_position_velocity(&DeadbandConfig::new(0.1, 3), &sim.position, &sim.velocity, 1e-3).unwrap();
        assert_eq!(e.flags, r.flags);
        assert_eq!(e.bits, 8 * 6 * r.transmitted() as u64);
        let t = tracking_error(&sim.position, &r.reconstruction, 3, 0).unwrap();
        assert_eq!(e.tracking, t);
        let no_v = Signal { velocity: None, ..s };
        assert!(evaluate(&"pd:recovery=velocity".parse().unwrap(), &no_v, &Parts::default(), &EvalOptions::default())
            .unwrap_err()
            .to_string()
            .contains("needs the velocity"));
    }

    #[test]
    fn what_a_codec_lacks_is_named() {
        let sim = foam();
        let s = Signal { samples: &sim.force, dof: 3, velocity: None, position: None, ts: 1e-3 };
        for (spec, says) in [
            ("lstm", "needs a model"),
            ("cluster", "a codebook or block labels"),
            ("pca", "fitted bases"),
            ("sae", "an autoencoder"),
            ("umap", "embedding and reconstruction network"),
            ("predictive", "position, velocity"),
        ] {
            let e = evaluate(&spec.parse().unwrap(), &s, &Parts::default(), &EvalOptions::default()).unwrap_err();
            assert!(e.to_string().contains(says), "{spec}: {e}");
        }
        let empty = Signal { samples: &[], ..s };
        assert!(matches!(
            evaluate(&CodecSpec::Raw, &empty, &Parts::default(), &EvalOptions::default()),
            Err(Error::Shape(_))
        ));
    }

    #[test]
    fn the_predictive_scheme_with_zoh_matches_its_parts() {
        let sim = foam();
        let s = Signal {
            samples: &sim.force,
            dof: 3,
            velocity: Some(&sim.velocity),
            position: Some(&sim.position),
            ts: 1e-3,
        };
        let e = eval("predictive:predictor=zoh,alpha=0.05", &s, &Parts::default(), &EvalOptions::default());
        let zeros = vec![0.0; sim.force.len() * 2];
        let r = run_predictive(ForcePredictor::Zoh, 0.05, 0.0, &zeros, &zeros, &sim.force).unwrap();
        assert_eq!(e.flags, r.updates);
        assert_eq!(e.reconstruction, r.felt);
        let p = e.predictive.unwrap();
        assert_eq!(p.predictive_rate, predictive_rate(&r.felt, &sim.force, 3, 0.05, 0.0).unwrap());
        let cmd = run_position_velocity(&DeadbandConfig::new(0.1, 3), &sim.position, &sim.velocity, 1e-3).unwrap();
        assert_eq!(p.command_flags, cmd.flags);
    }
}
