//! Dense networks (multi-layer perceptrons): the stacked autoencoder's encoder and decoder
//! (Fig. 2.10) and the UMAP reconstruction network (Fig. 2.11) of the dimensionality-reduction
//! codecs, trained in torch (`kinred_rs/training/train_drt.py`) and run here in f64.
//!
//! A layer computes y = act(W x + b) with torch's `nn.Linear` layout (W is out × in, row-major).
//! An optional scaler maps the network's input into [0, 1] per value, x' = (x − min)/(max − min),
//! and an optional output scaler maps its output back, y = min + y'·(max − min). The file format
//! is in docs/weights.md (`kind = "kinred.mlp"` for one network, `"kinred.autoencoder"` for an
//! encoder and decoder pair).

use std::path::Path;

use serde_json::Value;

use crate::isa::{dispatch, Isa};
use crate::names::named_enum;
use crate::weights::{finite, finite_list, named, parse_document, read_text, required};
use crate::{Error, Result};

/// `kind` of a single-network file.
pub const MLP_KIND: &str = "kinred.mlp";
/// `kind` of an encoder + decoder file.
pub const AUTOENCODER_KIND: &str = "kinred.autoencoder";
/// The one `format_version` both kinds have.
pub const MLP_FORMAT_VERSION: u64 = 1;
/// Widest layer accepted (the UMAP reconstruction net's widest is 512).
pub const MAX_WIDTH: usize = 4096;
/// Most layers accepted.
pub const MAX_LAYERS: usize = 32;

named_enum! {
    /// A layer's activation.
    pub enum Activation("activation") { Identity = "identity", Sigmoid = "sigmoid", Tanh = "tanh", Relu = "relu" }
}

impl Activation {
    #[inline(always)]
    fn apply(self, v: f64) -> f64 {
        match self {
            Activation::Identity => v,
            Activation::Sigmoid => 1.0 / (1.0 + exp(-v)),
            Activation::Tanh => tanh(v),
            Activation::Relu => v.max(0.0),
        }
    }
}

/// (e^t − 1, e^t) for |t| ≤ 700, branch-free (so loops over it vectorise): t = n ln 2 + r with
/// |r| ≤ ln 2 / 2 (Cody–Waite), e^r − 1 by its Taylor series to r¹³ (error below 1e-16
/// relative), and e^t − 1 = 2ⁿ(e^r − 1) + (2ⁿ − 1), exact in form for n = 0 (no cancellation
/// near 0). Used by the activations instead of libm, whose calls do not vectorise; it agrees
/// with libm to a few ulp (tested).
#[inline(always)]
fn expm1_exp(t: f64) -> (f64, f64) {
    // ln 2 split as fdlibm does: a high part with trailing zero bits, so n·LN2_HI is exact
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // 1.5·2⁵²: adding and subtracting it rounds to the nearest integer (vectorises, unlike
    // f64::round); adding 2⁵² + 1023 puts n + 1023 in the low mantissa bits, which the shift
    // moves into the exponent: 2ⁿ without an f64 → integer conversion
    const ROUND: f64 = 6_755_399_441_055_744.0;
    const BIAS: f64 = 4_503_599_627_370_496.0 + 1023.0;
    let t = t.clamp(-700.0, 700.0);
    let n = (t * std::f64::consts::LOG2_E + ROUND) - ROUND;
    let r = (t - n * LN2_HI) - n * LN2_LO;
    let q = expm1_poly(r);
    let s = f64::from_bits((n + BIAS).to_bits() << 52);
    (s * q + (s - 1.0), s * q + s)
}

#[inline(always)]
fn exp(t: f64) -> f64 {
    expm1_exp(t).1
}

/// e^r − 1 for |r| ≤ 0.35 by Taylor to r¹³ (Horner), accurate to about 1e-16 relative.
#[inline(always)]
fn expm1_poly(r: f64) -> f64 {
    const C: [f64; 13] = [
        1.0 / 6_227_020_800.0,
        1.0 / 479_001_600.0,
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
    ];
    let mut p = 0.0;
    for c in C {
        p = p * r + c;
    }
    p * r
}

