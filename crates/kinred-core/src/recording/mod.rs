//! Recordings of kinesthetic streams: the thesis's whitespace format (Fig. 3.3, §3.2), headered
//! CSV with a column mapping, and velocity from position by the backward difference of
//! eq. 3.1 where a file has none.
//!
//! Readers never panic: every malformed input is an [`Error::Recording`] naming the file, the
//! 1-based line and the problem in one sentence; an OS failure is an [`Error::Io`] that keeps
//! its [`std::io::ErrorKind`]. Formats, options and every message are listed in
//! `docs/recordings.md`.

mod csv;
mod scan;
mod thesis;

use std::path::Path;

pub use csv::{write_csv, write_csv_file};
pub use thesis::{write_thesis, write_thesis_file};

use crate::names::named_enum;
use crate::{Error, Result};

named_enum! {
    /// One of the three kinesthetic signals of a recording (`ALL` in the thesis's column order).
    pub enum SignalKind("signal") { Force = "force", Velocity = "velocity", Position = "position" }
}

impl SignalKind {
    /// The column prefix of Fig. 3.3: sensed force, master velocity, master position.
    fn thesis_prefix(self) -> &'static str {
        match self {
            SignalKind::Force => "SF",
            SignalKind::Velocity => "MV",
            SignalKind::Position => "MP",
        }
    }

    fn index(self) -> usize {
        match self {
            SignalKind::Force => 0,
            SignalKind::Velocity => 1,
            SignalKind::Position => 2,
        }
    }
}

/// One signal of a recording: `dof` values per sample, row-major (N x dof).
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub dof: usize,
    pub data: Vec<f64>,
}

impl Track {
    /// A track of `data.len() / dof` samples; `dof` must be at least 1 and divide the length.
    pub fn new(dof: usize, data: Vec<f64>) -> Result<Self> {
        if dof == 0 {
            return Err(Error::config("dof", "must be at least 1"));
        }
        if !data.len().is_multiple_of(dof) {
            return Err(Error::Shape(format!("{} values do not make whole samples of dof {dof}", data.len())));
        }
        Ok(Track { dof, data })
    }

    /// Number of samples (whole rows; 0 when `dof` is 0).
    pub fn rows(&self) -> usize {
        self.data.len().checked_div(self.dof).unwrap_or(0)
    }

    /// Sample `i`, `dof` values. Panics if `i >= self.rows()`, as slice indexing does.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.dof..(i + 1) * self.dof]
    }
}

/// A recording: a time axis and up to three signals sampled on it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    /// Seconds, strictly increasing.
    pub time: Vec<f64>,
    pub force: Option<Track>,
    pub velocity: Option<Track>,
    pub position: Option<Track>,
    /// True when `velocity` was computed from `position` by eq. 3.1 rather than read.
    pub velocity_derived: bool,
    /// The file's comment lines, without the leading `#` (and one space after it), in order.
    pub header: Vec<String>,
}

