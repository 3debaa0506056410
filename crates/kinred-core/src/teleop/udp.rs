//! The loop as two processes over UDP (issue 7): [`serve_top`] is the teleoperator with its
//! environment, [`run_op`] the operator; each ticks at 1 kHz in real time and exchanges the
//! packets of [`crate::packet`] with the other. The channel emulator ([`crate::channel`]) can
//! sit inside each end, on its outgoing datagrams, so loss, delay, jitter, reordering and
//! duplication act on a real socket (netem is not available here).
//!
//! - **Clock.** Packets are stamped in µs since the Unix epoch (the wall clock at the end's
//!   start plus its monotonic clock since), so on one host, or hosts with synchronised clocks,
//!   the receiver measures one-way latency: arrival − timestamp.
//! - **Start.** The TOP waits for the OP's first well-formed packet and answers to the address
//!   it came from; datagrams from anywhere else are counted (`foreign`) and dropped, and
//!   malformed ones before it are counted by the receiver.
//! - **End.** After its last tick the OP waits until its emulator has delivered everything in
//!   flight, then sends a packet with the end flag (outside the emulator, so it is not lost to
//!   it); the TOP, once it has it, does the same and stops; the OP waits for the TOP's end
//!   packet (at most `linger`). Each end then knows every sequence number the other sent, and
//!   `sent = received + lost` can be checked per direction, lost being the emulator's losses
//!   plus any the kernel made.
//! - **Pacing.** Each tick sleeps until its deadline (`std::thread::sleep`). By default there is
//!   no busy wait, since the machine is usually shared; [`EndConfig::spin_us`] sleeps until
//!   that long before the deadline and spins the rest, and [`EndConfig::realtime`] asks for
//!   `SCHED_FIFO` and locked memory ([`super::realtime`]).
//! - **The tail.** Each tick scheduled on the period records its *lateness* (when its work
//!   started − its deadline) and its *work time* (from then until it is ready to sleep again)
//!   in two histograms ([`super::tail`]) allocated before the loop; the report gives their
//!   percentiles, the *overruns* (ticks that started more than one period late) and the ticks
//!   whose work took more than a period. The end protocol is not a tick's work: the waits for
//!   the emulator to deliver what is in flight, and the OP's end tick that follows its wait
//!   (started as soon as the wait ends, off the schedule), are left out of the histograms, so a
//!   20 ms delay no longer shows as one 20 ms-late tick at the end of every run.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::channel::{Channel, ChannelConfig, ChannelStats};
use crate::packet::{ReceiverStats, MAX_PACKET_BYTES};
use crate::samples::check_samples;
use crate::sim::MaterialParams;
use crate::{Error, Result};

use super::realtime::{Realtime, RealtimeConfig, RealtimeState};
use super::sides::{Hand, OperatorSide, Slave, TeleoperatorSide};
use super::stream::{StreamCodec, DOF};
use super::tail::Histogram;
use super::tdpa::{Books, Passivity};

/// What one end did, printed by the CLI on exit.
#[derive(Debug, Clone, PartialEq)]
pub struct EndReport {
    /// Ticks run (the OP's last one carries its end packet).
    pub ticks: u64,
    /// Packets this end's sender produced (its sequence numbers), and what its emulator did with
    /// them (lost, duplicated, handed to the socket).
    pub sent: u64,
    pub channel: ChannelStats,
    /// Datagrams handed to the socket, and those the socket refused (counted, not retried).
    pub datagrams_out: u64,
    pub send_errors: u64,
    /// What this end's receiver did with the datagrams that reached it.
    pub received: ReceiverStats,
    /// Datagrams from an address other than the peer's.
    pub foreign: u64,
    /// The other end's last packet arrived: its sent count is then known exactly as
    /// `last sequence + 1`.
    pub peer_ended: bool,
    pub peer_sent: Option<u64>,
    /// One-way latency of the accepted packets, ms: mean, median, 99th percentile, largest.
    pub latency_ms: [f64; 4],
    /// Ticks that started more than one period late, and the worst lateness, ms (the
    /// histogram's maximum).
    pub overruns: u64,
    pub max_late_ms: f64,
    /// The period, µs; each scheduled tick's lateness and work time, µs (their count is the
    /// ticks run on the schedule: every tick but the OP's end tick); the ticks whose work took
    /// longer than a period.
    pub period_us: f64,
    pub lateness_us: Histogram,
    pub work_us: Histogram,
    pub work_overruns: u64,
    /// The busy wait before each deadline, µs (0: none), and the real-time settings in effect.
    pub spin_us: f64,
    pub realtime: RealtimeState,
    /// Wall time of the run, s.
    pub seconds: f64,
    /// This end's passivity observer at the end (its port's input and output energy, what its
    /// controller dissipated, the peer's input energy as last received), J.
    pub energy: Books,
}

