"""The closed-loop study (issue 7; the thesis's bilateral system, Fig. 2.6, 2.9): every codec
that streams, under delay and loss, on marble tapping and foam dragging (:mod:`kinred_rs.teleop`),
and the two ends over UDP on loopback."""

from __future__ import annotations

import socket
import sys
import threading
from dataclasses import dataclass
from typing import Any, Optional, Sequence

from .. import _kinred_rs as _rs
from .. import teleop as tp
from .._kinred_rs import ConfigError
from ..cluster import require as require_cluster
from ..recording import Recording, simulate
from .common import Context, Dataset, Figure, Study, db, flatten, jobs
from .figures import finite, plt, save

#: The grid of the report: delay (ms) with no loss, then loss with no delay.
STUDY_DELAYS_MS = (0.0, 10.0, 25.0, 50.0, 100.0)
STUDY_LOSSES = (0.0, 0.05, 0.1, 0.2)
#: The study's row with a refresh (both streams at least every 20 ms: not in the thesis).
REFRESHED = "pd-folp k=0.1, refresh 20 ms"
REFRESH_MS = 20.0
UDP_JITTER_MS = 1.0


def require_udp() -> None:
    """ConfigError when this machine cannot bind a UDP socket on loopback."""
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
    except OSError as e:
        raise ConfigError(f"no UDP on loopback here ({e})") from None


def study_codecs(train: Optional[Recording] = None) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """(label, OP→TOP codec, TOP→OP codec) for every codec that streams: uncoded, PD with ZOH and
    FOLP, the streaming LSTM, the shipped force autoencoder, the GBDT predictive scheme (the
    shipped model, α_f = 0.1, the thesis's floor of 0), and, when ``train`` is given, the
    streaming k-means codebook fitted on ``train``'s force (hold receiver; needs scikit-learn).
    The force-only codecs run with PD on the OP→TOP stream."""
    rows = [("raw", tp.codec("raw"), tp.codec("raw")),
            ("pd-zoh k=0.1", tp.codec("pd", 0.1), tp.codec("pd", 0.1)),
            ("pd-folp k=0.1", tp.codec("pd", 0.1), tp.codec("pd-folp", 0.1)),
            (REFRESHED, tp.codec("pd", 0.1), tp.codec("pd-folp", 0.1)),
            ("lstm (streaming)", tp.codec("lstm", signal="velocity"), tp.codec("lstm", signal="force")),
            ("sae 3-2-3 (force)", tp.codec("pd", 0.1), tp.codec("sae")),
            ("gbdt α_f=0.1 (force)", tp.codec("pd", 0.1), tp.codec("gbdt", alpha=0.1))]
    if train is not None:
        from ..cluster import StreamingClusterCodec

        book = StreamingClusterCodec(n_clusters=7, n_sent=2, receiver="hold",
                                     signal="force").fit(train.signal("force")).codebook_
        rows.append(("k-means K=7 TC=2 (force)", tp.codec("pd", 0.1), tp.codec("cluster", codebook=book)))
    return rows


@dataclass
class LoopRow:
    """One codec over one channel setting (both directions alike) on one dataset."""

    dataset: str
    codec: str
    delay_ms: float
    loss: float
    #: packets per tick, OP→TOP and TOP→OP
    position_rate: float
    force_rate: float
    #: felt force against the TOP's at the same tick, and shifted back by the loop's lag
    hpw_psnr: float
    hpw_psnr_aligned: float
    #: master against TOP probe at the same tick
    tracking_rms_mm: float
    tracking_max_mm: float
    finite: bool
    force_latency_ms: float
    position_lost: int
    force_lost: int


