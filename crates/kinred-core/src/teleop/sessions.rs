//! Many independent streams in one process (issue 7, "many streams"): S sessions, each a coded
//! force stream end to end — encoder, packet written, packet parsed by its [`PacketReceiver`],
//! decoder — advanced one 1 kHz tick at a time, every session once per tick, as a server
//! relaying S teleoperation sessions must. The sessions are split across a pool of threads,
//! each thread owning a contiguous block of them.
//!
//! PD with ZOH and the reference magnitude (the thesis's codec) runs on a compact layout: what
//! a tick touches is one 64-byte line per session (the encoder's [`ZohState3`] and the
//! decoder's output) and a 4-byte read cursor; the sequence numbers and the receiver's window
//! sit apart and are touched only when a packet goes. 100 000 sessions are then 6.8 MB per
//! tick; the general encoder's 288 bytes plus the decoder's and receiver's 300 would be 60 MB,
//! and a tick would wait on memory. The packet is still written and accepted by the stream's
//! own rule ([`Stream::write_next`], [`Stream::accept`]), each session keeping its
//! [`SequenceWindow`]. Other configurations (FOLP, current magnitude) and the LSTM run the
//! general objects.
//!
//! Run as fast as possible over T ticks, the wall time W gives the throughput S·T/W session
//! ticks per second; divided by the threads and by 1000, the number of 1 kHz sessions one core
//! sustains in real time (each tick's work must fit in its millisecond: a server would run the
//! same loop paced by a clock).

use std::sync::Arc;
use std::time::Instant;

use crate::deadband::{DeadbandConfig, DeadbandDecoder, DeadbandEncoder, Magnitude, ZohKernel3, ZohState3};
use crate::lstm_codec::LstmEncoder;
use crate::nn::{LstmBatch, LstmMode, LstmModel};
use crate::packet::{CodecId, PacketReceiver, ReceiverStats, SequenceWindow, Stream, MAX_PACKET_BYTES, MAX_VALUES};
use crate::predict::PredictorKind;
use crate::samples::check_samples;
use crate::{Error, Result};

use super::stream::DOF;

/// The codec every session runs.
#[derive(Debug, Clone)]
pub enum SessionCodec {
    /// PD (eq. 2.2) with its predictor on both sides.
    Pd(DeadbandConfig),
    /// The streaming LSTM (one step per tick, (h, c) carried) with a ZOH receiver.
    Lstm(Arc<LstmModel>),
}

/// What a many-sessions run measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionsReport {
    pub sessions: usize,
    pub ticks: usize,
    pub threads: usize,
    /// Wall time of the ticks, s.
    pub seconds: f64,
    /// Session ticks per second, all threads.
    pub session_ticks_per_second: f64,
    /// 1 kHz sessions one core keeps in real time: session ticks per second / threads / 1000.
    pub sessions_per_core: f64,
    /// Packets sent over all sessions, and those accepted by the receivers (all of them: no
    /// channel in between).
    pub packets: u64,
    pub accepted: u64,
    /// The compact PD layout ran (see the module's documentation).
    pub compact: bool,
    /// The sum of every decoded value, a check that the work was done (the same for any number
    /// of threads up to the order of the additions).
    pub checksum: f64,
}

/// What one PD + ZOH session touches every tick, one cache line: the encoder's state and the
/// decoder's output.
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct PdHot {
    encoder: ZohState3,
    out: [f64; 3],
}

/// What it touches only when a packet goes: the sender's sequence number and the receiver's
/// window.
#[derive(Clone, Copy, Default)]
struct PdCold {
    sequence: u32,
    window: SequenceWindow,
}

/// What one thread's block of compact sessions did.
#[derive(Default)]
struct BlockTotals {
    packets: u64,
    accepted: u64,
    /// Σ over ticks of Σ over the block's sessions of the decoded values.
    sum: f64,
}