/// tanh(v) = sign(v) · (1 − e^{−2|v|}) / (1 + e^{−2|v|}) from e^{−2|v|} − 1 ([`expm1_exp`], no
/// cancellation near 0); branch-free.
#[inline(always)]
fn tanh(v: f64) -> f64 {
    let em1 = expm1_exp(-2.0 * v.abs()).0;
    let y = -em1 / (2.0 + em1);
    y.copysign(v)
}

#[derive(Debug, Clone, PartialEq)]
struct Layer {
    inputs: usize,
    outputs: usize,
    /// outputs × inputs, row-major.
    weight: Vec<f64>,
    bias: Vec<f64>,
    act: Activation,
}

/// Min-max scaling of each value.
#[derive(Debug, Clone, PartialEq)]
pub struct Scaler {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    /// 1 / (max − min), or 0 for a constant value (which then scales to 0).
    inv_span: Vec<f64>,
}

impl Scaler {
    fn new(min: Vec<f64>, max: Vec<f64>) -> Scaler {
        let inv_span = min.iter().zip(&max).map(|(a, b)| if b > a { 1.0 / (b - a) } else { 0.0 }).collect();
        Scaler { min, max, inv_span }
    }
    #[inline(always)]
    fn forward(&self, j: usize, v: f64) -> f64 {
        (v - self.min[j]) * self.inv_span[j]
    }
    #[inline(always)]
    fn inverse(&self, j: usize, v: f64) -> f64 {
        self.min[j] + v * (self.max[j] - self.min[j])
    }
}

/// A checked dense network.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    layers: Vec<Layer>,
    input_scaler: Option<Scaler>,
    output_scaler: Option<Scaler>,
    width: usize,
}

/// Buffers for [`Mlp::forward`]: make one per thread with [`Mlp::new_scratch`].
#[derive(Debug, Clone)]
pub struct MlpScratch {
    a: Vec<f64>,
    b: Vec<f64>,
}

impl Mlp {
    pub fn input_size(&self) -> usize {
        self.layers[0].inputs
    }
    pub fn output_size(&self) -> usize {
        self.layers[self.layers.len() - 1].outputs
    }
    /// (inputs, outputs, activation) of each layer.
    pub fn shape(&self) -> Vec<(usize, usize, Activation)> {
        self.layers.iter().map(|l| (l.inputs, l.outputs, l.act)).collect()
    }
    pub fn new_scratch(&self) -> MlpScratch {
        MlpScratch { a: vec![0.0; self.width], b: vec![0.0; self.width] }
    }

    /// The network's output for one input; allocates nothing.
    ///
    /// # Panics
    /// When `x` or `out` have the wrong length, or `scratch` is another network's.
    pub fn forward(&self, x: &[f64], scratch: &mut MlpScratch, out: &mut [f64]) {
        assert!(
            x.len() == self.input_size() && out.len() == self.output_size() && scratch.a.len() == self.width,
            "Mlp::forward: input, output or scratch of another network"
        );
        let MlpScratch { a, b } = scratch;
        for (j, (dst, &v)) in a.iter_mut().zip(x).enumerate() {
            *dst = match &self.input_scaler {
                Some(s) => s.forward(j, v),
                None => v,
            };
        }
        for layer in &self.layers {
            for (o, dst) in b[..layer.outputs].iter_mut().enumerate() {
                let row = &layer.weight[o * layer.inputs..(o + 1) * layer.inputs];
                let mut acc = layer.bias[o];
                for (w, v) in row.iter().zip(&a[..layer.inputs]) {
                    acc += w * v;
                }
                *dst = layer.act.apply(acc);
            }
            std::mem::swap(a, b);
        }
        for (j, (dst, &v)) in out.iter_mut().zip(&a[..self.output_size()]).enumerate() {
            *dst = match &self.output_scaler {
                Some(s) => s.inverse(j, v),
                None => v,
            };
        }
    }

    /// [`Mlp::forward`] for N inputs (row-major N × `input_size`, finite), appended to `out`:
    /// [`LANES`] inputs side by side (transposed) so each weight multiplies 32 samples in vector
    /// lanes, compiled for the CPU's widest vectors ([`Isa::detect`]). Measured on the 6-4-3-4-6
    /// autoencoder (AVX-512, encode + decode): one at a time with libm's tanh 160 ns per sample;
    /// 8 lanes 64 ns, with the activation over whole layers 48 ns, 16 lanes 46 ns, 32 lanes 43 ns. The same operations in
    /// the same order as one at a time: the same results (tested).
    pub fn forward_into(&self, xs: &[f64], out: &mut Vec<f64>) -> Result<()> {
        self.forward_into_on(Isa::detect(), xs, out)
    }

