//! What the pickling methods share (docs/pickling.md): models reduce to their weights document,
//! streaming objects to a fresh object of the same configuration and the core's state record.

use pyo3::prelude::*;
use pyo3::types::PyBytes;

/// What `__reduce__` gives pickle for a streaming object: a callable, its arguments (a fresh
/// object of the same configuration) and the running state, which pickle hands to
/// `__setstate__`.
pub type Reduced<'py, A> = (Bound<'py, PyAny>, A, Bound<'py, PyBytes>);

/// What `__reduce__` gives pickle for a model: a callable (its `from_json`) and the document.
pub type FromDocument<'py> = (Bound<'py, PyAny>, (String,));

/// A hash consistent with equality by content: of a few sizes that equal objects share.
pub fn hash_of(key: impl std::hash::Hash) -> u64 {
    use std::hash::Hasher;
    let mut h = std::collections::hash_map::DefaultHasher::new();
    key.hash(&mut h);
    h.finish()
}