def loop_study(datasets: Sequence[tuple[str, str, Recording | Dataset, Optional[Recording]]],
               seed: int = 0, quiet: bool = True) -> list[LoopRow]:
    """Every codec of :func:`study_codecs` over delay 0–100 ms (no loss) and loss 0–20 % (no
    delay) on each (name, material, track, codebook training recording), both directions alike,
    the hand a position source. A track given as a :class:`~.common.Dataset` travels to a Dask
    worker as its recipe."""
    grid = [(d, 0.0) for d in STUDY_DELAYS_MS] + [(0.0, p) for p in STUDY_LOSSES if p > 0]

    def job(j: tuple[str, str, Recording | Dataset, str, dict[str, Any], dict[str, Any]]) -> list[LoopRow]:
        """One codec on one track over the grid (each run seeds its channels)."""
        name, material, track_, label, pc, fc = j
        track = track_.recording if isinstance(track_, Dataset) else track_
        out = []
        for delay, loss in grid:
            fwd = tp.Channel(delay_ms=delay, loss=loss, seed=seed)
            bwd = tp.Channel(delay_ms=delay, loss=loss, seed=seed + 1)
            r = tp.run_loop(track, material, position_codec=pc, force_codec=fc, forward=fwd, backward=bwd,
                            refresh_ms=REFRESH_MS if label == REFRESHED else None)
            m, s = r["metrics"], r["stats"]
            out.append(LoopRow(name, label, delay, loss, m["position_rate"], m["force_rate"], m["hpw_psnr"],
                               m["hpw_psnr_aligned"], m["tracking_rms_mm"], m["tracking_max_mm"], m["finite"],
                               s["force_latency_ms"], s["forward"]["lost"], s["backward"]["lost"]))
        return out

    todo = [(name, material, track, label, pc, fc) for name, material, track, train in datasets
            for label, pc, fc in study_codecs(train)]
    return flatten(jobs(job, todo, "closed loop", quiet))


def udp_demo(seconds: float = 2.0, delay_ms: float = 20.0, loss: float = 0.05) -> dict[str, Any]:
    """Both ends over UDP on loopback for ``seconds`` of marble tapping, in two threads of this
    process (each end releases the GIL), the emulator adding ``delay_ms`` and ``loss`` to each
    end's outgoing datagrams; returns both ends' reports."""
    rec = simulate("marble", "tap", seconds, 7)
    x, v = tp._track(rec)
    ch = [tp.Channel(delay_ms=delay_ms, jitter_ms=UDP_JITTER_MS, loss=loss, seed=s).to_dict() for s in (1, 2)]
    pc, fc = tp.codec("pd", 0.1), tp.codec("pd", 0.1)
    top_end = _rs.UdpEnd("127.0.0.1:0")
    address = top_end.address
    result: dict[str, Any] = {}

    def serve() -> None:
        try:
            result["top"] = _rs.serve_top(top_end, material="marble", position_codec=pc, force_codec=fc,
                                          channel=ch[0], linger_s=10.0, max_seconds=seconds + 30)
        except Exception as e:  # reported below, in the caller's thread
            result["error"] = e

    t = threading.Thread(target=serve)
    t.start()
    result["op"] = _rs.run_op(_rs.UdpEnd("127.0.0.1:0"), address, x, v, position_codec=pc,
                              force_codec=fc, channel=ch[1], linger_s=5.0)
    t.join()
    if "error" in result:
        raise result["error"]
    result.update(seconds=seconds, delay_ms=delay_ms, jitter_ms=UDP_JITTER_MS, loss=loss)
    return result


@dataclass
class LoopRows:
    """The study's rows, the datasets they cover, and the k = 0 check."""

    datasets: list[str]
    rows: list[LoopRow]
    #: over a transparent channel PD at k = 0 gives the uncoded loop bit for bit
    exact: bool


# ---------------------------------------------------------------- figures


