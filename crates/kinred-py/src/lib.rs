//! The thin pyo3 binding of kinred-core: the module `kinred_rs._kinred_rs`.
//! Each function converts its arguments, makes one core call and converts the result.

mod arrays;
mod channel;
mod cluster;
mod deadband;
mod dicts;
mod drt;
mod errors;
mod evaluate;
mod gbdt;
mod lstm;
mod metrics;
mod packet;
mod pickle;
mod recording;
mod teleop;

use pyo3::prelude::*;

#[pymodule]
fn _kinred_rs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    errors::register(m)?;
    m.add_function(wrap_pyfunction!(instruction_set, m)?)?;
    m.add_class::<evaluate::CodecSpec>()?;
    m.add_function(wrap_pyfunction!(evaluate::codec_catalogue, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate::evaluate, m)?)?;
    m.add_class::<deadband::DeadbandEncoder>()?;
    m.add_class::<deadband::DeadbandDecoder>()?;
    m.add_class::<deadband::PositionRecovery>()?;
    m.add_class::<lstm::LstmModel>()?;
    m.add_class::<lstm::LstmEncoder>()?;
    m.add_class::<gbdt::TreeEnsemble>()?;
    m.add_class::<cluster::Codebook>()?;
    m.add_class::<cluster::ClusterEncoder>()?;
    m.add_class::<cluster::ClusterDecoder>()?;
    m.add_class::<drt::Mlp>()?;
    m.add_class::<drt::Autoencoder>()?;
    m.add_function(wrap_pyfunction!(drt::pca_codec, m)?)?;
    m.add_function(wrap_pyfunction!(drt::pca_inverse, m)?)?;
    m.add_function(wrap_pyfunction!(drt::network_codec, m)?)?;
    m.add_function(wrap_pyfunction!(cluster::codebook_codec, m)?)?;
    m.add_function(wrap_pyfunction!(cluster::block_cluster_codec, m)?)?;
    m.add_function(wrap_pyfunction!(deadband::deadband_codec, m)?)?;
    m.add_function(wrap_pyfunction!(deadband::position_velocity_codec, m)?)?;
    m.add_function(wrap_pyfunction!(deadband::reconstruct, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::hpw_psnr, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::hpw_psnr_mean, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::hpw_psnr_windows, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::transmission_rate, m)?)?;
    m.add_function(wrap_pyfunction!(metrics::bits, m)?)?;
    m.add_function(wrap_pyfunction!(gbdt::load_force_model, m)?)?;
    m.add_function(wrap_pyfunction!(gbdt::predictive_scheme, m)?)?;
    m.add_function(wrap_pyfunction!(gbdt::predictive_rate, m)?)?;
    m.add_function(wrap_pyfunction!(recording::read_recording_raw, m)?)?;
    m.add_function(wrap_pyfunction!(recording::parse_recording_raw, m)?)?;
    m.add_function(wrap_pyfunction!(recording::write_recording_raw, m)?)?;
    m.add_function(wrap_pyfunction!(recording::build_recording_raw, m)?)?;
    m.add_function(wrap_pyfunction!(recording::simulate_raw, m)?)?;
    m.add_function(wrap_pyfunction!(recording::materials, m)?)?;
    m.add_function(wrap_pyfunction!(recording::motions, m)?)?;
    m.add_class::<packet::PacketHeader>()?;
    m.add_class::<packet::PacketReceiver>()?;
    m.add_class::<teleop::udp::UdpEnd>()?;
    m.add_function(wrap_pyfunction!(teleop::closed_loop::teleop_loop, m)?)?;
    m.add_function(wrap_pyfunction!(teleop::sessions::run_sessions, m)?)?;
    m.add_function(wrap_pyfunction!(packet::write_packet, m)?)?;
    m.add_function(wrap_pyfunction!(packet::read_packet, m)?)?;
    m.add_function(wrap_pyfunction!(teleop::udp::serve_top, m)?)?;
    m.add_function(wrap_pyfunction!(teleop::udp::run_op, m)?)?;
    m.add_function(wrap_pyfunction!(teleop::udp::realtime_refusals, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("REALTIME_PRIORITY", kinred_core::teleop::realtime::RealtimeConfig::DEFAULT_PRIORITY)?;
    Ok(())
}

/// The instruction set the kernels run with on this CPU (`Isa::detect`, found once per
/// process): "baseline", "avx2+fma" or "avx512".
#[pyfunction]
fn instruction_set() -> &'static str {
    kinred_core::isa::Isa::detect().name()
}