impl Recording {
    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }

    pub fn signal(&self, kind: SignalKind) -> Option<&Track> {
        match kind {
            SignalKind::Force => self.force.as_ref(),
            SignalKind::Velocity => self.velocity.as_ref(),
            SignalKind::Position => self.position.as_ref(),
        }
    }

    fn tracks(&self) -> impl Iterator<Item = (SignalKind, &Track)> {
        SignalKind::ALL.into_iter().filter_map(|kind| self.signal(kind).map(|track| (kind, track)))
    }

    /// Checks what the readers guarantee, for a recording built by hand: every track has
    /// `dof >= 1` and one row per time sample ([`Error::Shape`]), every value is finite
    /// ([`Error::NonFinite`] with the sample index), time is strictly increasing
    /// ([`Error::Config`] on `time`), and `velocity_derived` implies a velocity.
    pub fn validate(&self) -> Result<()> {
        for (kind, track) in self.tracks() {
            if track.dof == 0 {
                return Err(Error::Shape(format!("{kind} has dof 0")));
            }
            if track.data.len() != track.dof * self.len() {
                return Err(Error::Shape(format!(
                    "{kind} has {} values, expected {} samples x {} dof = {}",
                    track.data.len(),
                    self.len(),
                    track.dof,
                    self.len() * track.dof
                )));
            }
        }
        if let Some(index) = self.time.iter().position(|t| !t.is_finite()) {
            return Err(Error::NonFinite { what: "time", index });
        }
        for (kind, track) in self.tracks() {
            if let Some(at) = track.data.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFinite { what: kind.name(), index: at / track.dof });
            }
        }
        if let Some(i) = self.time.windows(2).position(|w| w[1] <= w[0]) {
            let reason = format!(
                "not strictly increasing at sample {} ({} s after {} s)",
                i + 1,
                self.time[i + 1],
                self.time[i]
            );
            return Err(Error::config("time", reason));
        }
        if self.velocity_derived && self.velocity.is_none() {
            return Err(Error::config("velocity_derived", "is set but the recording has no velocity"));
        }
        Ok(())
    }
}

/// What both writers refuse, beyond [`Recording::validate`]: files that their readers could
/// not read back.
fn check_writable(rec: &Recording) -> Result<()> {
    rec.validate()?;
    if rec.is_empty() {
        return Err(Error::config("recording", "has no samples; a file needs at least one data row"));
    }
    if rec.tracks().next().is_none() {
        return Err(Error::config("recording", "has no force, velocity or position to write"));
    }
    if let Some(i) = rec.header.iter().position(|h| h.chars().any(|c| c.is_control() && c != '\t')) {
        return Err(Error::config("header", format!("entry {i} contains a line break or other control character")));
    }
    Ok(())
}

/// One `#` comment line per header entry; the readers strip the `# ` again.
/// Creates (or truncates) `path` for a writer; returns the file and its name for errors.
fn create_file(path: &Path) -> Result<(std::fs::File, String)> {
    let name = path.display().to_string();
    let file = std::fs::File::create(path).map_err(|source| Error::Io { path: name.clone(), source })?;
    Ok((file, name))
}

fn write_comments(out: &mut impl std::io::Write, header: &[String]) -> std::io::Result<()> {
    for entry in header {
        if entry.is_empty() {
            writeln!(out, "#")?;
        } else {
            writeln!(out, "# {entry}")?;
        }
    }
    Ok(())
}

named_enum! {
    /// Which reader a file goes to.
    #[derive(Default)]
    pub enum Format("format") {
        /// CSV when the first non-comment line has a comma or semicolon, or tabs under a header
        /// that is not the thesis's names; the thesis format otherwise. With a column mapping,
        /// always CSV.
        #[default]
        Auto = "auto",
        /// Whitespace-separated columns of Fig. 3.3, time in ms.
        Thesis = "thesis",
        /// Delimited columns under a header line, picked by name.
        Csv = "csv",
    }
}

named_enum! {
    /// Unit of the time column in a file; [`Recording::time`] is always seconds.
    pub enum TimeUnit("time_unit") { Seconds = "s", Milliseconds = "ms" }
}

impl TimeUnit {
    /// A file value in seconds. Milliseconds are divided by 1000 (correctly rounded, so
    /// `1311` ms becomes exactly the double nearest 1.311 s).
    pub fn to_seconds(self, value: f64) -> f64 {
        match self {
            TimeUnit::Seconds => value,
            TimeUnit::Milliseconds => value / 1000.0,
        }
    }
}

/// Names of the columns to read from a headered CSV file. A column may serve more than one
/// signal; the order of names is the order of the axes.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ColumnMap {
    /// The time column; `None` looks for `time`, `time_s`, `time_ms` or `t`.
    pub time: Option<String>,
    pub force: Vec<String>,
    pub velocity: Vec<String>,
    pub position: Vec<String>,
}

