//! Criterion benches of the kinred hot path live in benches/.

use std::path::{Path, PathBuf};

/// The shipped models, where the package keeps them (`python/kinred_rs/models/`): the path of
/// `name` there.
pub fn shipped_model(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/kinred_rs/models").join(name)
}