    /// [`Mlp::forward_into`] with the lanes compiled for `isa` (capped at what the CPU has):
    /// the same results under every instruction set (no `mul_add`); for benchmarks and tests of
    /// the narrower kernels.
    pub fn forward_into_on(&self, isa: Isa, xs: &[f64], out: &mut Vec<f64>) -> Result<()> {
        let n = crate::samples::check_samples(xs, self.input_size(), "inputs")?;
        let d = self.output_size();
        let start = out.len();
        out.resize(start + n * d, 0.0);
        let out = &mut out[start..];
        let full = n / LANES * LANES;
        let (head, tail) = out.split_at_mut(full * d);
        lanes_on(isa, self, &xs[..full * self.input_size()], head);
        let mut s = self.new_scratch();
        for (x, o) in xs[full * self.input_size()..].chunks_exact(self.input_size()).zip(tail.chunks_exact_mut(d)) {
            self.forward(x, &mut s, o);
        }
        Ok(())
    }

    /// Whole blocks of [`LANES`] inputs (see [`Mlp::forward_into`]).
    #[inline(always)]
    fn lanes(&self, xs: &[f64], out: &mut [f64]) {
        let (din, dout) = (self.input_size(), self.output_size());
        let mut a = vec![[0.0f64; LANES]; self.width];
        let mut b = vec![[0.0f64; LANES]; self.width];
        for (x, o) in xs.chunks_exact(din * LANES).zip(out.chunks_exact_mut(dout * LANES)) {
            for (l, row) in x.chunks_exact(din).enumerate() {
                for (j, &v) in row.iter().enumerate() {
                    a[j][l] = match &self.input_scaler {
                        Some(s) => s.forward(j, v),
                        None => v,
                    };
                }
            }
            for layer in &self.layers {
                for (oi, dst) in b[..layer.outputs].iter_mut().enumerate() {
                    let row = &layer.weight[oi * layer.inputs..(oi + 1) * layer.inputs];
                    let mut acc = [layer.bias[oi]; LANES];
                    for (w, av) in row.iter().zip(&a[..layer.inputs]) {
                        for l in 0..LANES {
                            acc[l] += w * av[l];
                        }
                    }
                    *dst = acc;
                }
                // the activation over the whole layer at once, chosen outside the loop: its
                // per-value polynomial chains are independent, so they overlap
                let values = b[..layer.outputs].as_flattened_mut();
                match layer.act {
                    Activation::Identity => {}
                    Activation::Tanh => values.iter_mut().for_each(|v| *v = tanh(*v)),
                    Activation::Sigmoid => values.iter_mut().for_each(|v| *v = 1.0 / (1.0 + exp(-*v))),
                    Activation::Relu => values.iter_mut().for_each(|v| *v = v.max(0.0)),
                }
                std::mem::swap(&mut a, &mut b);
            }
            for (l, row) in o.chunks_exact_mut(dout).enumerate() {
                for (j, dst) in row.iter_mut().enumerate() {
                    *dst = match &self.output_scaler {
                        Some(s) => s.inverse(j, a[j][l]),
                        None => a[j][l],
                    };
                }
            }
        }
    }

