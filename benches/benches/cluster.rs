//! Criterion benches of the clustering codecs' nearest-centroid assignment
//! (`kinred_core::cluster`): K = 7 centroids of 6 values (position + velocity), the size.
//!
//! - `cluster_assign/single`: one sample (`Codebook::assign_unchecked`), walking through the
//!   60 000 rows (one per iteration);
//! - `cluster_assign/batch`: the 60 000 rows at once (`assign_into`),
//!   `Throughput::Elements(60 000)`, so the per-element time is per sample; `…/batch/baseline`,
//!   `…/avx2+fma`, `…/avx512`: the same with the kernel's instruction set forced
//!   (`assign_into_on`), each one this CPU has; the plain id is what `Isa::detect` picks.
//!
//! The centroids are 7 rows of the signal spread over it (k-means' own centres come from
//! Python: the binding bench uses scikit-learn's, and the work per sample is the same). The
//! signal is the simulated foam tapping (seed 0, 60 s), position and velocity side by side.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use kinred_core::cluster::Codebook;
use kinred_core::isa::Isa;
use kinred_core::sim::{simulate, Material, Motion, SimConfig};

fn rows() -> Vec<f64> {
    let out = simulate(&SimConfig::new(Material::Foam, Motion::Tap, 60.0, 0)).expect("simulate");
    let n = out.position.len() / 3;
    let mut x = Vec::with_capacity(n * 6);
    for i in 0..n {
        x.extend_from_slice(&out.position[3 * i..3 * i + 3]);
        x.extend_from_slice(&out.velocity[3 * i..3 * i + 3]);
    }
    x
}

fn codebook(x: &[f64]) -> Codebook {
    let n = x.len() / 6;
    let centroids: Vec<f64> = (0..7).flat_map(|k| x[6 * (k * n / 7)..6 * (k * n / 7) + 6].to_vec()).collect();
    Codebook::new(6, centroids, vec![true, true, false, false, false, false, false]).expect("codebook")
}

fn bench(c: &mut Criterion) {
    let x = rows();
    let n = x.len() / 6;
    let book = codebook(&x);
    let mut g = c.benchmark_group("cluster_assign");
    g.throughput(Throughput::Elements(1));
    let mut i = 0;
    g.bench_function("single", |b| {
        b.iter(|| {
            let row = black_box(&x[6 * i..6 * i + 6]);
            i = if i + 1 == n { 0 } else { i + 1 };
            book.assign_unchecked(row)
        })
    });
    g.throughput(Throughput::Elements(n as u64));
    let mut out = Vec::with_capacity(n);
    g.bench_function("batch", |b| {
        b.iter(|| {
            out.clear();
            book.assign_into(black_box(&x), &mut out).unwrap();
            out[0]
        })
    });
    for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
        g.bench_function(format!("batch/{}", isa.name()), |b| {
            b.iter(|| {
                out.clear();
                book.assign_into_on(isa, black_box(&x), &mut out).unwrap();
                out[0]
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
