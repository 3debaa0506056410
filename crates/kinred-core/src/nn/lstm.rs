//! The multi-layer LSTM of the transmit-flag codec, eq. 2.11–2.16, with torch's `nn.LSTM`
//! semantics, and its linear head: one time step per call, in f64, allocating nothing.
//!
//! Per layer l and tick (gate order i, f, g, o, as torch stores them):
//! `gates = W_ih x + b_ih + W_hh h + b_hh`; `i, f, o = σ(·)`, `g = tanh(·)`;
//! `c' = f ⊙ c + i ⊙ g`; `h' = o ⊙ tanh(c')`. The input of layer 0 is the normalised sample,
//! of layer l ≥ 1 the new h of layer l − 1. The output is `w · h_L + b` (torch's `nn.Linear(H, 1)`).
//!
//! Layout, chosen for the per-tick mat-vec (which dominates: 4H × (in + H) multiply-adds per
//! layer): `W_ih` and `W_hh` of a layer are concatenated column-wise into one 4H × (in + H)
//! matrix and stored in *panels* of [`PANEL`] consecutive rows, column-major inside a panel.
//! Each column of a panel is then [`PANEL`] contiguous weights multiplied by one input value
//! into [`PANEL`] independent accumulators: no horizontal sums, no reassociation needed for
//! the compiler to vectorise it, and every weight is read exactly once per step, in order.
//! The two biases are pre-summed (b_ih + b_hh); that changes rounding against torch by about
//! one ulp of the bias, far below the 1e-5 parity tolerance.
//!
//! σ and tanh are evaluated through one branch-free exp (`exp_saturated`) whose relative error is
//! below 1e-15, so the activation loop vectorises too (a libm call per gate does not).
//!
//! What bounds a step (measured, 2 layers × 64, D = 3: 50k multiply-adds, 400 KB of weights,
//! which live in L2, not L1): on the x86-64 baseline (SSE2, no FMA) the mul + add throughput,
//! about 8 µs; with AVX2 + FMA (`-C target-cpu=x86-64-v3`) the L2 → L1 bandwidth, about 4–5
//! µs. Storing exactly-f32 weights as f32 halves the bytes but the f32 → f64 conversions then
//! cost as much (tried: no gain); f64 arithmetic stays.

use crate::{Error, Result};

/// Rows per weight panel: the accumulators of a panel must be about 8 independent vector add
/// chains to hide the add latency, and fit the register file. 16 f64 are 8 SSE2 registers
/// (the x86-64 baseline), 32 are 8 AVX registers.
#[cfg(not(target_feature = "avx"))]
pub const PANEL: usize = 16;
#[cfg(target_feature = "avx")]
pub const PANEL: usize = 32;

/// acc + w · v, fused when the target has FMA (one rounding instead of two; without FMA
/// `mul_add` would be a slow library call).
#[inline(always)]
fn madd(acc: f64, w: f64, v: f64) -> f64 {
    if cfg!(target_feature = "fma") {
        w.mul_add(v, acc)
    } else {
        acc + w * v
    }
}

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
    weights: Vec<f64>,
    /// b_ih + b_hh, padded with zeros like the rows.
    bias: Vec<f64>,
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
}

impl std::fmt::Debug for LstmNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LstmNet")
            .field("input_size", &self.input_size)
            .field("hidden_size", &self.hidden_size)
            .field("num_layers", &self.layers.len())
            .finish_non_exhaustive()
    }
}

/// The recurrent state (h, c) of every layer; preallocated, reused across ticks.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmState {
    hidden_size: usize,
    /// L × H, layer-major.
    h: Vec<f64>,
    /// L × H, layer-major.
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
    pub fn h(&self, layer: usize) -> &[f64] {
        &self.h[layer * self.hidden_size..(layer + 1) * self.hidden_size]
    }

    /// c of `layer` (0-based).
    pub fn c(&self, layer: usize) -> &[f64] {
        &self.c[layer * self.hidden_size..(layer + 1) * self.hidden_size]
    }
}

/// Working memory of [`LstmNet::step`], so that a step allocates nothing.
#[derive(Debug, Clone)]
pub struct Scratch {
    gates: Vec<f64>,
}

