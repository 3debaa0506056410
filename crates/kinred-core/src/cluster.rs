//! Clustering codecs (the thesis's §2.5 and §5.3–5.4): the samples of the largest clusters are
//! sent, every other sample is stood in for by its cluster.
//!
//! Two forms, one receiver model:
//!
//! - **Block codec** ([`run_blocks`]): the signal is cut into blocks of M samples, each block is
//!   clustered (k-means or average-linkage agglomerative, fitted in Python by scikit-learn, which
//!   hands over each sample's cluster label), clusters are ranked by size (ties: the lower
//!   label first), and the samples of the `sent` largest are transmitted. A block can only be
//!   clustered once it is complete, so this form delays every sample by up to M ticks; the
//!   thesis does not say so.
//! - **Streaming codec** ([`Codebook`], [`ClusterEncoder`]): a codebook trained beforehand
//!   (centroids, and which clusters are sent) is shared by both sides; each new sample is
//!   assigned to its nearest centroid and sent iff that cluster is a sent one. Causal, one
//!   sample per tick, nothing allocated per sample.
//!
//! **Receivers** ([`Receiver`]): `Centroid` shows a skipped sample's cluster centroid, so the
//! sender must also send the cluster's index (ceil(log2 u) bits for u unsent clusters, counted
//! by [`bits`]); in block form the unsent clusters' centroids (means of their samples) are sent
//! once per block. `Hold` and `Folp` show the zero-order hold or the first-order prediction from
//! the last sent samples (no index, no centroid); they need a start, so the first sample of a
//! signal is always sent with them.
//!
//! **Assignment.** The nearest centroid by squared Euclidean distance Σ (x_d − c_d)², the lowest
//! index on a tie. scikit-learn's `KMeans.predict` computes ‖c‖² − 2 x·c instead, which rounds
//! differently, so the two can differ where two centroids are equally near to within rounding.

use std::path::Path;

use serde_json::Value;

use crate::isa::{dispatch, Isa};
use crate::names::named_enum;
use crate::predict::{Predictor, PredictorKind};
use crate::samples::check_samples;
use crate::state::{StateReader, StateWriter};
use crate::weights::{boolean, finite_list, integer, parse_document, read_text, required};
use crate::{Error, Result};

/// `kind` of a codebook file.
pub const CODEBOOK_KIND: &str = "kinred.codebook";
/// The one `format_version` the loader reads.
pub const CODEBOOK_FORMAT_VERSION: u64 = 1;
/// The kind and version of a [`ClusterEncoder`]'s state record ([`crate::state`]).
pub const ENCODER_STATE: (&str, u16) = ("ClusterEncoder", 1);
/// The kind and version of a [`ClusterDecoder`]'s state record.
pub const DECODER_STATE: (&str, u16) = ("ClusterDecoder", 1);
/// Bounds beyond which a codebook is far more likely corrupt than meant.
pub const MAX_CLUSTER_DIM: usize = 64;
pub const MAX_CLUSTERS: usize = 4096;

named_enum! {
    /// What the receiver shows for a sample that was not sent.
    pub enum Receiver("receiver") {
        /// The centroid of the sample's cluster (its index is sent).
        Centroid = "centroid",
        /// The last sent sample.
        Hold = "hold",
        /// The line through the last two sent samples.
        Folp = "folp",
    }
}

impl Receiver {
    fn predictor(self) -> PredictorKind {
        if self == Receiver::Folp {
            PredictorKind::Folp
        } else {
            PredictorKind::Zoh
        }
    }
}

/// Bits of the index of an unsent cluster: ceil(log2 u) for u unsent clusters (0 for one).
pub fn index_bits(unsent: usize) -> u32 {
    if unsent <= 1 {
        0
    } else {
        usize::BITS - (unsent - 1).leading_zeros()
    }
}

/// A checked codebook: K centroids of D values, and which clusters' samples are sent.
#[derive(Debug, Clone, PartialEq)]
pub struct Codebook {
    dim: usize,
    /// Row-major K × D.
    centroids: Vec<f64>,
    sent: Vec<bool>,
    method: String,
    signal: String,
}

impl Codebook {
    /// A codebook from its parts; `centroids` is row-major K × `dim`.
    pub fn new(dim: usize, centroids: Vec<f64>, sent: Vec<bool>) -> Result<Self> {
        if dim == 0 || dim > MAX_CLUSTER_DIM {
            return Err(Error::config("dim", format!("{dim} is outside 1..={MAX_CLUSTER_DIM}")));
        }
        let k = check_samples(&centroids, dim, "centroids")?;
        if k == 0 || k > MAX_CLUSTERS {
            return Err(Error::config("centroids", format!("{k} clusters is outside 1..={MAX_CLUSTERS}")));
        }
        if sent.len() != k {
            return Err(Error::Shape(format!("{} sent flags for {k} clusters", sent.len())));
        }
        Ok(Codebook { dim, centroids, sent, method: String::new(), signal: String::new() })
    }

