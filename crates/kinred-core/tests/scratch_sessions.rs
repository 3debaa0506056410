use kinred_core::deadband::DeadbandConfig;
use kinred_core::nn::LstmModel;
use kinred_core::sim::{simulate, Material, Motion, SimConfig};
use kinred_core::teleop::sessions::*;
use std::sync::Arc;
#[test]
fn show() {
    let f = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 60.0, 0)).unwrap().force;
    for (s, t) in [(1000, 10000), (100_000, 1000), (200_000, 500)] {
        for th in [1, 2] {
            let r = run_sessions(&SessionCodec::Pd(DeadbandConfig::new(0.1, 3)), &f, s, t, th, 3).unwrap();
            let q = run_sessions(&SessionCodec::Pd(DeadbandConfig::new(0.1, 3)), &f, s, t, th, 7919).unwrap();
            println!("   scattered {:.0}", q.sessions_per_core);
            println!("pd {s} {t} {th}: {:.0} per core, {:.3}s, packets {}", r.sessions_per_core, r.seconds, r.packets);
        }
    }
    let m = Arc::new(
        LstmModel::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../benches/fixtures/lstm_2x64_streaming.json"))
            .unwrap(),
    );
    for th in [1, 2] {
        let r = run_sessions(&SessionCodec::Lstm(m.clone()), &f, 500, 1000, th, 3).unwrap();
        println!("lstm 500 1000 {th}: {:.0} per core, {:.3}s packets {}", r.sessions_per_core, r.seconds, r.packets);
    }
}
