//! The thesis's recording format (Fig. 3.3, §3.2): whitespace-separated columns
//! `time SF_x SF_y SF_z MV_x MV_y MV_z MP_x MP_y MP_z` (force, velocity, position), time in
//! milliseconds, generalised to any number of axes per signal.

use std::fmt::Write as _;
use std::io::{BufWriter, Write};
use std::path::Path;

use super::scan::{self, Lines, Parsed, Plan, Rows};
use super::{ReadOptions, Recording, SignalKind, TimeUnit};
use crate::{Error, Result};

pub(super) fn read(text: &str, path: &str, opts: &ReadOptions) -> Result<Parsed> {
    let unit = opts.time_unit.unwrap_or(TimeUnit::Milliseconds);
    let mut lines = Lines::new(text);
    let Some((first_line, first)) = lines.next() else {
        return Err(lines.no_rows_error(path, None));
    };
    let mut tokens: Vec<&str> = first.split_ascii_whitespace().collect();
    let header_line = tokens.first().is_some_and(|t| scan::is_name(t)).then_some(first_line);
    let plan = match header_line {
        Some(line) => plan_from_header(&tokens, unit, path, line)?,
        None => plan_headerless(tokens.len(), unit, path, first_line)?,
    };
    // About 9 bytes a value in the thesis's files; a guess only saves reallocations.
    let mut rows = Rows::new(&plan, text.len() / (9 * plan.names.len()).max(1));
    if header_line.is_none() {
        rows.push(&tokens, path, first_line)?;
    }
    for (line, row) in lines.by_ref() {
        tokens.clear();
        tokens.extend(row.split_ascii_whitespace());
        rows.push(&tokens, path, line)?;
    }
    if rows.time.is_empty() {
        return Err(lines.no_rows_error(path, header_line));
    }
    let (time, tracks) = rows.into_tracks();
    Ok((time, tracks, lines.header))
}

/// True when `line` is a names line of this format: `time`, then only `SF_*`, `MV_*`, `MP_*`.
pub(super) fn is_header(line: &str) -> bool {
    let mut tokens = line.split_ascii_whitespace().peekable();
    let starts_with_time = tokens.next().is_some_and(|t| t.eq_ignore_ascii_case("time"));
    starts_with_time && tokens.peek().is_some() && tokens.all(|t| scan::thesis_name(t).is_some())
}

/// The axis suffix of a column name: `x`, `y`, `z` (any case) or a number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Axis {
    Letter(u8),
    Number(usize),
}

impl Axis {
    fn parse(suffix: &str) -> Option<Axis> {
        match suffix {
            "x" | "X" => Some(Axis::Letter(0)),
            "y" | "Y" => Some(Axis::Letter(1)),
            "z" | "Z" => Some(Axis::Letter(2)),
            _ if suffix.bytes().all(|b| b.is_ascii_digit()) => suffix.parse().ok().map(Axis::Number),
            _ => None,
        }
    }

    /// The axis that must follow this one in a group.
    fn next(self) -> Option<Axis> {
        match self {
            Axis::Letter(i) if i < 2 => Some(Axis::Letter(i + 1)),
            Axis::Letter(_) => None,
            Axis::Number(n) => n.checked_add(1).map(Axis::Number),
        }
    }

    fn suffix(self) -> String {
        match self {
            Axis::Letter(i) => ["x", "y", "z"][usize::from(i.min(2))].to_string(),
            Axis::Number(n) => n.to_string(),
        }
    }
}

/// The suffix this crate writes for axis `i` of a signal with `dof` axes: x, y, z for up to
/// three axes, as the thesis; 0, 1, 2, … beyond.
fn axis_name(dof: usize, i: usize) -> String {
    if dof <= 3 {
        Axis::Letter(i.min(2) as u8).suffix()
    } else {
        i.to_string()
    }
}