fn run_compact_block(
    kernel: &ZohKernel3,
    hot: &mut [PdHot],
    cold: &mut [PdCold],
    cursors: &mut [u32],
    signal: &[f64],
    ticks: usize,
) -> BlockTotals {
    let n = (signal.len() / DOF) as u32;
    let mut buf = Vec::with_capacity(MAX_PACKET_BYTES);
    let mut values = [0.0; MAX_VALUES];
    let mut stats = ReceiverStats::default();
    let mut totals = BlockTotals::default();
    let stream = Stream { codec: CodecId::Pd, dof: DOF as u8, with_velocity: Some(false), with_energy: Some(false) };
    for _ in 0..ticks {
        let mut sum = 0.0;
        for ((h, c), cursor) in hot.iter_mut().zip(cold.iter_mut()).zip(cursors.iter_mut()) {
            let i = *cursor as usize * DOF;
            *cursor = if *cursor + 1 == n { 0 } else { *cursor + 1 };
            let x = [signal[i], signal[i + 1], signal[i + 2]];
            if kernel.step(&mut h.encoder, &x) {
                buf.clear();
                stream
                    .write_next(&mut c.sequence, 0, false, &x, None, &mut buf)
                    .expect("finite 3-DoF samples make packets");
                totals.packets += 1;
                if stream.accept(&buf, &mut c.window, &mut stats, &mut values).is_some() {
                    h.out = [values[0], values[1], values[2]];
                    totals.accepted += 1;
                }
            }
            sum += h.out[0] + h.out[1] + h.out[2];
        }
        totals.sum += sum;
    }
    totals
}

enum Encoder {
    Pd(Box<DeadbandEncoder>),
    Lstm(Box<LstmEncoder>),
}

struct Session {
    encoder: Encoder,
    link: Link,
}

/// A session past its encoder: the packet written and parsed, the decoder.
struct Link {
    stream: Stream,
    sequence: u32,
    receiver: PacketReceiver,
    decoder: DeadbandDecoder,
    /// Where in the shared signal this session reads (sessions are staggered).
    offset: usize,
    accepted: u64,
    sum: f64,
}

impl Session {
    #[inline]
    fn tick(&mut self, sample: &[f64], buf: &mut Vec<u8>) {
        let send = match &mut self.encoder {
            Encoder::Pd(e) => e.push_unchecked(sample),
            Encoder::Lstm(e) => e.push_unchecked(sample),
        };
        self.link.deliver(sample, send, buf);
    }
}

impl Link {
    /// The encoder decided `send` on `sample`: the packet if one goes, then the decoder's tick.
    #[inline]
    fn deliver(&mut self, sample: &[f64], send: bool, buf: &mut Vec<u8>) {
        let mut received = None;
        if send {
            buf.clear();
            self.stream
                .write_next(&mut self.sequence, 0, false, sample, None, buf)
                .expect("finite 3-DoF samples make packets");
            received = self.receiver.accept(buf).map(|(_, v)| [v[0], v[1], v[2]]);
            self.accepted += received.is_some() as u64;
        }
        let out = self.decoder.decode_unchecked(received.as_ref().map(|r| &r[..]));
        self.sum += out[0] + out[1] + out[2];
    }
}

/// Streaming LSTM sessions stepped together: measured best of 8–128 on the 2 × 64 bench (see
/// the module documentation).
const LSTM_GROUP: usize = 32;

/// One thread's block of streaming LSTM sessions, in groups of [`LSTM_GROUP`] whose states
/// are one [`LstmBatch`] each (the last group takes the rest). Per tick and session: the
/// sample normalised, then per group one [`LstmNet::step_batch`](crate::nn::LstmNet::step_batch),
/// then per session the decision (eq. 3.6, the first tick always sent) and its [`Link`].
/// `observe(session, send, output)` sees every decision (the tests compare them with each
/// session's own [`LstmEncoder`]).
fn run_lstm_block(
    model: &LstmModel,
    links: &mut [Link],
    signal: &[f64],
    ticks: usize,
    mut observe: impl FnMut(usize, bool, f64),
) {
    let n = signal.len() / DOF;
    let net = model.net();
    let mut groups: Vec<(LstmBatch, Vec<f64>, Vec<f64>)> = links
        .chunks(LSTM_GROUP)
        .map(|g| (net.new_batch(g.len()), vec![0.0; g.len() * DOF], vec![0.0; g.len()]))
        .collect();
    let mut buf = Vec::with_capacity(MAX_PACKET_BYTES);
    for t in 0..ticks {
        for (g, (links, (batch, xs, outs))) in links.chunks_mut(LSTM_GROUP).zip(groups.iter_mut()).enumerate() {
            for (link, x) in links.iter().zip(xs.chunks_exact_mut(DOF)) {
                let i = (link.offset + t) % n;
                model.normalise_into(&signal[DOF * i..DOF * i + DOF], x);
            }
            net.step_batch(batch, xs, outs);
            for (s, (link, out)) in links.iter_mut().zip(outs.iter()).enumerate() {
                let i = (link.offset + t) % n;
                let send = t == 0 || *out > 0.0;
                observe(g * LSTM_GROUP + s, send, *out);
                link.deliver(&signal[DOF * i..DOF * i + DOF], send, &mut buf);
            }
        }
    }
}

