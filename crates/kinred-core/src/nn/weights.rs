//! The LSTM weights file (`kind = "kinred.lstm"`, `format_version = 1`) and its golden file,
//! as `docs/weights.md` defines them: parsed with serde into a raw form, then validated into a
//! checked [`LstmModel`]. Every problem is an [`Error::Weights`] naming the file and the JSON
//! path of the field (`format_version`, `layers[1].weight_hh`, `scaler.max`, `head.bias`, …).
//!
//! Normalisation is Table 2.2's: x' = (x − min) / (max − min) − 0.5 per axis.

use std::borrow::Cow;
use std::path::Path;

use serde::de::{self, DeserializeOwned, Deserializer, Visitor};
use serde::Deserialize;
use serde_json::Value;

use super::lstm::{LstmNet, LstmState, Scratch, TorchLstmLayer};
use crate::deadband::{Comparison, Magnitude};
use crate::isa::Isa;
use crate::names::named_enum;
use crate::samples::MAX_DOF;
use crate::weights::{finite, integer, named, parse_document, read_text, required, string};
use crate::{Error, Result};

/// `kind` of an LSTM weights file.
pub const LSTM_KIND: &str = "kinred.lstm";
/// `kind` of a golden file.
pub const GOLDEN_KIND: &str = "kinred.lstm.golden";
/// The one `format_version` this loader reads (both kinds).
pub const LSTM_FORMAT_VERSION: u64 = 1;

/// Accepted ranges; beyond them a file is far more likely corrupt than meant.
const MAX_HIDDEN: usize = 1024;
const MAX_LAYERS: usize = 8;
const MAX_TIMESTEP: usize = 10_000;

named_enum! {
    /// How the encoder feeds the model (docs/weights.md).
    pub enum LstmMode("mode") {
        /// Each tick re-runs the last `timestep` samples from a zero state (the thesis, Table 2.2).
        Window = "window",
        /// (h, c) carried from tick to tick: one LSTM step per tick.
        Streaming = "streaming",
    }
}

/// How the training labels were made (Table 2.2, eq. 2.17): informative, for comparing the
/// model with the PD codec it imitates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Labels {
    /// The deadband parameter α of the PD run that labelled the training data.
    pub alpha: f64,
    pub magnitude: Magnitude,
    pub comparison: Comparison,
}

/// A checked LSTM transmit-flag model: the network, its scaler and how to run it. It keeps the
/// weights as the file gave them too (the network holds them rounded, packed and with the two
/// biases summed), so that [`LstmModel::to_json`] writes the document back. Equality compares
/// the document (not the instruction set the kernels run with).
#[derive(Clone)]
pub struct LstmModel {
    net: LstmNet,
    mode: LstmMode,
    signal: String,
    timestep: usize,
    scaler_min: Vec<f64>,
    scaler_range: Vec<f64>,
    scaler_max: Vec<f64>,
    labels: Labels,
    trainer: Option<String>,
    /// Each layer's weight_ih, weight_hh (row-major), bias_ih and bias_hh, as read.
    layers: Vec<[Vec<f64>; 4]>,
    head_weight: Vec<f64>,
    head_bias: f64,
}

impl PartialEq for LstmModel {
    fn eq(&self, o: &Self) -> bool {
        let key = |m: &LstmModel| {
            (m.mode, m.signal.clone(), m.timestep, m.labels, m.trainer.clone(), m.head_bias, m.input_size())
        };
        key(self) == key(o)
            && (&self.scaler_min, &self.scaler_max, &self.layers, &self.head_weight)
                == (&o.scaler_min, &o.scaler_max, &o.layers, &o.head_weight)
    }
}

impl std::fmt::Debug for LstmModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LstmModel")
            .field("mode", &self.mode)
            .field("signal", &self.signal)
            .field("input_size", &self.input_size())
            .field("hidden_size", &self.hidden_size())
            .field("num_layers", &self.num_layers())
            .field("timestep", &self.timestep)
            .field("labels", &self.labels)
            .finish_non_exhaustive()
    }
}