    /// A network from its JSON object (`field` names it in errors, e.g. `encoder`).
    fn from_value(v: &Value, path: &str, field: &str) -> Result<Mlp> {
        let bad = |f: String, reason: &str| Error::weights(path, f, reason.to_string());
        let obj = v.as_object().ok_or_else(|| bad(field.to_string(), "expected an object"))?;
        let layers_v = obj
            .get("layers")
            .and_then(|l| l.as_array())
            .ok_or_else(|| bad(format!("{field}.layers"), "missing or not a list"))?;
        if layers_v.is_empty() || layers_v.len() > MAX_LAYERS {
            return Err(bad(format!("{field}.layers"), &format!("expected 1..={MAX_LAYERS} layers")));
        }
        let mut layers = Vec::new();
        let mut width = 0;
        for (i, l) in layers_v.iter().enumerate() {
            let at = format!("{field}.layers[{i}]");
            let w = l
                .get("weight")
                .and_then(|w| w.as_array())
                .ok_or_else(|| bad(format!("{at}.weight"), "missing or not a list of rows"))?;
            let outputs = w.len();
            let mut weight = Vec::new();
            let mut inputs = None;
            for (r, row) in w.iter().enumerate() {
                let row =
                    row.as_array().ok_or_else(|| bad(format!("{at}.weight[{r}]"), "expected a list of numbers"))?;
                if *inputs.get_or_insert(row.len()) != row.len() {
                    return Err(bad(format!("{at}.weight[{r}]"), "rows of different lengths"));
                }
                for (c, x) in row.iter().enumerate() {
                    weight.push(finite(path, &format!("{at}.weight[{r}][{c}]"), Some(x))?);
                }
            }
            let inputs = inputs.unwrap_or(0);
            if inputs == 0 || outputs == 0 || inputs > MAX_WIDTH || outputs > MAX_WIDTH {
                return Err(bad(
                    format!("{at}.weight"),
                    &format!("a {outputs} × {inputs} matrix (1..={MAX_WIDTH} each)"),
                ));
            }
            if let Some(prev) = layers.last().map(|p: &Layer| p.outputs) {
                if prev != inputs {
                    return Err(bad(
                        format!("{at}.weight"),
                        &format!("takes {inputs} inputs, the layer before gives {prev}"),
                    ));
                }
            }
            let bias = finite_list(path, &format!("{at}.bias"), l.get("bias"), Some(outputs))?;
            let act: Activation = named(path, &format!("{at}.activation"), l.get("activation"))?;
            width = width.max(inputs).max(outputs);
            layers.push(Layer { inputs, outputs, weight, bias, act });
        }
        let scaler = |key: &str, n: usize| -> Result<Option<Scaler>> {
            match obj.get(key) {
                None | Some(Value::Null) => Ok(None),
                Some(s) => {
                    let min = finite_list(path, &format!("{field}.{key}.min"), s.get("min"), Some(n))?;
                    let max = finite_list(path, &format!("{field}.{key}.max"), s.get("max"), Some(n))?;
                    if min.iter().zip(&max).any(|(a, b)| b < a) {
                        return Err(bad(format!("{field}.{key}"), "max below min"));
                    }
                    Ok(Some(Scaler::new(min, max)))
                }
            }
        };
        let input_scaler = scaler("input_scaler", layers[0].inputs)?;
        let output_scaler = scaler("output_scaler", layers[layers.len() - 1].outputs)?;
        Ok(Mlp { layers, input_scaler, output_scaler, width })
    }
}

/// Inputs per block of [`Mlp::forward_into`].
pub const LANES: usize = 32;

dispatch! {
    /// [`Mlp::lanes`] compiled for `isa`'s vectors (the same operations: no `mul_add`).
    fn lanes_on(isa, m: &Mlp, xs: &[f64], out: &mut [f64]) {
        baseline => m.lanes(xs, out),
        avx2 => m.lanes(xs, out),
        avx512 => m.lanes(xs, out),
    }
}

impl Mlp {
    /// The network as its JSON object (no `kind`): its layers and scalers.
    fn to_value(&self) -> Value {
        let scaler = |s: &Scaler| serde_json::json!({"min": s.min, "max": s.max});
        let layers: Vec<Value> = self
            .layers
            .iter()
            .map(|l| {
                let rows: Vec<&[f64]> = l.weight.chunks_exact(l.inputs).collect();
                serde_json::json!({"weight": rows, "bias": l.bias, "activation": l.act.name()})
            })
            .collect();
        let mut v = serde_json::json!({ "layers": layers });
        for (key, s) in [("input_scaler", &self.input_scaler), ("output_scaler", &self.output_scaler)] {
            if let Some(s) = s {
                v[key] = scaler(s);
            }
        }
        v
    }