    /// This codebook with its informative `method` and `signal` names.
    pub fn named(mut self, method: &str, signal: &str) -> Self {
        self.method = method.to_string();
        self.signal = signal.to_string();
        self
    }

    /// Reads a codebook file (docs/weights.md); every problem is an [`Error::Weights`] naming the
    /// field, I/O problems [`Error::Io`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (text, shown) = read_text(path.as_ref())?;
        Self::from_json(&text, &shown)
    }

    /// Parses and checks a codebook's JSON; `path` only names it in errors.
    pub fn from_json(text: &str, path: &str) -> Result<Self> {
        let (doc, _): (Value, _) = parse_document(text, path, CODEBOOK_KIND, &[CODEBOOK_FORMAT_VERSION])?;
        let bad = |field: &str, reason: String| Error::weights(path, field, reason);
        let dim = integer(path, "dim", doc.get("dim"), 1, MAX_CLUSTER_DIM as u64)? as usize;
        let rows = required(path, "centroids", doc.get("centroids"))?;
        let rows = rows.as_array().ok_or_else(|| bad("centroids", "expected a list of rows".into()))?;
        if rows.is_empty() || rows.len() > MAX_CLUSTERS {
            return Err(bad("centroids", format!("{} rows is outside 1..={MAX_CLUSTERS}", rows.len())));
        }
        let mut centroids = Vec::with_capacity(rows.len() * dim);
        for (i, row) in rows.iter().enumerate() {
            let field = format!("centroids[{i}]");
            let row = finite_list(path, &field, Some(row), None)?;
            if row.len() != dim {
                return Err(bad(&field, format!("{} values, but dim is {dim}", row.len())));
            }
            centroids.extend(row);
        }
        let sent = required(path, "sent", doc.get("sent"))?;
        let sent = sent.as_array().ok_or_else(|| bad("sent", "expected a list of booleans".into()))?;
        if sent.len() != rows.len() {
            return Err(bad("sent", format!("{} flags for {} centroids", sent.len(), rows.len())));
        }
        let sent = sent
            .iter()
            .enumerate()
            .map(|(i, v)| boolean(path, &format!("sent[{i}]"), Some(v)))
            .collect::<Result<Vec<bool>>>()?;
        let text_of = |key: &str| doc.get(key).and_then(|v| v.as_str()).unwrap_or("").to_string();
        let mut cb = Codebook::new(dim, centroids, sent)?;
        cb.method = text_of("method");
        cb.signal = text_of("signal");
        Ok(cb)
    }

    /// The codebook's document (docs/weights.md): what [`Codebook::from_json`] reads back to an
    /// equal codebook (the file's optional `trainer` is not kept, so it is not written).
    pub fn to_json(&self) -> String {
        let rows: Vec<&[f64]> = self.centroids.chunks_exact(self.dim).collect();
        serde_json::json!({
            "kind": CODEBOOK_KIND,
            "format_version": CODEBOOK_FORMAT_VERSION,
            "method": self.method,
            "signal": self.signal,
            "dim": self.dim,
            "centroids": rows,
            "sent": self.sent,
        })
        .to_string()
    }

    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn num_clusters(&self) -> usize {
        self.sent.len()
    }
    /// Row-major K × D.
    pub fn centroids(&self) -> &[f64] {
        &self.centroids
    }
    pub fn centroid(&self, cluster: usize) -> &[f64] {
        &self.centroids[cluster * self.dim..(cluster + 1) * self.dim]
    }
    pub fn sent(&self) -> &[bool] {
        &self.sent
    }
    /// The file's `method` and `signal` (informative; empty when built by [`Codebook::new`]).
    pub fn method(&self) -> &str {
        &self.method
    }
    pub fn signal(&self) -> &str {
        &self.signal
    }
    /// Clusters whose samples are not sent.
    pub fn num_unsent(&self) -> usize {
        self.sent.iter().filter(|&&s| !s).count()
    }

    /// The nearest centroid to `x` (at least `dim` values; the first `dim` are used).
    ///
    /// # Panics
    /// When `x` has fewer than `dim` values (checked calls: [`Codebook::assign_into`]).
    #[inline]
    pub fn assign_unchecked(&self, x: &[f64]) -> usize {
        match self.dim {
            3 => nearest::<3>(&self.centroids, x),
            6 => nearest::<6>(&self.centroids, x),
            d => nearest_dyn(&self.centroids, d, x),
        }
    }

    /// The nearest centroid of each of N samples (row-major N × `dim`, finite), appended to `out`.
    pub fn assign_into(&self, samples: &[f64], out: &mut Vec<u32>) -> Result<()> {
        self.assign_into_on(Isa::detect(), samples, out)
    }

    /// [`Codebook::assign_into`] with the kernel compiled for `isa` (capped at what the CPU
    /// has): the same results under every instruction set (no FMA contraction); for benchmarks
    /// and tests of the narrower kernels.
    pub fn assign_into_on(&self, isa: Isa, samples: &[f64], out: &mut Vec<u32>) -> Result<()> {
        check_samples(samples, self.dim, "samples")?;
        out.reserve(samples.len() / self.dim);
        match self.dim {
            3 => rows_on::<3>(isa, &self.centroids, samples, out),
            6 => rows_on::<6>(isa, &self.centroids, samples, out),
            d => out.extend(samples.chunks_exact(d).map(|x| nearest_dyn(&self.centroids, d, x) as u32)),
        }
        Ok(())
    }
}