impl LstmModel {
    /// Reads and validates a weights file; I/O problems are [`Error::Io`].
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (text, shown) = read_text(path.as_ref())?;
        Self::from_json_str(&text, &shown)
    }

    /// Parses and validates the JSON text of a weights file; `path` only names it in errors.
    pub fn from_json_str(text: &str, path: &str) -> Result<Self> {
        let raw: RawModel = parse_lstm(text, path, LSTM_KIND)?;
        raw.validate(path)
    }

    pub fn net(&self) -> &LstmNet {
        &self.net
    }
    /// The same model running its kernels with `isa` (by default [`Isa::detect`]);
    /// [`Error::Config`] when this CPU lacks it.
    pub fn with_isa(mut self, isa: Isa) -> Result<Self> {
        self.net = self.net.with_isa(isa)?;
        Ok(self)
    }
    pub fn mode(&self) -> LstmMode {
        self.mode
    }
    /// Which signal it was trained on (informative: "velocity", "force", …).
    pub fn signal(&self) -> &str {
        &self.signal
    }
    /// D, the DoF of a sample.
    pub fn input_size(&self) -> usize {
        self.net.input_size()
    }
    pub fn hidden_size(&self) -> usize {
        self.net.hidden_size()
    }
    pub fn num_layers(&self) -> usize {
        self.net.num_layers()
    }
    /// Window length (window mode); for a streaming model, the TBPTT length it was trained with.
    pub fn timestep(&self) -> usize {
        self.timestep
    }
    pub fn scaler_min(&self) -> &[f64] {
        &self.scaler_min
    }
    pub fn scaler_max(&self) -> &[f64] {
        &self.scaler_max
    }
    pub fn labels(&self) -> &Labels {
        &self.labels
    }
    /// The `trainer` object (versions, epochs, data fingerprint) as compact JSON, if present.
    pub fn trainer_json(&self) -> Option<&str> {
        self.trainer.as_deref()
    }

    /// The model's weights document (docs/weights.md): what [`LstmModel::from_json_str`] reads
    /// back to an equal model, whose outputs are the same bit for bit.
    pub fn to_json(&self) -> String {
        let (d, h) = (self.input_size(), self.hidden_size());
        let rows = |m: &[f64], cols: usize| m.chunks_exact(cols).map(<[f64]>::to_vec).collect::<Vec<_>>();
        let layers: Vec<Value> = self
            .layers
            .iter()
            .enumerate()
            .map(|(l, [w_ih, w_hh, b_ih, b_hh])| {
                serde_json::json!({
                    "weight_ih": rows(w_ih, if l == 0 { d } else { h }),
                    "weight_hh": rows(w_hh, h),
                    "bias_ih": b_ih,
                    "bias_hh": b_hh,
                })
            })
            .collect();
        let mut doc = serde_json::json!({
            "kind": LSTM_KIND,
            "format_version": LSTM_FORMAT_VERSION,
            "mode": self.mode.name(),
            "signal": self.signal,
            "input_size": d,
            "hidden_size": h,
            "num_layers": self.num_layers(),
            "timestep": self.timestep,
            "scaler": {"min": self.scaler_min, "max": self.scaler_max},
            "labels": {
                "alpha": self.labels.alpha,
                "magnitude": self.labels.magnitude.name(),
                "comparison": self.labels.comparison.name(),
            },
            "layers": layers,
            "head": {"weight": [self.head_weight], "bias": [self.head_bias]},
        });
        if let Some(t) = self.trainer.as_deref().and_then(|t| serde_json::from_str::<Value>(t).ok()) {
            doc["trainer"] = t;
        }
        doc.to_string()
    }

    /// x' = (x − min) / (max − min) − 0.5 (Table 2.2). `x` and `out` have `input_size` values.
    #[inline]
    pub fn normalise_into(&self, x: &[f64], out: &mut [f64]) {
        for (((o, v), lo), range) in out.iter_mut().zip(x).zip(&self.scaler_min).zip(&self.scaler_range) {
            *o = (v - lo) / range - 0.5;
        }
    }

    /// A zero state for this model.
    pub fn new_state(&self) -> LstmState {
        self.net.new_state()
    }
    /// Working memory for [`LstmModel::step`].
    pub fn new_scratch(&self) -> Scratch {
        self.net.new_scratch(0)
    }
    /// One LSTM step on a *normalised* sample; see [`LstmNet::step`].
    #[inline]
    pub fn step(&self, state: &mut LstmState, x_normalised: &[f64], scratch: &mut Scratch) -> f64 {
        self.net.step(state, x_normalised, scratch)
    }
}

/// Golden inputs and torch's outputs for a model (`<model>.golden.json`).
#[derive(Debug, Clone, PartialEq)]
pub struct Golden {
    model: String,
    dof: usize,
    inputs: Vec<f64>,
    outputs: Vec<f64>,
    tolerance: f64,
}

