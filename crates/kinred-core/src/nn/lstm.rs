//! The multi-layer LSTM of the transmit-flag codec, eq. 2.11–2.16, with torch's `nn.LSTM`
//! semantics, and its linear head: one time step per call ([`LstmNet::step`]) or a whole window
//! from a zero state ([`LstmNet::run_window`]), in f32 like torch's own inference, allocating
//! nothing.
//!
//! Per layer l and tick (gate order i, f, g, o, as torch stores them):
//! `gates = W_ih x + b_ih + W_hh h + b_hh`; `i, f, o = σ(·)`, `g = tanh(·)`;
//! `c' = f ⊙ c + i ⊙ g`; `h' = o ⊙ tanh(c')`. The input of layer 0 is the normalised sample,
//! of layer l ≥ 1 the new h of layer l − 1. The output is `w · h_L + b` (torch's `nn.Linear(H, 1)`),
//! summed in f64.
//!
//! **Layout.** The per-tick mat-vec dominates (4H × (in + H) multiply-adds per layer). `W_ih`
//! and `W_hh` of a layer are concatenated column-wise into one 4H × (in + H) matrix and stored in
//! *panels* of [`PANEL`] consecutive rows, column-major inside a panel. Each column of a panel is
//! then [`PANEL`] contiguous weights multiplied by one input value into [`PANEL`] independent
//! accumulators: no horizontal sums, no reassociation needed for the compiler to vectorise, and
//! every weight is read once per step, in order. The two biases are pre-summed (b_ih + b_hh).
//!
//! **Precision.** Weights, h, the gate sums and the activations are f32 (torch trains and runs
//! these models in f32, so the weights are exactly f32 values); the cell state c is f64,
//! because c integrates over many ticks and f32 rounding there drifts over a long recording; the sum over a row runs in a fixed order (bias, input
//! columns, hidden columns) whatever the instruction set, so [`LstmNet::step`] and
//! [`LstmNet::run_window`] give bit-identical outputs. Against torch in float64 the outputs agree
//! to a few 1e-7 (the golden tests allow 1e-5). With FMA the multiply-add rounds once instead of
//! twice, so a baseline and an FMA machine may differ in the last bits of an output (a decision
//! can only differ where the output is within about 1e-6 of 0).
//!
//! **Instruction sets** ([`Isa`]): the kernels are compiled three times, for the x86-64
//! baseline (SSE2), for AVX2 + FMA and for AVX-512 (`crate::isa::dispatch!`), and
//! [`Isa::detect`] picks one at run time, so one portable wheel runs the wide kernel where the
//! CPU has it. The variants differ only in how many panels they run side by side (8 vector
//! accumulators each) and in fused multiply-add.
//!
//! σ and tanh go through one branch-free f32 exp (`exp_saturated`, relative error < 2e-7), so
//! the activation loop vectorises too (a libm call per gate does not).

use crate::isa::{dispatch, Isa};
use crate::state::{StateReader, StateWriter};
use crate::{Error, Result};

/// Rows per weight panel: 32 f32 are 8 SSE registers, 4 AVX registers, 2 AVX-512 registers;
/// the wider kernels run 2 or 4 panels side by side so that every variant keeps 8 independent
/// accumulator chains.
pub const PANEL: usize = 32;

/// One layer of a torch `nn.LSTM`, as torch stores it (row-major, gate rows ordered i, f, g, o).
#[derive(Debug, Clone, Copy)]
pub struct TorchLstmLayer<'a> {
    /// 4H × in_l, row-major (`in_0` = input size, `in_l` = H for l ≥ 1).
    pub weight_ih: &'a [f64],
    /// 4H × H, row-major.
    pub weight_hh: &'a [f64],
    /// 4H.
    pub bias_ih: &'a [f64],
    /// 4H.
    pub bias_hh: &'a [f64],
}

/// One layer in the kernel's layout (see the module documentation).
#[derive(Clone)]
struct PackedLayer {
    /// Width of the layer's input (D for layer 0, H after).
    input: usize,
    /// Panels of [`PANEL`] rows × (input + H) columns, column-major within a panel; the rows
    /// past 4H (padding up to a multiple of [`PANEL`]) are zero.
    weights: Vec<f32>,
    /// b_ih + b_hh, padded with zeros like the rows.
    bias: Vec<f32>,
}

/// An LSTM stack with a linear head, immutable once built; share it behind an `Arc`.
#[derive(Clone)]
pub struct LstmNet {
    input_size: usize,
    hidden_size: usize,
    /// 4H rounded up to a multiple of [`PANEL`].
    padded_rows: usize,
    layers: Vec<PackedLayer>,
    head_weight: Vec<f64>,
    head_bias: f64,
    isa: Isa,
}

impl std::fmt::Debug for LstmNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LstmNet")
            .field("input_size", &self.input_size)
            .field("hidden_size", &self.hidden_size)
            .field("num_layers", &self.layers.len())
            .field("isa", &self.isa)
            .finish_non_exhaustive()
    }
}

/// The recurrent state (h, c) of every layer; preallocated, reused across ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmState {
    hidden_size: usize,
    /// L × H, layer-major.
    h: Vec<f32>,
    /// L × H, layer-major (f64: see [`cell`]).
    c: Vec<f64>,
}

impl LstmState {
    /// Back to the zero state torch starts a sequence from.
    pub fn reset(&mut self) {
        self.h.fill(0.0);
        self.c.fill(0.0);
    }

    pub fn num_layers(&self) -> usize {
        self.h.len() / self.hidden_size
    }

    /// h of `layer` (0-based).
    pub fn h(&self, layer: usize) -> &[f32] {
        &self.h[layer * self.hidden_size..(layer + 1) * self.hidden_size]
    }

    /// c of `layer` (0-based).
    pub fn c(&self, layer: usize) -> &[f64] {
        &self.c[layer * self.hidden_size..(layer + 1) * self.hidden_size]
    }

    /// Writes h and c into an encoder's state record ([`crate::state`]).
    pub(crate) fn write_state(&self, w: &mut StateWriter) {
        w.f32s(&self.h);
        w.f64s(&self.c);
    }

    /// A state of this one's sizes with the h and c [`LstmState::write_state`] wrote.
    pub(crate) fn read_state(&self, r: &mut StateReader<'_>) -> Result<LstmState> {
        let h = r.f32s("h", self.h.len())?;
        let c = r.f64s("c", self.c.len())?;
        Ok(LstmState { hidden_size: self.hidden_size, h, c })
    }
}

/// Working memory of [`LstmNet::step`] and [`LstmNet::run_window`], so that neither allocates.
#[derive(Debug, Clone)]
pub struct Scratch {
    /// One step's pre-activations, `padded_rows`.
    gates: Vec<f32>,
    /// Window: every step's input projection of the current layer, T × `padded_rows`.
    projections: Vec<f32>,
    /// Window: the current layer's input sequence, then its h sequence, T × max(D, H).
    sequence: Vec<f32>,
    /// The cell state of the current layer (window), H.
    c: Vec<f64>,
    /// The sample in f32, D.
    x32: Vec<f32>,
    /// Window: the longest window this scratch holds.
    window: usize,
}

impl Scratch {
    /// The longest window [`LstmNet::run_window`] accepts with this scratch (0: steps only).
    pub fn window(&self) -> usize {
        self.window
    }
}

