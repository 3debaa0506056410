//! Criterion benches of the tree-ensemble evaluation (`kinred_core::gbdt`): the force predictor
//! of §2.6, three regressors (one per force axis) on 6 features.
//!
//! - `gbdt_single/{fixture,shipped}/{avx512,avx2+fma,portable}`: one sample, all three axes
//!   (`TreeEnsemble::predict_unchecked` × 3), walking through 10 000 unseen rows (one per
//!   iteration);
//! - `gbdt_batch/{fixture,shipped}/{avx512,avx2+fma,portable}`: the 10 000 rows at once
//!   (`predict_into` × 3), `Throughput::Elements(10 000)`, so the per-element time is per sample;
//! - `gbdt_batch_shuffled/fixture/{avx512,avx2+fma,portable}`: the same rows in a random order
//!   (the block kernel gains from consecutive samples staying together; this is its worse case).
//!
//! `avx512` and `avx2+fma` are the kernels of `gbdt::fast` (`TreeEnsemble::with_isa`; only those
//! the CPU has), `portable` the walk every CPU runs (`TreeEnsemble::portable`); all give the same
//! bits. The default evaluation is the widest the CPU has.
//!
//! `fixture` is the size (3 × 1000 trees × 31 leaves), made by
//! `benches/make_gbdt_fixture.py` into `$KINRED_GBDT_FIXTURE` (default `target/gbdt_fixture`);
//! `shipped` is the package's default model (3 × 100 trees). The rows are ticks 30 000–40 000 of
//! the simulated marble tapping (seed 0) the models were trained on the first 20 000 ticks of.

use std::hint::black_box;
use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use kinred_core::gbdt::{ForceModel, TreeEnsemble};
use kinred_core::isa::Isa;
use kinred_core::sim::{simulate, Material, Motion, SimConfig};

fn rows() -> Vec<f64> {
    let out = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 60.0, 0)).expect("simulate");
    let mut x = Vec::with_capacity(10_000 * 6);
    for i in 30_000..40_000 {
        x.extend_from_slice(&out.position[3 * i..3 * i + 3]);
        x.extend_from_slice(&out.velocity[3 * i..3 * i + 3]);
    }
    x
}

fn load(manifest: &Path) -> [TreeEnsemble; 3] {
    ForceModel::load(manifest).unwrap_or_else(|e| panic!("{e} (run benches/make_gbdt_fixture.py)")).models
}

/// (model/evaluation name, the three regressors), each model with the kernels of each
/// instruction set the CPU has, widest first, and the portable walk.
fn models() -> Vec<(String, [TreeEnsemble; 3])> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let fixture =
        std::env::var_os("KINRED_GBDT_FIXTURE").map(PathBuf::from).unwrap_or(root.join("target/gbdt_fixture"));
    let mut out = Vec::new();
    for (id, m) in [
        ("fixture", load(&fixture.join("force.json"))),
        ("shipped", load(&kinred_benches::shipped_model("gbdt_force.json"))),
    ] {
        for isa in [Isa::Avx512, Isa::Avx2Fma].into_iter().filter(|isa| isa.is_available()) {
            let forced = m.clone().map(|e| e.with_isa(isa).expect("available"));
            out.push((format!("{id}/{}", isa.name()), forced));
        }
        out.push((format!("{id}/portable"), m.map(TreeEnsemble::portable)));
    }
    out
}

/// The rows in a fixed pseudo-random order.
fn shuffled(x: &[f64]) -> Vec<f64> {
    let n = x.len() / 6;
    let mut order: Vec<usize> = (0..n).collect();
    let mut state: u64 = 1;
    for i in (1..n).rev() {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        order.swap(i, (state >> 33) as usize % (i + 1));
    }
    order.iter().flat_map(|&i| x[6 * i..6 * i + 6].iter().copied()).collect()
}

fn single(c: &mut Criterion) {
    let x = rows();
    for (id, m) in models() {
        let mut g = c.benchmark_group("gbdt_single");
        g.throughput(Throughput::Elements(1));
        let mut i = 0;
        g.bench_function(&id, |b| {
            b.iter(|| {
                let row = black_box(&x[i * 6..i * 6 + 6]);
                i = if i + 1 == 10_000 { 0 } else { i + 1 };
                [m[0].predict_unchecked(row), m[1].predict_unchecked(row), m[2].predict_unchecked(row)]
            })
        });
        g.finish();
    }
}

fn batch(c: &mut Criterion) {
    let x = rows();
    let xs = shuffled(&x);
    for (id, m) in models() {
        for (group, rows) in [("gbdt_batch", &x), ("gbdt_batch_shuffled", &xs)] {
            if group == "gbdt_batch_shuffled" && !id.starts_with("fixture") {
                continue;
            }
            let mut g = c.benchmark_group(group);
            g.throughput(Throughput::Elements(10_000));
            g.sample_size(20);
            let mut out: [Vec<f64>; 3] = Default::default();
            g.bench_function(&id, |b| {
                b.iter(|| {
                    for (o, e) in out.iter_mut().zip(&m) {
                        o.clear();
                        e.predict_into(black_box(rows), o).unwrap();
                    }
                    out[0][0]
                })
            });
            g.finish();
        }
    }
}

criterion_group!(benches, single, batch);
criterion_main!(benches);
