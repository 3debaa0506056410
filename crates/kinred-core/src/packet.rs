//! The wire format of a kinesthetic sample (issue 7) and its defensive receiver: a versioned,
//! little-endian packet (version, codec, DoF, sequence number, timestamp, payload) whose parser
//! never panics and never lets a lost, reordered, duplicated, truncated or random datagram into
//! a decoder's state.
//!
//! Layout (all integers little-endian). Version 2 adds the energy field (issue 15: the
//! cumulative input energy of the sender's port, for the time-domain passivity approach); a
//! packet without it is written as version 1, byte for byte what a version-1 end writes and reads.
//!
//! | bytes | field |
//! | --- | --- |
//! | 0–1 | magic `b"KR"` |
//! | 2 | version: 1, or 2 when the energy flag is set |
//! | 3 | codec id ([`CodecId`]) |
//! | 4 | DoF, 1 … [`MAX_DOF`] |
//! | 5 | flags: bit 0 = the payload carries velocity after position (2·DoF values); bit 1 = the stream's last packet; bit 2 (version 2 only) = an energy field follows the payload; other bits 0 |
//! | 6–9 | sequence number (u32, wraps; compared in serial-number arithmetic, RFC 1982) |
//! | 10–17 | timestamp, µs on the sender's stream clock (u64): from 0 in the simulator, since the Unix epoch over UDP |
//! | 18 … | payload: DoF (or 2·DoF) f64 values, all finite |
//! | next 8 | (bit 2 only) energy: the sender's cumulative input energy, J, f64, finite and ≥ 0 |
//! | last 4 | CRC-32 (IEEE) of everything before it |
//!
//! An old (version-1) end refuses a version-2 packet by its version; a new end reads both.
//!
//! The CRC makes a random datagram pass with probability 2⁻³², on top of the magic, the
//! version, the exact length the header implies and the finite payload.

use crate::samples::{check_dof, MAX_DOF};
use crate::state::{StateReader, StateWriter};
use crate::{Error, Result};

/// The kind and version of a [`PacketReceiver`]'s state record ([`crate::state`]).
pub const RECEIVER_STATE: (&str, u16) = ("PacketReceiver", 1);

/// The packet format's version: packets with the energy field are written as this version,
/// packets without it as [`PACKET_VERSION_PLAIN`].
pub const PACKET_VERSION: u8 = 2;
/// The version of a packet without the energy field (the format of issue 7, unchanged).
pub const PACKET_VERSION_PLAIN: u8 = 1;
const MAGIC: [u8; 2] = *b"KR";
/// Bytes before the payload.
pub const HEADER_BYTES: usize = 18;
/// Bytes after it (the CRC).
pub const TRAILER_BYTES: usize = 4;
/// The most values a payload holds (position and velocity of MAX_DOF axes).
pub const MAX_VALUES: usize = 2 * MAX_DOF;
/// The longest packet.
pub const MAX_PACKET_BYTES: usize = HEADER_BYTES + 8 * (MAX_VALUES + 1) + TRAILER_BYTES;
const FLAG_VELOCITY: u8 = 1;
const FLAG_END: u8 = 2;
const FLAG_ENERGY: u8 = 4;

/// Which codec produced a packet (the receiver checks it is the one it decodes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum CodecId {
    Pd = 1,
    PdFolp = 2,
    Lstm = 3,
    Cluster = 4,
    Drt = 5,
    Predictive = 6,
    /// Every sample sent (no reduction).
    Raw = 7,
}

impl CodecId {
    pub const ALL: [CodecId; 7] = [
        CodecId::Pd,
        CodecId::PdFolp,
        CodecId::Lstm,
        CodecId::Cluster,
        CodecId::Drt,
        CodecId::Predictive,
        CodecId::Raw,
    ];

    pub fn from_u8(v: u8) -> Option<CodecId> {
        CodecId::ALL.into_iter().find(|c| *c as u8 == v)
    }

    /// The name a packet header shows for the id.
    pub fn name(self) -> &'static str {
        match self {
            CodecId::Pd => "pd",
            CodecId::PdFolp => "pd-folp",
            CodecId::Lstm => "lstm",
            CodecId::Cluster => "cluster",
            CodecId::Drt => "drt",
            CodecId::Predictive => "predictive",
            CodecId::Raw => "raw",
        }
    }
}

impl std::str::FromStr for CodecId {
    type Err = Error;
    fn from_str(s: &str) -> Result<CodecId> {
        CodecId::ALL.into_iter().find(|c| c.name() == s).ok_or_else(|| {
            let names: Vec<&str> = CodecId::ALL.iter().map(|c| c.name()).collect();
            Error::config("codec", format!("unknown codec id name {s:?} (expected {})", names.join(", ")))
        })
    }
}

