//! Fuzz target: any bytes through the packet parser and a receiver. It must never panic, and
//! whatever it accepts must be a well-formed payload of finite values.
#![no_main]

use kinred_core::packet::{read_packet, CodecId, PacketReceiver, MAX_VALUES};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut values = [0.0; MAX_VALUES];
    if let Ok(h) = read_packet(data, &mut values) {
        assert!(values[..h.values()].iter().all(|v| v.is_finite()));
        assert!(h.energy.is_none_or(|e| e.is_finite() && e >= 0.0));
    }
    let mut r = PacketReceiver::new(CodecId::Pd, 3).expect("receiver");
    for chunk in data.chunks(32) {
        if let Some((h, v)) = r.accept(chunk) {
            assert!(v.len() == h.values() && v.iter().all(|x| x.is_finite()));
        }
    }
});