def fig_loop(rows: Sequence[LoopRow], dataset: str, path: Any) -> None:
    """HPW-PSNR (felt against the TOP's force) and tracking error against delay; HPW-PSNR and
    the force packet rate against loss; one line per codec."""
    rs = [r for r in rows if r.dataset == dataset]
    codecs = list(dict.fromkeys(r.codec for r in rs))
    fig, ax = plt().subplots(2, 2, figsize=(11, 7.5))
    for i, c in enumerate(codecs):
        col = f"C{i}"
        d = [r for r in rs if r.codec == c and r.loss == 0]
        ls = [r for r in rs if r.codec == c and r.delay_ms == 0]
        xd = [r.delay_ms for r in d]
        ax[0, 0].plot(xd, [finite(r.hpw_psnr) for r in d], "o-", color=col, label=c)
        ax[0, 0].plot(xd, [finite(r.hpw_psnr_aligned) for r in d], "x:", color=col)
        ax[0, 1].plot(xd, [r.tracking_rms_mm for r in d], "o-", color=col, label=c)
        xl = [100 * r.loss for r in ls]
        ax[1, 0].plot(xl, [finite(r.hpw_psnr) for r in ls], "o-", color=col, label=c)
        ax[1, 1].plot(xl, [100 * r.force_rate for r in ls], "o-", color=col, label=f"{c}: force")
        ax[1, 1].plot(xl, [100 * r.position_rate for r in ls], "x:", color=col)
    ax[0, 0].set(xlabel="one-way delay, ms (both ways)", ylabel="HPW-PSNR felt vs TOP force, dB",
                 title="solid: same tick; dotted: shifted by the loop's lag")
    ax[0, 1].set(xlabel="one-way delay, ms (both ways)", ylabel="tracking error RMS, mm",
                 title="master vs TOP probe, same tick")
    ax[1, 0].set(xlabel="loss, % (both ways)", ylabel="HPW-PSNR felt vs TOP force, dB")
    ax[1, 1].set(xlabel="loss, % (both ways)", ylabel="packets per tick, %",
                 title="solid: TOP→OP force; dotted: OP→TOP position")
    for a in ax.flat:
        a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=7)
    ax[1, 1].legend(fontsize=7)
    fig.suptitle(f"Closed loop, {dataset}")
    save(fig, path)


# ---------------------------------------------------------------- markdown


