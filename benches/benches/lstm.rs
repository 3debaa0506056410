//! Criterion benches of the LSTM transmit-flag codec's per-tick decision, one group per mode:
//!
//! - `lstm_streaming`: one `LstmEncoder::push_unchecked` of a streaming encoder per iteration,
//!   i.e. normalisation, one step of the 2-layer LSTM with (h, c) carried from the previous
//!   tick, the head and the decision;
//! - `lstm_window`: one `push_unchecked` of a window encoder at steady state (its window of
//!   `timestep` = 100 samples full): the sample enters the ring and the LSTM re-runs over the
//!   last 100 samples from a zero state (the thesis's Table 2.2), 100 steps per decision.
//!
//! The model is the benchmark fixture `benches/fixtures/lstm_2x64_{window,streaming}.json`
//! (2 layers × 64 hidden, D = 3, timestep 100, the same weights in both files; written by
//! `benches/make_lstm_fixture.py`). The signal is the simulator's foam/tap velocity, 60 s at
//! 1 kHz, seed 0 (N = 60 000 rows of 3 DoF); each iteration takes the next row, so the state
//! evolves as on a real recording. Both groups report `Throughput::Elements(1)`: one decision
//! (one 1 kHz tick) per iteration.
//!
//! - `lstm_batch/2x64_b<B>`: one `LstmNet::step_batch` of B streams of the streaming model
//!   (B = 8, 16, 32, 64; each stream its own place in the signal), the normalisation included,
//!   `Throughput::Elements(B)`: per element = one stream's step (no decision, no packets).
//!
//! Each is measured with the instruction set a user gets (`Isa::detect`, the plain id) and with
//! every one this CPU has (`<id>/<isa>`).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use kinred_core::isa::Isa;
use kinred_core::lstm_codec::LstmEncoder;
use kinred_core::nn::{LstmMode, LstmModel};
use kinred_core::sim::{simulate, Material, Motion, SimConfig};

const DOF: usize = 3;
const TIMESTEP: usize = 100;

fn velocity_rows() -> Vec<[f64; DOF]> {
    let out = simulate(&SimConfig::new(Material::Foam, Motion::Tap, 60.0, 0)).expect("simulate foam/tap");
    assert_eq!(out.len(), 60_000);
    out.velocity.chunks_exact(DOF).map(|r| [r[0], r[1], r[2]]).collect()
}

fn model(mode: &str, isa: Isa) -> Arc<LstmModel> {
    let path = format!("{}/fixtures/lstm_2x64_{mode}.json", env!("CARGO_MANIFEST_DIR"));
    let m = LstmModel::load(&path).unwrap_or_else(|e| panic!("{path}: {e} (run benches/make_lstm_fixture.py)"));
    assert_eq!((m.input_size(), m.hidden_size(), m.num_layers(), m.timestep()), (DOF, 64, 2, TIMESTEP));
    Arc::new(m.with_isa(isa).expect("available instruction set"))
}

/// One `push_unchecked` per iteration, walking through the signal (after `prime` ticks).
fn walk(c: &mut Criterion, group: &str, id: &str, mode: LstmMode, prime: usize, isa: Isa) {
    let rows = velocity_rows();
    let m = model(mode.name(), isa);
    assert_eq!(m.mode(), mode);
    let mut enc = LstmEncoder::new(m);
    for r in &rows[..prime] {
        enc.push_unchecked(r);
    }
    let mut i = prime;
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(1));
    g.bench_function(id, |b| {
        b.iter(|| {
            let sent = enc.push_unchecked(black_box(&rows[i]));
            i = if i + 1 == rows.len() { 0 } else { i + 1 };
            sent
        })
    });
    g.finish();
    assert!(enc.last_output().is_finite());
}

/// The default (what `Isa::detect` picks, i.e. what a user gets) as `id`, then every
/// instruction set this CPU has as `id/<isa>`.
fn variants(id: &str) -> Vec<(String, Isa)> {
    let mut v = vec![(id.to_string(), Isa::detect())];
    v.extend(Isa::ALL.into_iter().filter(|i| i.is_available()).map(|i| (format!("{id}/{}", i.name()), i)));
    v
}

fn streaming(c: &mut Criterion) {
    for (id, isa) in variants("2x64") {
        walk(c, "lstm_streaming", &id, LstmMode::Streaming, 1, isa);
    }
}

fn window(c: &mut Criterion) {
    // steady state: the window is full before the first timed call
    for (id, isa) in variants("2x64_t100") {
        walk(c, "lstm_window", &id, LstmMode::Window, TIMESTEP, isa);
    }
}

/// `LstmNet::step_batch`: B streams of the streaming model stepped together, per element = one
/// stream's step (its normalisation and the head included; no decision, no packets).
fn batch(c: &mut Criterion) {
    let rows = velocity_rows();
    for b in [8usize, 16, 32, 64] {
        for (id, isa) in variants(&format!("2x64_b{b}")) {
            let m = model("streaming", isa);
            let net = m.net();
            let mut batch = net.new_batch(b);
            let mut xs = vec![0.0; b * DOF];
            let mut outs = vec![0.0; b];
            let mut i = 0;
            let mut g = c.benchmark_group("lstm_batch");
            g.throughput(Throughput::Elements(b as u64));
            g.bench_function(id, |bench| {
                bench.iter(|| {
                    for (s, x) in xs.chunks_exact_mut(DOF).enumerate() {
                        m.normalise_into(&rows[(i + 7 * s) % rows.len()], x);
                    }
                    net.step_batch(&mut batch, black_box(&xs), &mut outs);
                    i = if i + 1 == rows.len() { 0 } else { i + 1 };
                    outs[0]
                })
            });
            g.finish();
        }
    }
}

criterion_group!(benches, streaming, window, batch);
criterion_main!(benches);
