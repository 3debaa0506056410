//! The running state of a streaming object as bytes (issue 16: what a pickled encoder, decoder
//! or receiver carries, docs/pickling.md). Each object's module writes and reads its own fields
//! with [`StateWriter`] and [`StateReader`]; this module only fixes the record around them.
//!
//! | bytes | field |
//! | --- | --- |
//! | 0–3 | magic `b"KRST"` |
//! | 4 | n, the length of the kind's name |
//! | 5 … 4 + n | the kind (ASCII: `DeadbandEncoder`, `LstmEncoder`, …) |
//! | next 2 | the kind's state version (u16) |
//! | … | the fields, in the order the kind's module writes them |
//!
//! A field is a u64 or an f64 / f32 (its bits), little-endian; a bool is one byte, 0 or 1; a
//! text or a list is a u64 count, then the UTF-8 bytes or the values. Every float must be
//! finite. Nothing may follow the last field.
//!
//! Reading never panics and allocates nothing beyond what the object it restores holds: a list
//! must have exactly the count the reader expects (the object's DoF, layers × hidden size, …).
//! Every problem is an [`Error::Config`] on the field `state` that names the kind and the field:
//! a truncated record, another kind, a version this build does not read, a value out of range.

use crate::{Error, Result};

/// The first bytes of every state record.
pub const STATE_MAGIC: [u8; 4] = *b"KRST";

/// Builds one state record (see the module documentation).
#[derive(Debug)]
pub struct StateWriter {
    out: Vec<u8>,
}

impl StateWriter {
    /// A record of `kind` (at most 255 ASCII bytes) at `version`.
    pub fn new(kind: &str, version: u16) -> Self {
        let mut out = Vec::with_capacity(64);
        out.extend_from_slice(&STATE_MAGIC);
        let name = &kind.as_bytes()[..kind.len().min(255)];
        out.push(name.len() as u8);
        out.extend_from_slice(name);
        out.extend_from_slice(&version.to_le_bytes());
        StateWriter { out }
    }
    pub fn u64(&mut self, v: u64) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f64(&mut self, v: f64) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    pub fn bool(&mut self, v: bool) {
        self.out.push(v as u8);
    }
    pub fn text(&mut self, v: &str) {
        self.u64(v.len() as u64);
        self.out.extend_from_slice(v.as_bytes());
    }
    pub fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for x in v {
            self.f64(*x);
        }
    }
    pub fn f32s(&mut self, v: &[f32]) {
        self.u64(v.len() as u64);
        for x in v {
            self.out.extend_from_slice(&x.to_le_bytes());
        }
    }
    /// The record's bytes.
    pub fn finish(self) -> Vec<u8> {
        self.out
    }
}

/// Reads one state record field by field (see the module documentation).
#[derive(Debug)]
pub struct StateReader<'a> {
    kind: &'static str,
    version: u16,
    rest: &'a [u8],
}

impl<'a> StateReader<'a> {
    /// A record of `kind` at one of `versions`; another kind or version is an error.
    pub fn new(bytes: &'a [u8], kind: &'static str, versions: &[u16]) -> Result<Self> {
        let mut r = StateReader { kind, version: 0, rest: bytes };
        if r.take(4, "magic")? != STATE_MAGIC {
            return Err(r.bad("magic", "not a kinred state record"));
        }
        let n = r.take(1, "kind")?[0] as usize;
        let name = r.take(n, "kind")?;
        if name != kind.as_bytes() {
            return Err(r.bad("kind", format!("the state of a {}, not of a {kind}", String::from_utf8_lossy(name))));
        }
        let v = r.take(2, "version")?;
        r.version = u16::from_le_bytes([v[0], v[1]]);
        if !versions.contains(&r.version) {
            let reads = versions.iter().map(u16::to_string).collect::<Vec<_>>().join(" or ");
            return Err(r.bad("version", format!("version {} (this build reads {reads})", r.version)));
        }
        Ok(r)
    }

    /// The record's version.
    pub fn version(&self) -> u16 {
        self.version
    }

    /// The error of `field`: [`Error::Config`] on `state`, naming the kind and the field.
    pub fn bad(&self, field: &str, reason: impl std::fmt::Display) -> Error {
        Error::config("state", format!("{} state: {field}: {reason}", self.kind))
    }