/// The header defines which signals exist and how many axes each has; every column after
/// `time` must belong to a group, and a group's columns must be adjacent and in axis order.
fn plan_from_header(tokens: &[&str], time_unit: TimeUnit, path: &str, line: usize) -> Result<Plan> {
    let fail = |reason: String| Err(Error::recording(path, line, reason));
    let first = tokens.first().copied().unwrap_or("");
    if !first.eq_ignore_ascii_case("time") {
        return fail(format!("header must start with \"time\", found {}", scan::show(first)));
    }
    let mut picks: [Vec<usize>; 3] = Default::default();
    let mut group: Option<(SignalKind, Axis)> = None;
    for (c, &name) in tokens.iter().enumerate().skip(1) {
        let Some((kind, suffix)) = scan::thesis_name(name) else {
            return fail(format!("unknown column {} in header (expected SF_*, MV_* or MP_*)", scan::show(name)));
        };
        let prefix = kind.thesis_prefix();
        let axis = match group {
            Some((current, last)) if current == kind => {
                let Some(expected) = last.next() else {
                    return fail(format!(
                        "too many axes in {prefix}_* (x, y, z name three; use {prefix}_0, {prefix}_1, …)"
                    ));
                };
                if Axis::parse(suffix) != Some(expected) {
                    let expected = format!("{prefix}_{}", expected.suffix());
                    return fail(format!("column {} out of order (expected {expected})", scan::show(name)));
                }
                expected
            }
            _ if !picks[kind.index()].is_empty() => {
                let previous = tokens[c - 1];
                return fail(format!("{prefix}_* columns are split by other columns ({name} after {previous})"));
            }
            _ => match Axis::parse(suffix) {
                Some(axis) => axis,
                None => {
                    return fail(format!(
                        "column {} has an unknown axis (use x, y, z or 0, 1, 2, …)",
                        scan::show(name)
                    ));
                }
            },
        };
        group = Some((kind, axis));
        picks[kind.index()].push(c);
    }
    if picks.iter().all(Vec::is_empty) {
        return fail("header names no SF_*, MV_* or MP_* columns".to_string());
    }
    Ok(Plan { names: tokens.iter().map(|t| t.to_string()).collect(), time_col: 0, time_unit, picks })
}

/// Without a names line, the first data row's column count decides D: 1 + 3D columns.
fn plan_headerless(columns: usize, time_unit: TimeUnit, path: &str, line: usize) -> Result<Plan> {
    if columns < 4 || !(columns - 1).is_multiple_of(3) {
        let reason =
            format!("expected 1 + 3D columns (time, then D each of force, velocity, position), found {columns}");
        return Err(Error::recording(path, line, reason));
    }
    let dof = (columns - 1) / 3;
    let mut names = vec!["time".to_string()];
    let picks = std::array::from_fn(|k| {
        let prefix = SignalKind::ALL[k].thesis_prefix();
        names.extend((0..dof).map(|i| format!("{prefix}_{}", axis_name(dof, i))));
        (1 + k * dof..1 + (k + 1) * dof).collect()
    });
    Ok(Plan { names, time_col: 0, time_unit, picks })
}

/// Writes `rec` in the thesis format: `# ` comment lines from `rec.header`, the names line
/// (only the signals present, so a derived velocity is written as `MV_*` like a measured one),
/// then one row per sample with time in ms (shortest exact decimal, `1311` for 1.311 s) and
/// values in `{:.6}` fixed notation as Fig. 3.3 — which keeps 6 decimals and no more.
pub fn write_thesis<W: Write>(rec: &Recording, out: W) -> Result<()> {
    write_named(rec, out, "<writer>")
}

/// [`write_thesis`] to a new or truncated file.
pub fn write_thesis_file(rec: &Recording, path: &Path) -> Result<()> {
    let (file, name) = super::create_file(path)?;
    write_named(rec, file, &name)
}

fn write_named<W: Write>(rec: &Recording, out: W, name: &str) -> Result<()> {
    super::check_writable(rec)?;
    let io = |source| Error::Io { path: name.to_string(), source };
    let mut out = BufWriter::new(out);
    super::write_comments(&mut out, &rec.header).map_err(io)?;
    let mut line = String::from("time");
    for (kind, track) in rec.tracks() {
        for i in 0..track.dof {
            let _ = write!(line, " {}_{}", kind.thesis_prefix(), axis_name(track.dof, i));
        }
    }
    writeln!(out, "{line}").map_err(io)?;
    let tracks: Vec<_> = rec.tracks().map(|(_, track)| track).collect();
    for (i, &t) in rec.time.iter().enumerate() {
        line.clear();
        line.push_str(&seconds_as_ms(t));
        for track in &tracks {
            for v in track.row(i) {
                let _ = write!(line, " {v:.6}");
            }
        }
        line.push('\n');
        out.write_all(line.as_bytes()).map_err(io)?;
    }
    out.flush().map_err(io)
}

