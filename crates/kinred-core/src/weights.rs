//! What every weights file shares (docs/weights.md): read as text, parsed as strict JSON, its
//! `kind` and `format_version` checked before anything else, and every problem an
//! [`Error::Weights`] naming the file and the JSON path of the field. The loaders built on it:
//! the LSTM and its golden file (`nn::weights`), the dense networks and the autoencoder
//! (`nn::mlp`), the codebook (`cluster`), LightGBM's dump (`gbdt::lightgbm`) and the GBDT force
//! model's manifest (`gbdt::force_model`).

use std::path::Path;
use std::str::FromStr;

use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::{Error, Result};

/// The field named by problems of the document as a whole: truncated or invalid JSON, a
/// document that is not an object, a value of the wrong JSON type inside an array.
pub const DOCUMENT: &str = "(document)";

/// The text of a weights file and its path as shown in errors; I/O problems are [`Error::Io`].
pub(crate) fn read_text(path: &Path) -> Result<(String, String)> {
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: shown.clone(), source })?;
    Ok((text, shown))
}

/// The text parsed as `T` by serde (strict JSON); a problem is an [`Error::Weights`] on
/// [`DOCUMENT`]: "truncated JSON", "invalid JSON" or "unexpected JSON content", then serde's
/// message with its line and column.
pub(crate) fn parse<T: DeserializeOwned>(text: &str, path: &str) -> Result<T> {
    serde_json::from_str(text).map_err(|e| {
        let what = match e.classify() {
            serde_json::error::Category::Eof => "truncated JSON",
            serde_json::error::Category::Syntax => "invalid JSON",
            _ => "unexpected JSON content",
        };
        Error::weights(path, DOCUMENT, format!("{what}: {e}"))
    })
}

/// A document of `kind`: a JSON object whose `kind` and `format_version` (one of `versions`)
/// are checked first, then parsed as `T`. Returns it and its version.
pub(crate) fn parse_document<T: DeserializeOwned>(
    text: &str,
    path: &str,
    kind: &str,
    versions: &[u64],
) -> Result<(T, u64)> {
    let doc: Value = parse(text, path)?;
    let version = check_kind_version(path, &doc, kind, versions)?;
    Ok((parse(text, path)?, version))
}

/// Checks that `doc` is an object with `kind` and one of `versions` as `format_version`;
/// returns the version.
pub(crate) fn check_kind_version(path: &str, doc: &Value, kind: &str, versions: &[u64]) -> Result<u64> {
    if !doc.is_object() {
        return Err(Error::weights(path, DOCUMENT, format!("expected a JSON object, got {}", describe(doc))));
    }
    let k = string(path, "kind", doc.get("kind"))?;
    if k != kind {
        return Err(Error::weights(path, "kind", format!("expected {kind:?}, got {k:?}")));
    }
    let v = present(path, "format_version", doc.get("format_version"))?;
    match v.as_u64() {
        Some(n) if versions.contains(&n) => Ok(n),
        _ => {
            let reads = versions.iter().map(u64::to_string).collect::<Vec<_>>().join(" or ");
            Err(Error::weights(
                path,
                "format_version",
                format!("unsupported version {} (this build reads {reads})", describe(v)),
            ))
        }
    }
}

/// The value of a field that must be there (serde reads a JSON `null` as missing too).
pub(crate) fn required<'a, T>(path: &str, field: &str, v: Option<&'a T>) -> Result<&'a T> {
    v.ok_or_else(|| Error::weights(path, field, "missing (or null)"))
}

/// [`required`] for a JSON value, where `null` counts as missing.
fn present<'a>(path: &str, field: &str, v: Option<&'a Value>) -> Result<&'a Value> {
    required(path, field, v.filter(|v| !v.is_null()))
}

/// A value as shown in an error: its JSON, cut after 40 characters.
pub(crate) fn describe(v: &Value) -> String {
    let s = v.to_string();
    match s.char_indices().nth(40) {
        Some((i, _)) => format!("{}…", &s[..i]),
        None => s,
    }
}

pub(crate) fn string<'a>(path: &str, field: &str, v: Option<&'a Value>) -> Result<&'a str> {
    let v = present(path, field, v)?;
    v.as_str().ok_or_else(|| Error::weights(path, field, format!("expected a string, got {}", describe(v))))
}

/// An integer in `lo..=hi`.
pub(crate) fn integer(path: &str, field: &str, v: Option<&Value>, lo: u64, hi: u64) -> Result<u64> {
    let v = present(path, field, v)?;
    let n =
        v.as_u64().ok_or_else(|| Error::weights(path, field, format!("expected an integer, got {}", describe(v))))?;
    if n < lo || n > hi {
        return Err(Error::weights(path, field, format!("must be {lo}..={hi}, got {n}")));
    }
    Ok(n)
}

pub(crate) fn finite(path: &str, field: &str, v: Option<&Value>) -> Result<f64> {
    let v = present(path, field, v)?;
    match v.as_f64() {
        Some(x) if x.is_finite() => Ok(x),
        _ => Err(Error::weights(path, field, format!("expected a finite number, got {}", describe(v)))),
    }
}

