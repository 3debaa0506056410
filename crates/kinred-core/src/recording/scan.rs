//! Text handling shared by both recording readers: the binary check, line splitting with
//! comments, number parsing with one-sentence error reasons, and the row accumulator that
//! checks time order.
//!
//! Everything here returns an error for bad input; nothing indexes past what it checked, so no
//! input can make a reader panic.

use super::{SignalKind, TimeUnit, Track};
use crate::{Error, Result};

/// What a reader returns: time in seconds, the tracks in [`SignalKind::ALL`] order, and the
/// comment lines.
pub(super) type Parsed = (Vec<f64>, [Option<Track>; 3], Vec<String>);

/// Returns the bytes as text, without a UTF-8 byte-order mark, or the line of the first NUL
/// byte or invalid UTF-8 sequence.
pub(super) fn as_text<'a>(bytes: &'a [u8], path: &str) -> Result<&'a str> {
    let nul = bytes.iter().position(|&b| b == 0);
    let bad = match std::str::from_utf8(bytes) {
        Ok(text) => match nul {
            None => return Ok(text.strip_prefix('\u{feff}').unwrap_or(text)),
            Some(at) => at,
        },
        Err(e) => nul.map_or(e.valid_up_to(), |at| at.min(e.valid_up_to())),
    };
    let line = 1 + bytes[..bad].iter().filter(|&&b| b == b'\n').count();
    Err(Error::recording(path, line, "binary data (NUL byte or invalid UTF-8)"))
}

/// The non-blank, non-comment lines of a text with their 1-based line numbers; comment lines
/// (first non-blank character `#`) are collected into `header` on the way. `\n` and `\r\n`
/// both end a line.
pub(super) struct Lines<'a> {
    inner: std::iter::Enumerate<std::str::Split<'a, char>>,
    /// Comment lines seen so far, without the `#` and one space after it.
    pub header: Vec<String>,
    /// Line number of the last non-blank line seen (comment or content); 0 if none yet.
    pub last_line: usize,
}

impl<'a> Lines<'a> {
    pub fn new(text: &'a str) -> Self {
        Lines { inner: text.split('\n').enumerate(), header: Vec::new(), last_line: 0 }
    }

    /// The error for a text that ended before its first data row, reported at `header_line`
    /// (the names line) or, without one, at the last comment line.
    pub fn no_rows_error(&self, path: &str, header_line: Option<usize>) -> Error {
        match header_line {
            _ if self.last_line == 0 => Error::recording(path, 0, "file is empty"),
            Some(line) => Error::recording(path, line, "header only, no data rows"),
            None => Error::recording(path, self.last_line, "header only, no data rows"),
        }
    }
}