    /// The network's `kinred.mlp` document (docs/weights.md): what [`Mlp::from_json`] reads back
    /// to an equal network, which computes the same outputs bit for bit.
    pub fn to_json(&self) -> String {
        let mut v = self.to_value();
        v["kind"] = MLP_KIND.into();
        v["format_version"] = MLP_FORMAT_VERSION.into();
        v.to_string()
    }

    /// Reads a `kinred.mlp` file.
    pub fn load(path: impl AsRef<Path>) -> Result<Mlp> {
        let (text, shown) = read_text(path.as_ref())?;
        Self::from_json(&text, &shown)
    }
    /// Parses a `kinred.mlp` document; `path` only names it in errors.
    pub fn from_json(text: &str, path: &str) -> Result<Mlp> {
        let (v, _): (Value, _) = parse_document(text, path, MLP_KIND, &[MLP_FORMAT_VERSION])?;
        Mlp::from_value(&v, path, "network").map_err(|e| match e {
            // the network is the document itself: drop the "network." prefix from field paths
            Error::Weights { path, field, reason } => {
                Error::Weights { path, field: field.trim_start_matches("network.").to_string(), reason }
            }
            e => e,
        })
    }
}

/// An encoder and its decoder (the stacked autoencoder): the decoder takes what the encoder gives
/// and gives back the encoder's input size.
#[derive(Debug, Clone, PartialEq)]
pub struct Autoencoder {
    pub encoder: Mlp,
    pub decoder: Mlp,
}

impl Autoencoder {
    /// The pair's `kinred.autoencoder` document (docs/weights.md): what
    /// [`Autoencoder::from_json`] reads back to an equal pair (the file's informative fields
    /// beside the two networks are not kept, so they are not written).
    pub fn to_json(&self) -> String {
        serde_json::json!({
            "kind": AUTOENCODER_KIND,
            "format_version": MLP_FORMAT_VERSION,
            "encoder": self.encoder.to_value(),
            "decoder": self.decoder.to_value(),
        })
        .to_string()
    }

    /// Reads a `kinred.autoencoder` file.
    pub fn load(path: impl AsRef<Path>) -> Result<Autoencoder> {
        let (text, shown) = read_text(path.as_ref())?;
        Self::from_json(&text, &shown)
    }
    /// Parses a `kinred.autoencoder` document; `path` only names it in errors.
    pub fn from_json(text: &str, path: &str) -> Result<Autoencoder> {
        let (v, _): (Value, _) = parse_document(text, path, AUTOENCODER_KIND, &[MLP_FORMAT_VERSION])?;
        let get = |k: &str| required(path, k, v.get(k));
        let encoder = Mlp::from_value(get("encoder")?, path, "encoder")?;
        let decoder = Mlp::from_value(get("decoder")?, path, "decoder")?;
        if decoder.input_size() != encoder.output_size() || decoder.output_size() != encoder.input_size() {
            return Err(Error::weights(
                path,
                "decoder",
                format!(
                    "maps {} → {}, but the encoder maps {} → {}",
                    decoder.input_size(),
                    decoder.output_size(),
                    encoder.input_size(),
                    encoder.output_size()
                ),
            ));
        }
        Ok(Autoencoder { encoder, decoder })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NET: &str = r#"{"kind":"kinred.mlp","format_version":1,
        "input_scaler":{"min":[0,0],"max":[2,4]},
        "layers":[{"weight":[[1,2],[0,-1],[0.5,0.5]],"bias":[0,1,-1],"activation":"tanh"},
                  {"weight":[[1,1,1]],"bias":[0.5],"activation":"identity"}],
        "output_scaler":{"min":[10],"max":[12]}}"#;

    #[test]
    fn forward_matches_a_hand_computation() {
        let m = Mlp::from_json(NET, "n.json").unwrap();
        assert_eq!((m.input_size(), m.output_size()), (2, 1));
        let x = [1.0, 2.0]; // scaled: 0.5, 0.5
        let h = [(0.5f64 + 1.0).tanh(), (-0.5f64 + 1.0).tanh(), (0.5f64 - 1.0).tanh()];
        let want = 10.0 + (h[0] + h[1] + h[2] + 0.5) * 2.0;
        let mut out = [0.0];
        m.forward(&x, &mut m.new_scratch(), &mut out);
        assert!((out[0] - want).abs() < 1e-15);
        let mut all = Vec::new();
        m.forward_into(&[1.0, 2.0, 1.0, 2.0], &mut all).unwrap();
        assert_eq!(all, [out[0], out[0]]);
    }