impl ColumnMap {
    fn names(&self, kind: SignalKind) -> &[String] {
        match kind {
            SignalKind::Force => &self.force,
            SignalKind::Velocity => &self.velocity,
            SignalKind::Position => &self.position,
        }
    }
}

/// How to read a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadOptions {
    pub format: Format,
    /// Columns to pick from a CSV file; `None` recognises the names itself.
    pub columns: Option<ColumnMap>,
    /// Unit of the time column; `None` is the format's default: ms for the thesis format; for
    /// CSV, ms if the time column's name ends in `_ms`, else seconds.
    pub time_unit: Option<TimeUnit>,
    /// Compute a missing velocity from position by eq. 3.1 (default true).
    pub derive_velocity: bool,
}

impl Default for ReadOptions {
    fn default() -> Self {
        ReadOptions { format: Format::Auto, columns: None, time_unit: None, derive_velocity: true }
    }
}

/// Parses a recording from memory; `path_for_errors` names it in error messages.
pub fn parse_recording(bytes: &[u8], path_for_errors: &str, opts: &ReadOptions) -> Result<Recording> {
    if let Some(map) = &opts.columns {
        if SignalKind::ALL.into_iter().all(|kind| map.names(kind).is_empty()) {
            return Err(Error::config("columns", "the column mapping names no force, velocity or position column"));
        }
    }
    let text = scan::as_text(bytes, path_for_errors)?;
    let format = match opts.format {
        Format::Auto if opts.columns.is_some() => Format::Csv,
        Format::Auto => detect_format(text),
        Format::Thesis if opts.columns.is_some() => {
            return Err(Error::config("columns", "a column mapping applies to CSV input, not the thesis format"));
        }
        format => format,
    };
    let (time, tracks, header) = match format {
        Format::Csv => csv::read(text, path_for_errors, opts)?,
        _ => thesis::read(text, path_for_errors, opts)?,
    };
    let [force, mut velocity, position] = tracks;
    let mut velocity_derived = false;
    if velocity.is_none() && opts.derive_velocity {
        if let Some(position) = &position {
            velocity = Some(backward_difference(&time, position));
            velocity_derived = true;
        }
    }
    let rec = Recording { time, force, velocity, position, velocity_derived, header };
    debug_assert!(rec.validate().is_ok(), "reader let through {:?}", rec.validate());
    Ok(rec)
}

/// Reads a recording from a file; a missing file is [`Error::Io`] with
/// [`std::io::ErrorKind::NotFound`].
pub fn read_recording(path: &Path, opts: &ReadOptions) -> Result<Recording> {
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: name.clone(), source })?;
    parse_recording(&bytes, &name, opts)
}

/// The rule of [`Format::Auto`], applied to the first non-comment line.
fn detect_format(text: &str) -> Format {
    let Some((_, line)) = scan::Lines::new(text).next() else {
        return Format::Thesis;
    };
    if line.contains(',') {
        return Format::Csv;
    }
    let first = line.split_ascii_whitespace().next().unwrap_or("");
    let named = scan::is_name(first.trim_start_matches('"'));
    // A tab-separated file under the thesis's own names is still the thesis format.
    if named && (line.contains(';') || (line.contains('\t') && !thesis::is_header(line))) {
        return Format::Csv;
    }
    Format::Thesis
}