pub(crate) fn boolean(path: &str, field: &str, v: Option<&Value>) -> Result<bool> {
    let v = present(path, field, v)?;
    v.as_bool().ok_or_else(|| Error::weights(path, field, format!("expected true or false, got {}", describe(v))))
}

/// A string naming a variant of a `named_enum!` (`"window"`, `"tanh"`, `"NaN"`, …), with that
/// enum's message for an unknown name.
pub(crate) fn named<T: FromStr<Err = Error>>(path: &str, field: &str, v: Option<&Value>) -> Result<T> {
    string(path, field, v)?.parse().map_err(|e| match e {
        Error::Config { reason, .. } => Error::weights(path, field, reason),
        e => e,
    })
}

/// A list of exactly `n` finite numbers (`n` = `None`: any length).
pub(crate) fn finite_list(path: &str, field: &str, v: Option<&Value>, n: Option<usize>) -> Result<Vec<f64>> {
    let v = present(path, field, v)?;
    let a = v.as_array().ok_or_else(|| Error::weights(path, field, format!("expected a list, got {}", describe(v))))?;
    if let Some(n) = n.filter(|&n| n != a.len()) {
        return Err(Error::weights(path, field, format!("has {} values, expected {n}", a.len())));
    }
    a.iter().enumerate().map(|(i, x)| finite(path, &format!("{field}[{i}]"), Some(x))).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[track_caller]
    fn assert_problem<T: std::fmt::Debug>(r: Result<T>, want_field: &str, reason_has: &str) {
        match r {
            Err(Error::Weights { path, field, reason }) => {
                assert_eq!((path.as_str(), field.as_str()), ("w.json", want_field), "{reason}");
                assert!(reason.contains(reason_has), "{reason:?} lacks {reason_has:?}");
            }
            other => panic!("expected a Weights error on {want_field}, got {other:?}"),
        }
    }

    #[test]
    fn documents_are_objects_of_the_right_kind_and_version() {
        let check = |doc: Value| check_kind_version("w.json", &doc, "kinred.x", &[1, 2]);
        assert_eq!(check(json!({"kind": "kinred.x", "format_version": 2})).unwrap(), 2);
        assert_problem(check(json!([1, 2])), DOCUMENT, "expected a JSON object, got [1,2]");
        assert_problem(check(json!({"format_version": 1})), "kind", "missing");
        assert_problem(check(json!({"kind": 3, "format_version": 1})), "kind", "expected a string, got 3");
        assert_problem(check(json!({"kind": "kinred.y", "format_version": 1})), "kind", r#"expected "kinred.x""#);
        assert_problem(check(json!({"kind": "kinred.x"})), "format_version", "missing");
        assert_problem(
            check(json!({"kind": "kinred.x", "format_version": "1"})),
            "format_version",
            r#"unsupported version "1" (this build reads 1 or 2)"#,
        );
        let text = r#"{"kind": "kinred.x", "format_version": 1, "n": 1"#;
        assert_problem(parse_document::<Value>(text, "w.json", "kinred.x", &[1]), DOCUMENT, "truncated JSON");
        assert_problem(parse::<Value>("{\"a\" 1}", "w.json"), DOCUMENT, "invalid JSON: expected `:` at line 1");
    }

    #[test]
    fn fields_name_their_path() {
        let v = json!({"s": "x", "n": 7, "f": 1.5, "b": true, "l": [1, 2.5], "bad": [1, "x"], "z": null});
        assert_eq!(string("w.json", "s", v.get("s")).unwrap(), "x");
        assert_eq!(integer("w.json", "n", v.get("n"), 1, 7).unwrap(), 7);
        assert_problem(integer("w.json", "n", v.get("n"), 1, 6), "n", "must be 1..=6, got 7");
        assert_problem(integer("w.json", "f", v.get("f"), 0, 9), "f", "expected an integer, got 1.5");
        assert_eq!(finite("w.json", "f", v.get("f")).unwrap(), 1.5);
        assert_problem(finite("w.json", "s", v.get("s")), "s", r#"expected a finite number, got "x""#);
        assert!(boolean("w.json", "b", v.get("b")).unwrap());
        assert_eq!(finite_list("w.json", "l", v.get("l"), Some(2)).unwrap(), [1.0, 2.5]);
        assert_problem(finite_list("w.json", "l", v.get("l"), Some(3)), "l", "has 2 values, expected 3");
        assert_problem(finite_list("w.json", "bad", v.get("bad"), None), "bad[1]", "finite number");
        assert_problem(present("w.json", "z", v.get("z")), "z", "missing (or null)");
        assert_problem(present("w.json", "q", v.get("q")), "q", "missing");
        let mode: crate::nn::LstmMode = named("w.json", "s", Some(&json!("window"))).unwrap();
        assert_eq!(mode, crate::nn::LstmMode::Window);
        assert_problem(named::<crate::nn::LstmMode>("w.json", "s", v.get("s")), "s", r#"unknown mode "x""#);
        assert_eq!(describe(&json!("a".repeat(50))), format!("\"{}…", "a".repeat(39)));
    }
}