    #[test]
    fn activations_agree_with_libm() {
        let mut worst: f64 = 0.0;
        for i in -40_000..=40_000 {
            let v = i as f64 * 1e-3 + 1e-9 * (i % 7) as f64;
            let t = tanh(v);
            worst = worst.max((t - v.tanh()).abs() / v.tanh().abs().max(1e-300));
            assert!((exp(-v.abs()) - (-v.abs()).exp()).abs() <= 4.0 * f64::EPSILON * (-v.abs()).exp());
        }
        assert!(worst < 4.0 * f64::EPSILON, "tanh relative error {worst}");
        for v in [1e-300, -1e-20, 1e-8, 0.0, -0.0, 30.0, -800.0] {
            assert!((tanh(v) - v.tanh()).abs() <= 4.0 * f64::EPSILON * v.tanh().abs());
        }
    }

    #[test]
    fn batch_equals_one_at_a_time() {
        let m = Mlp::from_json(NET, "n.json").unwrap();
        // two whole blocks of LANES side by side, then a tail one at a time
        let n = 2 * LANES + 5;
        let xs: Vec<f64> = (0..2 * n).map(|i| (i as f64 * 0.37).sin() * 2.0 + 1.0).collect();
        let mut s = m.new_scratch();
        for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
            let mut all = Vec::new();
            m.forward_into_on(isa, &xs, &mut all).unwrap();
            assert_eq!(all.len(), n);
            for (x, got) in xs.chunks(2).zip(&all) {
                let mut o = [0.0];
                m.forward(x, &mut s, &mut o);
                assert_eq!(o[0].to_bits(), got.to_bits(), "{isa:?}");
            }
        }
    }

    #[test]
    fn bad_files_name_the_field() {
        for (change, field) in [
            (NET.replace(r#""activation":"tanh""#, r#""activation":"gelu""#), "layers[0].activation"),
            (NET.replace(r#"[[1,1,1]]"#, r#"[[1,1]]"#), "layers[1].weight"),
            (NET.replace(r#""bias":[0,1,-1]"#, r#""bias":[0,1]"#), "layers[0].bias"),
            (NET.replace(r#"[0,-1]"#, r#"[0,"x"]"#), "layers[0].weight[1][1]"),
            (NET.replace(r#""max":[2,4]"#, r#""max":[2]"#), "input_scaler.max"),
            (NET.replace("kinred.mlp", "kinred.lstm"), "kind"),
            (NET[..40].to_string(), crate::weights::DOCUMENT),
        ] {
            match Mlp::from_json(&change, "n.json") {
                Err(Error::Weights { field: f, .. }) => assert_eq!(f, field, "{change}"),
                other => panic!("{change}: {other:?}"),
            }
        }
    }

    #[test]
    fn writes_its_documents_back() {
        let m = Mlp::from_json(NET, "n.json").unwrap();
        assert_eq!(Mlp::from_json(&m.to_json(), "n.json").unwrap(), m);
        let no_scalers = Mlp::from_json(&NET.replace(r#""input_scaler":{"min":[0,0],"max":[2,4]},"#, ""), "n.json");
        let no_scalers = no_scalers.unwrap();
        assert_eq!(Mlp::from_json(&no_scalers.to_json(), "n.json").unwrap(), no_scalers);
        for name in ["sae_force.json", "sae_position_velocity.json"] {
            let a = Autoencoder::load(crate::shipped_model(name)).unwrap();
            let back = Autoencoder::from_json(&a.to_json(), name).unwrap();
            assert_eq!(back, a);
            let d = a.encoder.input_size();
            let xs: Vec<f64> = (0..d * 40).map(|i| (i as f64 * 0.13).sin() * 0.04).collect();
            let (mut ya, mut yb) = (Vec::new(), Vec::new());
            a.encoder.forward_into(&xs, &mut ya).unwrap();
            back.encoder.forward_into(&xs, &mut yb).unwrap();
            assert_eq!(
                ya.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                yb.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
        }
    }
}