impl<'a> Iterator for Lines<'a> {
    type Item = (usize, &'a str);

    fn next(&mut self) -> Option<(usize, &'a str)> {
        loop {
            let (index, raw) = self.inner.next()?;
            let line = raw.strip_suffix('\r').unwrap_or(raw);
            if line.trim().is_empty() {
                continue;
            }
            self.last_line = index + 1;
            if let Some(comment) = line.trim_start().strip_prefix('#') {
                self.header.push(comment.strip_prefix(' ').unwrap_or(comment).to_string());
                continue;
            }
            return Some((index + 1, line));
        }
    }
}

/// True when a first token is a column name rather than a number: it starts with a letter and
/// is not one of the words Rust's float parser takes (`nan`, `inf`, `infinity`).
pub(super) fn is_name(token: &str) -> bool {
    token.starts_with(|c: char| c.is_ascii_alphabetic()) && token.parse::<f64>().is_err()
}

/// A token quoted for an error message, cut to a readable length.
pub(super) fn show(token: &str) -> String {
    const MAX_CHARS: usize = 24;
    match token.char_indices().nth(MAX_CHARS) {
        Some((cut, _)) => format!("{:?}", format!("{}…", &token[..cut])),
        None => format!("{token:?}"),
    }
}

/// A time value for an error message: three decimals when that is exact (`13.000`, as the
/// thesis's integer milliseconds), else the shortest form that round-trips (`17.9725`).
pub(super) fn show_time(v: f64) -> String {
    if v.abs() >= 1e15 || (v != 0.0 && v.abs() < 1e-6) {
        format!("{v:e}")
    } else if (v * 1000.0).round() / 1000.0 == v {
        format!("{v:.3}")
    } else {
        format!("{v}")
    }
}

/// A column list for an error message; long lists are cut after 20 names.
pub(super) fn show_columns(names: &[String]) -> String {
    const MAX_NAMES: usize = 20;
    let shown: Vec<&str> = names.iter().take(MAX_NAMES).map(String::as_str).collect();
    let mut out = shown.join(", ");
    if names.len() > MAX_NAMES {
        out.push_str(&format!(", … ({} more)", names.len() - MAX_NAMES));
    }
    out
}

/// Which columns of a row become the time and the samples of each signal, and their names
/// for error messages.
#[derive(Debug)]
pub(super) struct Plan {
    /// One name per column of every row (the header's, or made up for a headerless file).
    pub names: Vec<String>,
    pub time_col: usize,
    pub time_unit: TimeUnit,
    /// Per signal (in [`SignalKind::ALL`] order), its columns in sample order.
    pub picks: [Vec<usize>; 3],
}

impl Plan {
    /// Columns that must hold finite numbers: the time and every picked column.
    fn needed(&self) -> Vec<bool> {
        let mut needed = vec![false; self.names.len()];
        for &c in std::iter::once(&self.time_col).chain(self.picks.iter().flatten()) {
            if let Some(slot) = needed.get_mut(c) {
                *slot = true;
            }
        }
        needed
    }
}

/// Collects rows under a [`Plan`], checking column count, numbers and time order.
pub(super) struct Rows<'p> {
    plan: &'p Plan,
    needed: Vec<bool>,
    row: Vec<f64>,
    pub time: Vec<f64>,
    data: [Vec<f64>; 3],
    /// The previous row's time as written in the file, for error messages.
    prev_raw: f64,
}

impl<'p> Rows<'p> {
    pub fn new(plan: &'p Plan, capacity: usize) -> Self {
        let data = std::array::from_fn(|k| Vec::with_capacity(capacity * plan.picks[k].len()));
        Rows {
            plan,
            needed: plan.needed(),
            row: vec![0.0; plan.names.len()],
            time: Vec::with_capacity(capacity),
            data,
            prev_raw: f64::NAN,
        }
    }

    /// Adds one data row (already split into tokens) found on line `line`.
    pub fn push(&mut self, tokens: &[&str], path: &str, line: usize) -> Result<()> {
        let plan = self.plan;
        if tokens.len() != plan.names.len() {
            let reason = format!("expected {} columns, found {}", plan.names.len(), tokens.len());
            return Err(Error::recording(path, line, reason));
        }
        for (c, (&token, &needed)) in tokens.iter().zip(&self.needed).enumerate() {
            if needed {
                self.row[c] = parse_value(token, c, &plan.names[c], path, line)?;
            }
        }
        let raw = self.row[plan.time_col];
        let t = plan.time_unit.to_seconds(raw);
        if let Some(&prev) = self.time.last() {
            if t <= prev {
                let reason = if t == prev {
                    format!("time repeats ({})", show_time(raw))
                } else {
                    format!("time goes backwards ({} after {})", show_time(raw), show_time(self.prev_raw))
                };
                return Err(Error::recording(path, line, reason));
            }
        }
        self.time.push(t);
        self.prev_raw = raw;
        for (data, picks) in self.data.iter_mut().zip(&plan.picks) {
            data.extend(picks.iter().map(|&c| self.row[c]));
        }
        Ok(())
    }

    /// The collected signals, in [`SignalKind::ALL`] order; `None` for a signal with no
    /// columns.
    pub fn into_tracks(self) -> (Vec<f64>, [Option<Track>; 3]) {
        let plan = self.plan;
        let mut data = self.data.into_iter();
        let tracks = std::array::from_fn(|k| {
            let values = data.next().unwrap_or_default();
            let dof = plan.picks[k].len();
            (dof > 0).then_some(Track { dof, data: values })
        });
        (self.time, tracks)
    }
}