    fn take(&mut self, n: usize, field: &str) -> Result<&'a [u8]> {
        if self.rest.len() < n {
            return Err(self.bad(field, format!("truncated ({} bytes left, {n} needed)", self.rest.len())));
        }
        let (head, rest) = self.rest.split_at(n);
        self.rest = rest;
        Ok(head)
    }

    fn bytes8(&mut self, field: &str) -> Result<[u8; 8]> {
        Ok(self.take(8, field)?.try_into().expect("8 bytes"))
    }

    pub fn u64(&mut self, field: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.bytes8(field)?))
    }

    /// A finite f64.
    pub fn f64(&mut self, field: &str) -> Result<f64> {
        let v = f64::from_le_bytes(self.bytes8(field)?);
        if !v.is_finite() {
            return Err(self.bad(field, format!("non-finite value {v}")));
        }
        Ok(v)
    }

    pub fn bool(&mut self, field: &str) -> Result<bool> {
        match self.take(1, field)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(self.bad(field, format!("expected 0 or 1, got {b}"))),
        }
    }

    /// A list count that must be `n`.
    fn count(&mut self, field: &str, n: usize) -> Result<()> {
        let got = self.u64(field)?;
        if got != n as u64 {
            return Err(self.bad(field, format!("{got} values, expected {n}")));
        }
        Ok(())
    }

    /// A text of at most `max` bytes.
    pub fn text(&mut self, field: &str, max: usize) -> Result<&'a str> {
        let n = self.u64(field)?;
        if n > max as u64 {
            return Err(self.bad(field, format!("{n} bytes, at most {max} expected")));
        }
        let b = self.take(n as usize, field)?;
        std::str::from_utf8(b).map_err(|_| self.bad(field, "not UTF-8"))
    }

    /// Exactly `n` finite f64.
    pub fn f64s(&mut self, field: &str, n: usize) -> Result<Vec<f64>> {
        self.count(field, n)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    /// Exactly `n` finite f32.
    pub fn f32s(&mut self, field: &str, n: usize) -> Result<Vec<f32>> {
        self.count(field, n)?;
        let b = self.take(4 * n, field)?;
        let v: Vec<f32> = b.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        if let Some(x) = v.iter().find(|x| !x.is_finite()) {
            return Err(self.bad(field, format!("non-finite value {x}")));
        }
        Ok(v)
    }

    /// `value` read by `read` must equal `want` (a configuration the state belongs to).
    pub fn expect<T: PartialEq + std::fmt::Debug>(&self, field: &str, value: T, want: T) -> Result<()> {
        if value != want {
            return Err(self.bad(field, format!("the state of {value:?}, this object has {want:?}")));
        }
        Ok(())
    }

    /// The end of the record: nothing may follow.
    pub fn finish(self) -> Result<()> {
        if !self.rest.is_empty() {
            return Err(self.bad("(end)", format!("{} bytes after the last field", self.rest.len())));
        }
        Ok(())
    }
}

/// Asserts that `r` is the state error whose message has `has` (the tests of every kind).
#[cfg(test)]
#[track_caller]
pub(crate) fn assert_refused<T: std::fmt::Debug>(r: Result<T>, has: &str) {
    match r {
        Err(Error::Config { field: "state", reason }) => assert!(reason.contains(has), "{reason:?} lacks {has:?}"),
        other => panic!("expected a state error with {has:?}, got {other:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record() -> Vec<u8> {
        let mut w = StateWriter::new("Thing", 1);
        w.u64(7);
        w.f64(-0.5);
        w.bool(true);
        w.text("zoh");
        w.f64s(&[1.0, 2.0]);
        w.f32s(&[0.25]);
        w.finish()
    }

    /// The fields of [`record`].
    type Fields = (u64, f64, bool, String, Vec<f64>, Vec<f32>);

    fn read(bytes: &[u8]) -> Result<Fields> {
        let mut r = StateReader::new(bytes, "Thing", &[1])?;
        let v = (r.u64("n")?, r.f64("x")?, r.bool("b")?, r.text("t", 8)?.to_string(), r.f64s("v", 2)?, r.f32s("w", 1)?);
        r.finish()?;
        Ok(v)
    }

    #[test]
    fn round_trips_and_refuses_what_is_not_its_record() {
        let b = record();
        assert_eq!(read(&b).unwrap(), (7, -0.5, true, "zoh".into(), vec![1.0, 2.0], vec![0.25]));
        for cut in 0..b.len() {
            assert_refused(read(&b[..cut]), "truncated");
        }
        let mut longer = b.clone();
        longer.push(0);
        assert_refused(read(&longer), "1 bytes after the last field");
        assert_refused(StateReader::new(&b, "Other", &[1]), "the state of a Thing, not of a Other");
        assert_refused(StateReader::new(&b, "Thing", &[2, 3]), "version 1 (this build reads 2 or 3)");
        assert_refused(StateReader::new(b"JUNK", "Thing", &[1]), "magic");
        let mut nan = b.clone();
        nan[20..28].copy_from_slice(&f64::NAN.to_le_bytes());
        assert_refused(read(&nan), "x: non-finite");
        let mut flag = b.clone();
        flag[28] = 2;
        assert_refused(read(&flag), "b: expected 0 or 1, got 2");
        let mut count = b.clone();
        count[40..48].copy_from_slice(&3u64.to_le_bytes());
        assert_refused(read(&count), "v: 3 values, expected 2");
        let mut huge = b.clone();
        huge[29..37].copy_from_slice(&u64::MAX.to_le_bytes());
        assert_refused(read(&huge), "t: 18446744073709551615 bytes");
    }
}
