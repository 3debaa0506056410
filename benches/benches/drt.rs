//! Criterion benches of the dimensionality-reduction codecs' networks (`kinred_core::nn::mlp`):
//! the shipped stacked autoencoder for position + velocity (6-4-3 encoder, 3-4-6 decoder, tanh),
//! encode then decode.
//!
//! - `sae_roundtrip/single`: one sample (`Mlp::forward` × 2), walking through the rows;
//! - `sae_roundtrip/batch`: the 60 000 rows (`forward_into` × 2), per-element time per sample;
//!   `…/batch/baseline`, `…/avx2+fma`, `…/avx512`: the same with the lanes' instruction set
//!   forced (`forward_into_on`), each one this CPU has; the plain id is what `Isa::detect` picks.
//!
//! The signal is the simulated foam tapping (seed 0, 60 s), position and velocity side by side.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use kinred_core::isa::Isa;
use kinred_core::nn::mlp::Autoencoder;
use kinred_core::sim::{simulate, Material, Motion, SimConfig};

fn rows() -> Vec<f64> {
    let out = simulate(&SimConfig::new(Material::Foam, Motion::Tap, 60.0, 0)).expect("simulate");
    let n = out.position.len() / 3;
    (0..n)
        .flat_map(|i| {
            out.position[3 * i..3 * i + 3].iter().chain(&out.velocity[3 * i..3 * i + 3]).copied().collect::<Vec<_>>()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let x = rows();
    let n = x.len() / 6;
    let path = kinred_benches::shipped_model("sae_position_velocity.json");
    let ae = Autoencoder::load(&path).expect("the shipped autoencoder");
    let (enc, dec) = (&ae.encoder, &ae.decoder);
    let mut g = c.benchmark_group("sae_roundtrip");
    g.throughput(Throughput::Elements(1));
    let (mut se, mut sd) = (enc.new_scratch(), dec.new_scratch());
    let (mut y, mut out) = ([0.0; 3], [0.0; 6]);
    let mut i = 0;
    g.bench_function("single", |b| {
        b.iter(|| {
            let row = black_box(&x[6 * i..6 * i + 6]);
            i = if i + 1 == n { 0 } else { i + 1 };
            enc.forward(row, &mut se, &mut y);
            dec.forward(&y, &mut sd, &mut out);
            out[0]
        })
    });
    g.throughput(Throughput::Elements(n as u64));
    let (mut ys, mut outs) = (Vec::with_capacity(n * 3), Vec::with_capacity(n * 6));
    g.bench_function("batch", |b| {
        b.iter(|| {
            ys.clear();
            outs.clear();
            enc.forward_into(black_box(&x), &mut ys).unwrap();
            dec.forward_into(&ys, &mut outs).unwrap();
            outs[0]
        })
    });
    for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
        g.bench_function(format!("batch/{}", isa.name()), |b| {
            b.iter(|| {
                ys.clear();
                outs.clear();
                enc.forward_into_on(isa, black_box(&x), &mut ys).unwrap();
                dec.forward_into_on(isa, &ys, &mut outs).unwrap();
                outs[0]
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