impl Golden {
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let (text, shown) = read_text(path.as_ref())?;
        Self::from_json_str(&text, &shown)
    }

    pub fn from_json_str(text: &str, path: &str) -> Result<Self> {
        let raw: RawGolden = parse_lstm(text, path, GOLDEN_KIND)?;
        raw.validate(path)
    }

    /// File name of the model the outputs belong to.
    pub fn model_file(&self) -> &str {
        &self.model
    }
    /// D, the values per input sample.
    pub fn dof(&self) -> usize {
        self.dof
    }
    /// T.
    pub fn len(&self) -> usize {
        self.outputs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.outputs.is_empty()
    }
    /// Raw (unnormalised) samples, row-major T × D.
    pub fn inputs(&self) -> &[f64] {
        &self.inputs
    }
    /// torch's output at each tick.
    pub fn outputs(&self) -> &[f64] {
        &self.outputs
    }
    /// Absolute tolerance of the comparison.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }
}

// ---------------------------------------------------------------------------------------------
// Raw form

/// A JSON number, or one of the tokens `NaN`, `Infinity`, `-Infinity` that Python's `json`
/// writes by default: they are read (see [`quote_non_finite`]) so that validation can name the
/// field that holds them, instead of failing as a syntax error at some column.
#[derive(Debug, Clone, Copy)]
struct Num(f64);

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Num;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> std::result::Result<Num, E> {
                Ok(Num(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> std::result::Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> std::result::Result<Num, E> {
                Ok(Num(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<Num, E> {
                match v {
                    "NaN" => Ok(Num(f64::NAN)),
                    "Infinity" => Ok(Num(f64::INFINITY)),
                    "-Infinity" => Ok(Num(f64::NEG_INFINITY)),
                    _ => Err(E::invalid_type(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

type Matrix = Option<Vec<Vec<Num>>>;
type Vector = Option<Vec<Num>>;

#[derive(Deserialize)]
struct RawModel {
    mode: Option<Value>,
    signal: Option<Value>,
    input_size: Option<Value>,
    hidden_size: Option<Value>,
    num_layers: Option<Value>,
    timestep: Option<Value>,
    scaler: Option<RawScaler>,
    labels: Option<RawLabels>,
    layers: Option<Vec<RawLayer>>,
    head: Option<RawHead>,
    trainer: Option<Value>,
}

#[derive(Deserialize)]
struct RawScaler {
    min: Vector,
    max: Vector,
}

#[derive(Deserialize)]
struct RawLabels {
    alpha: Option<Value>,
    magnitude: Option<Value>,
    comparison: Option<Value>,
}

#[derive(Deserialize)]
struct RawLayer {
    weight_ih: Matrix,
    weight_hh: Matrix,
    bias_ih: Vector,
    bias_hh: Vector,
}

#[derive(Deserialize)]
struct RawHead {
    weight: Matrix,
    bias: Vector,
}

#[derive(Deserialize)]
struct RawGolden {
    model: Option<Value>,
    inputs: Matrix,
    outputs: Vector,
    tolerance: Option<Value>,
}

/// A document of `kind` (either this loader reads): the bare non-finite tokens quoted (see
/// [`quote_non_finite`]), its header checked, then parsed as `T`.
fn parse_lstm<T: DeserializeOwned>(text: &str, path: &str, kind: &str) -> Result<T> {
    Ok(parse_document(&quote_non_finite(text), path, kind, &[LSTM_FORMAT_VERSION])?.0)
}

/// Puts the bare tokens `NaN`, `Infinity` and `-Infinity` (outside strings) in quotes, so
/// that serde can read them and [`Num`] turn them into non-finite values. A text without them
/// is returned as it is. A quoted token moves later columns of its line by two.
fn quote_non_finite(text: &str) -> Cow<'_, str> {
    if !text.contains("NaN") && !text.contains("Infinity") {
        return Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len() + 64);
    let (mut in_string, mut escaped) = (false, false);
    let mut rest = text;
    while let Some(ch) = rest.chars().next() {
        if in_string {
            if escaped {
                escaped = false;
            } else if ch == '\\' {
                escaped = true;
            } else if ch == '"' {
                in_string = false;
            }
        } else if ch == '"' {
            in_string = true;
        } else if let Some(tok) = ["-Infinity", "Infinity", "NaN"].into_iter().find(|t| rest.starts_with(t)) {
            out.push('"');
            out.push_str(tok);
            out.push('"');
            rest = &rest[tok.len()..];
            continue;
        }
        out.push(ch);
        rest = &rest[ch.len_utf8()..];
    }
    Cow::Owned(out)
}

// ---------------------------------------------------------------------------------------------
// Validation

/// A vector of exactly `n` finite values.
fn vector(path: &str, field: &str, v: &Vector, n: usize, what: &str) -> Result<Vec<f64>> {
    let v = required(path, field, v.as_ref())?;
    if v.len() != n {
        return Err(Error::weights(path, field, format!("has {} values, expected {what} = {n}", v.len())));
    }
    v.iter().enumerate().map(|(i, x)| finite_num(path, || format!("{field}[{i}]"), x.0)).collect()
}

/// `x` (a [`Num`] read), or an error naming the element when it is NaN or ±inf.
fn finite_num(path: &str, field: impl FnOnce() -> String, x: f64) -> Result<f64> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(Error::weights(path, field(), format!("non-finite value {x}")))
    }
}

/// A `rows` × `cols` matrix of finite values, flattened row-major.
fn matrix(path: &str, field: &str, m: &Matrix, rows: (usize, &str), cols: (usize, &str)) -> Result<Vec<f64>> {
    let m = required(path, field, m.as_ref())?;
    if m.len() != rows.0 {
        return Err(Error::weights(path, field, format!("has {} rows, expected {} = {}", m.len(), rows.1, rows.0)));
    }
    let mut out = Vec::with_capacity(rows.0 * cols.0);
    for (i, row) in m.iter().enumerate() {
        if row.len() != cols.0 {
            return Err(Error::weights(
                path,
                format!("{field}[{i}]"),
                format!("has {} values, expected {} = {}", row.len(), cols.1, cols.0),
            ));
        }
        for (j, x) in row.iter().enumerate() {
            out.push(finite_num(path, || format!("{field}[{i}][{j}]"), x.0)?);
        }
    }
    Ok(out)
}

impl RawModel {
    fn validate(self, path: &str) -> Result<LstmModel> {
        let mode: LstmMode = named(path, "mode", self.mode.as_ref())?;
        let signal = string(path, "signal", self.signal.as_ref())?.to_string();
        let size =
            |field: &str, v: &Option<Value>, hi: usize| Ok(integer(path, field, v.as_ref(), 1, hi as u64)? as usize);
        let d = size("input_size", &self.input_size, MAX_DOF)?;
        let h = size("hidden_size", &self.hidden_size, MAX_HIDDEN)?;
        let num_layers = size("num_layers", &self.num_layers, MAX_LAYERS)?;
        let timestep = size("timestep", &self.timestep, MAX_TIMESTEP)?;

        let scaler = required(path, "scaler", self.scaler.as_ref())?;
        let lo = vector(path, "scaler.min", &scaler.min, d, "input_size")?;
        let hi = vector(path, "scaler.max", &scaler.max, d, "input_size")?;
        let mut range = Vec::with_capacity(d);
        for (j, (a, b)) in lo.iter().zip(&hi).enumerate() {
            let r = b - a;
            if !(b > a && r.is_finite()) {
                return Err(Error::weights(
                    path,
                    "scaler.max",
                    format!(
                        "scaler.max[{j}] = {b} must be greater than scaler.min[{j}] = {a} (with a finite difference)"
                    ),
                ));
            }
            range.push(r);
        }

        let labels = required(path, "labels", self.labels.as_ref())?;
        let alpha = finite(path, "labels.alpha", labels.alpha.as_ref())?;
        if alpha < 0.0 {
            return Err(Error::weights(path, "labels.alpha", format!("must be >= 0, got {alpha}")));
        }
        let magnitude: Magnitude = named(path, "labels.magnitude", labels.magnitude.as_ref())?;
        let comparison: Comparison = named(path, "labels.comparison", labels.comparison.as_ref())?;

        let layers = required(path, "layers", self.layers.as_ref())?;
        if layers.len() != num_layers {
            return Err(Error::weights(
                path,
                "layers",
                format!("has {} entries, expected num_layers = {num_layers}", layers.len()),
            ));
        }
        let gates = (4 * h, "4 * hidden_size");
        let mut flat = Vec::with_capacity(num_layers);
        for (l, layer) in layers.iter().enumerate() {
            let f = |name: &str| format!("layers[{l}].{name}");
            let input = if l == 0 { (d, "input_size") } else { (h, "hidden_size") };
            let w_ih = matrix(path, &f("weight_ih"), &layer.weight_ih, gates, input)?;
            let w_hh = matrix(path, &f("weight_hh"), &layer.weight_hh, gates, (h, "hidden_size"))?;
            let b_ih = vector(path, &f("bias_ih"), &layer.bias_ih, 4 * h, "4 * hidden_size")?;
            let b_hh = vector(path, &f("bias_hh"), &layer.bias_hh, 4 * h, "4 * hidden_size")?;
            flat.push([w_ih, w_hh, b_ih, b_hh]);
        }
        let head = required(path, "head", self.head.as_ref())?;
        let head_w = matrix(path, "head.weight", &head.weight, (1, "1 (one output)"), (h, "hidden_size"))?;
        let head_b = vector(path, "head.bias", &head.bias, 1, "1 (one output)")?[0];

        let torch: Vec<TorchLstmLayer> = flat
            .iter()
            .map(|[w_ih, w_hh, b_ih, b_hh]| TorchLstmLayer {
                weight_ih: w_ih,
                weight_hh: w_hh,
                bias_ih: b_ih,
                bias_hh: b_hh,
            })
            .collect();
        // every shape and value was checked above, naming its field; this cannot fail
        let net = LstmNet::new(d, h, &torch, &head_w, head_b)
            .map_err(|e| Error::weights(path, "layers", format!("internal shape check: {e}")))?;
        Ok(LstmModel {
            net,
            mode,
            signal,
            timestep,
            scaler_min: lo,
            scaler_range: range,
            scaler_max: hi,
            labels: Labels { alpha, magnitude, comparison },
            trainer: self.trainer.as_ref().filter(|t| !t.is_null()).map(|t| t.to_string()),
            layers: flat,
            head_weight: head_w,
            head_bias: head_b,
        })
    }
}

impl RawGolden {
    fn validate(self, path: &str) -> Result<Golden> {
        let model = string(path, "model", self.model.as_ref())?.to_string();
        let rows = required(path, "inputs", self.inputs.as_ref())?;
        let dof = rows.first().map_or(0, Vec::len);
        if dof == 0 || dof > MAX_DOF {
            return Err(Error::weights(path, "inputs", format!("rows must have 1..={MAX_DOF} values, got {dof}")));
        }
        let inputs =
            matrix(path, "inputs", &self.inputs, (rows.len(), "its row count"), (dof, "the first row's length"))?;
        let outputs = vector(path, "outputs", &self.outputs, rows.len(), "the number of inputs")?;
        let tolerance = finite(path, "tolerance", self.tolerance.as_ref())?;
        if !(tolerance.is_finite() && tolerance > 0.0) {
            return Err(Error::weights(path, "tolerance", format!("must be finite and > 0, got {tolerance}")));
        }
        Ok(Golden { model, dof, inputs, outputs, tolerance })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::weights::DOCUMENT;

    /// A valid weights file: D inputs, H hidden, L layers, every weight from `w(index)`.
    pub(crate) fn model_json(d: usize, h: usize, layers: usize, mode: &str, timestep: usize) -> Value {
        let mut k = 0u64;
        let mut next = || {
            k += 1;
            // small, varied, deterministic values in (-0.5, 0.5)
            ((k.wrapping_mul(2654435761) % 1000) as f64 / 1000.0 - 0.5) * 0.8
        };
        let mut mat = |r: usize, c: usize| -> Value {
            Value::from((0..r).map(|_| Value::from((0..c).map(|_| next()).collect::<Vec<_>>())).collect::<Vec<_>>())
        };
        let mut ls = Vec::new();
        for l in 0..layers {
            let ih = mat(4 * h, if l == 0 { d } else { h });
            let hh = mat(4 * h, h);
            let bias = mat(2, 4 * h);
            ls.push(serde_json::json!({"weight_ih": ih, "weight_hh": hh, "bias_ih": bias[0], "bias_hh": bias[1]}));
        }
        let head = mat(1, h);
        serde_json::json!({
            "kind": "kinred.lstm", "format_version": 1, "mode": mode, "signal": "velocity",
            "input_size": d, "hidden_size": h, "num_layers": layers, "timestep": timestep,
            "scaler": {"min": vec![-1.0; d], "max": (0..d).map(|j| 1.0 + j as f64).collect::<Vec<_>>()},
            "labels": {"alpha": 0.1, "magnitude": "current", "comparison": "strict"},
            "layers": ls, "head": {"weight": head, "bias": [0.02]},
            "trainer": {"torch": "2.5.0", "epochs": 3}
        })
    }

    fn load(v: &Value) -> Result<LstmModel> {
        LstmModel::from_json_str(&v.to_string(), "m.json")
    }

    #[track_caller]
    fn assert_field(r: Result<LstmModel>, want: &str, reason_has: &str) {
        match r {
            Err(Error::Weights { path, field, reason }) => {
                assert_eq!(path, "m.json");
                assert_eq!(field, want, "reason: {reason}");
                assert!(reason.contains(reason_has), "{field}: {reason:?} lacks {reason_has:?}");
            }
            Err(e) => panic!("expected Weights error on {want}, got {e:?}"),
            Ok(_) => panic!("expected Weights error on {want}, got a model"),
        }
    }

    fn with(mut v: Value, pointer: &str, x: Value) -> Value {
        *v.pointer_mut(pointer).unwrap_or_else(|| panic!("{pointer}")) = x;
        v
    }

    fn without(mut v: Value, parent: &str, key: &str) -> Value {
        v.pointer_mut(parent).unwrap().as_object_mut().unwrap().remove(key).unwrap();
        v
    }

    #[test]
    fn loads_a_valid_file() {
        let m = load(&model_json(3, 5, 2, "window", 100)).unwrap();
        assert_eq!((m.input_size(), m.hidden_size(), m.num_layers(), m.timestep()), (3, 5, 2, 100));
        assert_eq!(m.mode(), LstmMode::Window);
        assert_eq!(m.signal(), "velocity");
        assert_eq!(m.labels(), &Labels { alpha: 0.1, magnitude: Magnitude::Current, comparison: Comparison::Strict });
        assert_eq!(m.scaler_min(), &[-1.0; 3]);
        assert_eq!(m.scaler_max(), &[1.0, 2.0, 3.0]);
        assert!(m.trainer_json().unwrap().contains("\"epochs\":3"));
        let mut out = [0.0; 3];
        m.normalise_into(&[-1.0, 0.5, 3.0], &mut out);
        assert_eq!(out, [-0.5, 0.0, 0.5]);
        let s = load(&model_json(1, 2, 1, "streaming", 50)).unwrap();
        assert_eq!(s.mode(), LstmMode::Streaming);
        assert!(format!("{s:?}").contains("Streaming"));
    }

    #[test]
    fn rejects_kind_version_mode() {
        let v = model_json(3, 4, 2, "window", 10);
        assert_field(load(&with(v.clone(), "/kind", "kinred.lstm.golden".into())), "kind", "expected \"kinred.lstm\"");
        assert_field(load(&with(v.clone(), "/kind", 3.into())), "kind", "expected a string");
        assert_field(load(&without(v.clone(), "", "kind")), "kind", "missing");
        assert_field(load(&with(v.clone(), "/format_version", 2.into())), "format_version", "unsupported version 2");
        assert_field(load(&with(v.clone(), "/format_version", "1".into())), "format_version", "unsupported");
        assert_field(load(&without(v.clone(), "", "format_version")), "format_version", "missing");
        assert_field(load(&with(v.clone(), "/mode", "batch".into())), "mode", "unknown mode \"batch\"");
        assert_field(load(&without(v, "", "mode")), "mode", "missing");
    }

    #[test]
    fn rejects_sizes_out_of_range() {
        let v = model_json(3, 4, 2, "window", 10);
        for (field, bad) in [
            ("input_size", 0),
            ("input_size", 8),
            ("hidden_size", 0),
            ("hidden_size", 1025),
            ("num_layers", 0),
            ("num_layers", 9),
            ("timestep", 0),
            ("timestep", 10_001),
        ] {
            assert_field(load(&with(v.clone(), &format!("/{field}"), bad.into())), field, "must be");
        }
        assert_field(load(&with(v.clone(), "/hidden_size", (-3).into())), "hidden_size", "expected an integer");
        assert_field(load(&with(v.clone(), "/timestep", 2.5.into())), "timestep", "expected an integer");
        assert_field(load(&without(v, "", "signal")), "signal", "missing");
    }

    #[test]
    fn rejects_wrong_shapes() {
        let v = model_json(3, 4, 2, "window", 10);
        // sizes that disagree with the arrays
        assert_field(load(&with(v.clone(), "/input_size", 2.into())), "scaler.min", "expected input_size = 2");
        let v2 = with(v.clone(), "/num_layers", 3.into());
        assert_field(load(&v2), "layers", "has 2 entries, expected num_layers = 3");
        // layer 0's weight_ih is 4H × D, later layers' 4H × H
        let mut bad = v.clone();
        bad["layers"][1]["weight_ih"] = bad["layers"][0]["weight_ih"].clone();
        assert_field(load(&bad), "layers[1].weight_ih[0]", "has 3 values, expected hidden_size = 4");
        let mut bad = v.clone();
        bad["layers"][0]["weight_ih"] = bad["layers"][1]["weight_ih"].clone();
        assert_field(load(&bad), "layers[0].weight_ih[0]", "expected input_size = 3");
        let mut bad = v.clone();
        bad["layers"][1]["weight_hh"].as_array_mut().unwrap().pop();
        assert_field(load(&bad), "layers[1].weight_hh", "has 15 rows, expected 4 * hidden_size = 16");
        let mut bad = v.clone();
        bad["layers"][1]["weight_hh"][7].as_array_mut().unwrap().push(0.0.into());
        assert_field(load(&bad), "layers[1].weight_hh[7]", "has 5 values");
        let mut bad = v.clone();
        bad["layers"][0]["bias_hh"].as_array_mut().unwrap().pop();
        assert_field(load(&bad), "layers[0].bias_hh", "has 15 values, expected 4 * hidden_size = 16");
        let mut bad = v.clone();
        bad["head"]["bias"] = serde_json::json!([0.1, 0.2]);
        assert_field(load(&bad), "head.bias", "has 2 values");
        let mut bad = v.clone();
        bad["head"]["weight"] = serde_json::json!([[0.1, 0.2, 0.3, 0.4], [0.0, 0.0, 0.0, 0.0]]);
        assert_field(load(&bad), "head.weight", "has 2 rows");
        let mut bad = v.clone();
        bad["head"]["weight"] = serde_json::json!([[0.1, 0.2, 0.3]]);
        assert_field(load(&bad), "head.weight[0]", "expected hidden_size = 4");
        let mut bad = v.clone();
        bad["scaler"]["max"] = serde_json::json!([1.0, 2.0]);
        assert_field(load(&bad), "scaler.max", "has 2 values, expected input_size = 3");
    }

    #[test]
    fn rejects_missing_fields() {
        let v = model_json(3, 4, 2, "window", 10);
        for key in ["weight_ih", "weight_hh", "bias_ih", "bias_hh"] {
            let mut bad = v.clone();
            bad["layers"][1].as_object_mut().unwrap().remove(key);
            assert_field(load(&bad), &format!("layers[1].{key}"), "missing");
        }
        let mut bad = v.clone();
        bad["layers"][0]["weight_hh"] = Value::Null;
        assert_field(load(&bad), "layers[0].weight_hh", "missing (or null)");
        for key in ["scaler", "labels", "layers", "head", "input_size", "hidden_size", "num_layers", "timestep"] {
            assert_field(load(&without(v.clone(), "", key)), key, "missing");
        }
        assert_field(load(&without(v.clone(), "/scaler", "max")), "scaler.max", "missing");
        assert_field(load(&without(v.clone(), "/head", "bias")), "head.bias", "missing");
        assert_field(load(&without(v.clone(), "/head", "weight")), "head.weight", "missing");
        assert_field(load(&without(v.clone(), "/labels", "alpha")), "labels.alpha", "missing");
        assert_field(load(&with(v.clone(), "/labels/magnitude", "peak".into())), "labels.magnitude", "unknown");
        assert_field(load(&with(v.clone(), "/labels/comparison", "loose".into())), "labels.comparison", "unknown");
        assert_field(load(&with(v, "/labels/alpha", (-0.1).into())), "labels.alpha", ">= 0");
        // trainer is optional metadata
        let ok = without(model_json(3, 4, 2, "window", 10), "", "trainer");
        assert!(load(&ok).unwrap().trainer_json().is_none());
    }

    #[test]
    fn rejects_non_finite_values_naming_the_element() {
        let v = model_json(3, 4, 2, "window", 10);
        // Python's json writes NaN / Infinity bare by default: read, then named
        let text = with(v.clone(), "/layers/1/weight_hh/2/3", 12345.5.into()).to_string();
        let bad = text.replacen("12345.5", "NaN", 1);
        assert_field(LstmModel::from_json_str(&bad, "m.json"), "layers[1].weight_hh[2][3]", "non-finite value NaN");
        let text = v.to_string();
        let bad = text.replacen("\"bias\":[0.02]", "\"bias\":[-Infinity]", 1);
        assert_field(LstmModel::from_json_str(&bad, "m.json"), "head.bias[0]", "non-finite value -inf");
        let bad = text.replacen("\"min\":[-1.0,", "\"min\":[Infinity,", 1);
        assert_field(LstmModel::from_json_str(&bad, "m.json"), "scaler.min[0]", "non-finite");
        // the tokens inside a string stay strings
        let odd = with(v.clone(), "/signal", "NaN Infinity \\\" -Infinity".into());
        assert_eq!(load(&odd).unwrap().signal(), "NaN Infinity \\\" -Infinity");
        // a number too large for f64 is a JSON error with its position
        let bad = text.replacen("\"bias\":[0.02]", "\"bias\":[1e999]", 1);
        assert_field(LstmModel::from_json_str(&bad, "m.json"), DOCUMENT, "line 1 column");
    }

    #[test]
    fn rejects_scaler_max_not_above_min() {
        let v = model_json(3, 4, 2, "window", 10);
        let bad = with(v.clone(), "/scaler/max/1", (-1.0).into());
        assert_field(load(&bad), "scaler.max", "scaler.max[1] = -1 must be greater than scaler.min[1] = -1");
        let bad = with(v, "/scaler/max/2", (-2.0).into());
        assert_field(load(&bad), "scaler.max", "scaler.max[2] = -2 must be greater");
    }

    #[test]
    fn rejects_truncated_and_invalid_json() {
        let text = model_json(3, 4, 2, "window", 10).to_string();
        let r = LstmModel::from_json_str(&text[..text.len() / 2], "m.json");
        assert_field(r, DOCUMENT, "truncated JSON: EOF while parsing");
        let r = LstmModel::from_json_str(&text.replacen(':', "=", 1), "m.json");
        assert_field(r, DOCUMENT, "invalid JSON: expected `:` at line 1 column");
        let r = LstmModel::from_json_str("", "m.json");
        assert_field(r, DOCUMENT, "truncated JSON");
        let r = LstmModel::from_json_str("[1, 2]", "m.json");
        assert_field(r, DOCUMENT, "expected a JSON object, got [1,2]");
        let bad = text.replacen("\"bias\":[0.02]", "\"bias\":[\"x\"]", 1);
        assert_field(LstmModel::from_json_str(&bad, "m.json"), DOCUMENT, "expected a number at line 1 column");
    }

    #[test]
    fn load_reports_io_errors_and_reads_files() {
        let missing = std::env::temp_dir().join("kinred-no-such-model-8c1f.json");
        match LstmModel::load(&missing) {
            Err(Error::Io { path, source }) => {
                assert!(path.ends_with("kinred-no-such-model-8c1f.json"));
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            }
            other => panic!("{other:?}"),
        }
        let p = std::env::temp_dir().join(format!("kinred-model-{}.json", std::process::id()));
        std::fs::write(&p, model_json(2, 3, 1, "streaming", 20).to_string()).unwrap();
        let m = LstmModel::load(&p);
        std::fs::remove_file(&p).unwrap();
        assert_eq!(m.unwrap().hidden_size(), 3);
    }

    #[test]
    fn golden_loader_checks_its_fields() {
        let g = serde_json::json!({"kind": "kinred.lstm.golden", "format_version": 1, "model": "m.json",
            "inputs": [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]], "outputs": [0.1, -0.2, 0.3], "tolerance": 1e-5});
        let ok = Golden::from_json_str(&g.to_string(), "g.json").unwrap();
        assert_eq!((ok.len(), ok.dof(), ok.model_file(), ok.tolerance()), (3, 2, "m.json", 1e-5));
        assert_eq!(ok.inputs(), &[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!(ok.outputs(), &[0.1, -0.2, 0.3]);
        let field_of = |v: Value| match Golden::from_json_str(&v.to_string(), "g.json") {
            Err(Error::Weights { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field_of(with(g.clone(), "/kind", "kinred.lstm".into())), "kind");
        assert_eq!(field_of(with(g.clone(), "/inputs/1", serde_json::json!([0.3]))), "inputs[1]");
        assert_eq!(field_of(with(g.clone(), "/outputs", serde_json::json!([0.1]))), "outputs");
        assert_eq!(field_of(with(g.clone(), "/tolerance", 0.into())), "tolerance");
        assert_eq!(field_of(with(g.clone(), "/inputs", serde_json::json!([]))), "inputs");
        assert_eq!(field_of(without(g, "", "model")), "model");
    }

    #[test]
    fn writes_its_document_back() {
        let v = model_json(3, 5, 2, "window", 10);
        let m = load(&v).unwrap();
        let back = LstmModel::from_json_str(&m.to_json(), "m.json").unwrap();
        assert_eq!(back, m);
        let written: Value = serde_json::from_str(&m.to_json()).unwrap();
        assert_eq!(written, v, "the same document");
        let other = load(&with(v, "/head/bias/0", 0.5.into())).unwrap();
        assert!(other != m);
    }
}