/// Velocity from position by the backward difference of eq. 3.1: v_0 = 0 and
/// v_i = (x_i − x_{i−1}) / (t_i − t_{i−1}), with the real time steps (seconds) rather than a
/// fixed T_s = 1 ms, so 2 kHz logs come out right. Time must be strictly increasing (as in
/// any validated [`Recording`]); if `time` and `position` differ in length, only their
/// common prefix is differentiated.
pub fn backward_difference(time: &[f64], position: &Track) -> Track {
    let dof = position.dof;
    let n = position.rows().min(time.len());
    let mut data = Vec::with_capacity(n * dof);
    if n > 0 {
        data.resize(dof, 0.0);
    }
    for i in 1..n {
        let dt = time[i] - time[i - 1];
        let (prev, cur) = (position.row(i - 1), position.row(i));
        data.extend(cur.iter().zip(prev).map(|(x, x_prev)| (x - x_prev) / dt));
    }
    Track { dof, data }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Recording> {
        parse_recording(text.as_bytes(), "rec.txt", &ReadOptions::default())
    }

    fn reason(result: Result<Recording>) -> String {
        result.expect_err("expected an error").to_string()
    }

    /// A tiny deterministic generator (xorshift64*), so the random tests need no crate.
    struct Prng(u64);

    impl Prng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }

        fn below(&mut self, n: usize) -> usize {
            (self.next() % n as u64) as usize
        }

        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    #[test]
    fn names_parse_and_print() {
        for kind in SignalKind::ALL {
            assert_eq!(kind.name().parse::<SignalKind>().unwrap(), kind);
            assert_eq!(kind.to_string(), kind.name());
        }
        assert_eq!(
            "Force".parse::<SignalKind>().unwrap_err().to_string(),
            "invalid signal: unknown signal \"Force\" (expected force, velocity or position)"
        );
        assert_eq!("ms".parse::<TimeUnit>().unwrap(), TimeUnit::Milliseconds);
        assert_eq!("s".parse::<TimeUnit>().unwrap().name(), "s");
        assert_eq!(
            "sec".parse::<TimeUnit>().unwrap_err().to_string(),
            "invalid time_unit: unknown time_unit \"sec\" (expected s or ms)"
        );
        assert_eq!("csv".parse::<Format>().unwrap(), Format::Csv);
        assert!("xml".parse::<Format>().is_err());
        let opts = ReadOptions::default();
        assert_eq!((opts.format, opts.time_unit, opts.derive_velocity), (Format::Auto, None, true));
    }

    #[test]
    fn track_shape() {
        let track = Track::new(3, vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        assert_eq!((track.rows(), track.row(1)), (2, &[4.0, 5.0, 6.0][..]));
        assert_eq!(Track::new(0, vec![]).unwrap_err().to_string(), "invalid dof: must be at least 1");
        assert_eq!(
            Track::new(2, vec![1.0; 3]).unwrap_err().to_string(),
            "shape mismatch: 3 values do not make whole samples of dof 2"
        );
        assert_eq!(Track { dof: 0, data: vec![1.0] }.rows(), 0);
    }

    fn small() -> Recording {
        Recording {
            time: vec![0.0, 0.001, 0.002],
            force: Some(Track { dof: 1, data: vec![0.1, 0.2, 0.3] }),
            position: Some(Track { dof: 2, data: vec![0.0, 1.0, 0.5, 1.0, 1.5, 0.0] }),
            ..Recording::default()
        }
    }

    #[test]
    fn validate_names_what_is_wrong() {
        let rec = small();
        assert!(rec.validate().is_ok());
        assert_eq!((rec.len(), rec.is_empty()), (3, false));
        assert_eq!(rec.signal(SignalKind::Force).unwrap().dof, 1);
        assert!(rec.signal(SignalKind::Velocity).is_none());

        let mut bad = small();
        bad.force.as_mut().unwrap().data.pop();
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "shape mismatch: force has 2 values, expected 3 samples x 1 dof = 3"
        );
        let mut bad = small();
        bad.position.as_mut().unwrap().dof = 0;
        assert_eq!(bad.validate().unwrap_err().to_string(), "shape mismatch: position has dof 0");
        let mut bad = small();
        bad.position.as_mut().unwrap().data[5] = f64::NAN;
        assert_eq!(bad.validate().unwrap_err().to_string(), "non-finite value in position at sample 2");
        let mut bad = small();
        bad.time[0] = f64::INFINITY;
        assert_eq!(bad.validate().unwrap_err().to_string(), "non-finite value in time at sample 0");
        let mut bad = small();
        bad.time[2] = 0.001;
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "invalid time: not strictly increasing at sample 2 (0.001 s after 0.001 s)"
        );
        let mut bad = small();
        bad.velocity_derived = true;
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "invalid velocity_derived: is set but the recording has no velocity"
        );
    }

    #[test]
    fn backward_difference_is_eq_3_1() {
        let position = Track { dof: 2, data: vec![0.0, 1.0, 0.5, 1.0, 1.5, 0.0] };
        let v = backward_difference(&[0.0, 0.5e-3, 1.5e-3], &position);
        assert_eq!(v.dof, 2);
        assert_eq!(v.data, vec![0.0, 0.0, 1000.0, 0.0, 1000.0, -1000.0]);
        assert_eq!(backward_difference(&[], &position).data, Vec::<f64>::new());
        assert_eq!(backward_difference(&[1.0, 2.0], &position).rows(), 2);
    }

    #[test]
    fn velocity_is_derived_only_when_missing_and_asked() {
        let text = "time SF_x MP_x\n0 1 0\n1 1 0.002\n3 1 0.003\n";
        let rec = parse(text).unwrap();
        assert!(rec.velocity_derived);
        let v = rec.velocity.unwrap().data;
        assert!((v[1] - 2.0).abs() < 1e-12 && (v[2] - 0.5).abs() < 1e-12, "{v:?}");
        let opts = ReadOptions { derive_velocity: false, ..ReadOptions::default() };
        let rec = parse_recording(text.as_bytes(), "rec.txt", &opts).unwrap();
        assert!(rec.velocity.is_none() && !rec.velocity_derived);
        let rec = parse("time SF_x MV_x MP_x\n0 1 5 0\n1 1 5 0.002\n").unwrap();
        assert!(!rec.velocity_derived);
        assert_eq!(rec.velocity.unwrap().data, vec![5.0, 5.0]);
        let rec = parse("time SF_x\n0 1\n1 1\n").unwrap();
        assert!(rec.velocity.is_none() && !rec.velocity_derived);
    }

    #[test]
    fn empty_and_header_only() {
        assert_eq!(reason(parse("")), "rec.txt: file is empty");
        assert_eq!(reason(parse("\n  \r\n\t\n")), "rec.txt: file is empty");
        assert_eq!(reason(parse("# a comment\n# another\n")), "rec.txt:2: header only, no data rows");
        assert_eq!(reason(parse("# made by hand\ntime SF_x MV_x MP_x\n\n")), "rec.txt:2: header only, no data rows");
        assert_eq!(reason(parse("time_s,force_0\n")), "rec.txt:1: header only, no data rows");
        for format in [Format::Thesis, Format::Csv] {
            let opts = ReadOptions { format, ..ReadOptions::default() };
            assert_eq!(reason(parse_recording(b"", "e", &opts)), "e: file is empty");
        }
    }

    #[test]
    fn binary_garbage() {
        let err = parse_recording(b"time SF_x MV_x MP_x\n1 2 3 4\n\x00\x01\x02\n", "bin", &ReadOptions::default());
        assert_eq!(reason(err), "bin:3: binary data (NUL byte or invalid UTF-8)");
        let err = parse_recording(b"\x89PNG\r\n\x1a\n", "img.png", &ReadOptions::default());
        assert_eq!(reason(err), "img.png:1: binary data (NUL byte or invalid UTF-8)");
    }

    #[test]
    fn missing_file_keeps_not_found() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("no-such-recording.txt");
        match read_recording(&path, &ReadOptions::default()) {
            Err(Error::Io { path: p, source }) => {
                assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
                assert_eq!(p, path.display().to_string());
            }
            other => panic!("expected Io NotFound, got {other:?}"),
        }
    }

    #[test]
    fn auto_detects_the_format() {
        assert_eq!(detect_format("# c\n\ntime SF_x MV_x MP_x\n"), Format::Thesis);
        assert_eq!(detect_format("1311 0 0 0\n"), Format::Thesis);
        assert_eq!(detect_format("time\tSF_x\tMV_x\tMP_x\n"), Format::Thesis);
        assert_eq!(detect_format("time_s,a\n"), Format::Csv);
        assert_eq!(detect_format("1,2\n"), Format::Csv);
        assert_eq!(detect_format("time;force_0\n"), Format::Csv);
        assert_eq!(detect_format("t\tx\n"), Format::Csv);
        assert_eq!(detect_format("1\t2\t3\t4\n"), Format::Thesis);
        assert_eq!(detect_format(""), Format::Thesis);
    }

    #[test]
    fn a_mapping_is_for_csv_only() {
        let map = ColumnMap { force: vec!["SF_x".into()], ..ColumnMap::default() };
        let opts = ReadOptions { format: Format::Thesis, columns: Some(map), ..Default::default() };
        assert_eq!(
            reason(parse_recording(b"1 2 3 4\n", "m", &opts)),
            "invalid columns: a column mapping applies to CSV input, not the thesis format"
        );
    }

    /// Random bytes, and random mixes of the tokens the readers care about, must give `Ok` or
    /// `Err`, never a panic; and whatever is `Ok` must validate.
    #[test]
    fn random_input_never_panics() {
        const PIECES: [&str; 30] = [
            "0",
            "1311",
            "-0.5",
            "1e400",
            "nan",
            "inf",
            "-inf",
            "1.7976931348623157e308",
            "time",
            "time_s",
            "t",
            "SF_x",
            "MV_y",
            "MP_z",
            "SF_0",
            "force_0",
            "position_x",
            "velocity",
            ",",
            ";",
            "\t",
            " ",
            " ",
            "\n",
            "\r\n",
            "#",
            "\u{feff}",
            "é",
            "\"",
            "SF_18446744073709551615",
        ];
        let mut rng = Prng(0x9e37_79b9_7f4a_7c15);
        let map = ColumnMap { force: vec!["force_0".into()], position: vec!["MP_z".into()], ..ColumnMap::default() };
        let option_sets = [
            ReadOptions::default(),
            ReadOptions { format: Format::Thesis, ..ReadOptions::default() },
            ReadOptions { format: Format::Csv, ..ReadOptions::default() },
            ReadOptions { columns: Some(map), time_unit: Some(TimeUnit::Milliseconds), ..ReadOptions::default() },
        ];
        let mut accepted = 0;
        for case in 0..4000 {
            let mut bytes = Vec::new();
            for _ in 0..rng.below(120) {
                if case % 4 == 0 || rng.below(20) == 0 {
                    bytes.push(rng.next() as u8);
                } else {
                    bytes.extend_from_slice(PIECES[rng.below(PIECES.len())].as_bytes());
                }
            }
            for opts in &option_sets {
                if let Ok(rec) = parse_recording(&bytes, "fuzz", opts) {
                    rec.validate().unwrap();
                    accepted += 1;
                }
            }
        }
        // Also well-formed files, so the test reaches the end of the readers, not only errors.
        for _ in 0..500 {
            let dof = 1 + rng.below(3);
            let mut text = String::from("time");
            for prefix in ["SF", "MV", "MP"] {
                for axis in 0..dof {
                    text.push_str(&format!(" {prefix}_{axis}"));
                }
            }
            for row in 0..1 + rng.below(5) {
                text.push_str(&format!("\n{}", row * (1 + rng.below(3))));
                for _ in 0..3 * dof {
                    text.push_str(&format!(" {}", rng.unit() - 0.5));
                }
            }
            if let Ok(rec) = parse(&text) {
                rec.validate().unwrap();
                accepted += 1;
            }
        }
        assert!(accepted > 100, "only {accepted} inputs were accepted");
    }
}