/// Window mode as a pipeline: the state of every window still in flight. The window that
/// decides tick t covers samples t − T + 1 … t (T = `timestep`; fewer at the start) and runs
/// from a zero state; it starts at sample t − T + 1, so at tick t the windows of ticks
/// t … t + T − 1 have all begun and *all of them need sample t next*. [`LstmNet::pipeline_push`]
/// therefore advances every window in flight by one step on the new sample, emits the oldest
/// one (complete: it has now seen its T samples) and starts a new one. Each tick still computes
/// T LSTM steps, the same arithmetic in the same order as re-running the window
/// ([`LstmNet::run_window`]; the outputs are bit-identical), but as one batch: each weight is
/// loaded once per tick for T states instead of T times, and layer 0's input projection of the
/// sample is shared by all of them.
#[derive(Debug, Clone)]
pub struct WindowPipeline {
    timestep: usize,
    /// Ticks pushed since the last reset.
    tick: u64,
    /// h of every window in flight: slot × layer × H (slot = its first tick mod T).
    h: Vec<f32>,
    /// c, laid out as `h` (f64: see [`cell`]).
    c: Vec<f64>,
    /// Pre-activations of every slot: slot × `padded_rows`.
    gates: Vec<f32>,
    /// bias + W_ih x of layer 0 for the current sample, `padded_rows`.
    shared: Vec<f32>,
    /// The sample in f32.
    x32: Vec<f32>,
}

impl WindowPipeline {
    pub fn timestep(&self) -> usize {
        self.timestep
    }
    /// Ticks pushed since the last reset.
    pub fn ticks(&self) -> u64 {
        self.tick
    }
    /// Back to no window in flight (the next sample starts the first window).
    pub fn reset(&mut self) {
        self.tick = 0;
        self.h.fill(0.0);
        self.c.fill(0.0);
    }

    /// Writes the windows in flight (the tick, every slot's h and c) into an encoder's state
    /// record ([`crate::state`]); the rest is scratch, recomputed every tick.
    pub(crate) fn write_state(&self, w: &mut StateWriter) {
        w.u64(self.tick);
        w.f32s(&self.h);
        w.f64s(&self.c);
    }

    /// A pipeline of this one's sizes with the windows [`WindowPipeline::write_state`] wrote.
    pub(crate) fn read_state(&self, r: &mut StateReader<'_>) -> Result<WindowPipeline> {
        let tick = r.u64("pipeline.tick")?;
        let h = r.f32s("pipeline.h", self.h.len())?;
        let c = r.f64s("pipeline.c", self.c.len())?;
        Ok(WindowPipeline { tick, h, c, ..self.clone() })
    }
}

/// The states of B independent streams of one network, stepped together by
/// [`LstmNet::step_batch`]: the same weights serve every stream, so each weight column loaded
/// from cache is multiplied into several streams' accumulators (a matrix–matrix product per
/// layer) instead of once per stream. Stream s's outputs are bit for bit those of its own
/// [`LstmState`] stepped by [`LstmNet::step`] on the same instruction set: each (row, stream)
/// sum runs in the same order (bias, input columns, hidden columns) with the same multiply-add.
///
/// Layout, stream-major: stream s owns `[x (D) | h_0 (H) | … | h_{L−1} (H)]` in f32, so the
/// input of layer l and its own h are adjacent (one column run, as in the packed weights), its
/// c (L × H, f64) and one row of pre-activations.
#[derive(Debug, Clone)]
pub struct LstmBatch {
    streams: usize,
    hidden: usize,
    layers: usize,
    /// D + L · H: one stream's run of `xh`.
    stride: usize,
    /// streams × [x | h_0 | … | h_{L−1}].
    xh: Vec<f32>,
    /// streams × L × H.
    c: Vec<f64>,
    /// streams × `padded_rows`.
    gates: Vec<f32>,
}

impl LstmBatch {
    /// The number of streams B.
    pub fn streams(&self) -> usize {
        self.streams
    }

    /// Every stream back to the zero state.
    pub fn reset(&mut self) {
        self.xh.fill(0.0);
        self.c.fill(0.0);
    }

    /// h of `layer` of stream `s`.
    pub fn h(&self, s: usize, layer: usize) -> &[f32] {
        let at = s * self.stride + self.stride - (self.layers - layer) * self.hidden;
        &self.xh[at..at + self.hidden]
    }

    /// c of `layer` of stream `s`.
    pub fn c(&self, s: usize, layer: usize) -> &[f64] {
        let at = (s * self.layers + layer) * self.hidden;
        &self.c[at..at + self.hidden]
    }
}