impl LstmNet {
    /// Builds the kernel's layout from torch's parameters. Shapes and finiteness are checked
    /// (the weights loader checks them first, naming the JSON field).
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
            if all.iter().any(|a| a.iter().any(|v| !v.is_finite())) {
                return Err(Error::NonFinite { what: "LSTM weights", index: l });
            }
            let cols = input + h;
            let mut weights = vec![0.0; padded_rows * cols];
            for (p, panel) in weights.chunks_exact_mut(PANEL * cols).enumerate() {
                for (j, column) in panel.chunks_exact_mut(PANEL).enumerate() {
                    for (r, w) in column.iter_mut().enumerate() {
                        let row = p * PANEL + r;
                        if row < rows {
                            *w =
                                if j < input { t.weight_ih[row * input + j] } else { t.weight_hh[row * h + j - input] };
                        }
                    }
                }
            }
            let mut bias = vec![0.0; padded_rows];
            for (b, (bi, bh)) in bias.iter_mut().zip(t.bias_ih.iter().zip(t.bias_hh)) {
                *b = bi + bh;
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
        })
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

    /// Working memory for [`LstmNet::step`].
    pub fn new_scratch(&self) -> Scratch {
        Scratch { gates: vec![0.0; self.padded_rows] }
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
        let gates = &mut scratch.gates[..];
        for (l, layer) in self.layers.iter().enumerate() {
            // h of the layers below (the last H of it feed this layer) and this layer's own h
            let (below, own) = state.h.split_at_mut(l * h);
            let own = &mut own[..h];
            let input = if l == 0 { x } else { &below[(l - 1) * h..] };
            matvec(layer, input, own, gates);
            cell(gates, &mut state.c[l * h..(l + 1) * h], own);
        }
        self.head(&state.h[(self.layers.len() - 1) * h..])
    }

    /// The linear head on the last layer's h.
    #[inline]
    fn head(&self, h_last: &[f64]) -> f64 {
        let mut acc = [0.0; 4];
        let (chunks, rest) = h_last.as_chunks::<4>();
        let (wchunks, wrest) = self.head_weight.as_chunks::<4>();
        for (a, b) in chunks.iter().zip(wchunks) {
            for k in 0..4 {
                acc[k] += a[k] * b[k];
            }
        }
        let tail: f64 = rest.iter().zip(wrest).map(|(a, b)| a * b).sum();
        (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail + self.head_bias
    }
}

/// gates = bias + W_ih · x + W_hh · h over the packed panels of `layer`.
#[inline(always)]
fn matvec(layer: &PackedLayer, x: &[f64], h: &[f64], gates: &mut [f64]) {
    let cols = layer.input + h.len();
    let split = PANEL * layer.input;
    let panels = layer.weights.chunks_exact(PANEL * cols);
    let (bias, _) = layer.bias.as_chunks::<PANEL>();
    let (out, _) = gates.as_chunks_mut::<PANEL>();
    for ((panel, b), o) in panels.zip(bias).zip(out) {
        let mut acc = *b;
        let (wx, wh) = panel.split_at(split);
        for (w, &v) in wx.as_chunks::<PANEL>().0.iter().zip(x) {
            for r in 0..PANEL {
                acc[r] = madd(acc[r], w[r], v);
            }
        }
        for (w, &v) in wh.as_chunks::<PANEL>().0.iter().zip(h) {
            for r in 0..PANEL {
                acc[r] = madd(acc[r], w[r], v);
            }
        }
        *o = acc;
    }
}

/// The activations are saturated in f64 beyond this argument of their exp: σ(40) and
/// tanh(20) round to exactly 1, and σ(−40) ≈ 4e-18 is within 5e-18 of anything smaller. The
/// clamp also keeps the products of (1 + e) factors in [`cell`] finite.
const SATURATE: f64 = 40.0;

/// The cell update from the pre-activations `gates` = [i | f | g | o] (each H long):
/// c' = σ(f) c + σ(i) tanh(g), h' = σ(o) tanh(c').
///
/// With e_x = e^−x for the sigmoids and e_g = e^2g, this is c' = c / (1 + e_f) +
/// (e_g − 1) / ((1 + e_i)(e_g + 1)) and h' = (e_c − 1) / ((1 + e_o)(e_c + 1)): written over
/// common denominators it costs two divisions per unit instead of five (a division costs as
/// much as several multiply-adds), with the same absolute rounding error (a few 1e-16).
#[inline(always)]
fn cell(gates: &[f64], c: &mut [f64], h: &mut [f64]) {
    let n = h.len();
    let (gi, rest) = gates.split_at(n);
    let (gf, rest) = rest.split_at(n);
    let (gg, go) = rest.split_at(n);
    let lanes = gi.iter().zip(gf).zip(gg.iter().zip(&go[..n]));
    for (((&i, &f), (&g, &o)), (c, h)) in lanes.zip(c.iter_mut().zip(h.iter_mut())) {
        let di = 1.0 + exp_saturated(-i);
        let df = 1.0 + exp_saturated(-f);
        let eg = exp_saturated(2.0 * g);
        let d_o = 1.0 + exp_saturated(-o);
        let a = di * (eg + 1.0);
        let cn = (*c * a + (eg - 1.0) * df) / (df * a);
        let ec = exp_saturated(2.0 * cn);
        *c = cn;
        *h = (ec - 1.0) / (d_o * (ec + 1.0));
    }
}

