//! Results cross into Python as dicts: [`py_dict!`] builds one from `key => value` pairs.

/// A `PyDict` of `key => value` pairs, each value anything pyo3 converts; `?` on a failed
/// insertion, so it is used in a function returning `PyResult`.
macro_rules! py_dict {
    ($py:expr, { $($key:literal => $val:expr),* $(,)? }) => {{
        let d = ::pyo3::types::PyDict::new($py);
        $( ::pyo3::types::PyDictMethods::set_item(&d, $key, $val)?; )*
        d
    }};
}

pub(crate) use py_dict;