/// Seconds as a millisecond decimal, by moving the point of the shortest round-trip form
/// three places: exact in decimal, so `1.311` gives `1311` and `17.9725` gives `17972.5`, with
/// none of the `1311.0000000000002` that multiplying by 1000 can give.
fn seconds_as_ms(t: f64) -> String {
    // `{}` never uses exponent notation for f64.
    let text = t.to_string();
    let (sign, digits) = match text.strip_prefix('-') {
        Some(digits) => ("-", digits),
        None => ("", text.as_str()),
    };
    let (int, frac) = digits.split_once('.').unwrap_or((digits, ""));
    let frac = format!("{frac:0<3}");
    let (moved, rest) = frac.split_at(3);
    let whole = format!("{int}{moved}");
    let whole = whole.trim_start_matches('0');
    let whole = if whole.is_empty() { "0" } else { whole };
    if rest.is_empty() {
        format!("{sign}{whole}")
    } else {
        format!("{sign}{whole}.{rest}")
    }
}

#[cfg(test)]
mod tests {
    use super::super::{parse_recording, Format, Track};
    use super::*;

    /// The first rows of Fig. 3.3 as the thesis prints them (its names line reads `SF x` in the
    /// text extraction; the format's names are `SF_x`).
    const FIG_3_3: &str = "\
time SF_x SF_y SF_z MV_x MV_y MV_z MP_x MP_y MP_z
1311 0.000000 0.000000 0.000000 -13.175000 -1.121000 -7.581000 0.008278 -0.127982 -0.237417
1312 0.030432 0.062474 0.369221 -13.569000 -2.925000 -8.379000 -0.005291 -0.130907 -0.245796
1313 0.155065 0.265443 0.607589 -10.144000 -2.166000 -8.159000 -0.015435 -0.133073 -0.253955
1314 0.142542 0.133319 0.707640 -4.205000 -3.422000 -6.733000 -0.019640 -0.136495 -0.260688
1315 0.189214 0.218373 0.729449 -0.742000 -3.627000 -4.229000 -0.020382 -0.140122 -0.264917
1333 0.126599 -0.254145 0.839974 -1.441000 -3.551000 6.617000 -0.024994 -0.205031 -0.274250
1334 -0.004782 -0.203021 1.387641 -22.881000 -41.701000 166.029000 -0.047875 -0.246732 -0.108221
";

    fn opts() -> ReadOptions {
        ReadOptions::default()
    }

    fn parse(text: &str) -> Result<Recording> {
        parse_recording(text.as_bytes(), "rec.txt", &opts())
    }

    fn reason(text: &str) -> String {
        parse(text).expect_err("expected an error").to_string()
    }

    #[test]
    fn figure_3_3_rows_parse() {
        let rec = parse(FIG_3_3).unwrap();
        assert_eq!(rec.len(), 7);
        assert_eq!(rec.time[0], 1.311);
        assert_eq!(rec.time[6], 1.334);
        let force = rec.force.as_ref().unwrap();
        assert_eq!((force.dof, force.row(1)), (3, &[0.030432, 0.062474, 0.369221][..]));
        assert_eq!(rec.velocity.as_ref().unwrap().row(6), &[-22.881, -41.701, 166.029]);
        assert_eq!(rec.position.as_ref().unwrap().row(0), &[0.008278, -0.127982, -0.237417]);
        assert!(!rec.velocity_derived);
        // Without the names line the column count gives the same recording.
        let body = FIG_3_3.split_once('\n').unwrap().1;
        assert_eq!(parse(body).unwrap(), rec);
    }

    /// The thesis's velocities are eq. 3.1 of its positions (T_s = 1 ms, position units per
    /// second), up to the 6-decimal rounding of the positions.
    #[test]
    fn figure_3_3_velocity_is_eq_3_1_of_its_position() {
        let rec = parse(FIG_3_3).unwrap();
        let derived = super::super::backward_difference(&rec.time, rec.position.as_ref().unwrap());
        let printed = rec.velocity.as_ref().unwrap();
        for i in [1, 2, 3, 4, 6] {
            for (d, p) in derived.row(i).iter().zip(printed.row(i)) {
                assert!((d - p).abs() < 2e-3, "row {i}: {d} vs {p}");
            }
        }
        assert_eq!(derived.row(0), &[0.0, 0.0, 0.0]);
    }