/// Parses one number of column `col` (0-based), rejecting NaN and infinities.
pub(super) fn parse_value(token: &str, col: usize, name: &str, path: &str, line: usize) -> Result<f64> {
    match token.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        result => Err(bad_value(result.ok(), token, col, name, path, line)),
    }
}

#[cold]
fn bad_value(parsed: Option<f64>, token: &str, col: usize, name: &str, path: &str, line: usize) -> Error {
    let col = col + 1;
    let reason = match parsed {
        Some(v) if v.is_nan() => format!("NaN in column {col} ({name})"),
        Some(_) => format!("infinite value {} in column {col} ({name})", show(token)),
        None if token.is_empty() => format!("empty value in column {col} ({name})"),
        None => format!("non-numeric token {} in column {col} ({name})", show(token)),
    };
    Error::recording(path, line, reason)
}

/// The signal a column name belongs to by the thesis's names (`SF_x`, `MV_1`, `MP_z`, any
/// case), with the axis suffix.
pub(super) fn thesis_name(name: &str) -> Option<(SignalKind, &str)> {
    SignalKind::ALL.into_iter().find_map(|kind| {
        let prefix = kind.thesis_prefix();
        let head = name.get(..prefix.len())?;
        let suffix = name.get(prefix.len()..)?.strip_prefix('_')?;
        (head.eq_ignore_ascii_case(prefix) && !suffix.is_empty()).then_some((kind, suffix))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_data_is_reported_on_its_line() {
        let err = as_text(b"a\nb\nc\0d\n", "f").unwrap_err();
        assert_eq!(err.to_string(), "f:3: binary data (NUL byte or invalid UTF-8)");
        let err = as_text(b"a\n\xff\xfe\n", "f").unwrap_err();
        assert_eq!(err.to_string(), "f:2: binary data (NUL byte or invalid UTF-8)");
        // The earlier of a NUL and an invalid sequence wins.
        let err = as_text(b"\n\n\xc3\n\0", "f").unwrap_err();
        assert_eq!(err.to_string(), "f:3: binary data (NUL byte or invalid UTF-8)");
        assert_eq!(as_text("\u{feff}time".as_bytes(), "f").unwrap(), "time");
    }

    #[test]
    fn lines_skip_blanks_and_keep_comments() {
        let mut lines = Lines::new("# one\r\n\r\n  #two\n 1 2\r\n\n#  three\n3 4\n\n");
        assert_eq!(lines.next(), Some((4, " 1 2")));
        assert_eq!(lines.next(), Some((7, "3 4")));
        assert_eq!(lines.next(), None);
        assert_eq!(lines.header, ["one", "two", " three"]);
        assert_eq!(lines.last_line, 7);
    }

    #[test]
    fn names_and_numbers_are_told_apart() {
        for name in ["time", "SF_x", "t", "pos_master_rad"] {
            assert!(is_name(name), "{name}");
        }
        for number in ["1311", "-0.5", ".5", "+1e5", "nan", "inf", "Infinity", "-"] {
            assert!(!is_name(number), "{number}");
        }
    }

    #[test]
    fn messages_quote_and_cut_tokens() {
        assert_eq!(show("abc"), "\"abc\"");
        assert_eq!(show("a\"b\tc"), "\"a\\\"b\\tc\"");
        assert_eq!(show(&"é".repeat(30)), format!("\"{}…\"", "é".repeat(24)));
        assert_eq!(show_time(13.0), "13.000");
        assert_eq!(show_time(17.9725), "17.9725");
        assert_eq!(show_time(0.001), "0.001");
        assert_eq!(show_time(1e300), "1e300");
        assert_eq!(show_time(-2.5e-9), "-2.5e-9");
    }

    #[test]
    fn thesis_names_give_signal_and_axis() {
        assert_eq!(thesis_name("SF_x"), Some((SignalKind::Force, "x")));
        assert_eq!(thesis_name("mv_2"), Some((SignalKind::Velocity, "2")));
        assert_eq!(thesis_name("MP_z"), Some((SignalKind::Position, "z")));
        for other in ["SF", "SF_", "SFx", "time", "M", "é", "MPé_x"] {
            assert_eq!(thesis_name(other), None, "{other}");
        }
    }
}