/// Settings common to both ends.
#[derive(Debug, Clone)]
pub struct EndConfig {
    pub position_codec: StreamCodec,
    pub force_codec: StreamCodec,
    /// The emulator on this end's outgoing datagrams.
    pub channel: ChannelConfig,
    pub rate_hz: f64,
    /// How long to wait for the peer: the TOP for the first datagram, the OP for the TOP's end.
    pub linger: Duration,
    /// This end's stream sends at least every that many ticks (None: only when its codec says).
    pub refresh_ticks: Option<u32>,
    /// The time-domain passivity approach at this end; both ends must agree (a packet with or
    /// without the energy field that this end does not expect is refused, and said so).
    pub passivity: Passivity,
    /// Sleep until this many µs before each deadline, then busy-wait for it (0: sleep all the
    /// way; less than one period). The spin takes a core for that long every period.
    pub spin_us: f64,
    /// `SCHED_FIFO` and locked memory for the end's thread while it runs ([`super::realtime`]).
    pub realtime: RealtimeConfig,
}

impl EndConfig {
    /// The codecs and the emulator, at 1 kHz, waiting 10 s for the peer, no refresh, no
    /// passivity, no spin, the default scheduler.
    pub fn new(position_codec: StreamCodec, force_codec: StreamCodec, channel: ChannelConfig) -> Self {
        EndConfig {
            position_codec,
            force_codec,
            channel,
            rate_hz: 1000.0,
            linger: Duration::from_secs(10),
            refresh_ticks: None,
            passivity: Passivity::Off,
            spin_us: 0.0,
            realtime: RealtimeConfig::default(),
        }
    }

    /// The checks made before anything runs: the rate and the spin.
    fn check(&self) -> Result<()> {
        let rate_hz = self.rate_hz;
        if !(rate_hz.is_finite() && (100.0..=10_000.0).contains(&rate_hz)) {
            return Err(Error::config("rate_hz", format!("must be in [100, 10000] Hz over UDP, got {rate_hz}")));
        }
        let period_us = 1e6 / rate_hz;
        if !(self.spin_us.is_finite() && self.spin_us >= 0.0 && self.spin_us < period_us) {
            return Err(Error::config(
                "spin_us",
                format!("must be >= 0 and below the period ({period_us} µs), got {}", self.spin_us),
            ));
        }
        Ok(())
    }
}

fn wall_us() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0)
}

fn io(what: &str, e: std::io::Error) -> Error {
    Error::Io { path: what.to_string(), source: e }
}

/// The clock of one end: µs since the Unix epoch, advanced by the monotonic clock.
struct Clock {
    start: Instant,
    epoch_us: u64,
}

impl Clock {
    fn new() -> Self {
        Clock { start: Instant::now(), epoch_us: wall_us() }
    }
    fn since_start_us(&self) -> u64 {
        self.start.elapsed().as_micros() as u64
    }
    fn now_us(&self) -> u64 {
        self.epoch_us + self.since_start_us()
    }
}