    #[test]
    fn names_lines_are_recognised() {
        assert!(is_header("time SF_x MV_x MP_x"));
        assert!(is_header("TIME\tmp_0"));
        assert!(!is_header("time"));
        assert!(!is_header("time SF_x pos"));
        assert!(!is_header("t SF_x"));
    }

    #[test]
    fn header_picks_the_signals() {
        let rec = parse("# one-axis probe\ntime SF_x MP_x\n1 0.5 0.001\n2 0.6 0.003\n").unwrap();
        assert_eq!(rec.header, ["one-axis probe"]);
        assert_eq!(rec.force.as_ref().unwrap().data, vec![0.5, 0.6]);
        assert!(rec.velocity_derived);
        assert!((rec.velocity.as_ref().unwrap().data[1] - 2.0).abs() < 1e-9);
        let rec = parse("time MP_0 MP_1 MP_2 MP_3 SF_x\n0 1 2 3 4 5\n").unwrap();
        assert_eq!(rec.position.as_ref().unwrap().dof, 4);
        assert_eq!(rec.force.as_ref().unwrap().data, vec![5.0]);
        let seconds = ReadOptions { time_unit: Some(TimeUnit::Seconds), ..opts() };
        let rec = parse_recording(b"0.5 1 2 3\n", "s", &seconds).unwrap();
        assert_eq!(rec.time, vec![0.5]);
    }

    #[test]
    fn windows_line_endings_and_blank_lines() {
        let text = FIG_3_3.replace('\n', "\r\n").replace("\r\n1313", "\r\n\r\n   \r\n1313") + "\r\n\r\n";
        assert_eq!(parse(&text).unwrap(), parse(FIG_3_3).unwrap());
    }

    #[test]
    fn bad_rows() {
        let head = "time SF_x SF_y SF_z MV_x MV_y MV_z MP_x MP_y MP_z\n";
        let good = "13 1 2 3 4 5 6 7 8 9\n";
        let cases = [
            ("12 1 2 3 4 5 6 7 8\n", "rec.txt:3: expected 10 columns, found 9"),
            ("14 1 2 3 4 5 6 7 8 9 10\n", "rec.txt:3: expected 10 columns, found 11"),
            ("14 1 abc 3 4 5 6 7 8 9\n", "rec.txt:3: non-numeric token \"abc\" in column 3 (SF_y)"),
            ("14 1 2 3 4 NaN 6 7 8 9\n", "rec.txt:3: NaN in column 6 (MV_y)"),
            ("14 1 2 3 nan 5 6 7 8 9\n", "rec.txt:3: NaN in column 5 (MV_x)"),
            ("14 1 2 3 4 5 inf 7 8 9\n", "rec.txt:3: infinite value \"inf\" in column 7 (MV_z)"),
            ("14 1 2 3 4 5 6 -inf 8 9\n", "rec.txt:3: infinite value \"-inf\" in column 8 (MP_x)"),
            ("14 1 2 3 4 5 6 7 8 Infinity\n", "rec.txt:3: infinite value \"Infinity\" in column 10 (MP_z)"),
            ("14 1e400 2 3 4 5 6 7 8 9\n", "rec.txt:3: infinite value \"1e400\" in column 2 (SF_x)"),
            ("12 1 2 3 4 5 6 7 8 9\n", "rec.txt:3: time goes backwards (12.000 after 13.000)"),
            ("13 1 2 3 4 5 6 7 8 9\n", "rec.txt:3: time repeats (13.000)"),
            ("13.0000 1 2 3 4 5 6 7 8 9\n", "rec.txt:3: time repeats (13.000)"),
            ("nan 1 2 3 4 5 6 7 8 9\n", "rec.txt:3: NaN in column 1 (time)"),
            ("14 1,5 2 3 4 5 6 7 8 9\n", "rec.txt:3: non-numeric token \"1,5\" in column 2 (SF_x)"),
            ("14 0x10 2 3 4 5 6 7 8 9\n", "rec.txt:3: non-numeric token \"0x10\" in column 2 (SF_x)"),
        ];
        for (row, expected) in cases {
            assert_eq!(reason(&format!("{head}{good}{row}")), expected, "row {row:?}");
        }
        // Line numbers count comments and blank lines.
        assert_eq!(
            reason(&format!("# c\n\n{head}\n{good}# c\n{}", cases[0].0)),
            "rec.txt:7: expected 10 columns, found 9"
        );
        // Headerless rows are named as the thesis names them.
        assert_eq!(reason("1 2 3 4\n2 5 x 7\n"), "rec.txt:2: non-numeric token \"x\" in column 3 (MV_x)");
        assert_eq!(reason("1 2 3 4\n2 5 6\n"), "rec.txt:2: expected 4 columns, found 3");
    }