/// Runs `sessions` sessions of `codec` over `ticks` ticks on `threads` threads (≥ 1). Every
/// session reads `signal` (row-major N × 3, finite, N ≥ 1; wrapping around), session i from
/// sample `i · stride` on: a small stride (3, the default of the benchmarks) lays a tick's
/// inputs out in address order, as a server's per-session receive buffers would be; a large
/// one (7919) scatters them, each input a cache miss.
pub fn run_sessions(
    codec: &SessionCodec,
    signal: &[f64],
    sessions: usize,
    ticks: usize,
    threads: usize,
    stride: usize,
) -> Result<SessionsReport> {
    let n = check_samples(signal, DOF, "signal")?;
    if n == 0 {
        return Err(Error::Shape("an empty signal".into()));
    }
    if sessions == 0 || ticks == 0 || threads == 0 {
        return Err(Error::config("sessions", "sessions, ticks and threads must be >= 1"));
    }
    let (id, predictor) = match codec {
        SessionCodec::Pd(cfg) => {
            if cfg.dof != DOF {
                return Err(Error::config("dof", format!("sessions carry {DOF}-DoF force, got {}", cfg.dof)));
            }
            cfg.validate()?;
            (if cfg.predictor == PredictorKind::Folp { CodecId::PdFolp } else { CodecId::Pd }, cfg.predictor)
        }
        SessionCodec::Lstm(model) => {
            if model.input_size() != DOF {
                return Err(Error::config("model", "the sessions' LSTM must be a model of 3 inputs"));
            }
            (CodecId::Lstm, PredictorKind::Zoh)
        }
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::config("threads", e.to_string()))?;
    let per = sessions.div_ceil(threads);
    let offset = |i: usize| (i % n) * (stride % n) % n;
    if let SessionCodec::Pd(cfg) = codec {
        if cfg.predictor == PredictorKind::Zoh && cfg.magnitude == Magnitude::Reference {
            let kernel = ZohKernel3::new(*cfg)?;
            let mut hot = vec![PdHot { encoder: kernel.fresh(), out: [0.0; 3] }; sessions];
            let mut cold = vec![PdCold::default(); sessions];
            let mut cursors: Vec<u32> = (0..sessions).map(|i| offset(i) as u32).collect();
            let mut totals: Vec<BlockTotals> = (0..sessions.div_ceil(per)).map(|_| BlockTotals::default()).collect();
            let start = Instant::now();
            pool.scope(|scope| {
                let blocks = hot.chunks_mut(per).zip(cold.chunks_mut(per)).zip(cursors.chunks_mut(per));
                for (((h, c), cur), slot) in blocks.zip(totals.iter_mut()) {
                    let kernel = &kernel;
                    scope.spawn(move |_| *slot = run_compact_block(kernel, h, c, cur, signal, ticks));
                }
            });
            let seconds = start.elapsed().as_secs_f64();
            return Ok(report(
                sessions,
                ticks,
                threads,
                seconds,
                totals.iter().map(|t| t.packets).sum(),
                totals.iter().map(|t| t.accepted).sum(),
                totals.iter().map(|t| t.sum).sum(),
                true,
            ));
        }
    }
    let link = |i: usize| -> Result<Link> {
        Ok(Link {
            stream: Stream { codec: id, dof: DOF as u8, with_velocity: Some(false), with_energy: Some(false) },
            sequence: 0,
            receiver: PacketReceiver::new(id, DOF)?,
            decoder: DeadbandDecoder::new(predictor, DOF)?,
            offset: offset(i),
            accepted: 0,
            sum: 0.0,
        })
    };
    if let SessionCodec::Lstm(model) = codec {
        if model.mode() == LstmMode::Streaming {
            let mut links: Vec<Link> = (0..sessions).map(link).collect::<Result<_>>()?;
            let start = Instant::now();
            pool.scope(|scope| {
                for block in links.chunks_mut(per) {
                    scope.spawn(move |_| run_lstm_block(model, block, signal, ticks, |_, _, _| {}));
                }
            });
            let seconds = start.elapsed().as_secs_f64();
            return Ok(links_report(&links, ticks, threads, seconds));
        }
    }
    let make = |i: usize| -> Result<Session> {
        let encoder = match codec {
            SessionCodec::Pd(cfg) => Encoder::Pd(Box::new(DeadbandEncoder::new(*cfg)?)),
            SessionCodec::Lstm(model) => Encoder::Lstm(Box::new(LstmEncoder::new(model.clone()))),
        };
        Ok(Session { encoder, link: link(i)? })
    };
    let mut all: Vec<Session> = (0..sessions).map(make).collect::<Result<_>>()?;
    let start = Instant::now();
    pool.scope(|scope| {
        for block in all.chunks_mut(per) {
            scope.spawn(move |_| {
                let mut buf = Vec::with_capacity(MAX_PACKET_BYTES);
                for t in 0..ticks {
                    for s in block.iter_mut() {
                        let i = (s.link.offset + t) % n;
                        s.tick(&signal[3 * i..3 * i + 3], &mut buf);
                    }
                }
            });
        }
    });
    let seconds = start.elapsed().as_secs_f64();
    let links: Vec<Link> = all.into_iter().map(|s| s.link).collect();
    Ok(links_report(&links, ticks, threads, seconds))
}