/// A packet's header fields (and its energy field).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Header {
    pub codec: CodecId,
    pub dof: u8,
    /// The payload carries velocity after position (2·DoF values).
    pub with_velocity: bool,
    /// The stream's last packet: the receiver then knows every sequence number that was sent.
    pub end: bool,
    pub sequence: u32,
    pub timestamp_us: u64,
    /// The sender's cumulative input energy, J (version 2; None: a version-1 packet).
    pub energy: Option<f64>,
}

impl Header {
    /// Values in the payload.
    pub fn values(&self) -> usize {
        self.dof as usize * if self.with_velocity { 2 } else { 1 }
    }
}

fn bad(at: &str, reason: impl Into<String>) -> Error {
    Error::Packet { field: at.to_string(), reason: reason.into() }
}

/// Appends the packet of `header` and `values` to `out`.
pub fn write_packet(header: &Header, values: &[f64], out: &mut Vec<u8>) -> Result<()> {
    if header.dof == 0 || header.dof as usize > MAX_DOF {
        return Err(bad("dof", format!("{} is outside 1..={MAX_DOF}", header.dof)));
    }
    if values.len() != header.values() {
        return Err(bad("payload", format!("{} values for a header that says {}", values.len(), header.values())));
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(bad("payload", format!("value {i} is not finite")));
    }
    if let Some(e) = header.energy {
        if !(e.is_finite() && e >= 0.0) {
            return Err(bad("energy", format!("must be finite and >= 0 J, got {e}")));
        }
    }
    // The CRC is computed from the body's 8-byte words built in registers: read back from the
    // buffer, each word would span several smaller stores, and every load would wait for them
    // (a failed store-to-load forward costs more than the CRC itself).
    let seq = header.sequence as u64;
    let flags = if header.with_velocity { FLAG_VELOCITY } else { 0 }
        | if header.end { FLAG_END } else { 0 }
        | if header.energy.is_some() { FLAG_ENERGY } else { 0 };
    let version = if header.energy.is_some() { PACKET_VERSION } else { PACKET_VERSION_PLAIN };
    let w0 = MAGIC[0] as u64
        | (MAGIC[1] as u64) << 8
        | (version as u64) << 16
        | (header.codec as u64) << 24
        | (header.dof as u64) << 32
        | (flags as u64) << 40
        | (seq & 0xFFFF) << 48;
    let w1 = seq >> 16 | header.timestamp_us << 16;
    let mut c = !0u32;
    c = crc_word(c, w0);
    c = crc_word(c, w1);
    let mut prev = header.timestamp_us;
    for v in values.iter().chain(header.energy.as_ref()) {
        let bits = v.to_bits();
        c = crc_word(c, prev >> 48 | bits << 16);
        prev = bits;
    }
    let crc = !crc_tail(c, &((prev >> 48) as u16).to_le_bytes());
    out.extend_from_slice(&w0.to_le_bytes());
    out.extend_from_slice(&w1.to_le_bytes());
    out.extend_from_slice(&((header.timestamp_us >> 48) as u16).to_le_bytes());
    for v in values.iter().chain(header.energy.as_ref()) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(())
}

/// Parses one datagram into its header and `values` (which must hold [`MAX_VALUES`]); returns
/// the header (the payload is `values[..header.values()]`). Allocates nothing; every problem is
/// an [`Error::Packet`] naming the field.
pub fn read_packet(bytes: &[u8], values: &mut [f64; MAX_VALUES]) -> Result<Header> {
    if bytes.len() < HEADER_BYTES + TRAILER_BYTES {
        return Err(bad("length", format!("{} bytes, shorter than a header", bytes.len())));
    }
    if bytes[0..2] != MAGIC {
        return Err(bad("magic", "not a kinred packet"));
    }
    let version = bytes[2];
    if version != PACKET_VERSION && version != PACKET_VERSION_PLAIN {
        return Err(bad(
            "version",
            format!("{version} (this reader knows {PACKET_VERSION_PLAIN} and {PACKET_VERSION}: the sender runs another kinred)"),
        ));
    }
    let codec = CodecId::from_u8(bytes[3]).ok_or_else(|| bad("codec", format!("unknown codec id {}", bytes[3])))?;
    let dof = bytes[4];
    if dof == 0 || dof as usize > MAX_DOF {
        return Err(bad("dof", format!("{dof} is outside 1..={MAX_DOF}")));
    }
    let flags = bytes[5];
    let known =
        if version == PACKET_VERSION { FLAG_VELOCITY | FLAG_END | FLAG_ENERGY } else { FLAG_VELOCITY | FLAG_END };
    if flags & !known != 0 {
        return Err(bad("flags", format!("unknown flag bits {flags:#04x} in a version-{version} packet")));
    }
    if version == PACKET_VERSION && flags & FLAG_ENERGY == 0 {
        return Err(bad("flags", "a version-2 packet without its energy field"));
    }
    let with_energy = flags & FLAG_ENERGY != 0;
    let header = Header {
        codec,
        dof,
        with_velocity: flags & FLAG_VELOCITY != 0,
        end: flags & FLAG_END != 0,
        sequence: u32::from_le_bytes([bytes[6], bytes[7], bytes[8], bytes[9]]),
        timestamp_us: u64::from_le_bytes(bytes[10..18].try_into().expect("8 bytes")),
        energy: None,
    };
    let mut header = header;
    let n = header.values();
    let want = HEADER_BYTES + 8 * (n + with_energy as usize) + TRAILER_BYTES;
    if bytes.len() != want {
        return Err(bad("length", format!("{} bytes, the header implies {want}", bytes.len())));
    }
    let body = &bytes[..want - TRAILER_BYTES];
    let crc = u32::from_le_bytes(bytes[want - TRAILER_BYTES..].try_into().expect("4 bytes"));
    if crc32(body) != crc {
        return Err(bad("crc", "checksum mismatch (corrupted)"));
    }
    for (i, (dst, chunk)) in values.iter_mut().zip(body[HEADER_BYTES..HEADER_BYTES + 8 * n].chunks_exact(8)).enumerate()
    {
        let v = f64::from_le_bytes(chunk.try_into().expect("8 bytes"));
        if !v.is_finite() {
            return Err(bad("payload", format!("value {i} is not finite")));
        }
        *dst = v;
    }
    if with_energy {
        let at = HEADER_BYTES + 8 * n;
        let e = f64::from_le_bytes(body[at..at + 8].try_into().expect("8 bytes"));
        if !(e.is_finite() && e >= 0.0) {
            return Err(bad("energy", format!("must be finite and >= 0 J, got {e}")));
        }
        header.energy = Some(e);
    }
    Ok(header)
}