#[inline(always)]
fn nearest<const D: usize>(centroids: &[f64], x: &[f64]) -> usize {
    let x: &[f64; D] = x[..D].try_into().expect("D values");
    let (mut best, mut best_d) = (0, f64::INFINITY);
    for (k, c) in centroids.chunks_exact(D).enumerate() {
        let mut d = 0.0;
        for j in 0..D {
            let e = x[j] - c[j];
            d += e * e;
        }
        if d < best_d {
            best = k;
            best_d = d;
        }
    }
    best
}

dispatch! {
    /// [`nearest_rows`] compiled for `isa`'s vectors (the portable wheel's baseline is SSE2, two
    /// f64 lanes). No FMA contraction happens, so every build gives the same sums.
    fn rows_on<const D: usize>(isa, centroids: &[f64], samples: &[f64], out: &mut Vec<u32>) {
        baseline => nearest_rows::<D>(centroids, samples, out),
        avx2 => nearest_rows::<D>(centroids, samples, out),
        avx512 => nearest_rows::<D>(centroids, samples, out),
    }
}

/// Samples per block of [`nearest_rows`].
const ROWS: usize = 16;

/// [`nearest`] for many rows, [`ROWS`] at a time with the samples side by side (transposed),
/// so the distance of one centroid to 16 samples is computed in vector lanes and the running
/// minimum kept with selects instead of branches (measured, AVX-512, K = 7, D = 6: 8 rows
/// 6.2 ns per sample, 16 rows 5.2, 32 rows 5.2; one sample at a time 13.9). The same sums in the same order as
/// [`nearest`]: the same result, tie rule included.
#[inline(always)]
fn nearest_rows<const D: usize>(centroids: &[f64], samples: &[f64], out: &mut Vec<u32>) {
    let mut blocks = samples.chunks_exact(ROWS * D);
    for xs in &mut blocks {
        let mut xt = [[0.0f64; ROWS]; D];
        for (l, x) in xs.chunks_exact(D).enumerate() {
            for j in 0..D {
                xt[j][l] = x[j];
            }
        }
        let mut best = [f64::INFINITY; ROWS];
        let mut idx = [0u32; ROWS];
        for (k, c) in centroids.chunks_exact(D).enumerate() {
            let mut d = [0.0f64; ROWS];
            for (xj, &cj) in xt.iter().zip(c) {
                for (dl, &xl) in d.iter_mut().zip(xj) {
                    let e = xl - cj;
                    *dl += e * e;
                }
            }
            for l in 0..ROWS {
                let closer = d[l] < best[l];
                best[l] = if closer { d[l] } else { best[l] };
                idx[l] = if closer { k as u32 } else { idx[l] };
            }
        }
        out.extend_from_slice(&idx);
    }
    out.extend(blocks.remainder().chunks_exact(D).map(|x| nearest::<D>(centroids, x) as u32));
}

fn nearest_dyn(centroids: &[f64], dim: usize, x: &[f64]) -> usize {
    let x = &x[..dim];
    let (mut best, mut best_d) = (0, f64::INFINITY);
    for (k, c) in centroids.chunks_exact(dim).enumerate() {
        let d: f64 = x.iter().zip(c).map(|(a, b)| (a - b) * (a - b)).sum();
        if d < best_d {
            best = k;
            best_d = d;
        }
    }
    best
}