/// The report of a run of the general objects.
fn links_report(links: &[Link], ticks: usize, threads: usize, seconds: f64) -> SessionsReport {
    report(
        links.len(),
        ticks,
        threads,
        seconds,
        links.iter().map(|s| s.sequence as u64).sum(),
        links.iter().map(|s| s.accepted).sum(),
        links.iter().map(|s| s.sum).sum(),
        false,
    )
}

#[allow(clippy::too_many_arguments)]
fn report(
    sessions: usize,
    ticks: usize,
    threads: usize,
    seconds: f64,
    packets: u64,
    accepted: u64,
    checksum: f64,
    compact: bool,
) -> SessionsReport {
    let rate = (sessions * ticks) as f64 / seconds;
    SessionsReport {
        sessions,
        ticks,
        threads,
        seconds,
        session_ticks_per_second: rate,
        sessions_per_core: rate / threads as f64 / 1000.0,
        packets,
        accepted,
        compact,
        checksum,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::run_deadband;
    use crate::isa::Isa;
    use crate::sim::{simulate, Material, Motion, SimConfig};

    #[test]
    fn every_session_decodes_what_one_stream_does_for_any_thread_count() {
        let f = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 2.0, 0)).unwrap().force;
        let n = f.len() / 3;
        let cfg = DeadbandConfig::new(0.1, 3);
        let codec = SessionCodec::Pd(cfg);
        let one = run_sessions(&codec, &f, 1, n, 1, 3).unwrap();
        let reference = run_deadband(&cfg, &f).unwrap();
        let expected = reference.reconstruction.chunks_exact(3).fold(0.0, |acc, r| acc + (r[0] + r[1] + r[2]));
        assert_eq!(one.checksum, expected);
        assert_eq!(one.packets, reference.transmitted() as u64);
        assert_eq!(one.accepted, one.packets);
        let a = run_sessions(&codec, &f, 37, 500, 1, 3).unwrap();
        let b = run_sessions(&codec, &f, 37, 500, 3, 3).unwrap();
        assert_eq!(a.packets, b.packets);
        assert!((a.checksum - b.checksum).abs() <= 1e-12 * a.checksum.abs(), "{a:?} {b:?}");
        assert!(matches!(run_sessions(&codec, &f, 0, 1, 1, 3), Err(Error::Config { .. })));
        let five = SessionCodec::Pd(DeadbandConfig::new(0.1, 5));
        assert!(matches!(run_sessions(&five, &f, 1, 1, 1, 3), Err(Error::Config { field: "dof", .. })));
    }

    /// Each session alone: its own [`LstmEncoder`] on its staggered signal, a ZOH hold of the
    /// samples it sent; per tick (flag, output), and the sum of the held values.
    fn lstm_alone(model: &Arc<LstmModel>, f: &[f64], offset: usize, ticks: usize) -> (Vec<(bool, f64)>, f64) {
        let n = f.len() / 3;
        let mut enc = LstmEncoder::new(model.clone());
        let (mut held, mut sum, mut out) = ([0.0; 3], 0.0, Vec::new());
        for t in 0..ticks {
            let i = (offset + t) % n;
            let x = &f[3 * i..3 * i + 3];
            let send = enc.push(x).unwrap();
            if send {
                held = [x[0], x[1], x[2]];
            }
            sum += held[0] + held[1] + held[2];
            out.push((send, enc.last_output()));
        }
        (out, sum)
    }

    /// The shipped force model (2 × 32, a mix of decisions on this signal) over 200 ticks, and
    /// the benchmarks' 2 × 64 (random weights: it sends every sample) over 60.
    fn lstm_models() -> Vec<(LstmModel, usize, bool)> {
        let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/../../benches/fixtures/lstm_2x64_streaming.json");
        let load = |p: std::path::PathBuf| LstmModel::load(p).unwrap();
        vec![(load(crate::shipped_model("lstm_force_streaming.json")), 200, true), (load(fixture.into()), 60, false)]
    }

    #[test]
    fn batched_lstm_sessions_decide_as_each_session_alone_on_every_isa() {
        let f = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 2.0, 0)).unwrap().force;
        let n = f.len() / 3;
        // 37 sessions: a group of LSTM_GROUP and a tail of 5; 2 and 3 threads split them unevenly
        let (sessions, stride) = (LSTM_GROUP + 5, 41);
        for (base, ticks, mixed) in lstm_models() {
            for isa in Isa::ALL.into_iter().filter(|i| i.is_available()) {
                let model = Arc::new(base.clone().with_isa(isa).unwrap());
                let offset = |i: usize| (i % n) * (stride % n) % n;
                let alone: Vec<_> = (0..sessions).map(|i| lstm_alone(&model, &f, offset(i), ticks)).collect();
                let sent = alone.iter().flat_map(|(d, _)| d).filter(|(s, _)| *s).count();
                assert!(!mixed || (sent > sessions && sent < sessions * ticks / 2), "{isa:?}: {sent} sent");

                let mut links: Vec<Link> = (0..sessions)
                    .map(|i| Link {
                        stream: Stream {
                            codec: CodecId::Lstm,
                            dof: 3,
                            with_velocity: Some(false),
                            with_energy: Some(false),
                        },
                        sequence: 0,
                        receiver: PacketReceiver::new(CodecId::Lstm, 3).unwrap(),
                        decoder: DeadbandDecoder::new(PredictorKind::Zoh, 3).unwrap(),
                        offset: offset(i),
                        accepted: 0,
                        sum: 0.0,
                    })
                    .collect();
                let mut seen = vec![Vec::new(); sessions];
                run_lstm_block(&model, &mut links, &f, ticks, |s, send, out| seen[s].push((send, out)));
                for (i, ((want, sum), link)) in alone.iter().zip(&links).enumerate() {
                    let got = &seen[i];
                    assert_eq!(got.len(), ticks);
                    for (t, (g, w)) in got.iter().zip(want).enumerate() {
                        assert_eq!((g.0, g.1.to_bits()), (w.0, w.1.to_bits()), "{isa:?} session {i} tick {t}");
                    }
                    assert_eq!(link.sum, *sum, "{isa:?} session {i}: reconstruction");
                }

                let packets = sent as u64;
                let checksum: f64 = alone.iter().map(|(_, s)| s).sum();
                for threads in [1, 3] {
                    let r =
                        run_sessions(&SessionCodec::Lstm(model.clone()), &f, sessions, ticks, threads, stride).unwrap();
                    assert_eq!((r.packets, r.accepted), (packets, packets), "{isa:?} {threads} threads");
                    assert_eq!(r.checksum, checksum, "{isa:?} {threads} threads");
                    assert!(!r.compact);
                }
            }
        }
    }

    #[test]
    fn window_lstm_sessions_decide_as_each_session_alone() {
        let f = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 1.0, 0)).unwrap().force;
        let model = Arc::new(LstmModel::load(crate::shipped_model("lstm_force_window.json")).unwrap());
        assert_eq!(model.mode(), LstmMode::Window);
        let (sessions, ticks, stride) = (3, 120, 3);
        let n = f.len() / 3;
        let alone: Vec<_> = (0..sessions).map(|i| lstm_alone(&model, &f, i * stride % n, ticks)).collect();
        let packets = alone.iter().flat_map(|(d, _)| d).filter(|(s, _)| *s).count() as u64;
        let checksum: f64 = alone.iter().map(|(_, s)| s).sum();
        let r = run_sessions(&SessionCodec::Lstm(model), &f, sessions, ticks, 2, stride).unwrap();
        assert_eq!((r.packets, r.accepted), (packets, packets));
        assert_eq!(r.checksum, checksum);
    }
}