/// e^x for x clamped to ±[`SATURATE`], branch-free so that loops over it vectorise; relative
/// error < 1e-15. x = k ln2 + r with |r| ≤ ln2 / 2, e^r by its Taylor series to degree 12
/// (remainder < 2e-16), and 2^k assembled in the exponent bits.
#[inline(always)]
fn exp_saturated(x: f64) -> f64 {
    const LOG2_E: f64 = std::f64::consts::LOG2_E;
    // ln 2 split so that k · LN2_HI is exact for |k| < 2^20 (fdlibm's ln2_hi, ln2_lo)
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // adding 1.5 · 2^52 rounds to an integer and leaves it in the low mantissa bits
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    // written as comparisons so that they compile to maxpd / minpd (a NaN becomes −SATURATE)
    let x = if x > -SATURATE { x } else { -SATURATE };
    let x = if x < SATURATE { x } else { SATURATE };
    let kf = x * LOG2_E + SHIFT;
    let bits = kf.to_bits();
    let k = kf - SHIFT;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // Horner on 1/n!
    let mut p = 1.0 / 479_001_600.0;
    for c in [
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = madd(c, p, r);
    }
    // the low 12 bits of the mantissa hold k (two's complement): (k + 1023) << 52 is 2^k
    let scale = f64::from_bits(bits.wrapping_add(1023) << 52);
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
        let mut worst = 0.0f64;
        for i in -400_000..=400_000 {
            let x = i as f64 * 1e-4; // -40 .. 40
            let (a, b) = (exp_saturated(x), x.exp());
            worst = worst.max(((a - b) / b).abs());
        }
        assert!(worst < 1e-15, "exp relative error {worst:e}");
        assert_eq!(exp_saturated(0.0), 1.0);
        assert_eq!(exp_saturated(1e300), exp_saturated(SATURATE));
        assert_eq!(exp_saturated(-1e300), exp_saturated(-SATURATE));
    }

    #[test]
    fn cell_matches_the_textbook_formulas() {
        // gates and states from tiny to saturating, against σ and tanh from libm
        let mut seed = 3;
        let mut worst = 0.0f64;
        for round in 0..2000 {
            let scale = [0.01, 1.0, 5.0, 30.0, 1e6][round % 5];
            let n = 8;
            let gates: Vec<f64> = (0..4 * n).map(|_| lcg(&mut seed, scale)).collect();
            let c0: Vec<f64> = (0..n).map(|_| lcg(&mut seed, scale.min(10.0))).collect();
            let (mut c, mut h) = (c0.clone(), vec![0.0; n]);
            cell(&gates, &mut c, &mut h);
            for k in 0..n {
                let want_c = sig(gates[n + k]) * c0[k] + sig(gates[k]) * gates[2 * n + k].tanh();
                let want_h = sig(gates[3 * n + k]) * want_c.tanh();
                worst = worst.max((c[k] - want_c).abs() / want_c.abs().max(1.0)).max((h[k] - want_h).abs());
            }
        }
        assert!(worst < 1e-14, "cell error {worst:e}");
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
        let net = LstmNet::new(1, 2, &[layer], &head, hb).unwrap();
        let mut st = net.new_state();
        let mut sc = net.new_scratch();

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
        assert!((got1 - y1).abs() < 1e-14, "{got1} {y1}");
        assert!((st.h(0)[0] - h0).abs() < 1e-15 && (st.c(0)[1] - c1).abs() < 1e-15);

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
        assert!((got2 - y2).abs() < 1e-14, "{got2} {y2}");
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
            (0..rows).map(|_| (0..cols).map(|_| lcg(s, 0.4)).collect()).collect()
        };
        let mut n = Naive { w_ih: vec![], w_hh: vec![], b_ih: vec![], b_hh: vec![], head: vec![], head_b: 0.0 };
        for l in 0..layers {
            n.w_ih.push(mat(4 * hsz, if l == 0 { d } else { hsz }, seed));
            n.w_hh.push(mat(4 * hsz, hsz, seed));
            n.b_ih.push((0..4 * hsz).map(|_| lcg(seed, 0.3)).collect());
            n.b_hh.push((0..4 * hsz).map(|_| lcg(seed, 0.3)).collect());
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
        // H = 5 and 7 leave padded rows in the last panel; 64 is the production size
        for (d, hsz, layers) in [(3, 5, 2), (1, 7, 3), (7, 64, 2), (2, 4, 1)] {
            let naive = random_naive(d, hsz, layers, &mut seed);
            let net = net_of(&naive, d);
            let xs: Vec<Vec<f64>> = (0..60).map(|_| (0..d).map(|_| lcg(&mut seed, 0.5)).collect()).collect();
            let want = naive.run(&xs);
            let mut st = net.new_state();
            let mut sc = net.new_scratch();
            for (t, x) in xs.iter().enumerate() {
                let got = net.step(&mut st, x, &mut sc);
                assert!((got - want[t]).abs() < 1e-12, "d={d} h={hsz} L={layers} t={t}: {got} vs {}", want[t]);
            }
            st.reset();
            assert_eq!(st, net.new_state());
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
    }

    #[test]
    fn state_and_scratch_are_send_sync() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<LstmNet>();
        assert_send_sync::<LstmState>();
        assert_send_sync::<Scratch>();
    }
}