/// The sending side of the streaming codec: per sample, its nearest centroid, and whether the
/// sample is sent (its cluster is a sent one, or it is the first sample and `first_sent`).
#[derive(Debug, Clone)]
pub struct ClusterEncoder {
    codebook: std::sync::Arc<Codebook>,
    receiver: Receiver,
    first_sent: bool,
    started: bool,
}

impl ClusterEncoder {
    /// `receiver` decides whether the first sample is always sent (hold and FOLP need a start).
    pub fn new(codebook: std::sync::Arc<Codebook>, receiver: Receiver) -> Self {
        ClusterEncoder { codebook, receiver, first_sent: receiver != Receiver::Centroid, started: false }
    }

    pub fn codebook(&self) -> &std::sync::Arc<Codebook> {
        &self.codebook
    }
    pub fn receiver(&self) -> Receiver {
        self.receiver
    }

    /// (sent, cluster) for the next sample (at least `dim` values, finite: unchecked).
    #[inline]
    pub fn push_unchecked(&mut self, x: &[f64]) -> (bool, usize) {
        let c = self.codebook.assign_unchecked(x);
        let first = !self.started && self.first_sent;
        self.started = true;
        (first || self.codebook.sent[c], c)
    }

    pub fn reset(&mut self) {
        self.started = false;
    }

    /// The running state as a record ([`crate::state`], [`ENCODER_STATE`]): the codebook's
    /// shape and the receiver (checked on import), and whether the first sample has passed.
    pub fn export_state(&self) -> Vec<u8> {
        let mut w = StateWriter::new(ENCODER_STATE.0, ENCODER_STATE.1);
        w.u64(self.codebook.dim as u64);
        w.u64(self.codebook.num_clusters() as u64);
        w.text(self.receiver.name());
        w.bool(self.started);
        w.finish()
    }

    /// Continues from a state [`ClusterEncoder::export_state`] wrote for an encoder of a
    /// codebook of this shape and this receiver; another record is an [`Error::Config`] on
    /// `state`, and this encoder is unchanged.
    pub fn import_state(&mut self, bytes: &[u8]) -> Result<()> {
        let mut r = StateReader::new(bytes, ENCODER_STATE.0, &[ENCODER_STATE.1])?;
        check_codebook_receiver(&mut r, &self.codebook, self.receiver)?;
        let started = r.bool("started")?;
        r.finish()?;
        self.started = started;
        Ok(())
    }
}

/// The codebook's shape and the receiver a state record was written for must be these.
fn check_codebook_receiver(r: &mut StateReader<'_>, codebook: &Codebook, receiver: Receiver) -> Result<()> {
    let dim = r.u64("dim")?;
    r.expect("dim", dim, codebook.dim as u64)?;
    let k = r.u64("clusters")?;
    r.expect("clusters", k, codebook.num_clusters() as u64)?;
    let got: Receiver = r.text("receiver", 16)?.parse().map_err(|e| r.bad("receiver", e))?;
    r.expect("receiver", got, receiver)
}

/// The receiving side of the streaming codec: per tick, the sample when one arrived, else what
/// the receiver shows (the cluster's centroid, whose index arrived; or the hold / FOLP
/// prediction). Allocates nothing per tick.
#[derive(Debug, Clone)]
pub struct ClusterDecoder {
    codebook: std::sync::Arc<Codebook>,
    receiver: Receiver,
    predictor: Predictor,
    out: Vec<f64>,
    zeros: Vec<f64>,
    tick: u64,
}

impl ClusterDecoder {
    pub fn new(codebook: std::sync::Arc<Codebook>, receiver: Receiver) -> Self {
        let d = codebook.dim;
        ClusterDecoder {
            predictor: Predictor::new(receiver.predictor(), d),
            codebook,
            receiver,
            out: vec![0.0; d],
            zeros: vec![0.0; d],
            tick: 0,
        }
    }