/// Latency samples of accepted packets.
#[derive(Default)]
struct Latency(Vec<u32>);

impl Latency {
    fn add(&mut self, arrival_us: u64, stamp_us: u64) {
        self.0.push(arrival_us.saturating_sub(stamp_us).min(u32::MAX as u64) as u32);
    }
    fn summary(mut self) -> [f64; 4] {
        if self.0.is_empty() {
            return [f64::NAN; 4];
        }
        self.0.sort_unstable();
        let n = self.0.len();
        let mean = self.0.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let at = |q: f64| self.0[((q * (n - 1) as f64).round() as usize).min(n - 1)] as f64;
        [mean / 1e3, at(0.5) / 1e3, at(0.99) / 1e3, self.0[n - 1] as f64 / 1e3]
    }
}

/// The socket side of one end: its emulator, its counters and its pacing.
struct Wire {
    socket: UdpSocket,
    peer: Option<SocketAddr>,
    channel: Channel,
    clock: Clock,
    period_us: f64,
    spin_us: u64,
    arrived: Vec<Vec<u8>>,
    buf: Vec<u8>,
    datagrams_out: u64,
    send_errors: u64,
    foreign: u64,
    overruns: u64,
    work_overruns: u64,
    lateness: Histogram,
    work: Histogram,
    /// When the current scheduled tick's work started (None between ticks and off the schedule).
    work_started: Option<u64>,
    latency: Latency,
}

impl Wire {
    fn new(socket: UdpSocket, peer: Option<SocketAddr>, cfg: &EndConfig) -> Result<Self> {
        cfg.check()?;
        socket.set_nonblocking(true).map_err(|e| io("socket", e))?;
        Ok(Wire {
            socket,
            peer,
            channel: Channel::new(cfg.channel)?,
            clock: Clock::new(),
            period_us: 1e6 / cfg.rate_hz,
            spin_us: cfg.spin_us.round() as u64,
            arrived: Vec::new(),
            buf: vec![0u8; 2048],
            datagrams_out: 0,
            send_errors: 0,
            foreign: 0,
            overruns: 0,
            work_overruns: 0,
            lateness: Histogram::new(),
            work: Histogram::new(),
            work_started: None,
            latency: Latency::default(),
        })
    }

    /// Ends the scheduled tick under way (if any), sleeps (and spins) until tick `i`'s
    /// deadline and starts it; returns the tick's stream time (µs since the epoch).
    fn wait_tick(&mut self, i: u64) -> u64 {
        self.work_done();
        let deadline = (i as f64 * self.period_us).round() as u64;
        let now = self.clock.since_start_us();
        let wake = deadline.saturating_sub(self.spin_us);
        if now < wake {
            std::thread::sleep(Duration::from_micros(wake - now));
        }
        let mut start = self.clock.since_start_us();
        while start < deadline {
            std::hint::spin_loop();
            start = self.clock.since_start_us();
        }
        let late = start - deadline;
        self.lateness.add(late);
        if late as f64 > self.period_us {
            self.overruns += 1;
        }
        self.work_started = Some(start);
        self.clock.epoch_us + start
    }

    /// The scheduled tick under way has done its work: its work time goes in the histogram.
    fn work_done(&mut self) {
        if let Some(start) = self.work_started.take() {
            let work = self.clock.since_start_us() - start;
            self.work.add(work);
            if work as f64 > self.period_us {
                self.work_overruns += 1;
            }
        }
    }

