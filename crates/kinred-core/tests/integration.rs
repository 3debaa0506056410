//! End-to-end checks of the core as a user of the crate sees it: simulate → write → read →
//! code → measure, the real lever logs, and the thread-safety promises.

use std::path::PathBuf;

use kinred_core::deadband::{DeadbandConfig, DeadbandDecoder, DeadbandEncoder};
use kinred_core::evaluate::run_deadband;
use kinred_core::metrics::{hpw_psnr, hpw_psnr_mean, transmission_rate, HpwParams};
use kinred_core::predict::PredictorKind;
use kinred_core::recording::{parse_recording, read_recording, write_thesis, ColumnMap, ReadOptions, Recording, Track};
use kinred_core::sim::{simulate, Material, Motion, SimConfig};

fn lever(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../python/kinred_rs/data/tue-1dof").join(format!("{name}.csv"))
}

#[test]
fn pd_rates_on_the_real_lever_logs_are_pinned() {
    let opts = ReadOptions {
        columns: Some(ColumnMap {
            time: Some("time_s".into()),
            force: vec!["F_e_Nm".into()],
            position: vec!["pos_slave_rad".into()],
            ..ColumnMap::default()
        }),
        ..ReadOptions::default()
    };
    for (name, want) in [("foam", 0.150), ("rigid", 0.168), ("spring", 0.048), ("free_motion", 0.087)] {
        let rec = read_recording(&lever(name), &opts).unwrap();
        let force = rec.force.as_ref().unwrap();
        let run = run_deadband(&DeadbandConfig::new(0.1, 1), &force.data).unwrap();
        let rate = transmission_rate(&run.flags);
        assert!((rate - want).abs() < 0.0005, "{name}: {rate}");
    }
}

#[test]
fn simulate_write_read_code_measure() {
    let out = simulate(&SimConfig::new(Material::Wood, Motion::Drag, 5.0, 9)).unwrap();
    let rec = Recording {
        time: out.time.clone(),
        force: Some(Track { dof: 3, data: out.force.clone() }),
        velocity: Some(Track { dof: 3, data: out.velocity.clone() }),
        position: Some(Track { dof: 3, data: out.position.clone() }),
        velocity_derived: true,
        header: out.header.clone(),
    };
    let mut bytes = Vec::new();
    write_thesis(&rec, &mut bytes).unwrap();
    let back = parse_recording(&bytes, "mem.txt", &ReadOptions::default()).unwrap();
    assert_eq!(back.len(), 5000);
    let f = &back.force.as_ref().unwrap().data;
    for (a, b) in f.iter().zip(&out.force) {
        assert!((a - b).abs() <= 5e-7);
    }
    for p in [PredictorKind::Zoh, PredictorKind::Folp] {
        let cfg = DeadbandConfig { predictor: p, ..DeadbandConfig::new(0.1, 3) };
        let run = run_deadband(&cfg, f).unwrap();
        let series = hpw_psnr(f, &run.reconstruction, 3, &HpwParams::default()).unwrap();
        let mean = hpw_psnr_mean(&series);
        assert!(mean.is_finite() && mean > 10.0, "{mean}");
        let rate = transmission_rate(&run.flags);
        assert!(rate > 0.0 && rate < 1.0);
    }
}

#[test]
fn codecs_are_send_and_sync() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<DeadbandEncoder>();
    assert_send_sync::<DeadbandDecoder>();
    assert_send_sync::<kinred_core::recovery::PositionRecovery>();
    assert_send_sync::<kinred_core::Error>();
}

#[test]
fn determinism_across_threads() {
    let cfg = SimConfig::new(Material::Marble, Motion::Tap, 3.0, 42);
    let here = simulate(&cfg).unwrap();
    let there = std::thread::spawn(move || simulate(&cfg).unwrap()).join().unwrap();
    assert_eq!(here.force, there.force);
    assert_eq!(here.position, there.position);
}