    /// One tick: `sample` when it arrived, else `cluster` (its index, with the centroid
    /// receiver; ignored by hold and FOLP). A cluster index out of range is an error, and the
    /// decoder's state is left as it was.
    pub fn decode(&mut self, sample: Option<&[f64]>, cluster: Option<usize>) -> Result<&[f64]> {
        let d = self.codebook.dim;
        match sample {
            Some(x) => {
                if x.len() != d || !x.iter().all(|v| v.is_finite()) {
                    return Err(Error::Shape(format!("a sample of {d} finite values expected, got {}", x.len())));
                }
                self.predictor.update(x, self.tick);
                self.out.copy_from_slice(x);
            }
            None if self.receiver == Receiver::Centroid => {
                let c =
                    cluster.ok_or_else(|| Error::config("cluster", "the centroid receiver needs the cluster index"))?;
                if c >= self.codebook.num_clusters() {
                    return Err(Error::config(
                        "cluster",
                        format!("{c} is not one of {} clusters", self.codebook.num_clusters()),
                    ));
                }
                self.out.copy_from_slice(self.codebook.centroid(c));
            }
            None => self.predictor.predict_into(self.tick, &self.zeros, &mut self.out),
        }
        self.tick += 1;
        Ok(&self.out)
    }

    pub fn reset(&mut self) {
        self.predictor.reset();
        self.out.fill(0.0);
        self.tick = 0;
    }

    pub fn codebook(&self) -> &std::sync::Arc<Codebook> {
        &self.codebook
    }
    pub fn receiver(&self) -> Receiver {
        self.receiver
    }

    /// The running state as a record ([`crate::state`], [`DECODER_STATE`]): the codebook's shape
    /// and the receiver (checked on import), the tick and the hold / FOLP predictor's state (the
    /// output is recomputed every tick, so it is not part of it).
    pub fn export_state(&self) -> Vec<u8> {
        let mut w = StateWriter::new(DECODER_STATE.0, DECODER_STATE.1);
        w.u64(self.codebook.dim as u64);
        w.u64(self.codebook.num_clusters() as u64);
        w.text(self.receiver.name());
        w.u64(self.tick);
        self.predictor.write_state(&mut w);
        w.finish()
    }

    /// Continues from a state [`ClusterDecoder::export_state`] wrote for a decoder of a codebook
    /// of this shape and this receiver; another record is an [`Error::Config`] on `state`, and
    /// this decoder is unchanged.
    pub fn import_state(&mut self, bytes: &[u8]) -> Result<()> {
        let mut r = StateReader::new(bytes, DECODER_STATE.0, &[DECODER_STATE.1])?;
        check_codebook_receiver(&mut r, &self.codebook, self.receiver)?;
        let tick = r.u64("tick")?;
        let predictor = self.predictor.read_state(&mut r, tick)?;
        r.finish()?;
        (self.predictor, self.tick) = (predictor, tick);
        Ok(())
    }
}

/// Flags, clusters and what the receiver showed for a whole signal.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterRun {
    pub flags: Vec<bool>,
    /// Each sample's cluster (streaming: its codebook cluster; blocks: its label in its block).
    pub clusters: Vec<u32>,
    /// Row-major N × D.
    pub reconstruction: Vec<f64>,
    /// Centroid vectors sent (block form with the centroid receiver; 0 otherwise).
    pub centroids_sent: usize,
    /// Bits spent on cluster indices (the centroid receiver).
    pub index_bits: u64,
    /// Ticks whose skipped sample still needed a packet for its index (the centroid receiver
    /// with more than one unsent cluster); the ticks with a packet are `transmitted() +
    /// index_packets`.
    pub index_packets: usize,
}

impl ClusterRun {
    pub fn transmitted(&self) -> usize {
        self.flags.iter().filter(|&&f| f).count()
    }
}

/// Total bits of a run: `bits_per_value` per value of each sent sample and centroid, plus the
/// index bits (eq. 4.11's 8 bits per value, extended by what the centroid receiver needs).
pub fn bits(run: &ClusterRun, dim: usize, bits_per_value: u32) -> u64 {
    (run.transmitted() + run.centroids_sent) as u64 * dim as u64 * bits_per_value as u64 + run.index_bits
}

/// The streaming codec over a whole signal (row-major N × `dim`), loss-free.
pub fn run_codebook(codebook: &Codebook, samples: &[f64], receiver: Receiver) -> Result<ClusterRun> {
    let d = codebook.dim;
    let n = check_samples(samples, d, "samples")?;
    let cb = std::sync::Arc::new(codebook.clone());
    let mut enc = ClusterEncoder::new(cb.clone(), receiver);
    let mut dec = ClusterDecoder::new(cb, receiver);
    let per_index = index_bits(codebook.num_unsent()) as u64;
    let mut run = ClusterRun {
        flags: Vec::with_capacity(n),
        clusters: Vec::with_capacity(n),
        reconstruction: Vec::with_capacity(samples.len()),
        centroids_sent: 0,
        index_bits: 0,
        index_packets: 0,
    };
    for x in samples.chunks_exact(d) {
        let (sent, c) = enc.push_unchecked(x);
        run.flags.push(sent);
        run.clusters.push(c as u32);
        if !sent && receiver == Receiver::Centroid {
            run.index_bits += per_index;
            run.index_packets += (per_index > 0) as usize;
        }
        let shown = dec.decode(sent.then_some(x), Some(c))?;
        run.reconstruction.extend_from_slice(shown);
    }
    Ok(run)
}