def _reading(rows: Sequence[LoopRow], ctx: Context) -> list[str]:
    """What the tables say, with the numbers read from them (first dataset unless named)."""
    F = ctx.facts
    names = list(dict.fromkeys(r.dataset for r in rows))
    if not names:
        return []
    ds, last = names[0], names[-1]
    codecs = list(dict.fromkeys(r.codec for r in rows))
    hi = max(STUDY_DELAYS_MS)
    worst = max(STUDY_LOSSES)
    pd, folp, lstm, raw = "pd-zoh k=0.1", "pd-folp k=0.1", "lstm (streaming)", "raw"
    cfg = F.results["config"]

    def row(codec: str, delay: float, loss: float, d: str = ds) -> Optional[LoopRow]:
        key = (d, codec, delay, loss)
        return next((r for r in rows if (r.dataset, r.codec, r.delay_ms, r.loss) == key), None)

    def db(codec: str, delay: float, loss: float, key: str = "hpw_psnr", d: str = ds) -> str:
        r = row(codec, delay, loss, d)
        return "—" if r is None else F(r, key, "db")

    def pct(codec: str, delay: float, loss: float, key: str, d: str = ds) -> str:
        r = row(codec, delay, loss, d)
        return "—" if r is None else F(r, key, "pct")

    def mm(codec: str, delay: float, d: str = ds) -> str:
        r = row(codec, delay, 0.0, d)
        return "—" if r is None else F(r, "tracking_rms_mm", "f2") + " mm"

    def ms(delay: float) -> str:
        r = row(raw, delay, 0.0)
        return "—" if r is None else F(r, "delay_ms", "g") + " ms"

    def loss(p: float) -> str:
        r = row(raw, 0.0, p)
        return "—" if r is None else F(r, "loss", "pct")

    def named(prefix: str) -> Optional[str]:
        return next((c for c in codecs if c.startswith(prefix)), None)

    at_hi = [r.tracking_rms_mm for r in rows if r.dataset == ds and r.delay_ms == hi and r.loss == 0]
    sent = [r.position_rate for r in rows if r.codec == pd and r.loss == 0]
    out = ["**How to read it** (numbers from the tables above).\n",
           f"- *Delay dominates what is felt.* On {ds}, same-tick HPW-PSNR falls from {db(raw, 0, 0)} dB "
           f"(raw) and {db(pd, 0, 0)} dB (PD + ZOH) without delay to {db(raw, hi, 0)} and {db(pd, hi, 0)} dB at "
           f"{ms(hi)}: the codecs' differences vanish under latency. The aligned column does not move with a "
           "constant delay: the codec makes the same errors, they only arrive later.",
           f"- *Tracking error grows with delay*: {mm(pd, 0)} without delay, {mm(pd, hi)} at {ms(hi)} on {ds} "
           f"({mm(pd, hi, last)} on {last}). At {ms(hi)} the codecs' tracking errors on {ds} span "
           f"{F.derive('loop_tracking_min_mm', min(at_hi) if at_hi else 0.0, 'f2')}–"
           f"{F.derive('loop_tracking_max_mm', max(at_hi) if at_hi else 0.0, 'f2')} mm against {mm(raw, hi)} raw, "
           "while PD on velocity with eq. 2.7 recovery sends "
           f"{F.derive('loop_pd_sent_min', min(sent) if sent else 0.0, 'pct')}–"
           f"{F.derive('loop_pd_sent_max', max(sent) if sent else 0.0, 'pct')} of OP→TOP ticks (loss-free, every "
           "delay, both datasets).",
           f"- *PD + ZOH degrades gracefully under loss*: {db(pd, 0, 0)} → {db(pd, 0, worst)} dB at "
           f"{loss(worst)} loss on {ds}, {db(pd, 0, 0, d=last)} → {db(pd, 0, worst, d=last)} dB on {last}; "
           f"its force packet rate rises ({pct(pd, 0, 0, 'force_rate')} → {pct(pd, 0, worst, 'force_rate')}) "
           "because a lossy command makes the probe, and so the contact force, move in jumps.",
           f"- *PD + FOLP does not survive loss without a refresh*: {db(folp, 0, 0)} dB loss-free, "
           f"{db(folp, 0, 0.05)} dB at {loss(0.05)} on {ds} ({db(folp, 0, 0.1, d=last)} dB at {loss(0.1)} and "
           f"{db(folp, 0, worst, d=last)} dB at {loss(worst)} on {last}). After a lost packet the OP "
           "extrapolates a line the TOP does not know of, and the TOP, predicting what it believes the OP "
           "shows, sees no reason to send: the error grows until the next packet, where ZOH's stays bounded "
           "by the change since the last one. A periodic refresh, which the thesis does not have, repairs "
           f"it: with both streams sending at least every {F(cfg, 'refresh_ms', 'g')} ms, PD + FOLP keeps "
           f"{db(REFRESHED, 0, 0.05)} dB at {loss(0.05)} and {db(REFRESHED, 0, worst)} dB at {loss(worst)} loss "
           f"for {pct(REFRESHED, 0, 0, 'force_rate')} of force ticks loss-free (against "
           f"{pct(folp, 0, 0, 'force_rate')} without).",
    ]
    if lstm in codecs:
        out.append(f"- *The streaming LSTM* sends {pct(lstm, 0, 0, 'force_rate')} of force ticks against PD's "
                   f"{pct(pd, 0, 0, 'force_rate')} for {db(lstm, 0, 0)} dB against {db(pd, 0, 0)} dB on {ds}; its "
                   f"OP→TOP decisions on velocity are PD's ({pct(lstm, 0, 0, 'position_rate')} of ticks).")
    if sae := named("sae"):
        out.append(f"- *The autoencoder* sends a code of {F(cfg, 'sae_code_values', 'int')} values every tick "
                   f"({F(cfg, 'sae_payload_bytes', 'int')} payload bytes instead of "
                   f"{F(cfg, 'raw_force_payload_bytes', 'int')}): {db(sae, 0, 0)} dB on {ds}, "
                   f"{db(sae, 0, 0, d=last)} dB on {last}. The shipped network was trained on simulated foam "
                   "tapping, where the force is mostly normal; in dragging the three components vary "
                   "independently and two values cannot hold them. Under loss the OP holds the last decoded sample "
                   f"({db(sae, 0, worst)} dB at {loss(worst)} on {ds}).")
    if gb := named("gbdt"):
        out.append(f"- *The GBDT predictive scheme* (eq. 2.64–2.66, with no floor, as the thesis) updates on "
                   f"{pct(gb, 0, 0, 'force_rate')} of ticks on {ds} and {pct(gb, 0, 0, 'force_rate', d=last)} on "
                   f"{last}: the model, trained on simulated marble tapping, rarely predicts the closed loop's "
                   "force within α_f = 0.1 of it (and never the exact zero of free air), so it sends almost every "
                   f"sample, and its HPW-PSNR ({db(gb, 0, 0)} dB) is that of sending everything. Under loss the OP "
                   f"shows its own poor prediction instead ({db(gb, 0, worst)} dB at {loss(worst)} on {ds}, "
                   f"{db(gb, 0, worst, d=last)} dB on {last}). Issue 4 found the same open-loop (docs/gbdt.md).")
    if km := named("k-means"):
        out.append(f"- *The k-means codec* (the two largest clusters sent, the rest held) sends "
                   f"{pct(km, 0, 0, 'force_rate')} of force ticks for {db(km, 0, 0)} dB on {ds} and "
                   f"{pct(km, 0, 0, 'force_rate', d=last)} for {db(km, 0, 0, d=last)} dB on {last}: the largest "
                   "clusters are where the force changes least (rest, free air), so it sends what the "
                   "receiver could have held and holds what it should have sent.")
    out.append("")
    return out