/// Why a well-formed packet is another stream's ([`ReceiverStats::mismatch`]).
const OTHER_VERSION: &str = "another packet version (the peer runs another kinred)";
const OTHER_CODEC: &str = "another codec";
const OTHER_DOF: &str = "another number of values (DoF)";
const OTHER_LAYOUT: &str = "another stream (velocity layout)";
const CARRIES_ENERGY: &str = "its packets carry energy (passivity tdpa), this end runs without passivity";
const CARRIES_NO_ENERGY: &str = "its packets carry no energy (no passivity), this end runs passivity tdpa";
/// Every reason [`ReceiverStats::mismatch`] gives (a receiver's state holds its index).
pub const MISMATCHES: [&str; 6] =
    [OTHER_VERSION, OTHER_CODEC, OTHER_DOF, OTHER_LAYOUT, CARRIES_ENERGY, CARRIES_NO_ENERGY];

/// What a [`PacketReceiver`] did with the datagrams it was given.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReceiverStats {
    /// Packets passed on to the decoder.
    pub accepted: u64,
    /// Well-formed packets older than the newest accepted one, arriving for the first time
    /// (reordered, late), dropped. Beyond the [`SequenceWindow`]'s 64 packets a copy cannot be
    /// told from a first arrival and counts here too.
    pub stale: u64,
    /// Well-formed packets whose sequence number was seen before (within the window), dropped.
    pub duplicate: u64,
    /// Datagrams that failed to parse, or were for another codec or DoF, dropped.
    pub malformed: u64,
    /// Sequence numbers skipped between accepted packets (lost, or arriving too late).
    pub gaps: u64,
    /// Why the last well-formed packet of another stream was refused (another codec, DoF,
    /// velocity layout, energy field or packet version), for an end to say what the peer runs
    /// differently; None when there was none.
    pub mismatch: Option<&'static str>,
}

/// The receiving end of a stream: accepts only well-formed packets of its codec and DoF that are
/// newer than the last one accepted (serial-number arithmetic, so the u32 may wrap), and counts
/// everything it drops. A decoder behind it never sees a stale, duplicated or corrupt sample.
#[derive(Debug, Clone)]
pub struct PacketReceiver {
    codec: CodecId,
    dof: u8,
    with_energy: Option<bool>,
    window: SequenceWindow,
    values: [f64; MAX_VALUES],
    stats: ReceiverStats,
}

impl PacketReceiver {
    pub fn new(codec: CodecId, dof: usize) -> Result<Self> {
        check_dof(dof)?;
        Ok(PacketReceiver {
            codec,
            dof: dof as u8,
            with_energy: None,
            window: SequenceWindow::default(),
            values: [0.0; MAX_VALUES],
            stats: ReceiverStats::default(),
        })
    }

    /// This stream's packets must (true) or must not (false) carry the energy field.
    pub fn with_energy(mut self, energy: bool) -> Self {
        self.with_energy = Some(energy);
        self
    }

    pub fn stats(&self) -> ReceiverStats {
        self.stats
    }

    /// The sequence number of the newest accepted packet.
    pub fn last_sequence(&self) -> Option<u32> {
        self.window.newest
    }

    pub fn codec(&self) -> CodecId {
        self.codec
    }
    pub fn dof(&self) -> usize {
        self.dof as usize
    }