/// The block codec: `labels[i]` is sample i's cluster within its block of `block` samples (from
/// the clustering fitted on that block); the samples of the `sent` largest clusters of each block
/// are transmitted. See the module's documentation for the receivers.
pub fn run_blocks(
    samples: &[f64],
    dim: usize,
    labels: &[u32],
    block: usize,
    sent: usize,
    receiver: Receiver,
) -> Result<ClusterRun> {
    let n = check_samples(samples, dim, "samples")?;
    if labels.len() != n {
        return Err(Error::Shape(format!("{} labels for {n} samples", labels.len())));
    }
    if block == 0 {
        return Err(Error::config("block", "must be at least 1"));
    }
    let mut pred = Predictor::new(receiver.predictor(), dim);
    let zeros = vec![0.0; dim];
    let mut run = ClusterRun {
        flags: Vec::with_capacity(n),
        clusters: labels.to_vec(),
        reconstruction: Vec::with_capacity(samples.len()),
        centroids_sent: 0,
        index_bits: 0,
        index_packets: 0,
    };
    let mut shown = vec![0.0; dim];
    for (b, (xs, ls)) in samples.chunks(block * dim).zip(labels.chunks(block)).enumerate() {
        let k = ls.iter().max().map_or(0, |&m| m as usize + 1);
        if k > MAX_CLUSTERS {
            return Err(Error::config("labels", format!("block {b} has {k} clusters (at most {MAX_CLUSTERS})")));
        }
        // centroids as the first member plus the mean deviation from it: exact for a cluster
        // of identical samples, and less cancellation than a plain sum
        let mut size = vec![0usize; k];
        let mut first = vec![usize::MAX; k];
        let mut mean = vec![0.0; k * dim];
        for (i, (x, &l)) in xs.chunks_exact(dim).zip(ls).enumerate() {
            let l = l as usize;
            if first[l] == usize::MAX {
                first[l] = i;
            }
            size[l] += 1;
            let f = &xs[first[l] * dim..][..dim];
            for ((m, v), f) in mean[l * dim..][..dim].iter_mut().zip(x).zip(f) {
                *m += v - f;
            }
        }
        for c in 0..k {
            if size[c] == 0 {
                continue;
            }
            let f = &xs[first[c] * dim..][..dim];
            for (m, f) in mean[c * dim..(c + 1) * dim].iter_mut().zip(f) {
                *m = f + *m / size[c] as f64;
            }
        }
        // rank the non-empty clusters by size, the lower label first on a tie
        let mut order: Vec<usize> = (0..k).filter(|&c| size[c] > 0).collect();
        order.sort_by(|&a, &b| size[b].cmp(&size[a]).then(a.cmp(&b)));
        let mut is_sent = vec![false; k];
        for &c in order.iter().take(sent) {
            is_sent[c] = true;
        }
        let unsent = order.len().saturating_sub(sent);
        let per_index = index_bits(unsent) as u64;
        if receiver == Receiver::Centroid {
            run.centroids_sent += unsent;
        }
        for (i, (x, &l)) in xs.chunks_exact(dim).zip(ls).enumerate() {
            let t = (b * block + i) as u64;
            let first = t == 0 && receiver != Receiver::Centroid;
            let s = first || is_sent[l as usize];
            run.flags.push(s);
            if s {
                pred.update(x, t);
                run.reconstruction.extend_from_slice(x);
            } else if receiver == Receiver::Centroid {
                run.index_bits += per_index;
                run.index_packets += (per_index > 0) as usize;
                run.reconstruction.extend_from_slice(&mean[l as usize * dim..][..dim]);
            } else {
                pred.predict_into(t, &zeros, &mut shown);
                run.reconstruction.extend_from_slice(&shown);
            }
        }
    }
    Ok(run)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn book() -> Codebook {
        Codebook::new(2, vec![0.0, 0.0, 10.0, 0.0, 0.0, 10.0], vec![true, false, false]).unwrap()
    }

    #[test]
    fn assignment_is_the_nearest_centroid_lowest_on_ties() {
        let b = book();
        assert_eq!(b.assign_unchecked(&[1.0, 1.0]), 0);
        assert_eq!(b.assign_unchecked(&[9.0, 1.0]), 1);
        assert_eq!(b.assign_unchecked(&[6.0, 6.0]), 1); // equidistant from 1 and 2: 1
        assert_eq!(b.assign_unchecked(&[5.0, 0.0]), 0); // equidistant from 0 and 1: 0
        let mut out = Vec::new();
        b.assign_into(&[1.0, 1.0, 0.0, 9.0], &mut out).unwrap();
        assert_eq!(out, [0, 2]);
        assert!(b.assign_into(&[1.0, f64::NAN], &mut out).is_err());
        assert!(b.assign_into(&[1.0], &mut out).is_err());
        for d in [3, 6, 5] {
            let c: Vec<f64> = (0..4 * d).map(|i| (i * 7 % 11) as f64).collect();
            let b = Codebook::new(d, c.clone(), vec![true; 4]).unwrap();
            let x: Vec<f64> = (0..d).map(|i| i as f64).collect();
            assert_eq!(b.assign_unchecked(&x), nearest_dyn(&c, d, &x));
            // the batch (16 rows side by side, then the rest) against one by one, ties included
            let rows: Vec<f64> = (0..37 * d).map(|i| ((i * 13 % 17) as f64) * 0.5).collect();
            let want: Vec<u32> = rows.chunks(d).map(|x| nearest_dyn(&c, d, x) as u32).collect();
            for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
                let mut got = Vec::new();
                b.assign_into_on(isa, &rows, &mut got).unwrap();
                assert_eq!(got, want, "{isa:?}");
            }
        }
    }

    #[test]
    fn index_bits_count_the_unsent_clusters() {
        assert_eq!([0, 1, 2, 3, 4, 5, 8, 9].map(index_bits), [0, 0, 1, 2, 2, 3, 3, 4]);
    }

    #[test]
    fn streaming_receivers() {
        let b = book();
        let x = [9.0, 1.0, 1.0, 1.0, 1.0, 9.0, 2.0, 2.0];
        let run = run_codebook(&b, &x, Receiver::Centroid).unwrap();
        assert_eq!(run.flags, [false, true, false, true]);
        assert_eq!(run.clusters, [1, 0, 2, 0]);
        assert_eq!(run.reconstruction, [10.0, 0.0, 1.0, 1.0, 0.0, 10.0, 2.0, 2.0]);
        assert_eq!(run.index_bits, 2); // two skipped samples, one bit each (2 unsent clusters)
        assert_eq!(bits(&run, 2, 8), 2 * 2 * 8 + 2);
        let run = run_codebook(&b, &x, Receiver::Hold).unwrap();
        assert_eq!(run.flags, [true, true, false, true]); // the first is sent for the hold
        assert_eq!(run.reconstruction, [9.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0]);
        assert_eq!(run.index_bits, 0);
    }

    #[test]
    fn decoder_checks_what_arrives() {
        let b = std::sync::Arc::new(book());
        let mut d = ClusterDecoder::new(b.clone(), Receiver::Centroid);
        assert_eq!(d.decode(None, Some(2)).unwrap(), [0.0, 10.0]);
        assert!(d.decode(None, Some(3)).is_err());
        assert!(d.decode(None, None).is_err());
        assert!(d.decode(Some(&[1.0]), None).is_err());
        assert_eq!(d.decode(Some(&[1.0, 2.0]), None).unwrap(), [1.0, 2.0]);
        let mut h = ClusterDecoder::new(b, Receiver::Hold);
        h.decode(Some(&[3.0, 4.0]), None).unwrap();
        assert_eq!(h.decode(None, Some(1)).unwrap(), [3.0, 4.0]);
    }

    #[test]
    fn blocks_send_the_largest_clusters() {
        // block of 5: labels 0,1,1,2,1 -> sizes 1,3,1: sent = {1}; with sent = 2: {1, 0}
        let x = [0.0, 1.0, 1.2, 5.0, 1.4, 7.0, 7.0];
        let labels = [0, 1, 1, 2, 1, 0, 0];
        let run = run_blocks(&x, 1, &labels, 5, 1, Receiver::Centroid).unwrap();
        assert_eq!(run.flags, [false, true, true, false, true, true, true]);
        assert_eq!(run.reconstruction, [0.0, 1.0, 1.2, 5.0, 1.4, 7.0, 7.0]); // means of singletons
        assert_eq!((run.centroids_sent, run.index_bits), (2, 2));
        let run = run_blocks(&x, 1, &labels, 5, 2, Receiver::Hold).unwrap();
        assert_eq!(run.flags, [true, true, true, false, true, true, true]);
        assert_eq!(run.reconstruction[3], 1.2);
        let run = run_blocks(&[1.0, 3.0], 1, &[0, 0], 5, 0, Receiver::Centroid).unwrap();
        assert_eq!(run.reconstruction, [2.0, 2.0]);
        assert!(run_blocks(&x, 1, &labels[..3], 5, 1, Receiver::Hold).is_err());
    }

    #[test]
    fn codebook_files_are_checked() {
        let ok =
            r#"{"kind":"kinred.codebook","format_version":1,"dim":2,"centroids":[[0,0],[1,1]],"sent":[true,false]}"#;
        assert_eq!(Codebook::from_json(ok, "c.json").unwrap().num_clusters(), 2);
        for (text, field) in [
            (
                r#"{"kind":"kinred.codebook","format_version":1,"dim":3,"centroids":[[0,0],[1,1]],"sent":[true,false]}"#,
                "centroids[0]",
            ),
            (
                r#"{"kind":"kinred.codebook","format_version":1,"dim":2,"centroids":[[0,0],[1,1]],"sent":[true]}"#,
                "sent",
            ),
            (
                r#"{"kind":"kinred.codebook","format_version":2,"dim":2,"centroids":[[0,0]],"sent":[true]}"#,
                "format_version",
            ),
            (r#"{"kind":"kinred.lstm","format_version":1,"dim":2,"centroids":[[0,0]],"sent":[true]}"#, "kind"),
            (
                r#"{"kind":"kinred.codebook","format_version":1,"dim":2,"centroids":[[0,"a"]],"sent":[true]}"#,
                "centroids[0][1]",
            ),
            (r#"{"kind":"kinred.codebook","format_version":1,"dim":2,"centroids":[],"sent":[]}"#, "centroids"),
            (r#"{"kind":"kinred.codebook","format_version":1,"dim":2,"centroids":[[0,0]]"#, crate::weights::DOCUMENT),
        ] {
            match Codebook::from_json(text, "c.json") {
                Err(Error::Weights { field: f, .. }) => assert_eq!(f, field, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_codebook_writes_its_document_back() {
        let cb = book().named("kmeans", "force");
        let back = Codebook::from_json(&cb.to_json(), "c.json").unwrap();
        assert_eq!(back, cb);
    }

    #[test]
    fn an_imported_state_continues_as_the_exporting_encoder_and_decoder() {
        use crate::state::assert_refused;
        let cb = std::sync::Arc::new(book());
        let x: Vec<f64> = (0..2 * 60).map(|i| ((i as f64) * 0.37).sin() * 12.0).collect();
        let (head, tail) = x.split_at(2 * 25);
        for receiver in [Receiver::Centroid, Receiver::Hold, Receiver::Folp] {
            let mut ea = ClusterEncoder::new(cb.clone(), receiver);
            let mut da = ClusterDecoder::new(cb.clone(), receiver);
            let step = |e: &mut ClusterEncoder, d: &mut ClusterDecoder, r: &[f64]| -> (bool, usize, Vec<u64>) {
                let (sent, c) = e.push_unchecked(r);
                let out = d.decode(sent.then_some(r), Some(c)).unwrap().iter().map(|v| v.to_bits()).collect();
                (sent, c, out)
            };
            for r in head.chunks(2) {
                step(&mut ea, &mut da, r);
            }
            let mut eb = ClusterEncoder::new(cb.clone(), receiver);
            let mut db = ClusterDecoder::new(cb.clone(), receiver);
            eb.import_state(&ea.export_state()).unwrap();
            db.import_state(&da.export_state()).unwrap();
            for r in tail.chunks(2) {
                assert_eq!(step(&mut ea, &mut da, r), step(&mut eb, &mut db, r), "{receiver:?}");
            }
        }
        let e = ClusterEncoder::new(cb.clone(), Receiver::Hold).export_state();
        assert_refused(ClusterEncoder::new(cb.clone(), Receiver::Centroid).import_state(&e), "receiver");
        let other = std::sync::Arc::new(Codebook::new(2, vec![0.0, 0.0], vec![true]).unwrap());
        assert_refused(ClusterEncoder::new(other.clone(), Receiver::Hold).import_state(&e), "clusters");
        let d = ClusterDecoder::new(cb.clone(), Receiver::Hold).export_state();
        assert_refused(ClusterDecoder::new(cb, Receiver::Hold).import_state(&d[..d.len() - 1]), "truncated");
        assert_refused(ClusterDecoder::new(other, Receiver::Hold).import_state(&e), "not of a ClusterDecoder");
    }
}