    /// Every datagram waiting in the socket, through `accept` (which returns the accepted
    /// packet's timestamp). The first datagram fixes the peer when none is known.
    fn drain(&mut self, mut accept: impl FnMut(&[u8]) -> Option<u64>) -> Result<()> {
        loop {
            match self.socket.recv_from(&mut self.buf) {
                Ok((len, from)) => {
                    let peer = *self.peer.get_or_insert(from);
                    if from != peer {
                        self.foreign += 1;
                        continue;
                    }
                    let arrival = self.clock.now_us();
                    if let Some(stamp) = accept(&self.buf[..len]) {
                        self.latency.add(arrival, stamp);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(()),
                // A previous datagram to a closed port comes back as an error on Linux: the peer
                // is gone or not yet there; nothing to read.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => return Ok(()),
                Err(e) => return Err(io("recv", e)),
            }
        }
    }

    fn emit(&mut self, bytes: &[u8]) {
        let Some(peer) = self.peer else { return };
        match self.socket.send_to(bytes, peer) {
            Ok(_) => self.datagrams_out += 1,
            Err(_) => self.send_errors += 1,
        }
    }

    /// A packet through the emulator, and whatever the emulator has due now onto the socket.
    fn send(&mut self, packet: Option<&[u8]>) {
        let now = self.clock.since_start_us();
        if let Some(p) = packet {
            self.channel.send(now, p);
        }
        let mut due = std::mem::take(&mut self.arrived);
        self.channel.deliver(now, &mut due);
        for d in due.drain(..) {
            self.emit(&d);
        }
        self.arrived = due;
    }

    /// Waits (at most `limit`) until the emulator has delivered everything in flight; the end
    /// protocol, not a tick's work.
    fn flush(&mut self, limit: Duration) {
        self.work_done();
        let until = Instant::now() + limit;
        while self.channel.in_flight() > 0 && Instant::now() < until {
            std::thread::sleep(Duration::from_micros(200));
            self.send(None);
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn report(
        mut self,
        ticks: u64,
        sent: u64,
        received: ReceiverStats,
        peer_sent: Option<u64>,
        energy: Books,
        realtime: &Realtime,
    ) -> EndReport {
        self.work_done();
        EndReport {
            ticks,
            sent,
            channel: self.channel.stats(),
            datagrams_out: self.datagrams_out,
            send_errors: self.send_errors,
            received,
            foreign: self.foreign,
            peer_ended: peer_sent.is_some(),
            peer_sent,
            latency_ms: self.latency.summary(),
            overruns: self.overruns,
            max_late_ms: self.lateness.max() as f64 / 1e3,
            period_us: self.period_us,
            work_overruns: self.work_overruns,
            spin_us: self.spin_us as f64,
            realtime: realtime.state().clone(),
            seconds: self.clock.start.elapsed().as_secs_f64(),
            lateness_us: self.lateness,
            work_us: self.work,
            energy,
        }
    }
}

/// Binds a UDP socket at `addr` ("127.0.0.1:0" picks a free port).
pub fn bind(addr: &str) -> Result<UdpSocket> {
    UdpSocket::bind(addr).map_err(|e| io(addr, e))
}

/// The teleoperator: waits up to `cfg.linger` for the operator's first datagram on `socket`,
/// then ticks until the operator's end packet has arrived (or `max_seconds` have passed, an
/// error), sends its own end packet and returns what it did.
pub fn serve_top(
    socket: UdpSocket,
    cfg: &EndConfig,
    slave: Slave,
    material: MaterialParams,
    max_seconds: f64,
) -> Result<EndReport> {
    cfg.check()?;
    let ts = 1.0 / cfg.rate_hz;
    let mut top = TeleoperatorSide::new(
        &cfg.position_codec,
        &cfg.force_codec,
        slave,
        material,
        cfg.refresh_ticks,
        cfg.passivity,
        ts,
    )?;
    let realtime = Realtime::enter(&cfg.realtime)?;
    // Wait for the first packet the receiver accepts; its sender is the operator.
    let clock = Clock::new();
    let mut first = vec![0u8; 2048];
    let started = Instant::now();
    let (from, stamp) = loop {
        let left = cfg.linger.saturating_sub(started.elapsed());
        let timeout = || {
            let why = match top.position_stats().mismatch {
                Some(m) => format!(" (its packets were refused: {m})"),
                None => String::new(),
            };
            Error::config("peer", format!("no packet from an operator within {:.1} s{why}", cfg.linger.as_secs_f64()))
        };
        if left.is_zero() {
            return Err(timeout());
        }
        socket.set_read_timeout(Some(left)).map_err(|e| io("socket", e))?;
        match socket.recv_from(&mut first) {
            Ok((len, from)) => {
                if let Some(stamp) = top.receive(&first[..len]) {
                    break (from, stamp);
                }
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Err(timeout())
            }
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {}
            Err(e) => return Err(io("recv", e)),
        }
    };
    let mut wire = Wire::new(socket, Some(from), cfg)?;
    wire.latency.add(clock.now_us(), stamp);
    let max_ticks = (max_seconds * cfg.rate_hz).ceil() as u64;
    let mut packet = Vec::with_capacity(MAX_PACKET_BYTES);
    let mut i = 0u64;
    loop {
        let now = wire.wait_tick(i);
        wire.drain(|d| top.receive(d))?;
        let end = top.ended();
        packet.clear();
        let t = top.tick(now, end, &mut packet);
        if end {
            wire.flush(Duration::from_secs(5));
            wire.emit(&packet);
            i += 1;
            break;
        }
        wire.send(t.sent.then_some(&packet[..]));
        i += 1;
        if i >= max_ticks {
            return Err(Error::config(
                "seconds",
                format!("the operator's end packet did not arrive within {max_seconds} s"),
            ));
        }
    }
    Ok(wire.report(i, top.force_sent() as u64, top.position_stats(), top.peer_sent(), top.books(), &realtime))
}

/// The operator: follows the track (`position`, `velocity`: row-major N × 3, finite) at the
/// loop rate, exchanging packets with the teleoperator at `peer`, then ends the stream and waits
/// up to `cfg.linger` for the teleoperator's end packet.
pub fn run_op(
    socket: UdpSocket,
    peer: SocketAddr,
    cfg: &EndConfig,
    hand: Hand,
    drift_m: f64,
    position: &[f64],
    velocity: &[f64],
) -> Result<EndReport> {
    let n = check_samples(position, DOF, "position")?;
    if check_samples(velocity, DOF, "velocity")? != n || n == 0 {
        return Err(Error::Shape("position and velocity must have the same number (> 0) of rows".into()));
    }
    let ts = 1.0 / cfg.rate_hz;
    let mut op =
        OperatorSide::new(&cfg.position_codec, &cfg.force_codec, hand, drift_m, cfg.refresh_ticks, cfg.passivity, ts)?;
    cfg.check()?;
    let realtime = Realtime::enter(&cfg.realtime)?;
    let mut wire = Wire::new(socket, Some(peer), cfg)?;
    let mut packet = Vec::with_capacity(MAX_PACKET_BYTES);
    let row = |v: &[f64], i: usize| [v[3 * i], v[3 * i + 1], v[3 * i + 2]];
    for i in 0..n {
        let now = wire.wait_tick(i as u64);
        wire.drain(|d| op.receive(d))?;
        packet.clear();
        let o = op.tick(now, row(position, i), row(velocity, i), false, &mut packet);
        wire.send(o.sent.then_some(&packet[..]));
    }
    wire.flush(Duration::from_secs(5));
    // The end tick, off the schedule: it starts once the emulator is empty.
    let now = wire.clock.now_us();
    wire.drain(|d| op.receive(d))?;
    packet.clear();
    op.tick(now, row(position, n - 1), row(velocity, n - 1), true, &mut packet);
    wire.emit(&packet);
    let until = Instant::now() + cfg.linger;
    while !op.ended() && Instant::now() < until {
        std::thread::sleep(Duration::from_micros(500));
        wire.drain(|d| op.receive(d))?;
    }
    Ok(wire.report(n as u64 + 1, op.position_sent() as u64, op.force_stats(), op.peer_sent(), op.books(), &realtime))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::channel::Loss;
    use crate::deadband::DeadbandConfig;
    use crate::sim::{simulate, Material, Motion, SimConfig};
    use crate::teleop::realtime::{RealtimeMode, RealtimeState};

    #[test]
    fn two_ends_over_loopback_account_for_every_packet() {
        let track = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 1.5, 4)).unwrap();
        let pd = StreamCodec::Pd(DeadbandConfig::new(0.1, 3));
        let lossy = |seed| ChannelConfig {
            delay_ms: 5.0,
            jitter_ms: 1.0,
            loss: Loss::Bernoulli(0.1),
            reorder: 0.05,
            duplicate: 0.05,
            seed,
            ..ChannelConfig::transparent()
        };
        let cfg =
            |seed| EndConfig { linger: Duration::from_secs(5), ..EndConfig::new(pd.clone(), pd.clone(), lossy(seed)) };
        let top_socket = bind("127.0.0.1:0").unwrap();
        let addr = top_socket.local_addr().unwrap();
        let top_cfg = cfg(1);
        let server = std::thread::spawn(move || {
            serve_top(top_socket, &top_cfg, Slave::default(), Material::Marble.params(), 30.0)
        });
        // Garbage from a stranger, before and during the run, is counted and dropped.
        let stranger = std::thread::spawn(move || {
            let s = bind("127.0.0.1:0").unwrap();
            for i in 0..20u8 {
                s.send_to(&[b'K', b'R', 1, i, 3, 0, 0, 0], addr).unwrap();
                std::thread::sleep(Duration::from_millis(25));
            }
        });
        std::thread::sleep(Duration::from_millis(30));
        let op = run_op(
            bind("127.0.0.1:0").unwrap(),
            addr,
            &cfg(2),
            Hand::Track,
            f64::INFINITY,
            &track.position,
            &track.velocity,
        )
        .unwrap();
        stranger.join().unwrap();
        let top = server.join().unwrap().unwrap();
        assert!(top.foreign + top.received.malformed >= 20, "{top:?}");
        assert!(op.peer_ended && top.peer_ended, "{op:?}\n{top:?}");
        for (tx, rx) in [(&op, &top), (&top, &op)] {
            // sent = received + lost, per direction: received counts the distinct packets
            // (accepted + stale), lost the emulator's losses; the kernel lost none on loopback.
            assert_eq!(rx.peer_sent, Some(tx.sent));
            let received = rx.received.accepted + rx.received.stale;
            assert_eq!(tx.sent, received + tx.channel.lost, "{tx:?}\n{rx:?}");
            assert!(tx.channel.lost > 0 && tx.channel.duplicated > 0);
            assert!(rx.latency_ms[1] >= 4.0, "median latency {:?} below the 5 ms delay", rx.latency_ms);
        }
        assert!(op.sent > 50 && top.sent > 10, "{op:?}\n{top:?}");
        check_tail(&op, &top);
    }

    /// The tail figures of a run agree with each other: one lateness and one work time per
    /// scheduled tick (every tick but the OP's end tick), quantiles in order, overruns only when
    /// the worst lateness (work) exceeds the period.
    fn check_tail(op: &EndReport, top: &EndReport) {
        for (r, scheduled) in [(op, op.ticks - 1), (top, top.ticks)] {
            assert_eq!((r.lateness_us.count(), r.work_us.count()), (scheduled, scheduled), "{r:?}");
            for h in [&r.lateness_us, &r.work_us] {
                let s = h.summary();
                assert!(s.p50 <= s.p99 && s.p99 <= s.p999 && s.p999 <= s.max, "{s:?}");
                assert_eq!(h.bins().map(|(_, _, c)| c).sum::<u64>(), scheduled);
            }
            assert_eq!(r.period_us, 1000.0);
            assert_eq!(r.max_late_ms, r.lateness_us.max() as f64 / 1e3);
            assert_eq!(r.overruns > 0, r.lateness_us.max() as f64 > r.period_us, "{r:?}");
            assert_eq!(r.work_overruns > 0, r.work_us.max() as f64 > r.period_us, "{r:?}");
            assert!(r.overruns <= scheduled && r.work_overruns <= scheduled);
        }
    }

    fn pair(top_cfg: EndConfig, op_cfg: EndConfig, seconds: f64) -> (EndReport, EndReport) {
        let track = simulate(&SimConfig::new(Material::Marble, Motion::Tap, seconds, 5)).unwrap();
        let top_socket = bind("127.0.0.1:0").unwrap();
        let addr = top_socket.local_addr().unwrap();
        let server = std::thread::spawn(move || {
            serve_top(top_socket, &top_cfg, Slave::default(), Material::Marble.params(), 30.0)
        });
        let op = run_op(
            bind("127.0.0.1:0").unwrap(),
            addr,
            &op_cfg,
            Hand::Track,
            f64::INFINITY,
            &track.position,
            &track.velocity,
        )
        .unwrap();
        (op, server.join().unwrap().unwrap())
    }

    #[test]
    fn a_spinning_pair_reports_its_tail_and_settings() {
        let pd = StreamCodec::Pd(DeadbandConfig::new(0.1, 3));
        let delayed =
            |seed| ChannelConfig { delay_ms: 20.0, loss: Loss::Bernoulli(0.05), seed, ..ChannelConfig::transparent() };
        let cfg = |seed| EndConfig { spin_us: 200.0, ..EndConfig::new(pd.clone(), pd.clone(), delayed(seed)) };
        let realtime = RealtimeConfig { mode: RealtimeMode::Try, priority: 5 };
        let (op, top) = pair(cfg(1), EndConfig { realtime, ..cfg(2) }, 1.0);
        assert_eq!(op.ticks, 1001);
        check_tail(&op, &top);
        for r in [&op, &top] {
            assert_eq!(r.spin_us, 200.0);
        }
        assert_eq!(top.realtime, RealtimeState::default());
        // granted (root here) or refused, each refusal one line
        let rt = &op.realtime;
        assert_eq!(rt.mode, RealtimeMode::Try);
        assert_eq!(rt.refused.len(), rt.fifo_priority.is_none() as usize + !rt.memory_locked as usize, "{rt:?}");
        assert!(rt.fifo_priority.is_none_or(|p| p == 5));
        // The OP's flush waits for the 20 ms delay; it is not a tick's work nor its lateness.
        assert!(op.work_us.max() < 20_000 && op.lateness_us.max() < 20_000, "{op:?}");
    }

    #[test]
    fn bad_spin_is_refused_before_the_run() {
        let pd = StreamCodec::Pd(DeadbandConfig::new(0.1, 3));
        let track = simulate(&SimConfig::new(Material::Marble, Motion::Tap, 0.1, 5)).unwrap();
        for (spin, rate) in [(-1.0, 1000.0), (f64::NAN, 1000.0), (1000.0, 1000.0), (600.0, 2000.0)] {
            let cfg = EndConfig {
                spin_us: spin,
                rate_hz: rate,
                ..EndConfig::new(pd.clone(), pd.clone(), ChannelConfig::transparent())
            };
            let peer = "127.0.0.1:9".parse().unwrap();
            let err =
                run_op(bind("127.0.0.1:0").unwrap(), peer, &cfg, Hand::Track, 1.0, &track.position, &track.velocity)
                    .unwrap_err();
            assert!(err.to_string().starts_with("invalid spin_us: must be >= 0 and below the period"), "{err}");
            let err = serve_top(bind("127.0.0.1:0").unwrap(), &cfg, Slave::default(), Material::Marble.params(), 1.0)
                .unwrap_err();
            assert!(err.to_string().starts_with("invalid spin_us"), "{err}");
        }
    }
}
