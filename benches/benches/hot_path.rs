//! Criterion benches of the per-sample hot path of kinred-core, one group per component:
//!
//! - `pd_zoh_whole`, `pd_folp_whole`: `codec::run_deadband` over a whole signal (flags and the
//!   loss-free receiver's reconstruction, allocated per call as the API does);
//! - `pd_zoh_flags`, `pd_folp_flags`: `DeadbandEncoder::encode_into`, flags only, into a
//!   reused buffer;
//! - `push_unchecked`: one `DeadbandEncoder::push_unchecked` per sample, as a loop over the
//!   signal and as a single call; `push` is the checked call the binding makes;
//! - `hpw_psnr`: `metrics::hpw_psnr` of the reference against its PD + ZOH reconstruction.
//!
//! The signal is the simulator's foam/tap recording, 60 s at 1 kHz, seed 0: N = 60 000 rows
//! of 3 DoF (force and velocity). Every group reports `Throughput::Elements` in samples (rows),
//! so criterion's per-element time is the time per 1 kHz tick.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use kinred_core::deadband::{DeadbandConfig, DeadbandEncoder};
use kinred_core::evaluate::run_deadband;
use kinred_core::metrics::{hpw_psnr, HpwParams};
use kinred_core::predict::PredictorKind;
use kinred_core::sim::{simulate, Material, Motion, SimConfig};

const DOF: usize = 3;
/// Force deadband of Table 2.1; the same k is used for velocity so the two rows compare.
const K: f64 = 0.1;

struct Signals {
    n: usize,
    /// (label, row-major N × 3 samples)
    signals: Vec<(&'static str, Vec<f64>)>,
}

fn signals() -> Signals {
    let out = simulate(&SimConfig::new(Material::Foam, Motion::Tap, 60.0, 0)).expect("simulate foam/tap");
    let n = out.len();
    assert_eq!(n, 60_000);
    Signals { n, signals: vec![("force", out.force), ("velocity", out.velocity)] }
}

fn cfg(predictor: PredictorKind) -> DeadbandConfig {
    DeadbandConfig { predictor, ..DeadbandConfig::new(K, DOF) }
}

fn whole_array(c: &mut Criterion, s: &Signals, group: &str, predictor: PredictorKind) {
    let cfg = cfg(predictor);
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(s.n as u64));
    for (label, x) in &s.signals {
        g.bench_with_input(BenchmarkId::new(*label, "3dof_60k"), x, |b, x| {
            b.iter(|| run_deadband(&cfg, black_box(x)).expect("run_deadband"))
        });
    }
    g.finish();
}

fn flags_only(c: &mut Criterion, s: &Signals, group: &str, predictor: PredictorKind) {
    let cfg = cfg(predictor);
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(s.n as u64));
    for (label, x) in &s.signals {
        let mut enc = DeadbandEncoder::new(cfg).expect("encoder");
        let mut flags = Vec::with_capacity(s.n);
        g.bench_with_input(BenchmarkId::new(*label, "3dof_60k"), x, |b, x| {
            b.iter(|| {
                enc.reset();
                flags.clear();
                enc.encode_into(black_box(x), &mut flags).expect("encode_into");
                black_box(flags.len())
            })
        });
    }
    g.finish();
}

fn pd_zoh(c: &mut Criterion) {
    let s = signals();
    whole_array(c, &s, "pd_zoh_whole", PredictorKind::Zoh);
    flags_only(c, &s, "pd_zoh_flags", PredictorKind::Zoh);
}

fn pd_folp(c: &mut Criterion) {
    let s = signals();
    whole_array(c, &s, "pd_folp_whole", PredictorKind::Folp);
    flags_only(c, &s, "pd_folp_flags", PredictorKind::Folp);
}

fn push(c: &mut Criterion) {
    let s = signals();
    let (_, force) = &s.signals[0];
    let mut g = c.benchmark_group("push_unchecked");

    // One call per tick over the whole signal: the streaming cost per sample.
    g.throughput(Throughput::Elements(s.n as u64));
    let mut enc = DeadbandEncoder::new(cfg(PredictorKind::Zoh)).expect("encoder");
    g.bench_function("force/3dof_60k_loop", |b| {
        b.iter(|| {
            enc.reset();
            let mut sent = 0u32;
            for x in black_box(force).chunks_exact(DOF) {
                sent += u32::from(enc.push_unchecked(x));
            }
            black_box(sent)
        })
    });

    // One call per iteration, walking through the signal so every call sees a fresh sample.
    g.throughput(Throughput::Elements(1));
    let rows: Vec<[f64; DOF]> = force.chunks_exact(DOF).map(|r| [r[0], r[1], r[2]]).collect();
    let mut enc = DeadbandEncoder::new(cfg(PredictorKind::Zoh)).expect("encoder");
    let mut i = 0usize;
    g.bench_function("force/single", |b| {
        b.iter(|| {
            let sent = enc.push_unchecked(black_box(&rows[i]));
            i = if i + 1 == rows.len() { 0 } else { i + 1 };
            sent
        })
    });
    g.finish();

    // The checked call the binding makes (length and finiteness of the sample, then the above).
    let mut g = c.benchmark_group("push");
    g.throughput(Throughput::Elements(1));
    let mut enc = DeadbandEncoder::new(cfg(PredictorKind::Zoh)).expect("encoder");
    let mut i = 0usize;
    g.bench_function("force/single", |b| {
        b.iter(|| {
            let sent = enc.push(black_box(&rows[i])).expect("push");
            i = if i + 1 == rows.len() { 0 } else { i + 1 };
            sent
        })
    });
    g.finish();
}

fn metric(c: &mut Criterion) {
    let s = signals();
    let mut g = c.benchmark_group("hpw_psnr");
    g.throughput(Throughput::Elements(s.n as u64));
    let p = HpwParams::default();
    for (label, x) in &s.signals {
        let y = run_deadband(&cfg(PredictorKind::Zoh), x).expect("run_deadband").reconstruction;
        g.bench_with_input(BenchmarkId::new(*label, "3dof_60k"), &(x, y), |b, (x, y)| {
            b.iter(|| hpw_psnr(black_box(x), black_box(y), DOF, &p).expect("hpw_psnr"))
        });
    }
    g.finish();
}

criterion_group!(benches, pd_zoh, pd_folp, push, metric);
criterion_main!(benches);