    /// The running state as a record ([`crate::state`], [`RECEIVER_STATE`]): the codec and DoF
    /// (checked on import), whether packets must carry the energy field, the sequence window
    /// and the counts of [`ReceiverStats`] (the reason of the last mismatch by its index in
    /// [`MISMATCHES`]).
    pub fn export_state(&self) -> Vec<u8> {
        let mut w = StateWriter::new(RECEIVER_STATE.0, RECEIVER_STATE.1);
        w.text(self.codec.name());
        w.u64(self.dof as u64);
        w.u64(match self.with_energy {
            None => 0,
            Some(false) => 1,
            Some(true) => 2,
        });
        w.bool(self.window.newest.is_some());
        w.u64(self.window.newest.unwrap_or(0) as u64);
        w.u64(self.window.seen);
        let s = &self.stats;
        for n in [s.accepted, s.stale, s.duplicate, s.malformed, s.gaps] {
            w.u64(n);
        }
        w.u64(s.mismatch.and_then(|m| MISMATCHES.iter().position(|&k| k == m)).map_or(0, |i| i as u64 + 1));
        w.finish()
    }

    /// Continues from a state [`PacketReceiver::export_state`] wrote for a receiver of this
    /// codec and DoF; another record is an [`Error::Config`] on `state`, and this receiver is
    /// unchanged.
    pub fn import_state(&mut self, bytes: &[u8]) -> Result<()> {
        let mut r = StateReader::new(bytes, RECEIVER_STATE.0, &[RECEIVER_STATE.1])?;
        let codec: CodecId = r.text("codec", 16)?.parse().map_err(|e| r.bad("codec", e))?;
        r.expect("codec", codec, self.codec)?;
        let dof = r.u64("dof")?;
        r.expect("dof", dof, self.dof as u64)?;
        let with_energy = match r.u64("with_energy")? {
            0 => None,
            1 => Some(false),
            2 => Some(true),
            n => return Err(r.bad("with_energy", format!("expected 0, 1 or 2, got {n}"))),
        };
        let has_newest = r.bool("newest")?;
        let newest = r.u64("newest")?;
        let newest = match u32::try_from(newest) {
            Ok(n) if has_newest => Some(n),
            Ok(0) => None,
            _ => return Err(r.bad("newest", format!("{newest} is not a sequence number"))),
        };
        let window = SequenceWindow { newest, seen: r.u64("seen")? };
        let mut count = |field: &str| r.u64(field);
        let (accepted, stale, duplicate, malformed, gaps) =
            (count("accepted")?, count("stale")?, count("duplicate")?, count("malformed")?, count("gaps")?);
        let m = r.u64("mismatch")?;
        let mismatch = match m {
            0 => None,
            i => Some(
                *MISMATCHES
                    .get(i as usize - 1)
                    .ok_or_else(|| r.bad("mismatch", format!("{i} is not one of {} reasons", MISMATCHES.len())))?,
            ),
        };
        r.finish()?;
        self.with_energy = with_energy;
        self.window = window;
        self.stats = ReceiverStats { accepted, stale, duplicate, malformed, gaps, mismatch };
        Ok(())
    }

    /// One datagram: the header and payload when it is accepted, None when it is dropped
    /// (counted in [`ReceiverStats`]). Never panics, whatever the bytes.
    pub fn accept(&mut self, bytes: &[u8]) -> Option<(Header, &[f64])> {
        self.accept_checked(bytes, None)
    }

    /// As [`PacketReceiver::accept`], and a packet whose velocity flag is not `with_velocity`
    /// is another stream's: dropped as malformed.
    pub fn accept_with(&mut self, bytes: &[u8], with_velocity: bool) -> Option<(Header, &[f64])> {
        self.accept_checked(bytes, Some(with_velocity))
    }

    fn accept_checked(&mut self, bytes: &[u8], with_velocity: Option<bool>) -> Option<(Header, &[f64])> {
        let stream = Stream { codec: self.codec, dof: self.dof, with_velocity, with_energy: self.with_energy };
        let header = stream.accept(bytes, &mut self.window, &mut self.stats, &mut self.values)?;
        Some((header, &self.values[..header.values()]))
    }
}

/// The receiver's sequence rule: a packet is admitted iff it is newer than the newest admitted
/// one in serial-number arithmetic (RFC 1982: the u32 wraps), so stale and duplicate packets
/// never reach a decoder. A 64-packet window of the sequence numbers seen below the newest (as
/// the anti-replay window of IPsec, RFC 4303) tells a late first arrival (`stale`) from a copy
/// (`duplicate`), so that accepted + stale counts the distinct packets that arrived.
/// [`PacketReceiver`] uses it; a server holding many streams in its own layout uses it directly.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SequenceWindow {
    /// The newest admitted sequence number (None before the first).
    pub newest: Option<u32>,
    /// Bit i: `newest − 1 − i` has arrived.
    seen: u64,
}