    #[test]
    fn edge_numbers_are_accepted() {
        let text = "time SF_x MV_x MP_x\n1 1.7976931348623157e308 -1.7e308 +1.5\n2 1e5 .5 5.\n3 4.9e-324 -0 1E-3\n";
        let rec = parse(text).unwrap();
        assert_eq!(rec.force.as_ref().unwrap().data, vec![f64::MAX, 1e5, 4.9e-324]);
        assert_eq!(rec.velocity.as_ref().unwrap().data, vec![-1.7e308, 0.5, 0.0]);
        assert_eq!(rec.position.as_ref().unwrap().data, vec![1.5, 5.0, 0.001]);
    }

    #[test]
    fn bad_first_rows_and_headers() {
        let cases = [
            (
                "1311 1 2 3 4 5 6 7\n",
                "rec.txt:1: expected 1 + 3D columns (time, then D each of force, velocity, position), found 8",
            ),
            ("1311\n", "rec.txt:1: expected 1 + 3D columns (time, then D each of force, velocity, position), found 1"),
            ("t SF_x\n1 2\n", "rec.txt:1: header must start with \"time\", found \"t\""),
            ("time SF_x foo\n", "rec.txt:1: unknown column \"foo\" in header (expected SF_*, MV_* or MP_*)"),
            ("time\n1\n", "rec.txt:1: header names no SF_*, MV_* or MP_* columns"),
            ("time SF_x SF_z\n", "rec.txt:1: column \"SF_z\" out of order (expected SF_y)"),
            ("time SF_x SF_x\n", "rec.txt:1: column \"SF_x\" out of order (expected SF_y)"),
            ("time MP_0 MP_2\n", "rec.txt:1: column \"MP_2\" out of order (expected MP_1)"),
            ("time SF_x MV_x SF_y\n", "rec.txt:1: SF_* columns are split by other columns (SF_y after MV_x)"),
            ("time SF_x SF_y SF_z SF_w\n", "rec.txt:1: too many axes in SF_* (x, y, z name three; use SF_0, SF_1, …)"),
            ("time SF_a\n", "rec.txt:1: column \"SF_a\" has an unknown axis (use x, y, z or 0, 1, 2, …)"),
            (
                "time SF_18446744073709551615 SF_0\n",
                "rec.txt:1: too many axes in SF_* (x, y, z name three; use SF_0, SF_1, …)",
            ),
            ("time SF_x MV_x MP_x\n", "rec.txt:1: header only, no data rows"),
        ];
        for (text, expected) in cases {
            assert_eq!(reason(text), expected, "text {text:?}");
        }
    }

    fn sample(dof: usize, n: usize, with_velocity: bool) -> Recording {
        let value =
            |i: usize, d: usize, s: f64| ((i * 7 + d * 3) as f64 * 0.137 * s).sin() * 10.0f64.powi(d as i32 - 1);
        let track = |s: f64| Track { dof, data: (0..n * dof).map(|j| value(j / dof, j % dof, s)).collect() };
        Recording {
            time: (0..n).map(|i| (1311 + i) as f64 / 1000.0).collect(),
            force: Some(track(1.0)),
            velocity: with_velocity.then(|| track(2.0)),
            position: Some(track(3.0)),
            velocity_derived: false,
            header: vec!["kinred test".into(), String::new(), "  indented # with hash".into()],
        }
    }

    fn assert_close(a: &Track, b: &Track, tol: f64) {
        assert_eq!((a.dof, a.data.len()), (b.dof, b.data.len()));
        for (x, y) in a.data.iter().zip(&b.data) {
            assert!((x - y).abs() <= tol, "{x} vs {y}");
        }
    }

