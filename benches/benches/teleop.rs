//! Criterion benches of issue 7 (`kinred_core::packet`, `kinred_core::teleop`):
//!
//! - `packet_encode/3dof`: `write_packet` of one 3-DoF force packet into a reused buffer;
//! - `packet_parse/3dof`: `read_packet` of it (checks and CRC-32 included);
//! - `closed_loop/pd_zoh_60s`: `teleop::run_loop`, PD + ZOH both ways over transparent
//!   channels, the simulated marble tapping (seed 0, 60 s), `Throughput::Elements(60 000)`: per
//!   element = one loop tick (both ends, both channels, the probe and the material);
//! - `sessions_pd/100k`: `teleop::sessions::run_sessions`, 100 000 PD + ZOH force sessions × 50
//!   ticks on one thread, inputs in address order, per element = one session tick (what one
//!   core spends per 1 kHz session per tick);
//! - `sessions_lstm/2x64`: 300 streaming LSTM 2 × 64 force sessions (the fixture of the LSTM
//!   benches, `benches/fixtures/lstm_2x64_streaming.json`) × 100 ticks on one thread, with the
//!   packet path, per element = one session tick; with the instruction set a user gets and with
//!   every one this CPU has forced (`2x64/<isa>`, through `LstmModel::with_isa`);
//! - `sessions_lstm_window/2x64_t100`: the same with the window-mode fixture (timestep 100),
//!   8 sessions × 300 ticks (the first 100 ticks of a session fill its window, so the mean tick
//!   is about 5/6 of a steady-state one).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use kinred_core::deadband::DeadbandConfig;
use kinred_core::isa::Isa;
use kinred_core::nn::LstmModel;
use kinred_core::packet::{read_packet, write_packet, CodecId, Header, MAX_VALUES};
use kinred_core::sim::{simulate, Material, Motion, SimConfig};
use kinred_core::teleop::sessions::{run_sessions, SessionCodec};
use kinred_core::teleop::tdpa::{OperatorPassivity, TeleoperatorPassivity};
use kinred_core::teleop::{run_loop, Hand, LoopConfig, Passivity, StreamCodec};