impl LstmNet {
    /// Builds the kernel's layout from torch's parameters, running with [`Isa::detect`]. Shapes
    /// and finiteness are checked (the weights loader checks them first, naming the JSON field);
    /// weights are rounded to f32 (exact for weights torch trained in f32).
    pub fn new(
        input_size: usize,
        hidden_size: usize,
        layers: &[TorchLstmLayer<'_>],
        head_weight: &[f64],
        head_bias: f64,
    ) -> Result<Self> {
        if input_size == 0 || hidden_size == 0 || layers.is_empty() {
            return Err(Error::Shape(format!(
                "LSTM needs input_size, hidden_size and layers >= 1, got {input_size}, {hidden_size}, {}",
                layers.len()
            )));
        }
        let h = hidden_size;
        let rows = 4 * h;
        let padded_rows = rows.div_ceil(PANEL) * PANEL;
        let mut packed = Vec::with_capacity(layers.len());
        for (l, t) in layers.iter().enumerate() {
            let input = if l == 0 { input_size } else { h };
            let want = [("weight_ih", t.weight_ih.len(), rows * input), ("weight_hh", t.weight_hh.len(), rows * h)];
            for (name, got, n) in
                want.into_iter().chain([("bias_ih", t.bias_ih.len(), rows), ("bias_hh", t.bias_hh.len(), rows)])
            {
                if got != n {
                    return Err(Error::Shape(format!("layer {l} {name}: {got} values, expected {n}")));
                }
            }
            let all = [t.weight_ih, t.weight_hh, t.bias_ih, t.bias_hh];
            // f32-finite too: a weight beyond f32's range would become infinite when rounded
            if all.iter().any(|a| a.iter().any(|v| !(*v as f32).is_finite())) {
                return Err(Error::NonFinite { what: "LSTM weights", index: l });
            }
            let cols = input + h;
            let mut weights = vec![0.0f32; padded_rows * cols];
            for (p, panel) in weights.chunks_exact_mut(PANEL * cols).enumerate() {
                for (j, column) in panel.chunks_exact_mut(PANEL).enumerate() {
                    for (r, w) in column.iter_mut().enumerate() {
                        let row = p * PANEL + r;
                        if row < rows {
                            let v =
                                if j < input { t.weight_ih[row * input + j] } else { t.weight_hh[row * h + j - input] };
                            *w = v as f32;
                        }
                    }
                }
            }
            let mut bias = vec![0.0f32; padded_rows];
            for (b, (bi, bh)) in bias.iter_mut().zip(t.bias_ih.iter().zip(t.bias_hh)) {
                *b = (bi + bh) as f32;
            }
            packed.push(PackedLayer { input, weights, bias });
        }
        if head_weight.len() != h {
            return Err(Error::Shape(format!("head weight: {} values, expected hidden_size = {h}", head_weight.len())));
        }
        if head_weight.iter().any(|v| !v.is_finite()) || !head_bias.is_finite() {
            return Err(Error::NonFinite { what: "LSTM head", index: 0 });
        }
        Ok(LstmNet {
            input_size,
            hidden_size,
            padded_rows,
            layers: packed,
            head_weight: head_weight.to_vec(),
            head_bias,
            isa: Isa::detect(),
        })
    }

    /// The same network running its kernels with `isa`; [`Error::Config`] when this CPU lacks it.
    pub fn with_isa(mut self, isa: Isa) -> Result<Self> {
        if !isa.is_available() {
            return Err(Error::config("isa", format!("this CPU cannot run the {} kernels", isa.name())));
        }
        self.isa = isa;
        Ok(self)
    }

    pub fn isa(&self) -> Isa {
        self.isa
    }
    pub fn input_size(&self) -> usize {
        self.input_size
    }
    pub fn hidden_size(&self) -> usize {
        self.hidden_size
    }
    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    /// A zero state for this network.
    pub fn new_state(&self) -> LstmState {
        let n = self.layers.len() * self.hidden_size;
        LstmState { hidden_size: self.hidden_size, h: vec![0.0; n], c: vec![0.0; n] }
    }

    /// Working memory for [`LstmNet::step`] and for [`LstmNet::run_window`] over up to
    /// `window` samples (0 for steps only).
    pub fn new_scratch(&self, window: usize) -> Scratch {
        let width = self.input_size.max(self.hidden_size);
        Scratch {
            gates: vec![0.0; self.padded_rows],
            projections: vec![0.0; window * self.padded_rows],
            sequence: vec![0.0; window * width],
            c: vec![0.0; self.hidden_size],
            x32: vec![0.0; self.input_size],
            window,
        }
    }

    /// One time step: feeds the normalised sample `x` (length `input_size`) through every
    /// layer, updating `state` in place, and returns the head's output. Allocates nothing.
    ///
    /// # Panics
    /// When `x`, `state` or `scratch` do not have this network's sizes (make them with
    /// [`LstmNet::new_state`] and [`LstmNet::new_scratch`]).
    #[inline]
    pub fn step(&self, state: &mut LstmState, x: &[f64], scratch: &mut Scratch) -> f64 {
        let h = self.hidden_size;
        assert!(
            x.len() == self.input_size
                && state.h.len() == self.layers.len() * h
                && state.hidden_size == h
                && scratch.gates.len() == self.padded_rows,
            "LstmNet::step: sample, state or scratch of another network"
        );
        step_on(self.isa, self, state, x, scratch)
    }

    /// The output after running the normalised samples `older` then `newer` (rows of
    /// `input_size`, e.g. the two halves of a ring buffer) from a zero state: what `step` gives
    /// on the last of them after a reset, bit for bit, but computed layer by layer, so that
    /// each layer's input projection is one matrix product over the window. Allocates nothing.
    /// An empty window gives the head's bias.
    ///
    /// # Panics
    /// When the rows do not have `input_size` values or there are more than the scratch's
    /// [`Scratch::window`].
    pub fn run_window(&self, older: &[f64], newer: &[f64], scratch: &mut Scratch) -> f64 {
        let d = self.input_size;
        assert!(
            older.len().is_multiple_of(d)
                && newer.len().is_multiple_of(d)
                && (older.len() + newer.len()) / d <= scratch.window
                && scratch.gates.len() == self.padded_rows,
            "LstmNet::run_window: rows of another width, or a window longer than the scratch"
        );
        window_on(self.isa, self, older, newer, scratch)
    }

    /// An empty pipeline of windows of `timestep` (≥ 1) samples for [`LstmNet::pipeline_push`].
    pub fn new_pipeline(&self, timestep: usize) -> Result<WindowPipeline> {
        if timestep == 0 {
            return Err(Error::config("timestep", "a window needs at least one sample"));
        }
        let per_slot = self.layers.len() * self.hidden_size;
        Ok(WindowPipeline {
            timestep,
            tick: 0,
            h: vec![0.0; timestep * per_slot],
            c: vec![0.0; timestep * per_slot],
            gates: vec![0.0; timestep * self.padded_rows],
            shared: vec![0.0; self.padded_rows],
            x32: vec![0.0; self.input_size],
        })
    }

    /// Window mode, one tick: pushes the normalised sample `x` into every window in flight and
    /// returns the output of the window ending at it (see [`WindowPipeline`]): the same value,
    /// bit for bit, as [`LstmNet::run_window`] over the last `timestep` samples. Allocates nothing.
    ///
    /// # Panics
    /// When `x` or the pipeline are not of this network (make it with [`LstmNet::new_pipeline`]).
    pub fn pipeline_push(&self, pipeline: &mut WindowPipeline, x: &[f64]) -> f64 {
        assert!(
            x.len() == self.input_size
                && pipeline.shared.len() == self.padded_rows
                && pipeline.h.len() == pipeline.timestep * self.layers.len() * self.hidden_size,
            "LstmNet::pipeline_push: sample or pipeline of another network"
        );
        pipeline_on(self.isa, self, pipeline, x)
    }

    /// Zero states for `streams` streams, stepped together by [`LstmNet::step_batch`].
    pub fn new_batch(&self, streams: usize) -> LstmBatch {
        let (h, layers) = (self.hidden_size, self.layers.len());
        let stride = self.input_size + layers * h;
        LstmBatch {
            streams,
            hidden: h,
            layers,
            stride,
            xh: vec![0.0; streams * stride],
            c: vec![0.0; streams * layers * h],
            gates: vec![0.0; streams * self.padded_rows],
        }
    }

    /// One time step of every stream of `batch`: `xs` holds stream s's normalised sample at
    /// `s · input_size`, and `outputs[s]` receives its head's output, bit for bit what
    /// [`LstmNet::step`] gives on that stream's own state. Allocates nothing.
    ///
    /// # Panics
    /// When `xs` or `outputs` do not hold one sample / value per stream, or the batch is of
    /// another network (make it with [`LstmNet::new_batch`]).
    pub fn step_batch(&self, batch: &mut LstmBatch, xs: &[f64], outputs: &mut [f64]) {
        let b = batch.streams;
        assert!(
            xs.len() == b * self.input_size
                && outputs.len() == b
                && batch.hidden == self.hidden_size
                && batch.layers == self.layers.len()
                && batch.stride == self.input_size + self.layers.len() * self.hidden_size,
            "LstmNet::step_batch: samples, outputs or batch of another network"
        );
        batch_on(self.isa, self, batch, xs, outputs);
    }

    /// The linear head on the last layer's h, in f64.
    #[inline(always)]
    fn head(&self, h_last: &[f32]) -> f64 {
        let mut acc = [0.0f64; 4];
        let (chunks, rest) = h_last.as_chunks::<4>();
        let (wchunks, wrest) = self.head_weight.as_chunks::<4>();
        for (a, b) in chunks.iter().zip(wchunks) {
            for k in 0..4 {
                acc[k] += f64::from(a[k]) * b[k];
            }
        }
        let tail: f64 = rest.iter().zip(wrest).map(|(a, b)| f64::from(*a) * b).sum();
        (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail + self.head_bias
    }
}

// ---------------------------------------------------------------------------------------------
// the kernels, generic over how many panels run side by side (G) and the multiply-add (M)

/// acc + w · v, either as two roundings or fused.
trait MulAdd {
    fn madd(acc: f32, w: f32, v: f32) -> f32;
    fn madd64(acc: f64, w: f64, v: f64) -> f64;
}

/// Multiply, then add (the baseline has no FMA; `mul_add` would be a slow library call).
struct Plain;
impl MulAdd for Plain {
    #[inline(always)]
    fn madd(acc: f32, w: f32, v: f32) -> f32 {
        acc + w * v
    }
    #[inline(always)]
    fn madd64(acc: f64, w: f64, v: f64) -> f64 {
        acc + w * v
    }
}

/// One fused multiply-add (compiled only into the FMA kernels).
struct Fused;
impl MulAdd for Fused {
    #[inline(always)]
    fn madd(acc: f32, w: f32, v: f32) -> f32 {
        w.mul_add(v, acc)
    }
    #[inline(always)]
    fn madd64(acc: f64, w: f64, v: f64) -> f64 {
        w.mul_add(v, acc)
    }
}

dispatch! {
    /// [`LstmNet::step`] on `isa`: 1, 2 or 4 panels side by side, FMA where there is one.
    #[inline]
    fn step_on(isa, net: &LstmNet, state: &mut LstmState, x: &[f64], scratch: &mut Scratch) -> f64 {
        baseline => step_kernel::<1, Plain>(net, state, x, scratch),
        avx2 => step_kernel::<2, Fused>(net, state, x, scratch),
        avx512 => step_kernel::<4, Fused>(net, state, x, scratch),
    }
}

dispatch! {
    /// [`LstmNet::run_window`] on `isa`, panels as in [`step_on`].
    fn window_on(isa, net: &LstmNet, older: &[f64], newer: &[f64], scratch: &mut Scratch) -> f64 {
        baseline => window_kernel::<1, Plain>(net, older, newer, scratch),
        avx2 => window_kernel::<2, Fused>(net, older, newer, scratch),
        avx512 => window_kernel::<4, Fused>(net, older, newer, scratch),
    }
}

/// `out[g] += Σ_k W[panel p + g][column first + k] · v[k]` for the `W` panels `p .. p + W`, with
/// every accumulator in a register for the whole column loop.
#[inline(always)]
fn panel_group<const W: usize, M: MulAdd>(
    weights: &[f32],
    cols: usize,
    first: usize,
    p: usize,
    v: &[f32],
    out: &mut [[f32; PANEL]],
) {
    let columns: [&[[f32; PANEL]]; W] = std::array::from_fn(|g| {
        let start = ((p + g) * cols + first) * PANEL;
        weights[start..start + v.len() * PANEL].as_chunks::<PANEL>().0
    });
    let mut acc: [[f32; PANEL]; W] = std::array::from_fn(|g| out[g]);
    for (k, &x) in v.iter().enumerate() {
        for g in 0..W {
            let w = &columns[g][k];
            for r in 0..PANEL {
                acc[g][r] = M::madd(acc[g][r], w[r], x);
            }
        }
    }
    out[..W].copy_from_slice(&acc);
}

/// `out` = bias + W_ih x for the panels `p .. p + W` of `layer`.
#[inline(always)]
fn project<const W: usize, M: MulAdd>(layer: &PackedLayer, cols: usize, p: usize, x: &[f32], out: &mut [[f32; PANEL]]) {
    for (g, o) in out.iter_mut().enumerate() {
        o.copy_from_slice(&layer.bias[(p + g) * PANEL..(p + g + 1) * PANEL]);
    }
    panel_group::<W, M>(&layer.weights, cols, 0, p, x, out);
}

/// `acc += W[:, first .. first + v.len()] · v` over all panels of a layer (`acc` has `padded_rows`).
#[inline(always)]
fn matvec_acc<const G: usize, M: MulAdd>(weights: &[f32], cols: usize, first: usize, v: &[f32], acc: &mut [f32]) {
    let (panels, _) = acc.as_chunks_mut::<PANEL>();
    let wide = panels.len() / G * G;
    for p in (0..wide).step_by(G) {
        panel_group::<G, M>(weights, cols, first, p, v, &mut panels[p..p + G]);
    }
    for p in wide..panels.len() {
        panel_group::<1, M>(weights, cols, first, p, v, &mut panels[p..p + 1]);
    }
}

#[inline(always)]
fn step_kernel<const G: usize, M: MulAdd>(
    net: &LstmNet,
    state: &mut LstmState,
    x: &[f64],
    scratch: &mut Scratch,
) -> f64 {
    let h = net.hidden_size;
    let d = net.input_size;
    let Scratch { gates, x32, .. } = scratch;
    for (o, v) in x32[..d].iter_mut().zip(x) {
        *o = *v as f32;
    }
    for (l, layer) in net.layers.iter().enumerate() {
        // h of the layers below (the last H of it feed this layer) and this layer's own h
        let (below, own) = state.h.split_at_mut(l * h);
        let own = &mut own[..h];
        let input: &[f32] = if l == 0 { &x32[..d] } else { &below[(l - 1) * h..] };
        let cols = layer.input + h;
        gates.copy_from_slice(&layer.bias);
        matvec_acc::<G, M>(&layer.weights, cols, 0, input, gates);
        matvec_acc::<G, M>(&layer.weights, cols, layer.input, own, gates);
        cell::<M>(gates, &mut state.c[l * h..(l + 1) * h], own);
    }
    net.head(&state.h[(net.layers.len() - 1) * h..])
}

#[inline(always)]
fn window_kernel<const G: usize, M: MulAdd>(net: &LstmNet, older: &[f64], newer: &[f64], scratch: &mut Scratch) -> f64 {
    let (d, h, rows) = (net.input_size, net.hidden_size, net.padded_rows);
    let t = (older.len() + newer.len()) / d;
    if t == 0 {
        return net.head_bias;
    }
    let Scratch { gates, projections, sequence, c, .. } = scratch;
    for (o, v) in sequence.iter_mut().zip(older.iter().chain(newer)) {
        *o = *v as f32;
    }
    let proj = &mut projections[..t * rows];
    for layer in &net.layers {
        let input = layer.input;
        let cols = input + h;
        // 1. every step's input projection, bias + W_ih x_s, a panel group at a time so that
        //    the group's input columns stay in L1 across the window
        let (panels, _) = proj.as_chunks_mut::<PANEL>();
        let per_step = rows / PANEL;
        let wide = per_step / G * G;
        for p in (0..wide).step_by(G) {
            for s in 0..t {
                let out = &mut panels[s * per_step + p..s * per_step + p + G];
                project::<G, M>(layer, cols, p, &sequence[s * input..(s + 1) * input], out);
            }
        }
        for p in wide..per_step {
            for s in 0..t {
                let out = &mut panels[s * per_step + p..s * per_step + p + 1];
                project::<1, M>(layer, cols, p, &sequence[s * input..(s + 1) * input], out);
            }
        }
        // 2. the recurrence from h = c = 0: gates = projection + W_hh h, then the cell; h_s
        //    overwrites the sequence, whose inputs are all in `proj` by now
        c.fill(0.0);
        for s in 0..t {
            gates.copy_from_slice(&proj[s * rows..(s + 1) * rows]);
            if s > 0 {
                matvec_acc::<G, M>(&layer.weights, cols, input, &sequence[(s - 1) * h..s * h], gates);
            }
            cell::<M>(gates, c, &mut sequence[s * h..(s + 1) * h]);
        }
    }
    net.head(&sequence[(t - 1) * h..t * h])
}

dispatch! {
    /// [`LstmNet::pipeline_push`] on `isa`: 1, 3 or 8 windows' states at once ([`panel_states`]).
    fn pipeline_on(isa, net: &LstmNet, pipeline: &mut WindowPipeline, x: &[f64]) -> f64 {
        baseline => pipeline_kernel::<1, Plain>(net, pipeline, x),
        avx2 => pipeline_kernel::<3, Fused>(net, pipeline, x),
        avx512 => pipeline_kernel::<8, Fused>(net, pipeline, x),
    }
}

/// `gates[s][panel p] += Σ_k W[panel p][column first + k] · v_s[k]` for `S` states at once (S = 1,
/// 3, 8 for the baseline, AVX2 and AVX-512: measured best of 1–8 on the 2 × 64 bench):
/// the panel's columns are loaded once for all of them.
#[inline(always)]
fn panel_states<const S: usize, M: MulAdd>(columns: &[[f32; PANEL]], v: [&[f32]; S], out: [&mut [f32; PANEL]; S]) {
    let n = columns.len();
    let v: [&[f32]; S] = std::array::from_fn(|s| &v[s][..n]);
    let mut acc: [[f32; PANEL]; S] = std::array::from_fn(|s| *out[s]);
    for (k, w) in columns.iter().enumerate() {
        // the S inputs first (bounds known from the slices above), then S × PANEL multiply-adds
        let x: [f32; S] = std::array::from_fn(|s| v[s][k]);
        // rows outermost: the small state loop unrolls inside, and the row loop vectorises
        for r in 0..PANEL {
            for s in 0..S {
                acc[s][r] = M::madd(acc[s][r], w[r], x[s]);
            }
        }
    }
    for (o, a) in out.into_iter().zip(acc) {
        *o = a;
    }
}

#[inline(always)]
fn pipeline_kernel<const S: usize, M: MulAdd>(net: &LstmNet, pl: &mut WindowPipeline, x: &[f64]) -> f64 {
    let (h, rows, layers) = (net.hidden_size, net.padded_rows, net.layers.len());
    let t = pl.timestep;
    let per_slot = layers * h;
    // the window starting now takes the slot of the one that finished last tick
    let new = (pl.tick % t as u64) as usize;
    pl.h[new * per_slot..(new + 1) * per_slot].fill(0.0);
    pl.c[new * per_slot..(new + 1) * per_slot].fill(0.0);
    // in flight: slots 0 ..= tick until the pipeline is full, then all of them
    let active = (pl.tick.min(t as u64 - 1) + 1) as usize;
    for (o, v) in pl.x32.iter_mut().zip(x) {
        *o = *v as f32;
    }
    let WindowPipeline { h: hs, c: cs, gates, shared, x32, .. } = pl;
    let gates = &mut gates[..active * rows];
    for (l, layer) in net.layers.iter().enumerate() {
        let cols = layer.input + h;
        // every slot's sum starts as bias + W_ih x, shared by all for layer 0 (the same sample)
        // and continues over the columns of `vector(slot)` from column `first`
        let first = if l == 0 {
            shared.copy_from_slice(&layer.bias);
            matvec_acc::<1, M>(&layer.weights, cols, 0, x32, shared);
            for g in gates.chunks_exact_mut(rows) {
                g.copy_from_slice(shared);
            }
            layer.input
        } else {
            for g in gates.chunks_exact_mut(rows) {
                g.copy_from_slice(&layer.bias);
            }
            0
        };
        // layer 0: [h_0]; layer l ≥ 1: [new h_{l−1} | h_l], adjacent in a slot's memory
        let from = if l == 0 { 0 } else { (l - 1) * h };
        let width = cols - first;
        let vector = |slot: usize| &hs[slot * per_slot + from..slot * per_slot + from + width];
        panels_times_states::<S, M>(layer, cols, first, gates, active, &vector);
        for (slot, g) in gates.chunks_exact(rows).enumerate() {
            let at = slot * per_slot + l * h;
            cell::<M>(g, &mut cs[at..at + h], &mut hs[at..at + h]);
        }
    }
    // the window that started T − 1 ticks ago (or at tick 0, before the pipeline is full)
    let oldest = if pl.tick + 1 >= t as u64 { ((pl.tick + 1) % t as u64) as usize } else { 0 };
    pl.tick += 1;
    let at = oldest * per_slot + (layers - 1) * h;
    net.head(&pl.h[at..at + h])
}

/// For each of the `n` states (gates `gates[s · rows ..]`, vector `vector(s)`): every panel's
/// columns `first ..` of `layer` times the vector, added to the state's gates; S states per
/// pass ([`panel_states`]), the rest one by one.
#[inline(always)]
fn panels_times_states<'v, const S: usize, M: MulAdd>(
    layer: &PackedLayer,
    cols: usize,
    first: usize,
    gates: &mut [f32],
    n: usize,
    vector: &impl Fn(usize) -> &'v [f32],
) {
    let width = cols - first;
    let (panels, _) = gates.as_chunks_mut::<PANEL>();
    let per_row = layer.bias.len() / PANEL;
    let wide = n / S * S;
    for p in 0..per_row {
        let start = (p * cols + first) * PANEL;
        let columns = layer.weights[start..start + width * PANEL].as_chunks::<PANEL>().0;
        let mut s = 0;
        while s < wide {
            let (v, out) = pick_states::<S>(panels, per_row, p, s, vector);
            panel_states::<S, M>(columns, v, out);
            s += S;
        }
        while s < n {
            let (v, out) = pick_states::<1>(panels, per_row, p, s, vector);
            panel_states::<1, M>(columns, v, out);
            s += 1;
        }
    }
}

/// The vectors and the gate panels `p` of the `S` slots from `slot` on (distinct slots, so the
/// panels are disjoint borrows).
#[inline(always)]
fn pick_states<'v, 'g, const S: usize>(
    panels: &'g mut [[f32; PANEL]],
    per_row: usize,
    p: usize,
    slot: usize,
    vector: &impl Fn(usize) -> &'v [f32],
) -> ([&'v [f32]; S], [&'g mut [f32; PANEL]; S]) {
    let v = std::array::from_fn(|s| vector(slot + s));
    // slots are `per_row` panels apart: split the run of S slots off, then take panel p of each
    let run = &mut panels[slot * per_row..(slot + S) * per_row];
    let mut it = run.chunks_exact_mut(per_row).map(|c| &mut c[p]);
    let out = std::array::from_fn(|_| it.next().expect("S slots"));
    (v, out)
}

dispatch! {
    /// [`LstmNet::step_batch`] on `isa`: each panel's columns multiplied into 1, 3 or 8
    /// streams' accumulators per pass ([`panel_states`]).
    fn batch_on(isa, net: &LstmNet, batch: &mut LstmBatch, xs: &[f64], outputs: &mut [f64]) {
        baseline => batch_kernel::<1, Plain>(net, batch, xs, outputs),
        avx2 => batch_kernel::<3, Fused>(net, batch, xs, outputs),
        avx512 => batch_kernel::<8, Fused>(net, batch, xs, outputs),
    }
}

#[inline(always)]
fn batch_kernel<const S: usize, M: MulAdd>(net: &LstmNet, batch: &mut LstmBatch, xs: &[f64], outputs: &mut [f64]) {
    let (d, h, rows, layers) = (net.input_size, net.hidden_size, net.padded_rows, net.layers.len());
    let LstmBatch { streams, stride, xh, c, gates, .. } = batch;
    let (n, stride) = (*streams, *stride);
    for (run, x) in xh.chunks_exact_mut(stride).zip(xs.chunks_exact(d)) {
        for (o, v) in run.iter_mut().zip(x) {
            *o = *v as f32;
        }
    }
    for (l, layer) in net.layers.iter().enumerate() {
        let cols = layer.input + h;
        for g in gates.chunks_exact_mut(rows) {
            g.copy_from_slice(&layer.bias);
        }
        // layer 0: [x | h_0]; layer l ≥ 1: [h_{l−1} (new) | h_l], one run in a stream's memory
        let from = if l == 0 { 0 } else { d + (l - 1) * h };
        let vector = |s: usize| &xh[s * stride + from..s * stride + from + cols];
        panels_times_states::<S, M>(layer, cols, 0, gates, n, &vector);
        for (s, g) in gates.chunks_exact(rows).enumerate() {
            let at = s * stride + d + l * h;
            cell::<M>(g, &mut c[(s * layers + l) * h..(s * layers + l + 1) * h], &mut xh[at..at + h]);
        }
    }
    for (s, o) in outputs.iter_mut().enumerate() {
        let at = s * stride + d + (layers - 1) * h;
        *o = net.head(&xh[at..at + h]);
    }
}

/// The activations are saturated beyond this argument of their exp: in f32, σ(20) and tanh(10)
/// round to exactly 1 and σ(−20) ≈ 2e-9 is within 2e-9 of anything smaller. The clamp also
/// keeps the products of two (1 + e) factors in [`cell`] finite.
const SATURATE: f32 = 20.0;

/// The cell update from the pre-activations `gates` = [i | f | g | o] (each H long):
/// c' = σ(f) c + σ(i) tanh(g), h' = σ(o) tanh(c').
///
/// The activations are f32 (their error is a few 1e-8 absolute, like torch's); c and its
/// update are f64, because c integrates over many ticks: rounding c itself to f32 every tick
/// (torch's f32 inference does) is what drifts over a long recording. With e_x = e^−x for the
/// sigmoids and e_g = e^2g, σ(i) tanh(g) = (e_g − 1) / ((1 + e_i)(e_g + 1)) and
/// h' = (e_c − 1) / ((1 + e_o)(e_c + 1)): three divisions per unit instead of five.
///
/// The units go [`CELL_LANES`] at a time in three passes, the two f32 ones (four
/// exponentials, then the last) apart from the f64 update of c between them: in one loop, f64
/// c sets the vector width, and the f32 work ran at half of it (a quarter with AVX-512); apart,
/// it runs at full width. Every unit computes the same operations either way, so the bits do
/// not depend on the split.
#[inline(always)]
fn cell<M: MulAdd>(gates: &[f32], c: &mut [f64], h: &mut [f32]) {
    let n = h.len();
    let (gi, rest) = gates.split_at(n);
    let (gf, rest) = rest.split_at(n);
    let (gg, go) = rest.split_at(n);
    let full = n / CELL_LANES * CELL_LANES;
    let mut k = 0;
    while k < full {
        let r = k..k + CELL_LANES;
        cell_lanes::<CELL_LANES, M>(
            [&gi[r.clone()], &gf[r.clone()], &gg[r.clone()], &go[r.clone()]].map(|g| g.try_into().expect("lanes")),
            (&mut c[r.clone()]).try_into().expect("lanes"),
            (&mut h[r]).try_into().expect("lanes"),
        );
        k += CELL_LANES;
    }
    for k in full..n {
        let g = [[gi[k]], [gf[k]], [gg[k]], [go[k]]];
        let (mut c1, mut h1) = ([c[k]], [h[k]]);
        cell_lanes::<1, M>([&g[0], &g[1], &g[2], &g[3]], &mut c1, &mut h1);
        (c[k], h[k]) = (c1[0], h1[0]);
    }
}

/// Units per pass of [`cell`]: one AVX-512 register of f32.
const CELL_LANES: usize = 16;

/// [`cell`] on `N` units, gates `[i, f, g, o]`.
#[inline(always)]
fn cell_lanes<const N: usize, M: MulAdd>(g: [&[f32; N]; 4], c: &mut [f64; N], h: &mut [f32; N]) {
    let [gi, gf, gg, go] = g;
    let (mut ig, mut sf, mut d_o) = ([0.0f32; N], [0.0f32; N], [0.0f32; N]);
    for k in 0..N {
        let di = 1.0 + exp_saturated::<M>(-gi[k]);
        sf[k] = 1.0 / (1.0 + exp_saturated::<M>(-gf[k]));
        let eg = exp_saturated::<M>(2.0 * gg[k]);
        d_o[k] = 1.0 + exp_saturated::<M>(-go[k]);
        ig[k] = (eg - 1.0) / (di * (eg + 1.0));
    }
    let mut cn32 = [0.0f32; N];
    for k in 0..N {
        let cn = M::madd64(f64::from(ig[k]), f64::from(sf[k]), c[k]);
        c[k] = cn;
        cn32[k] = cn as f32;
    }
    for k in 0..N {
        let ec = exp_saturated::<M>(2.0 * cn32[k]);
        h[k] = (ec - 1.0) / (d_o[k] * (ec + 1.0));
    }
}

/// e^x for x clamped to ±[`SATURATE`], branch-free so that loops over it vectorise; relative
/// error < 2e-7. x = k ln2 + r with |r| ≤ ln2 / 2, e^r by its Taylor series to degree 7
/// (remainder < 6e-9), and 2^k assembled in the exponent bits.
#[inline(always)]
fn exp_saturated<M: MulAdd>(x: f32) -> f32 {
    const LOG2_E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that k · LN2_HI is exact for small k (Cephes's C1, C2)
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // adding 1.5 · 2^23 rounds to an integer and leaves it in the low mantissa bits
    const SHIFT: f32 = 12_582_912.0;
    // written as comparisons so that they compile to maxps / minps (a NaN becomes −SATURATE)
    let x = if x > -SATURATE { x } else { -SATURATE };
    let x = if x < SATURATE { x } else { SATURATE };
    let kf = x * LOG2_E + SHIFT;
    let bits = kf.to_bits();
    let k = kf - SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Horner on 1/n!
    let mut p = 1.0 / 5_040.0;
    for c in [1.0 / 720.0, 1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
        p = M::madd(c, p, r);
    }
    // the low 9 bits of the mantissa hold k + 2^22 ≡ k (mod 512): (k + 127) << 23 is 2^k
    let scale = f32::from_bits(bits.wrapping_add(127) << 23);
    p * scale
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sig(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    #[test]
    fn exp_matches_libm() {
        fn worst<M: MulAdd>() -> f64 {
            let mut worst = 0.0f64;
            for i in -200_000..=200_000 {
                let x = i as f32 * 1e-4; // -20 .. 20
                let (a, b) = (f64::from(exp_saturated::<M>(x)), f64::from(x).exp());
                worst = worst.max(((a - b) / b).abs());
            }
            worst
        }
        for (name, w) in [("plain", worst::<Plain>()), ("fused", worst::<Fused>())] {
            assert!(w < 2e-7, "{name} exp relative error {w:e}");
        }
        assert_eq!(exp_saturated::<Plain>(0.0), 1.0);
        assert_eq!(exp_saturated::<Plain>(1e30), exp_saturated::<Plain>(SATURATE));
        assert_eq!(exp_saturated::<Plain>(-1e30), exp_saturated::<Plain>(-SATURATE));
        assert_eq!(exp_saturated::<Plain>(f32::NAN), exp_saturated::<Plain>(-SATURATE));
    }

    #[test]
    fn cell_matches_the_textbook_formulas() {
        // gates and states from tiny to saturating, against σ and tanh from libm in f64
        let mut seed = 3;
        let (mut worst_c, mut worst_h) = (0.0f64, 0.0f64);
        for round in 0..2000 {
            let scale = [0.01, 1.0, 5.0, 30.0, 1e6][round % 5];
            let n = 8;
            let gates: Vec<f32> = (0..4 * n).map(|_| lcg(&mut seed, scale) as f32).collect();
            let c0: Vec<f64> = (0..n).map(|_| lcg(&mut seed, scale.min(10.0))).collect();
            let (mut c, mut h) = (c0.clone(), vec![0.0f32; n]);
            cell::<Plain>(&gates, &mut c, &mut h);
            let g = |k: usize| f64::from(gates[k]);
            for k in 0..n {
                let want_c = sig(g(n + k)) * c0[k] + sig(g(k)) * g(2 * n + k).tanh();
                let want_h = sig(g(3 * n + k)) * want_c.tanh();
                worst_c = worst_c.max((c[k] - want_c).abs() / want_c.abs().max(1.0));
                // h is rounded to f32 once
                worst_h = worst_h.max((f64::from(h[k]) - want_h).abs());
            }
        }
        assert!(worst_c < 3e-7 && worst_h < 3e-7, "cell error c {worst_c:e}, h {worst_h:e}");
    }

    /// One layer, H = 2, D = 1, every value computed by hand from the gate formulas.
    #[test]
    fn tiny_layer_by_hand() {
        // gate rows i0 i1 f0 f1 g0 g1 o0 o1
        let w_ih = [0.5, -0.3, 0.8, 0.1, -0.6, 0.4, 0.2, -0.7];
        let w_hh = [0.1, 0.2, -0.2, 0.3, 0.05, -0.1, 0.3, 0.0, -0.4, 0.25, 0.15, -0.35, 0.6, -0.05, 0.0, 0.45];
        let b_ih = [0.1, -0.1, 0.2, 0.0, -0.05, 0.05, 0.3, -0.2];
        let b_hh = [0.0, 0.05, -0.1, 0.15, 0.02, 0.0, -0.1, 0.1];
        let head = [0.9, -1.1];
        let hb = 0.05;
        let layer = TorchLstmLayer { weight_ih: &w_ih, weight_hh: &w_hh, bias_ih: &b_ih, bias_hh: &b_hh };
        for isa in available() {
            let net = LstmNet::new(1, 2, &[layer], &head, hb).unwrap().with_isa(isa).unwrap();
            let mut st = net.new_state();
            let mut sc = net.new_scratch(0);

            // tick 1: x = 0.3 from h = c = 0, so only W_ih x + b_ih + b_hh matter
            let x1 = 0.3;
            let i0 = sig(0.5 * x1 + 0.1 + 0.0);
            let i1 = sig(-0.3 * x1 - 0.1 + 0.05);
            let f0 = sig(0.8 * x1 + 0.2 - 0.1);
            let f1 = sig(0.1 * x1 + 0.0 + 0.15);
            let g0 = (-0.6 * x1 - 0.05 + 0.02).tanh();
            let g1 = (0.4 * x1 + 0.05 + 0.0).tanh();
            let o0 = sig(0.2 * x1 + 0.3 - 0.1);
            let o1 = sig(-0.7 * x1 - 0.2 + 0.1);
            let c0 = f0 * 0.0 + i0 * g0;
            let c1 = f1 * 0.0 + i1 * g1;
            let h0 = o0 * c0.tanh();
            let h1 = o1 * c1.tanh();
            let y1 = 0.9 * h0 - 1.1 * h1 + 0.05;
            let got1 = net.step(&mut st, &[x1], &mut sc);
            assert!((got1 - y1).abs() < 1e-6, "{isa:?}: {got1} {y1}");
            assert!((f64::from(st.h(0)[0]) - h0).abs() < 1e-6 && (st.c(0)[1] - c1).abs() < 1e-6);

            // tick 2: x = -0.2, now with W_hh h and f ⊙ c
            let x2 = -0.2;
            // torch's weight_hh is row-major 4H × H: row r is [w_hh[2r], w_hh[2r + 1]]
            let pre = |r: usize, wi: f64| wi * x2 + w_hh[2 * r] * h0 + w_hh[2 * r + 1] * h1 + b_ih[r] + b_hh[r];
            let i0b = sig(pre(0, 0.5));
            let i1b = sig(pre(1, -0.3));
            let f0b = sig(pre(2, 0.8));
            let f1b = sig(pre(3, 0.1));
            let g0b = pre(4, -0.6).tanh();
            let g1b = pre(5, 0.4).tanh();
            let o0b = sig(pre(6, 0.2));
            let o1b = sig(pre(7, -0.7));
            let c0b = f0b * c0 + i0b * g0b;
            let c1b = f1b * c1 + i1b * g1b;
            let y2 = 0.9 * (o0b * c0b.tanh()) - 1.1 * (o1b * c1b.tanh()) + 0.05;
            let got2 = net.step(&mut st, &[x2], &mut sc);
            assert!((got2 - y2).abs() < 1e-6, "{isa:?}: {got2} {y2}");
        }
    }

    fn available() -> Vec<Isa> {
        Isa::ALL.into_iter().filter(|i| i.is_available()).collect()
    }

    /// Straightforward torch-semantics LSTM on `Vec<Vec<f64>>`, written independently.
    struct Naive {
        w_ih: Vec<Vec<Vec<f64>>>,
        w_hh: Vec<Vec<Vec<f64>>>,
        b_ih: Vec<Vec<f64>>,
        b_hh: Vec<Vec<f64>>,
        head: Vec<f64>,
        head_b: f64,
    }

    impl Naive {
        fn run(&self, xs: &[Vec<f64>]) -> Vec<f64> {
            let layers = self.w_ih.len();
            let hsz = self.head.len();
            let mut h = vec![vec![0.0; hsz]; layers];
            let mut c = vec![vec![0.0; hsz]; layers];
            let mut out = Vec::new();
            for x in xs {
                let mut input = x.clone();
                for l in 0..layers {
                    let mut pre = vec![0.0; 4 * hsz];
                    for (r, p) in pre.iter_mut().enumerate() {
                        let mut s = self.b_ih[l][r] + self.b_hh[l][r];
                        for (j, v) in input.iter().enumerate() {
                            s += self.w_ih[l][r][j] * v;
                        }
                        for (j, v) in h[l].iter().enumerate() {
                            s += self.w_hh[l][r][j] * v;
                        }
                        *p = s;
                    }
                    for k in 0..hsz {
                        let i = sig(pre[k]);
                        let f = sig(pre[hsz + k]);
                        let g = pre[2 * hsz + k].tanh();
                        let o = sig(pre[3 * hsz + k]);
                        c[l][k] = f * c[l][k] + i * g;
                        h[l][k] = o * c[l][k].tanh();
                    }
                    input = h[l].clone();
                }
                out.push(self.head.iter().zip(&h[layers - 1]).map(|(a, b)| a * b).sum::<f64>() + self.head_b);
            }
            out
        }
    }

    /// A deterministic pseudo-random sequence in (−a, a).
    fn lcg(seed: &mut u64, a: f64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * a
    }

    fn random_naive(d: usize, hsz: usize, layers: usize, seed: &mut u64) -> Naive {
        let mat = |rows: usize, cols: usize, s: &mut u64| -> Vec<Vec<f64>> {
            (0..rows).map(|_| (0..cols).map(|_| f64::from(lcg(s, 0.4) as f32)).collect()).collect()
        };
        let mut n = Naive { w_ih: vec![], w_hh: vec![], b_ih: vec![], b_hh: vec![], head: vec![], head_b: 0.0 };
        for l in 0..layers {
            n.w_ih.push(mat(4 * hsz, if l == 0 { d } else { hsz }, seed));
            n.w_hh.push(mat(4 * hsz, hsz, seed));
            // b_ih + b_hh is rounded to f32 once, so give the sum an exact f32 value
            n.b_ih.push((0..4 * hsz).map(|_| f64::from(lcg(seed, 0.3) as f32)).collect());
            n.b_hh.push(vec![0.0; 4 * hsz]);
        }
        n.head = (0..hsz).map(|_| lcg(seed, 0.5)).collect();
        n.head_b = lcg(seed, 0.1);
        n
    }

    fn net_of(n: &Naive, d: usize) -> LstmNet {
        let flat: Vec<[Vec<f64>; 2]> = (0..n.w_ih.len()).map(|l| [n.w_ih[l].concat(), n.w_hh[l].concat()]).collect();
        let layers: Vec<TorchLstmLayer> = flat
            .iter()
            .enumerate()
            .map(|(l, [ih, hh])| TorchLstmLayer {
                weight_ih: ih,
                weight_hh: hh,
                bias_ih: &n.b_ih[l],
                bias_hh: &n.b_hh[l],
            })
            .collect();
        LstmNet::new(d, n.head.len(), &layers, &n.head, n.head_b).unwrap()
    }

    #[test]
    fn multi_layer_matches_naive_implementation() {
        let mut seed = 7;
        // H = 5 and 7 leave padded rows in the last panel; H = 5 gives 1 panel, 7 gives 1, 24
        // gives 3 (a group of 2 and one left over), 64 (the production size) 8
        for (d, hsz, layers) in [(3, 5, 2), (1, 7, 3), (7, 64, 2), (2, 4, 1), (3, 24, 2), (9, 16, 1)] {
            let naive = random_naive(d, hsz, layers, &mut seed);
            let xs: Vec<Vec<f64>> = (0..60).map(|_| (0..d).map(|_| lcg(&mut seed, 0.5)).collect()).collect();
            let want = naive.run(&xs);
            let mut first: Option<Vec<f64>> = None;
            for isa in available() {
                let net = net_of(&naive, d).with_isa(isa).unwrap();
                let mut st = net.new_state();
                let mut sc = net.new_scratch(0);
                let got: Vec<f64> = xs.iter().map(|x| net.step(&mut st, x, &mut sc)).collect();
                for t in 0..xs.len() {
                    let e = (got[t] - want[t]).abs();
                    assert!(e < 2e-6, "{isa:?} d={d} h={hsz} L={layers} t={t}: {} vs {} ({e:e})", got[t], want[t]);
                }
                // the instruction sets agree with each other to rounding
                if let Some(f) = &first {
                    assert!(f.iter().zip(&got).all(|(a, b)| (a - b).abs() < 1e-6), "{isa:?} against baseline");
                }
                first.get_or_insert(got);
                st.reset();
                assert_eq!(st, net.new_state());
            }
        }
    }

    #[test]
    fn run_window_equals_steps_bit_for_bit() {
        let mut seed = 11;
        for (d, hsz, layers) in [(3, 5, 2), (1, 7, 3), (3, 64, 2), (2, 24, 2), (9, 16, 1)] {
            let naive = random_naive(d, hsz, layers, &mut seed);
            let xs: Vec<f64> = (0..30 * d).map(|_| lcg(&mut seed, 0.5)).collect();
            for isa in available() {
                let net = net_of(&naive, d).with_isa(isa).unwrap();
                let mut sc = net.new_scratch(30);
                let mut st = net.new_state();
                let mut by_step = 0.0;
                for x in xs.chunks(d) {
                    by_step = net.step(&mut st, x, &mut sc);
                }
                // any split of the window into older and newer rows
                for split in [0, 1, 13, 30] {
                    let (a, b) = xs.split_at(split * d);
                    assert_eq!(net.run_window(a, b, &mut sc), by_step, "{isa:?} d={d} h={hsz} split {split}");
                }
                assert_eq!(net.run_window(&[], &[], &mut sc), naive.head_b);
            }
        }
    }

    #[test]
    fn pipeline_equals_run_window_bit_for_bit() {
        let mut seed = 13;
        // T = 1 (every window one sample), 7 and 9 (S does not divide them), 100; past several wraps;
        // H = 24 leaves a panel group short, D = 9 a wide input
        for (d, hsz, layers, t) in
            [(3, 5, 2, 7), (1, 7, 3, 1), (3, 64, 2, 9), (3, 16, 2, 100), (2, 24, 2, 9), (9, 16, 1, 4)]
        {
            let naive = random_naive(d, hsz, layers, &mut seed);
            let n = if t >= 50 { t + 12 } else { 3 * t + 5 };
            let xs: Vec<f64> = (0..n * d).map(|_| lcg(&mut seed, 0.5)).collect();
            for isa in available() {
                let net = net_of(&naive, d).with_isa(isa).unwrap();
                let mut sc = net.new_scratch(t);
                let mut pl = net.new_pipeline(t).unwrap();
                for round in 0..2 {
                    for i in 0..n {
                        let got = net.pipeline_push(&mut pl, &xs[i * d..(i + 1) * d]);
                        let from = (i + 1).saturating_sub(t);
                        let want = net.run_window(&xs[from * d..(i + 1) * d], &[], &mut sc);
                        assert_eq!(got, want, "{isa:?} d={d} h={hsz} L={layers} T={t} tick {i} round {round}");
                    }
                    assert_eq!(pl.ticks(), n as u64);
                    pl.reset();
                }
            }
        }
        let mut seed = 1;
        let net = net_of(&random_naive(1, 4, 1, &mut seed), 1);
        assert!(matches!(net.new_pipeline(0), Err(Error::Config { .. })));
    }

    #[test]
    fn step_batch_equals_each_streams_own_steps_bit_for_bit() {
        let mut seed = 17;
        // B = 1, 5, 11 and 19 leave a tail after the groups of 3 and of 8; H = 5 and 24 padded
        // rows and a short panel group; D = 9 a wide input; 3 × 64 × 2 the production size
        for (d, hsz, layers, b) in [(3, 5, 2, 11), (1, 7, 3, 5), (3, 64, 2, 19), (2, 24, 2, 8), (9, 16, 1, 1)] {
            let naive = random_naive(d, hsz, layers, &mut seed);
            let ticks = 25;
            // every stream its own signal
            let xs: Vec<f64> = (0..ticks * b * d).map(|_| lcg(&mut seed, 0.5)).collect();
            for isa in available() {
                let net = net_of(&naive, d).with_isa(isa).unwrap();
                let mut batch = net.new_batch(b);
                let mut alone: Vec<LstmState> = (0..b).map(|_| net.new_state()).collect();
                let mut sc = net.new_scratch(0);
                let mut outs = vec![0.0; b];
                for t in 0..ticks {
                    let tick = &xs[t * b * d..(t + 1) * b * d];
                    net.step_batch(&mut batch, tick, &mut outs);
                    for (s, st) in alone.iter_mut().enumerate() {
                        let want = net.step(st, &tick[s * d..(s + 1) * d], &mut sc);
                        let at = format!("{isa:?} d={d} h={hsz} L={layers} B={b} tick {t} stream {s}");
                        assert_eq!(outs[s].to_bits(), want.to_bits(), "{at}");
                        for l in 0..layers {
                            assert_eq!(batch.h(s, l), st.h(l), "{at} h{l}");
                            assert_eq!(batch.c(s, l), st.c(l), "{at} c{l}");
                        }
                    }
                }
                batch.reset();
                net.step_batch(&mut batch, &xs[..b * d], &mut outs);
                let mut fresh = net.new_state();
                assert_eq!(outs[b - 1], net.step(&mut fresh, &xs[(b - 1) * d..b * d], &mut sc), "{isa:?} reset");
            }
        }
    }

    #[test]
    #[should_panic(expected = "step_batch: samples")]
    fn step_batch_refuses_samples_of_another_count() {
        let mut seed = 1;
        let net = net_of(&random_naive(1, 4, 1, &mut seed), 1);
        let mut batch = net.new_batch(3);
        net.step_batch(&mut batch, &[0.0; 2], &mut [0.0; 3]);
    }

    #[test]
    #[should_panic(expected = "longer than the scratch")]
    fn run_window_refuses_a_window_longer_than_its_scratch() {
        let mut seed = 1;
        let net = net_of(&random_naive(1, 4, 1, &mut seed), 1);
        let mut sc = net.new_scratch(5);
        net.run_window(&[0.0; 6], &[], &mut sc);
    }

    #[test]
    fn with_isa_accepts_what_this_cpu_has() {
        for isa in Isa::ALL {
            let mut seed = 2;
            let net = net_of(&random_naive(1, 4, 1, &mut seed), 1);
            assert_eq!(net.with_isa(isa).is_ok(), isa.is_available());
        }
    }

    #[test]
    fn rejects_wrong_shapes_and_non_finite() {
        let w = vec![0.1; 8];
        let hh = vec![0.1; 16];
        let b = vec![0.0; 8];
        let ok = TorchLstmLayer { weight_ih: &w, weight_hh: &hh, bias_ih: &b, bias_hh: &b };
        assert!(LstmNet::new(1, 2, &[ok], &[1.0, 1.0], 0.0).is_ok());
        let short = TorchLstmLayer { weight_hh: &hh[..15], ..ok };
        assert!(matches!(LstmNet::new(1, 2, &[short], &[1.0, 1.0], 0.0), Err(Error::Shape(_))));
        assert!(matches!(LstmNet::new(1, 2, &[ok], &[1.0], 0.0), Err(Error::Shape(_))));
        assert!(matches!(LstmNet::new(1, 2, &[ok], &[1.0, 1.0], f64::NAN), Err(Error::NonFinite { .. })));
        let nan = [f64::NAN; 8];
        let bad = TorchLstmLayer { bias_hh: &nan, ..ok };
        assert!(matches!(LstmNet::new(1, 2, &[bad], &[1.0, 1.0], 0.0), Err(Error::NonFinite { .. })));
        // finite in f64 but not in f32
        let huge = [1e39; 8];
        let bad = TorchLstmLayer { weight_ih: &huge, ..ok };
        assert!(matches!(LstmNet::new(1, 2, &[bad], &[1.0, 1.0], 0.0), Err(Error::NonFinite { .. })));
    }

    #[test]
    fn state_and_scratch_are_send_sync() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<LstmNet>();
        assert_send_sync::<LstmState>();
        assert_send_sync::<Scratch>();
        assert_send_sync::<LstmBatch>();
    }
}