def markdown(lr: LoopRows, ctx: Context) -> str:
    """The report's section on the closed loop (the UDP run's paragraph is :class:`UDP`'s)."""
    F = ctx.facts
    rows = lr.rows
    lc = F.results["config"]["loop_controller"]
    L = ["## The closed loop: codecs under delay and loss (issue 7)\n",
         "The thesis draws its codecs inside a bilateral system (Fig. 2.6, 2.9) but evaluates them open-loop "
         "on recordings; it gives no closed-loop figure to set beside these. Here the OP codes the master's "
         "position and velocity (the trigger looks at velocity, the TOP recovers position by eq. 2.7), the TOP's "
         f"probe follows under a PD position controller ({F(lc, 'mass_kg', 'g')} kg, {F(lc, 'kp', 'g')} N/m, "
         f"{F(lc, 'kd', 'g')} N·s/m) on the simulator's material, and the TOP codes the force it measures back to "
         "the OP (docs/teleop.md). The hand is a position source (the simulated operator's measured track), both "
         f"directions get the same seeded channel, {F(F.results, 'seconds', 'g')} s per run. "
         "*HPW-PSNR* compares the force the operator feels with the force the TOP measured at the same tick, so "
         "it counts latency as error; *aligned* shifts the felt force back by the loop's nominal lag (one tick "
         "plus the one-way delay), which leaves the codec's and the channel's distortion. *Tracking* is the RMS "
         "distance between the master and the TOP probe at the same tick.\n",
         f"**Check:** over a transparent channel PD at k = 0 (with a zero drift bound) gives the uncoded loop "
         f"bit for bit: **{'yes' if lr.exact else 'NO'}** (tested in CI, with and without the arm impedance).\n"]
    for ds in dict.fromkeys(r.dataset for r in rows):
        L.append(f"### {ds}\n")
        L.append("| codec | delay ms | loss | OP→TOP packets/tick | TOP→OP packets/tick | HPW-PSNR dB | aligned dB | "
                 "tracking RMS mm | max mm |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        for r in (r for r in rows if r.dataset == ds):
            L.append(f"| {r.codec} | {r.delay_ms:g} | {100 * r.loss:g} % | {100 * r.position_rate:.1f} % | "
                     f"{100 * r.force_rate:.1f} % | {db(r.hpw_psnr)} | {db(r.hpw_psnr_aligned)} | "
                     f"{r.tracking_rms_mm:.2f} | {r.tracking_max_mm:.2f} |")
        L.append("")
    L.extend(_reading(rows, ctx))
    return "\n".join(L)


class Loop(Study[LoopRows]):
    """The closed loop on marble tapping and foam dragging; the cluster codec's codebook fitted
    on another recording of the same material and motion (seed + 300)."""

    name = "loop"
    title = "The closed loop: codecs under delay and loss"

    requires = (require_cluster,)  # the study includes the streaming k-means codec

    def run(self, ctx: Context) -> LoopRows:
        sets = [(d.name, d.material, d, simulate(d.material, d.motion, ctx.seconds, ctx.seed + 300))
                for d in ctx.sim if d.name in ("marble_tap", "foam_drag")]
        if not ctx.quiet:
            print("closed loop: codecs under delay and loss", file=sys.stderr)
        rows = loop_study(sets, seed=ctx.seed, quiet=ctx.quiet)
        return LoopRows([s[0] for s in sets], rows, tp.uncoded_check(sets[0][2].recording, sets[0][1]))

    def figures(self, rows: LoopRows, ctx: Context) -> list[Figure]:
        figs = []
        for name in rows.datasets:
            fname = f"loop_{name}.png"
            fig_loop(rows.rows, name, ctx.figure(fname))
            figs.append((fname, f"Closed loop, {name}: HPW-PSNR of the felt force and tracking error against delay, "
                                "HPW-PSNR and packet rates against loss, per codec"))
        return figs

    def markdown(self, rows: LoopRows, ctx: Context) -> str:
        return markdown(rows, ctx)

    def results(self, rows: Optional[LoopRows]) -> dict[str, Any]:
        return {"loop": rows.rows if rows else [], "loop_exact": rows.exact if rows else False}


class UDP(Study[dict[str, Any]]):
    """The two ends over UDP on loopback (:func:`udp_demo`), reported in the loop's section: it
    runs only with the loop study."""

    name = "udp"
    part_of = "loop"

    requires = (require_udp,)

    def run(self, ctx: Context) -> dict[str, Any]:
        try:
            return udp_demo()
        except OSError as e:  # no loopback networking here: an error, as any section that cannot run
            raise ConfigError(f"the udp section cannot run: {e}; pass --skip udp") from None

    def markdown(self, udp: dict[str, Any], ctx: Context) -> str:
        F = ctx.facts
        o, t = udp["op"], udp["top"]
        ol, tl = o["tail"]["lateness_us"], t["tail"]["lateness_us"]
        return (f"**The two ends over UDP** (in two threads of this process, on loopback; "
                f"{F(udp, 'seconds', 'g')} s of marble tapping, PD k = 0.1 both ways, each end's emulator adding "
                f"{F(udp, 'delay_ms', 'g')} ms ± {F(udp, 'jitter_ms', 'g')} ms and {F(udp, 'loss', 'pct')} loss): "
                f"OP sent {F(o, 'sent', 'int')} position packets, TOP received "
                f"{F(t['received'], 'accepted', 'int')} + {F(t['received'], 'stale', 'int')} late, emulator lost "
                f"{F(o['channel'], 'lost', 'int')}; TOP sent {F(t, 'sent', 'int')} force packets, OP received "
                f"{F(o['received'], 'accepted', 'int')} + {F(o['received'], 'stale', 'int')} late, lost "
                f"{F(t['channel'], 'lost', 'int')}. One-way latency OP→TOP median "
                f"{F(t['latency_ms'], 'median', 'f2')} ms (p99 {F(t['latency_ms'], 'p99', 'f2')}), TOP→OP median "
                f"{F(o['latency_ms'], 'median', 'f2')} ms (p99 {F(o['latency_ms'], 'p99', 'f2')}); ticks that "
                f"started more than one period late: OP {F(o, 'overruns', 'int')}, TOP {F(t, 'overruns', 'int')}; "
                f"tick lateness p99 / max: OP {F(ol, 'p99', 'int')} / {F(ol, 'max', 'int')} µs, TOP "
                f"{F(tl, 'p99', 'int')} / {F(tl, 'max', 'int')} µs (a short run on a shared machine; the tail of a "
                "long run is in benches/README.md). "
                "As separate processes: `kinred serve-top` and `kinred run-op` (docs/teleop.md).\n")

    def skipped(self) -> str:
        return "**UDP run not made:** skipped (`--skip udp`)\n"

    def results(self, rows: Optional[dict[str, Any]]) -> dict[str, Any]:
        return {"udp": rows}