impl SequenceWindow {
    /// Whether `sequence` goes to the decoder; `stats` counts what is dropped and the sequence
    /// numbers skipped.
    #[inline]
    pub fn admit(&mut self, sequence: u32, stats: &mut ReceiverStats) -> bool {
        let Some(newest) = self.newest else {
            self.newest = Some(sequence);
            return true;
        };
        let ahead = sequence.wrapping_sub(newest) as i32;
        if ahead > 0 {
            stats.gaps += (ahead - 1) as u64;
            // shift the window: the old newest becomes bit ahead − 1
            self.seen = if ahead >= 64 { 0 } else { (self.seen << ahead) | (1u64 << (ahead - 1)) };
            if ahead == 64 {
                self.seen = 1u64 << 63;
            }
            self.newest = Some(sequence);
            return true;
        }
        if ahead == 0 {
            stats.duplicate += 1;
            return false;
        }
        let back = (-(ahead as i64) - 1) as u64; // 0 for newest − 1
        if back < 64 {
            let bit = 1u64 << back;
            if self.seen & bit != 0 {
                stats.duplicate += 1;
            } else {
                self.seen |= bit;
                stats.stale += 1;
            }
        } else {
            stats.stale += 1;
        }
        false
    }
}

/// What a stream's packets must say: its codec and DoF, and (when given) whether they carry
/// velocity. [`Stream::accept`] is the receiver's whole rule; [`PacketReceiver`] holds the state
/// it needs for one stream, and a server holding many streams in its own layout passes its own.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stream {
    pub codec: CodecId,
    pub dof: u8,
    pub with_velocity: Option<bool>,
    /// Whether its packets carry the energy field (None: either).
    pub with_energy: Option<bool>,
}

impl Stream {
    /// One datagram: its header when it is well formed, of this stream and newer than `window`'s
    /// newest (the payload is then in `values[..header.values()]`); None when it is dropped,
    /// counted in `stats`. Never panics, whatever the bytes.
    #[inline]
    pub fn accept(
        &self,
        bytes: &[u8],
        window: &mut SequenceWindow,
        stats: &mut ReceiverStats,
        values: &mut [f64; MAX_VALUES],
    ) -> Option<Header> {
        let header = match read_packet(bytes, values) {
            Ok(h) => match self.mismatch(&h) {
                None => h,
                Some(why) => {
                    stats.malformed += 1;
                    stats.mismatch = Some(why);
                    return None;
                }
            },
            Err(Error::Packet { field, .. }) if field == "version" => {
                stats.malformed += 1;
                stats.mismatch = Some(OTHER_VERSION);
                return None;
            }
            Err(_) => {
                stats.malformed += 1;
                return None;
            }
        };
        if !window.admit(header.sequence, stats) {
            return None;
        }
        stats.accepted += 1;
        Some(header)
    }

    /// Why a well-formed packet is not this stream's (None: it is).
    #[inline]
    fn mismatch(&self, h: &Header) -> Option<&'static str> {
        if h.codec != self.codec {
            Some(OTHER_CODEC)
        } else if h.dof != self.dof {
            Some(OTHER_DOF)
        } else if self.with_velocity.is_some_and(|w| w != h.with_velocity) {
            Some(OTHER_LAYOUT)
        } else if self.with_energy.is_some_and(|e| e != h.energy.is_some()) {
            Some(if h.energy.is_some() { CARRIES_ENERGY } else { CARRIES_NO_ENERGY })
        } else {
            None
        }
    }

    /// Appends the stream's next packet to `out`: `values` (and the energy field, when given)
    /// with sequence number `*sequence`, which then advances (wrapping).
    #[inline]
    pub fn write_next(
        &self,
        sequence: &mut u32,
        timestamp_us: u64,
        end: bool,
        values: &[f64],
        energy: Option<f64>,
        out: &mut Vec<u8>,
    ) -> Result<()> {
        let header = Header {
            codec: self.codec,
            dof: self.dof,
            with_velocity: self.with_velocity.unwrap_or(false),
            end,
            sequence: *sequence,
            timestamp_us,
            energy,
        };
        write_packet(&header, values, out)?;
        *sequence = sequence.wrapping_add(1);
        Ok(())
    }
}

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320), slicing by 8: eight bytes per step
/// through eight tables, and the tail in one step (a 42-byte body is six steps instead of 42
/// dependent table lookups, which matters when a server checks 100 000 streams' packets; the
/// result is the same, tested against the bit-at-a-time definition).
pub fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    let mut chunks = data.chunks_exact(8);
    for w in &mut chunks {
        c = crc_word(c, u64::from_le_bytes(w.try_into().expect("8 bytes")));
    }
    !crc_tail(c, chunks.remainder())
}

const CRC_TABLES: [[u32; 256]; 8] = {
    let mut t = [[0u32; 256]; 8];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut j = 1;
    while j < 8 {
        let mut i = 0;
        while i < 256 {
            let prev = t[j - 1][i];
            t[j][i] = t[0][(prev & 0xFF) as usize] ^ (prev >> 8);
            i += 1;
        }
        j += 1;
    }
    t
};