    #[test]
    fn round_trip_3_dof_and_1_dof() {
        for (dof, with_velocity) in [(3, true), (1, true), (1, false), (5, true)] {
            let rec = sample(dof, 50, with_velocity);
            let mut bytes = Vec::new();
            write_thesis(&rec, &mut bytes).unwrap();
            let text = String::from_utf8(bytes.clone()).unwrap();
            if dof == 3 {
                assert!(text.contains("\ntime SF_x SF_y SF_z MV_x MV_y MV_z MP_x MP_y MP_z\n1311 "), "{text}");
                assert!(text.contains("\n1312 "), "{text}");
            }
            let back = parse_recording(&bytes, "rt", &ReadOptions { format: Format::Thesis, ..opts() }).unwrap();
            assert_eq!(back.header, rec.header);
            assert_eq!(back.len(), rec.len());
            for (a, b) in back.time.iter().zip(&rec.time) {
                assert!((a - b).abs() <= 1e-12, "{a} vs {b}");
            }
            assert_close(back.force.as_ref().unwrap(), rec.force.as_ref().unwrap(), 1e-6);
            assert_close(back.position.as_ref().unwrap(), rec.position.as_ref().unwrap(), 1e-6);
            match &rec.velocity {
                Some(v) => assert_close(back.velocity.as_ref().unwrap(), v, 1e-6),
                None => assert!(back.velocity_derived && !text.contains("MV_")),
            }
        }
    }

    #[test]
    fn writer_refuses_what_cannot_be_read_back() {
        let write = |rec: &Recording| write_thesis(rec, Vec::new()).unwrap_err().to_string();
        let mut rec = sample(1, 3, false);
        rec.header.push("two\nlines".into());
        assert_eq!(write(&rec), "invalid header: entry 3 contains a line break or other control character");
        let mut rec = sample(1, 3, false);
        rec.time[2] = rec.time[1];
        assert!(write(&rec).starts_with("invalid time: not strictly increasing at sample 2"));
        let rec = Recording { time: vec![0.0], ..Recording::default() };
        assert_eq!(write(&rec), "invalid recording: has no force, velocity or position to write");
        let rec = Recording { force: Some(Track { dof: 1, data: vec![] }), ..Recording::default() };
        assert_eq!(write(&rec), "invalid recording: has no samples; a file needs at least one data row");
    }

    #[test]
    fn writes_to_a_file_and_reports_os_errors() {
        let dir = std::env::temp_dir().join(format!("kinred-thesis-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("rec.txt");
        let rec = sample(3, 10, true);
        write_thesis_file(&rec, &path).unwrap();
        let back = super::super::read_recording(&path, &opts()).unwrap();
        assert_eq!(back.len(), 10);
        let err = write_thesis_file(&rec, &dir.join("missing-dir").join("rec.txt")).unwrap_err();
        assert!(matches!(&err, Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn milliseconds_are_exact_decimals() {
        assert_eq!(seconds_as_ms(1.311), "1311");
        assert_eq!(seconds_as_ms(17.9725), "17972.5");
        assert_eq!(seconds_as_ms(0.0005), "0.5");
        assert_eq!(seconds_as_ms(0.0), "0");
        assert_eq!(seconds_as_ms(-0.25), "-250");
        assert_eq!(seconds_as_ms(-1.5e-7), "-0.00015");
        assert_eq!(seconds_as_ms(1e21), "1000000000000000000000000");
        assert_eq!(seconds_as_ms(123.456789), "123456.789");
        for t in [1.311, 17.9725, 0.1 + 0.2, 1e-9, 12345.678901234] {
            let back: f64 = seconds_as_ms(t).parse::<f64>().unwrap() / 1000.0;
            assert!((back - t).abs() <= t.abs() * 2.0 * f64::EPSILON, "{t} -> {back}");
        }
    }

    /// 60 000 rows of 3 DoF, the size of a minute at 1 kHz: parsing must stay well under 100 ms
    /// in release. Printed, and only loosely asserted, because debug builds are far slower.
    #[test]
    fn a_minute_of_data_parses_quickly() {
        let rec = sample(3, 60_000, true);
        let mut bytes = Vec::new();
        write_thesis(&rec, &mut bytes).unwrap();
        let start = std::time::Instant::now();
        let back = parse_recording(&bytes, "big", &opts()).unwrap();
        let elapsed = start.elapsed();
        assert_eq!(back.len(), 60_000);
        eprintln!("parsed 60 000 rows ({} bytes) in {elapsed:?}", bytes.len());
        assert!(elapsed.as_secs_f64() < 5.0);
    }
}