fn bench(c: &mut Criterion) {
    let header = Header {
        codec: CodecId::Pd,
        dof: 3,
        with_velocity: false,
        end: false,
        sequence: 7,
        timestamp_us: 7000,
        energy: None,
    };
    let values = [0.25, -1.5, 3.0];
    let mut g = c.benchmark_group("packet_encode");
    g.throughput(Throughput::Elements(1));
    let mut buf = Vec::with_capacity(64);
    g.bench_function("3dof", |b| {
        b.iter(|| {
            buf.clear();
            write_packet(black_box(&header), black_box(&values), &mut buf).unwrap();
            buf.len()
        })
    });
    g.finish();
    let mut g = c.benchmark_group("packet_parse");
    g.throughput(Throughput::Elements(1));
    let mut out = [0.0; MAX_VALUES];
    g.bench_function("3dof", |b| b.iter(|| read_packet(black_box(&buf), &mut out).unwrap().sequence));
    g.finish();

    let rec = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 60.0, 0)).expect("simulate");
    let pd = StreamCodec::Pd(DeadbandConfig::new(0.1, 3));
    let cfg = LoopConfig { position_codec: pd.clone(), force_codec: pd, ..LoopConfig::new(Material::Marble.params()) };
    let mut g = c.benchmark_group("closed_loop");
    g.sample_size(10);
    g.throughput(Throughput::Elements((rec.position.len() / 3) as u64));
    g.bench_function("pd_zoh_60s", |b| {
        b.iter(|| run_loop(&cfg, &rec.position, &rec.velocity).unwrap().stats.force_sent)
    });
    g.finish();

    // The same loop with TDPA on both sides, with a light grip under 100 ms each way (the
    // controllers at work), and its ticks without TDPA.
    let delayed = |seed| kinred_core::channel::ChannelConfig {
        delay_ms: 100.0,
        seed,
        ..kinred_core::channel::ChannelConfig::transparent()
    };
    let light = LoopConfig { hand: Hand::LIGHT_GRIP, forward: delayed(1), backward: delayed(2), ..cfg.clone() };
    let tdpa = LoopConfig { passivity: Passivity::tdpa(), ..light.clone() };
    let mut g = c.benchmark_group("closed_loop_light_100ms");
    g.sample_size(10);
    g.throughput(Throughput::Elements((rec.position.len() / 3) as u64));
    g.bench_function("pd_zoh_60s", |b| {
        b.iter(|| run_loop(&light, &rec.position, &rec.velocity).unwrap().stats.force_sent)
    });
    g.bench_function("pd_zoh_tdpa_60s", |b| {
        b.iter(|| run_loop(&tdpa, &rec.position, &rec.velocity).unwrap().stats.force_sent)
    });
    g.finish();

    // Observer + controller alone, per tick, on the signals of that TDPA run: the OP's
    // (display, book, report) and the TOP's (reference, report), replayed with the peer's
    // energy as it arrived.
    let run = run_loop(&tdpa, &rec.position, &rec.velocity).unwrap();
    let n = run.stats.ticks;
    let row = |v: &[f64], i: usize| [v[3 * i], v[3 * i + 1], v[3 * i + 2]];
    let e = &run.energy;
    let mut g = c.benchmark_group("tdpa_tick");
    g.throughput(Throughput::Elements(n as u64));
    g.bench_function("op_60k", |b| {
        b.iter(|| {
            let mut op = OperatorPassivity::new(Passivity::tdpa(), 1e-3).unwrap();
            let mut v = [0.0; 3];
            let mut acc = 0.0;
            for i in 0..n {
                op.receive(e.op_peer[i]);
                let f = op.display(row(&e.decoded_force, i), &v);
                let x = row(&run.master, i);
                let p = op.book(&row(&e.decoded_force, i), &f, black_box(&x));
                if i > 0 {
                    v = [0, 1, 2].map(|a| (x[a] - run.master[3 * (i - 1) + a]) * 1e3);
                }
                acc += p.alpha.min(1e9) + op.report().0.unwrap_or(0.0);
            }
            acc
        })
    });
    g.bench_function("top_60k", |b| {
        b.iter(|| {
            let mut top = TeleoperatorPassivity::new(Passivity::tdpa(), 1e-3).unwrap();
            let mut acc = 0.0;
            let mut force = [0.0; 3];
            for i in 0..n {
                top.receive(e.top_peer[i]);
                let xd = [0, 1, 2].map(|a| run.command[3 * i + a] - e.drift[3 * i + a]);
                let (x, _, p) = top.reference(black_box(&xd), &[0.0; 3], &force);
                force = row(&run.force, i);
                acc += x[2] + p.gain + top.report().0.unwrap_or(0.0);
            }
            acc
        })
    });
    g.finish();

    let foam = simulate(&SimConfig::new(Material::Foam, Motion::Tap, 60.0, 0)).expect("simulate").force;
    let (sessions, ticks) = (100_000, 50);
    let mut g = c.benchmark_group("sessions_pd");
    g.sample_size(10);
    g.throughput(Throughput::Elements((sessions * ticks) as u64));
    let codec = SessionCodec::Pd(DeadbandConfig::new(0.1, 3));
    g.bench_function("100k", |b| b.iter(|| run_sessions(&codec, &foam, sessions, ticks, 1, 3).unwrap().packets));
    g.finish();
}

/// The default (what `Isa::detect` picks) as `id`, then every instruction set this CPU has as
/// `id/<isa>`.
fn variants(id: &str) -> Vec<(String, Isa)> {
    let mut v = vec![(id.to_string(), Isa::detect())];
    v.extend(Isa::ALL.into_iter().filter(|i| i.is_available()).map(|i| (format!("{id}/{}", i.name()), i)));
    v
}

fn lstm_model(mode: &str, isa: Isa) -> Arc<LstmModel> {
    let path = format!("{}/fixtures/lstm_2x64_{mode}.json", env!("CARGO_MANIFEST_DIR"));
    let m = LstmModel::load(&path).unwrap_or_else(|e| panic!("{path}: {e} (run benches/make_lstm_fixture.py)"));
    Arc::new(m.with_isa(isa).expect("available instruction set"))
}

fn sessions_lstm(c: &mut Criterion) {
    let foam = simulate(&SimConfig::new(Material::Foam, Motion::Tap, 60.0, 0)).expect("simulate").force;
    for (group, mode, id, sessions, ticks) in
        [("sessions_lstm", "streaming", "2x64", 300, 100), ("sessions_lstm_window", "window", "2x64_t100", 8, 300)]
    {
        let mut g = c.benchmark_group(group);
        g.sample_size(10);
        g.throughput(Throughput::Elements((sessions * ticks) as u64));
        for (id, isa) in variants(id) {
            let codec = SessionCodec::Lstm(lstm_model(mode, isa));
            g.bench_function(id, |b| b.iter(|| run_sessions(&codec, &foam, sessions, ticks, 1, 3).unwrap().packets));
        }
        g.finish();
    }
}

criterion_group!(benches, bench, sessions_lstm);
criterion_main!(benches);