/// One slicing-by-8 step: the (pre-inverted) CRC `c` after the 8 bytes of `w` (little-endian).
#[inline(always)]
fn crc_word(c: u32, w: u64) -> u32 {
    let t = &CRC_TABLES;
    let lo = c ^ w as u32;
    let hi = (w >> 32) as u32;
    t[7][(lo & 0xFF) as usize]
        ^ t[6][((lo >> 8) & 0xFF) as usize]
        ^ t[5][((lo >> 16) & 0xFF) as usize]
        ^ t[4][(lo >> 24) as usize]
        ^ t[3][(hi & 0xFF) as usize]
        ^ t[2][((hi >> 8) & 0xFF) as usize]
        ^ t[1][((hi >> 16) & 0xFF) as usize]
        ^ t[0][(hi >> 24) as usize]
}

/// The r < 8 bytes left, in one step (slicing by r): byte j meets table r − 1 − j, the first
/// four XORed with the CRC's bytes; what of the CRC is not consumed shifts down.
#[inline(always)]
fn crc_tail(c: u32, rest: &[u8]) -> u32 {
    let r = rest.len();
    if r == 0 {
        return c;
    }
    let mut next = if r < 4 { c >> (8 * r) } else { 0 };
    for (j, &b) in rest.iter().enumerate() {
        let cb = if j < 4 { (c >> (8 * j)) & 0xFF } else { 0 };
        next ^= CRC_TABLES[r - 1 - j][((b as u32) ^ cb) as usize];
    }
    next
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(seq: u32) -> Header {
        Header {
            codec: CodecId::Pd,
            dof: 3,
            with_velocity: false,
            end: false,
            sequence: seq,
            timestamp_us: 1_000 * seq as u64,
            energy: None,
        }
    }

    #[test]
    fn crc32_check_value() {
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926); // the standard check value
                                                      // Slicing by 8 against the bit-at-a-time definition, at every length and alignment.
        let bitwise = |data: &[u8]| {
            let mut c = !0u32;
            for &b in data {
                c ^= b as u32;
                for _ in 0..8 {
                    c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
                }
            }
            !c
        };
        let data: Vec<u8> = (0..300u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
        for start in 0..8 {
            for len in 0..140 {
                assert_eq!(crc32(&data[start..start + len]), bitwise(&data[start..start + len]), "{start} {len}");
            }
        }
    }

    #[test]
    fn round_trip_and_errors_name_the_field() {
        let mut buf = Vec::new();
        write_packet(&header(7), &[1.0, -2.5, 3.25], &mut buf).unwrap();
        assert_eq!(buf.len(), HEADER_BYTES + 24 + TRAILER_BYTES);
        let mut v = [0.0; MAX_VALUES];
        let h = read_packet(&buf, &mut v).unwrap();
        assert_eq!((h, &v[..3]), (header(7), &[1.0, -2.5, 3.25][..]));
        let field = |b: &[u8]| match read_packet(b, &mut [0.0; MAX_VALUES]) {
            Err(Error::Packet { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field(&buf[..10]), "length");
        assert_eq!(field(&buf[..buf.len() - 1]), "length");
        let mut b = buf.clone();
        b[0] = b'X';
        assert_eq!(field(&b), "magic");
        let mut b = buf.clone();
        b[2] = 3;
        assert_eq!(field(&b), "version");
        let mut b = buf.clone();
        b[2] = 2; // a version-2 packet must carry its energy field
        assert_eq!(field(&b), "flags");
        let mut b = buf.clone();
        b[3] = 99;
        assert_eq!(field(&b), "codec");
        let mut b = buf.clone();
        b[4] = 0;
        assert_eq!(field(&b), "dof");
        let mut b = buf.clone();
        b[5] = 4;
        assert_eq!(field(&b), "flags");
        let mut b = buf.clone();
        b[20] ^= 1;
        assert_eq!(field(&b), "crc");
        assert!(write_packet(&header(1), &[1.0, f64::NAN, 0.0], &mut Vec::new()).is_err());
        assert!(write_packet(&header(1), &[1.0], &mut Vec::new()).is_err());
    }

    #[test]
    fn the_energy_field_is_version_2_and_a_plain_packet_is_version_1_unchanged() {
        // Without energy: version 1, the issue-7 layout (golden bytes of the header).
        let mut plain = Vec::new();
        write_packet(&header(7), &[1.0, -2.5, 3.25], &mut plain).unwrap();
        assert_eq!(&plain[..6], &[b'K', b'R', 1, 1, 3, 0]);
        // With energy: version 2, flag bit 2, 8 more bytes before the CRC.
        let mut rich = Vec::new();
        let h = Header { energy: Some(0.125), ..header(7) };
        write_packet(&h, &[1.0, -2.5, 3.25], &mut rich).unwrap();
        assert_eq!(rich.len(), plain.len() + 8);
        assert_eq!(&rich[..6], &[b'K', b'R', 2, 1, 3, 4]);
        assert_eq!(&rich[..rich.len() - 12], &{
            let mut p = plain[..plain.len() - 4].to_vec();
            p[2] = 2;
            p[5] = 4;
            p
        });
        assert_eq!(f64::from_le_bytes(rich[rich.len() - 12..rich.len() - 4].try_into().unwrap()), 0.125);
        assert_eq!(crc32(&rich[..rich.len() - 4]).to_le_bytes(), rich[rich.len() - 4..]);
        let mut v = [0.0; MAX_VALUES];
        assert_eq!(read_packet(&rich, &mut v).unwrap(), h);
        // What a version-1 reader refuses, a version-2 packet's, we refuse too where it is ours:
        // the energy bit in a version-1 packet, a version-2 packet without it, a bad energy.
        let field = |b: &[u8]| match read_packet(b, &mut [0.0; MAX_VALUES]) {
            Err(Error::Packet { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let recrc = |mut b: Vec<u8>| {
            let n = b.len() - 4;
            let c = crc32(&b[..n]);
            b[n..].copy_from_slice(&c.to_le_bytes());
            b
        };
        let mut b = rich.clone();
        b[2] = 1;
        assert_eq!(field(&recrc(b)), "flags");
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let n = rich.len() - 12;
            let mut b = rich.clone();
            b[n..n + 8].copy_from_slice(&f64::to_le_bytes(bad));
            assert_eq!(field(&recrc(b)), "energy");
            assert!(write_packet(&Header { energy: Some(bad), ..h }, &[0.0; 3], &mut Vec::new()).is_err());
        }
        // A receiver told what to expect names the mismatch.
        let mut r = PacketReceiver::new(CodecId::Pd, 3).unwrap().with_energy(false);
        assert!(r.accept(&rich).is_none());
        assert!(r.stats().mismatch.unwrap().contains("carry energy"));
        let mut r = PacketReceiver::new(CodecId::Pd, 3).unwrap().with_energy(true);
        assert!(r.accept(&plain).is_none());
        assert!(r.stats().mismatch.unwrap().contains("carry no energy"));
        assert_eq!(r.accept(&rich).map(|(h, _)| h.energy), Some(Some(0.125)));
    }

    #[test]
    fn the_window_tells_late_arrivals_from_copies() {
        // Against a model that remembers every sequence number seen: within 64 of the newest
        // the window classifies exactly.
        let mut state: u64 = 99;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut w = SequenceWindow::default();
        let mut stats = ReceiverStats::default();
        let mut seen = std::collections::HashSet::new();
        let mut newest: i64 = 1_000;
        assert!(w.admit(1_000, &mut stats));
        seen.insert(newest);
        let (mut admitted, mut late, mut copies) = (0, 0, 0);
        for _ in 0..200_000 {
            let r = next();
            let seq: i64 = match r % 10 {
                0..=5 => newest + 1 + (r >> 8) as i64 % 3,
                6..=8 => newest - (r >> 8) as i64 % 64,
                _ => newest - (r >> 8) as i64 % 40,
            };
            let first = seen.insert(seq);
            let before = stats;
            let ok = w.admit(seq as u32, &mut stats);
            if seq > newest {
                assert!(ok && first);
                newest = seq;
                admitted += 1;
            } else if first {
                assert!(!ok && stats.stale == before.stale + 1, "{seq} vs {newest}");
                late += 1;
            } else {
                assert!(!ok && stats.duplicate == before.duplicate + 1, "{seq} vs {newest}");
                copies += 1;
            }
        }
        assert!(admitted > 1000 && late > 1000 && copies > 1000);
    }

    #[test]
    fn receiver_drops_stale_duplicates_and_garbage_and_counts_gaps() {
        let mut r = PacketReceiver::new(CodecId::Pd, 3).unwrap();
        let pkt = |s: u32| {
            let mut b = Vec::new();
            write_packet(&header(s), &[s as f64, 0.0, 0.0], &mut b).unwrap();
            b
        };
        let mut got = Vec::new();
        for s in [u32::MAX - 1, u32::MAX, u32::MAX, 0, 3, 2, 4, 2, 1] {
            if let Some((h, v)) = r.accept(&pkt(s)) {
                got.push((h.sequence, v[0]));
            }
        }
        assert!(r.accept(b"garbage").is_none());
        let mut other = Vec::new();
        write_packet(&Header { dof: 2, ..header(9) }, &[0.0, 0.0], &mut other).unwrap();
        assert!(r.accept(&other).is_none());
        assert_eq!(got.iter().map(|g| g.0).collect::<Vec<_>>(), [u32::MAX - 1, u32::MAX, 0, 3, 4]); // wraps
                                                                                                    // 2 arrives late (stale), then again (a copy: duplicate), 1 late (stale)
        assert_eq!(
            r.stats(),
            ReceiverStats {
                accepted: 5,
                stale: 2,
                duplicate: 2,
                malformed: 2,
                gaps: 2,
                mismatch: Some("another number of values (DoF)")
            }
        );
        assert_eq!(r.last_sequence(), Some(4));
    }

    /// At least ten million random or mutated datagrams: the parser never panics, and whatever
    /// it accepts is a well-formed packet with finite values (a property test; the fuzz target
    /// in `fuzz/` runs the same check under cargo-fuzz where a nightly toolchain is available).
    #[test]
    fn ten_million_random_datagrams_never_panic_or_corrupt() {
        let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut valid = Vec::new();
        write_packet(&Header { with_velocity: true, ..header(5) }, &[0.5; 6], &mut valid).unwrap();
        let mut rich = Vec::new(); // with the energy field (version 2)
        write_packet(&Header { with_velocity: true, energy: Some(0.25), ..header(5) }, &[0.5; 6], &mut rich).unwrap();
        let mut r = PacketReceiver::new(CodecId::Pd, 3).unwrap();
        let mut buf = [0u8; MAX_PACKET_BYTES + 8];
        let mut accepted = 0u64;
        for i in 0..10_000_000u64 {
            let x = next();
            let len = (x % (MAX_PACKET_BYTES as u64 + 8)) as usize;
            if i % 2 == 0 {
                // random bytes
                for chunk in buf[..len].chunks_mut(8) {
                    let w = next().to_le_bytes();
                    chunk.copy_from_slice(&w[..chunk.len()]);
                }
            } else {
                // a valid packet (every other one with the energy field) with a few bytes flipped
                // or cut short
                let valid = if i % 4 == 1 { &valid } else { &rich };
                let n = valid.len().min(len.max(1));
                buf[..n].copy_from_slice(&valid[..n]);
                let flips = 1 + (x >> 40) % 3;
                for f in 0..flips {
                    let at = ((x >> (8 * f)) as usize) % n;
                    buf[at] ^= 1 << ((x >> (20 + f)) % 8);
                }
            }
            let full = if i % 4 == 1 { valid.len() } else { rich.len() };
            let n = if i % 2 == 0 { len } else { full.min(len.max(1)) };
            if let Some((h, v)) = r.accept(&buf[..n]) {
                accepted += 1;
                assert!(v.len() == h.values() && v.iter().all(|x| x.is_finite()));
                assert!(h.energy.is_none_or(|e| e.is_finite() && e >= 0.0));
            }
        }
        let s = r.stats();
        assert_eq!(s.accepted, accepted);
        assert_eq!(s.accepted + s.stale + s.duplicate + s.malformed, 10_000_000);
        assert!(s.malformed > 9_000_000, "{s:?}");
    }

    #[test]
    fn an_imported_state_continues_as_the_exporting_receiver() {
        use crate::state::assert_refused;
        let packet = |seq: u32| {
            let mut out = Vec::new();
            write_packet(&header(seq), &[0.5, -1.0, 2.0], &mut out).unwrap();
            out
        };
        let mut other = Vec::new();
        write_packet(&Header { codec: CodecId::Lstm, ..header(9) }, &[0.5, -1.0, 2.0], &mut other).unwrap();
        // lost, reordered, duplicated, foreign and corrupt datagrams around the cut
        let head: Vec<Vec<u8>> = vec![packet(1), packet(3), packet(2), packet(3), other.clone(), packet(7)];
        let tail: Vec<Vec<u8>> = vec![packet(6), packet(6), packet(5), packet(8), vec![1, 2, 3], packet(80), packet(7)];
        let mut a = PacketReceiver::new(CodecId::Pd, 3).unwrap();
        for p in &head {
            a.accept(p);
        }
        let mut b = PacketReceiver::new(CodecId::Pd, 3).unwrap();
        b.import_state(&a.export_state()).unwrap();
        assert_eq!((b.stats(), b.last_sequence()), (a.stats(), a.last_sequence()));
        assert_eq!(a.stats().mismatch, Some(OTHER_CODEC));
        for p in &tail {
            let ha = a.accept(p).map(|(h, v)| (h, v.to_vec()));
            assert_eq!(ha, b.accept(p).map(|(h, v)| (h, v.to_vec())));
        }
        assert_eq!(a.stats(), b.stats());
        let st = a.export_state();
        assert_refused(PacketReceiver::new(CodecId::Lstm, 3).unwrap().import_state(&st), "codec");
        assert_refused(PacketReceiver::new(CodecId::Pd, 2).unwrap().import_state(&st), "dof");
        let mut bad = st.clone();
        let n = bad.len();
        bad[n - 8..].copy_from_slice(&99u64.to_le_bytes());
        assert_refused(b.import_state(&bad), "mismatch: 99 is not one of 6 reasons");
        assert_refused(b.import_state(&st[..n - 6]), "truncated");
    }
}
