"""The bilateral loop, closed (issue 7): the operator side codes position and velocity, the
network carries packets, the teleoperator side recovers the command (eq. 2.7), follows it under a
position controller, touches the simulator's material and codes the force back.

Everything per tick runs in the Rust core (``kinred_core::teleop``); this module describes
codecs and channels, runs the loop in simulated time (:func:`run_loop`), runs the two ends as
processes over UDP (:func:`serve_top`, :func:`run_op`; the CLI's ``kinred serve-top`` and
``kinred run-op``), runs many sessions across cores (:func:`run_sessions`) and makes the
report's delay/loss study (:func:`loop_study`). See docs/teleop.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import asdict, dataclass
from typing import Any, Optional, Sequence

import numpy as np

from . import _kinred_rs as _rs
from .lstm import default_model
from .recording import Recording, read_recording, simulate

#: Codec names; "pd-folp" / "lstm-folp" / "cluster-folp" are for force only (the OP→TOP receiver
#: is eq. 2.7, which holds velocity), and so are "sae" (the stacked autoencoder's latent code
#: crosses every tick) and "gbdt" (the predictive scheme, eq. 2.64–2.66).
CODEC_NAMES = ("raw", "pd", "pd-folp", "lstm", "lstm-folp", "cluster", "cluster-folp", "sae", "gbdt")


@dataclass
class Channel:
    """One direction of the emulated network (kinred_core::channel): constant delay, Gaussian
    jitter, Bernoulli loss (``loss``) or Gilbert-Elliott loss (``gilbert`` = (p_gb, p_bg,
    loss_good, loss_bad)), reordering (probability ``reorder``, held back ``reorder_gap_ms``),
    duplication and a bandwidth cap (bits/s). Seeded: one seed, one result."""

    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0
    gilbert: Optional[tuple[float, float, float, float]] = None
    reorder: float = 0.0
    reorder_gap_ms: float = 2.0
    duplicate: float = 0.0
    bandwidth_bps: Optional[float] = None
    seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def codec(name: str, k: float = 0.1, *, signal: str = "force", model: Optional[_rs.LstmModel] = None,
          codebook: Optional[_rs.Codebook] = None, floor: float = 0.0,
          autoencoder: Optional[_rs.Autoencoder] = None, force_model: Any = None,
          alpha: float = 0.1) -> dict[str, Any]:
    """The description of a codec the core takes. ``name`` is one of :data:`CODEC_NAMES`;
    ``lstm`` defaults to the shipped streaming model of ``signal`` (velocity for the OP→TOP
    stream, force for the TOP→OP one); ``cluster`` needs a codebook (hold or FOLP receiver);
    ``sae`` defaults to the shipped force autoencoder; ``gbdt`` to the shipped force model
    (:func:`kinred_rs.gbdt.default_force_model`), with the JND ``alpha`` and ``floor`` of eq. 2.66."""
    if name not in CODEC_NAMES:
        raise _rs.ConfigError(f"invalid codec: unknown codec {name!r} (expected one of {', '.join(CODEC_NAMES)})")
    kind, _, pred = name.partition("-")
    spec: dict[str, Any] = {"kind": kind, "k": float(k), "predictor": pred or "zoh", "floor": float(floor)}
    if kind == "lstm":
        spec["model"] = model if model is not None else default_model(signal, "streaming")
    if kind == "cluster":
        if codebook is None:
            raise _rs.ConfigError("invalid codec: the cluster codec needs a codebook (kinred train codebook)")
        spec["codebook"] = codebook
    if kind == "sae":
        from .drt import default_sae_path

        spec["autoencoder"] = autoencoder if autoencoder is not None else _rs.Autoencoder.load(
            str(default_sae_path("force")))
    if kind == "gbdt":
        from .gbdt import default_force_model

        spec["models"] = (force_model or default_force_model()).models
        spec["alpha"] = float(alpha)
    return spec


def _track(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    if rec.position is None or rec.velocity is None or rec.position.shape[1] != 3:
        raise _rs.InputError("the loop needs a 3-DoF position track (and its velocity) in the recording")
    return np.ascontiguousarray(rec.position), np.ascontiguousarray(rec.velocity)


def run_loop(track: Recording, material: str, *, position_codec: Optional[dict[str, Any]] = None,
             force_codec: Optional[dict[str, Any]] = None, forward: Optional[Channel] = None,
             backward: Optional[Channel] = None, hand: str = "track", hand_stiffness: Optional[float] = None,
             drift_m: float = math.inf, refresh_ms: Optional[float] = None, uncoded: bool = False) -> dict[str, Any]:
    """The closed loop over ``track``'s position/velocity against ``material``, in simulated
    time. Returns per-tick arrays (master, command, probe, force, felt; flags), ``stats``
    (packets, receivers, channels, latency) and ``metrics`` (packet rates, HPW-PSNR of the felt
    force against the TOP's, tracking error). Codecs default to raw (every tick), channels to
    transparent; ``refresh_ms`` makes both streams send at least that often (for lossy links;
    the thesis has no refresh); ``uncoded=True`` is the reference loop with no codec, packet or
    channel."""
    x, v = _track(track)
    fwd = forward or Channel()
    bwd = backward or Channel(seed=fwd.seed + 1)
    return _rs.teleop_loop(x, v, material=material, position_codec=position_codec or codec("raw"),
                           force_codec=force_codec or codec("raw"), forward=fwd.to_dict(), backward=bwd.to_dict(),
                           hand=hand, hand_stiffness=hand_stiffness, drift_m=drift_m, refresh_ms=refresh_ms,
                           uncoded=uncoded)


def run_sessions(name: str, signal: np.ndarray, sessions: int, ticks: int, threads: int = 1,
                 k: float = 0.1, model: Optional[_rs.LstmModel] = None, stride: int = 3) -> dict[str, Any]:
    """``sessions`` independent coded force streams (``pd`` or ``lstm``, streaming) advanced
    tick by tick on ``threads`` threads (the GIL released); session i reads ``signal`` from
    sample ``i * stride`` on. Returns the throughput and the 1 kHz sessions one core sustains
    in real time."""
    spec = codec(name, k, signal="force", model=model)
    return _rs.run_sessions(spec, np.ascontiguousarray(signal, dtype=np.float64), sessions, ticks, threads, stride)


# ---------------------------------------------------------------- the report's study

#: The grid of the report: delay (ms) with no loss, then loss with no delay.
STUDY_DELAYS_MS = (0.0, 10.0, 25.0, 50.0, 100.0)
STUDY_LOSSES = (0.0, 0.05, 0.1, 0.2)


_WARNED: list[bool] = []  # the missing-extra message, said once per process
#: The study's row with a refresh (both streams at least every 20 ms: not in the thesis).
REFRESHED = "pd-folp k=0.1, refresh 20 ms"
REFRESH_MS = 20.0


def study_codecs(train: Optional[Recording] = None) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """(label, OP→TOP codec, TOP→OP codec) for every codec that streams: uncoded, PD with ZOH and
    FOLP, the streaming LSTM, the shipped force autoencoder, the GBDT predictive scheme (the
    shipped model, α_f = 0.1, the thesis's floor of 0), and, when scikit-learn is there and
    ``train`` is given, the streaming k-means codebook fitted on ``train``'s force (hold
    receiver). The force-only codecs run with PD on the OP→TOP stream."""
    rows = [("raw", codec("raw"), codec("raw")),
            ("pd-zoh k=0.1", codec("pd", 0.1), codec("pd", 0.1)),
            ("pd-folp k=0.1", codec("pd", 0.1), codec("pd-folp", 0.1)),
            (REFRESHED, codec("pd", 0.1), codec("pd-folp", 0.1)),
            ("lstm (streaming)", codec("lstm", signal="velocity"), codec("lstm", signal="force")),
            ("sae 3-2-3 (force)", codec("pd", 0.1), codec("sae")),
            ("gbdt α_f=0.1 (force)", codec("pd", 0.1), codec("gbdt", alpha=0.1))]
    if train is not None:
        try:
            from .cluster import StreamingClusterCodec, require

            require()
            book = StreamingClusterCodec(n_clusters=7, n_sent=2, receiver="hold",
                                         signal="force").fit(train.signal("force")).codebook_
            rows.append(("k-means K=7 TC=2 (force)", codec("pd", 0.1), codec("cluster", codebook=book)))
        except _rs.ConfigError as e:
            if not _WARNED:
                print(f"kinred reproduce: the loop study runs without the cluster codec: {e}", file=sys.stderr)
                _WARNED.append(True)
    return rows


def _json(v: float) -> Any:
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return float(v)


def loop_study(datasets: Sequence[tuple[str, str, Recording, Optional[Recording]]],
               seed: int = 0) -> list[dict[str, Any]]:
    """Every codec of :func:`study_codecs` over delay 0–100 ms (no loss) and loss 0–20 % (no
    delay) on each (name, material, track, codebook training recording), both directions alike,
    the hand a position source."""
    out = []
    grid = [(d, 0.0) for d in STUDY_DELAYS_MS] + [(0.0, p) for p in STUDY_LOSSES if p > 0]
    for name, material, track, train in datasets:
        for label, pc, fc in study_codecs(train):
            for delay, loss in grid:
                fwd = Channel(delay_ms=delay, loss=loss, seed=seed)
                bwd = Channel(delay_ms=delay, loss=loss, seed=seed + 1)
                r = run_loop(track, material, position_codec=pc, force_codec=fc, forward=fwd, backward=bwd,
                             refresh_ms=REFRESH_MS if label == REFRESHED else None)
                m, s = r["metrics"], r["stats"]
                out.append({"dataset": name, "codec": label, "delay_ms": delay, "loss": loss,
                            "position_rate": m["position_rate"], "force_rate": m["force_rate"],
                            "hpw_psnr": _json(m["hpw_psnr"]), "hpw_psnr_aligned": _json(m["hpw_psnr_aligned"]),
                            "tracking_rms_mm": m["tracking_rms_mm"], "tracking_max_mm": m["tracking_max_mm"],
                            "finite": m["finite"], "force_latency_ms": s["force_latency_ms"],
                            "position_lost": s["forward"]["lost"], "force_lost": s["backward"]["lost"]})
    return out


def udp_demo(seconds: float = 2.0, delay_ms: float = 20.0, loss: float = 0.05) -> dict[str, Any]:
    """Both ends over UDP on loopback for ``seconds`` of marble tapping, in two threads of this
    process (each end releases the GIL), the emulator adding ``delay_ms`` and ``loss`` to each
    end's outgoing datagrams; returns both ends' reports."""
    import threading

    rec = simulate("marble", "tap", seconds, 7)
    x, v = _track(rec)
    ch = [Channel(delay_ms=delay_ms, jitter_ms=1.0, loss=loss, seed=s).to_dict() for s in (1, 2)]
    pc, fc = codec("pd", 0.1), codec("pd", 0.1)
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
    result.update(seconds=seconds, delay_ms=delay_ms, loss=loss)
    return result


def _finite_db(v: Any, cap: float = 100.0) -> float:
    if isinstance(v, str):
        return cap if v == "inf" else math.nan
    return min(float(v), cap)


def fig_loop(rows: Sequence[dict[str, Any]], dataset: str, path: Any) -> None:
    """HPW-PSNR (felt against the TOP's force) and tracking error against delay; HPW-PSNR and
    the force packet rate against loss; one line per codec."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rs = [r for r in rows if r["dataset"] == dataset]
    codecs = list(dict.fromkeys(r["codec"] for r in rs))
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    for i, c in enumerate(codecs):
        col = f"C{i}"
        d = [r for r in rs if r["codec"] == c and r["loss"] == 0]
        ls = [r for r in rs if r["codec"] == c and r["delay_ms"] == 0]
        xd = [r["delay_ms"] for r in d]
        ax[0, 0].plot(xd, [_finite_db(r["hpw_psnr"]) for r in d], "o-", color=col, label=c)
        ax[0, 0].plot(xd, [_finite_db(r["hpw_psnr_aligned"]) for r in d], "x:", color=col)
        ax[0, 1].plot(xd, [r["tracking_rms_mm"] for r in d], "o-", color=col, label=c)
        xl = [100 * r["loss"] for r in ls]
        ax[1, 0].plot(xl, [_finite_db(r["hpw_psnr"]) for r in ls], "o-", color=col, label=c)
        ax[1, 1].plot(xl, [100 * r["force_rate"] for r in ls], "o-", color=col, label=f"{c}: force")
        ax[1, 1].plot(xl, [100 * r["position_rate"] for r in ls], "x:", color=col)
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _db(v: Any) -> str:
    if isinstance(v, str):
        return "+∞" if v == "inf" else "−∞"
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.1f}"


def _at(rows: Sequence[dict[str, Any]], ds: str, codec: str, delay: float, loss: float, key: str) -> Any:
    for r in rows:
        if (r["dataset"], r["codec"], r["delay_ms"], r["loss"]) == (ds, codec, delay, loss):
            return r[key]
    return None


def _loop_reading(rows: Sequence[dict[str, Any]]) -> list[str]:
    """What the tables say, with the numbers read from them (first dataset unless named)."""
    names = list(dict.fromkeys(r["dataset"] for r in rows))
    if not names:
        return []
    ds, last = names[0], names[-1]
    codecs = list(dict.fromkeys(r["codec"] for r in rows))
    hi = max(STUDY_DELAYS_MS)
    worst = max(STUDY_LOSSES)
    pd, folp, lstm, raw = "pd-zoh k=0.1", "pd-folp k=0.1", "lstm (streaming)", "raw"

    def db(codec: str, delay: float, loss: float, key: str = "hpw_psnr", d: str = ds) -> str:
        return _db(_at(rows, d, codec, delay, loss, key))

    def pct(codec: str, delay: float, loss: float, key: str, d: str = ds) -> str:
        v = _at(rows, d, codec, delay, loss, key)
        return "—" if v is None else f"{100 * v:.1f} %"

    def mm(codec: str, delay: float, d: str = ds) -> str:
        v = _at(rows, d, codec, delay, 0.0, "tracking_rms_mm")
        return "—" if v is None else f"{v:.2f} mm"

    out = ["**How to read it** (numbers from the tables above).\n",
           f"- *Delay dominates what is felt.* On {ds}, same-tick HPW-PSNR falls from {db(raw, 0, 0)} dB "
           f"(raw) and {db(pd, 0, 0)} dB (PD + ZOH) at 0 ms to {db(raw, hi, 0)} and {db(pd, hi, 0)} dB at "
           f"{hi:g} ms: the codecs' differences vanish under latency. The aligned column does not move with a "
           "constant delay: the codec makes the same errors, they only arrive later.",
           f"- *Tracking error grows with delay and not with the codec*: {mm(pd, 0)} at 0 ms, {mm(pd, hi)} at "
           f"{hi:g} ms on {ds} ({mm(pd, hi, last)} on {last}, which moves more), the same for every row, raw "
           "included: PD on velocity with eq. 2.7 recovery (53–74 % of ticks sent) tracks as well as sending "
           "every tick.",
           f"- *PD + ZOH degrades gracefully under loss*: {db(pd, 0, 0)} → {db(pd, 0, worst)} dB at "
           f"{100 * worst:g} % loss on {ds}, {db(pd, 0, 0, d=last)} → {db(pd, 0, worst, d=last)} dB on {last}; "
           f"its force packet rate rises ({pct(pd, 0, 0, 'force_rate')} → {pct(pd, 0, worst, 'force_rate')}) "
           "because a lossy command makes the probe, and so the contact force, move in jumps.",
           f"- *PD + FOLP does not survive loss without a refresh*: {db(folp, 0, 0)} dB loss-free, "
           f"{db(folp, 0, 0.05)} dB at 5 % on {ds} ({db(folp, 0, 0.1, d=last)} dB at 10 % and "
           f"{db(folp, 0, worst, d=last)} dB at {100 * worst:g} % on {last}). After a lost packet the OP "
           "extrapolates a line the TOP does not know of, and the TOP, predicting what it believes the OP "
           "shows, sees no reason to send: the error grows until the next packet, where ZOH's stays bounded "
           "by the change since the last one. A periodic refresh, which the thesis does not have, repairs "
           f"it: with both streams sending at least every {REFRESH_MS:g} ms, PD + FOLP keeps "
           f"{db(REFRESHED, 0, 0.05)} dB at 5 % and {db(REFRESHED, 0, worst)} dB at {100 * worst:g} % loss "
           f"for {pct(REFRESHED, 0, 0, 'force_rate')} of force ticks loss-free (against "
           f"{pct(folp, 0, 0, 'force_rate')} without).",
    ]
    if lstm in codecs:
        out.append(f"- *The streaming LSTM* sends {pct(lstm, 0, 0, 'force_rate')} of force ticks against PD's "
                   f"{pct(pd, 0, 0, 'force_rate')} for {db(lstm, 0, 0)} dB against {db(pd, 0, 0)} dB on {ds}; its "
                   f"OP→TOP decisions on velocity are PD's ({pct(lstm, 0, 0, 'position_rate')} of ticks).")
    sae = next((c for c in codecs if c.startswith("sae")), None)
    if sae:
        out.append(f"- *The autoencoder* sends a 2-value code every tick (100 % of ticks, 16 payload bytes instead "
                   f"of 24): {db(sae, 0, 0)} dB on {ds}, {db(sae, 0, 0, d=last)} dB on {last}. The shipped network "
                   "was trained on simulated foam tapping, where the force is mostly normal; in dragging the "
                   "three components vary independently and two values cannot hold them. Under loss the OP "
                   f"holds the last decoded sample ({db(sae, 0, worst)} dB at {100 * worst:g} % on {ds}).")
    gb = next((c for c in codecs if c.startswith("gbdt")), None)
    if gb:
        out.append(f"- *The GBDT predictive scheme* (eq. 2.64–2.66, floor 0 as the thesis) updates on "
                   f"{pct(gb, 0, 0, 'force_rate')} of ticks on {ds} and {pct(gb, 0, 0, 'force_rate', d=last)} on "
                   f"{last}: the model, trained on simulated marble tapping, rarely predicts the closed loop's "
                   "force within 10 % (and never the exact 0 of free air), so it sends almost every sample, "
                   f"and its HPW-PSNR ({db(gb, 0, 0)} dB) is that of sending everything. Under loss the OP shows "
                   f"its own poor prediction instead ({db(gb, 0, worst)} dB at {100 * worst:g} % on {ds}, "
                   f"{db(gb, 0, worst, d=last)} dB on {last}). Issue 4 found the same open-loop (docs/gbdt.md).")
    km = next((c for c in codecs if c.startswith("k-means")), None)
    if km:
        out.append(f"- *The k-means codec* (the two largest clusters sent, the rest held) sends "
                   f"{pct(km, 0, 0, 'force_rate')} of force ticks for {db(km, 0, 0)} dB on {ds} and "
                   f"{pct(km, 0, 0, 'force_rate', d=last)} for {db(km, 0, 0, d=last)} dB on {last}: the largest "
                   "clusters are where the force changes least (rest, free air), so it sends what the "
                   "receiver could have held and holds what it should have sent.")
    out.append("")
    return out


def loop_markdown(rows: Sequence[dict[str, Any]], exact: bool, udp: Optional[dict[str, Any]],
                  udp_missing: str = "") -> str:
    """The report's section on the closed loop."""
    L = ["## The closed loop: codecs under delay and loss (issue 7)\n",
         "The thesis draws its codecs inside a bilateral system (Fig. 2.6, 2.9) but evaluates them open-loop "
         "on recordings; it gives no closed-loop figure to set beside these. Here the OP codes the master's "
         "position and velocity (the trigger looks at velocity, the TOP recovers position by eq. 2.7), the TOP's "
         "probe follows under a PD position controller (0.1 kg, 3000 N/m, 30 N·s/m) on the simulator's material, "
         "and the TOP codes the force it measures back to the OP (docs/teleop.md). The hand is a position source "
         "(the simulated operator's measured track), both directions get the same seeded channel, 60 s per run. "
         "*HPW-PSNR* compares the force the operator feels with the force the TOP measured at the same tick, so "
         "it counts latency as error; *aligned* shifts the felt force back by the loop's nominal lag (one tick "
         "plus the one-way delay), which leaves the codec's and the channel's distortion. *Tracking* is the RMS "
         "distance between the master and the TOP probe at the same tick.\n",
         f"**Check:** over a transparent channel PD at k = 0 (with a zero drift bound) gives the uncoded loop "
         f"bit for bit: **{'yes' if exact else 'NO'}** (tested in CI, with and without the arm impedance).\n"]
    for ds in dict.fromkeys(r["dataset"] for r in rows):
        L.append(f"### {ds}\n")
        L.append("| codec | delay ms | loss | OP→TOP packets/tick | TOP→OP packets/tick | HPW-PSNR dB | aligned dB | "
                 "tracking RMS mm | max mm |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        for r in (r for r in rows if r["dataset"] == ds):
            L.append(f"| {r['codec']} | {r['delay_ms']:g} | {100 * r['loss']:g} % | {100 * r['position_rate']:.1f} % | "
                     f"{100 * r['force_rate']:.1f} % | {_db(r['hpw_psnr'])} | {_db(r['hpw_psnr_aligned'])} | "
                     f"{r['tracking_rms_mm']:.2f} | {r['tracking_max_mm']:.2f} |")
        L.append("")
    L.extend(_loop_reading(rows))
    if udp is not None:
        o, t = udp["op"], udp["top"]
        L.append(f"**The two ends over UDP** (in two threads of this process, on loopback; "
                 f"{udp['seconds']:g} s of marble tapping, PD k = 0.1 both ways, each end's emulator adding "
                 f"{udp['delay_ms']:g} ms ± 1 ms and {100 * udp['loss']:g} % loss): "
                 f"OP sent {o['sent']} position packets, TOP received {t['received']['accepted']} + "
                 f"{t['received']['stale']} late, emulator lost {o['channel']['lost']}; TOP sent {t['sent']} force "
                 f"packets, OP received {o['received']['accepted']} + {o['received']['stale']} late, lost "
                 f"{t['channel']['lost']}. One-way latency OP→TOP median {t['latency_ms']['median']:.2f} ms "
                 f"(p99 {t['latency_ms']['p99']:.2f}), TOP→OP median {o['latency_ms']['median']:.2f} ms "
                 f"(p99 {o['latency_ms']['p99']:.2f}); ticks more than 1 ms late: OP {o['overruns']}, TOP "
                 f"{t['overruns']}. As separate processes: `kinred serve-top` and `kinred run-op` "
                 "(docs/teleop.md).\n")
    elif udp_missing:
        L.append(f"**UDP run not made:** {udp_missing}\n")
    return "\n".join(L)


def uncoded_check(track: Recording, material: str) -> bool:
    """The check the report states: over a transparent channel, PD at k = 0 with a zero drift
    bound gives the uncoded loop bit for bit."""
    ref = run_loop(track, material, uncoded=True)
    k0 = run_loop(track, material, position_codec=codec("pd", 0.0), force_codec=codec("pd", 0.0), drift_m=0.0)
    return all(np.array_equal(ref[a], k0[a]) for a in ("master", "command", "probe", "force", "felt"))


# ---------------------------------------------------------------- the two processes

def _channel_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("channel emulator (on this end's outgoing datagrams)")
    g.add_argument("--delay-ms", type=float, default=0.0)
    g.add_argument("--jitter-ms", type=float, default=0.0)
    g.add_argument("--loss", type=float, default=0.0, help="Bernoulli loss probability")
    g.add_argument("--gilbert", type=float, nargs=4, metavar=("P_GB", "P_BG", "LOSS_GOOD", "LOSS_BAD"),
                   help="Gilbert-Elliott loss instead of --loss")
    g.add_argument("--reorder", type=float, default=0.0)
    g.add_argument("--reorder-gap-ms", type=float, default=2.0)
    g.add_argument("--duplicate", type=float, default=0.0)
    g.add_argument("--bandwidth-bps", type=float)
    g.add_argument("--channel-seed", type=int, default=0)


def _codec_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("codecs (both ends must agree)")
    g.add_argument("--position-codec", choices=[c for c in CODEC_NAMES if c in ("raw", "pd", "lstm", "cluster")],
                   default="pd")
    g.add_argument("--force-codec", choices=list(CODEC_NAMES), default="pd")
    g.add_argument("--k-position", type=float, default=0.1, help="PD deadband on velocity (default 0.1)")
    g.add_argument("--k-force", type=float, default=0.1, help="PD deadband on force (default 0.1)")
    g.add_argument("--codebook", help="codebook file for --force-codec cluster (kinred train codebook)")
    g.add_argument("--alpha", type=float, default=0.1, help="--force-codec gbdt: the force JND alpha_f (default 0.1)")
    g.add_argument("--refresh-ms", type=float,
                   help="send at least this often whatever the codec says (for lossy links; default: never)")


def _channel_of(a: argparse.Namespace) -> Channel:
    return Channel(delay_ms=a.delay_ms, jitter_ms=a.jitter_ms, loss=a.loss,
                   gilbert=tuple(a.gilbert) if a.gilbert else None, reorder=a.reorder,
                   reorder_gap_ms=a.reorder_gap_ms, duplicate=a.duplicate, bandwidth_bps=a.bandwidth_bps,
                   seed=a.channel_seed)


def _codecs_of(a: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    book = _rs.Codebook.load(a.codebook) if a.codebook else None
    if a.position_codec.startswith("cluster"):
        raise _rs.ConfigError("invalid position codec: the cluster codec is for force (--force-codec)")
    return (codec(a.position_codec, a.k_position, signal="velocity"),
            codec(a.force_codec, a.k_force, signal="force", codebook=book, alpha=a.alpha))


def _summary(role: str, r: dict[str, Any]) -> str:
    lat = r["latency_ms"]
    rx = r["received"]
    lines = [f"kinred {role}: {r['ticks']} ticks in {r['seconds']:.2f} s, {r['overruns']} overruns "
             f"(worst {r['max_late_ms']:.2f} ms late)",
             f"  sent {r['sent']} packets: emulator lost {r['channel']['lost']}, duplicated "
             f"{r['channel']['duplicated']}; {r['datagrams_out']} datagrams out, {r['send_errors']} send errors",
             f"  received: {rx['accepted']} accepted, {rx['stale']} late, {rx['duplicate']} duplicate, "
             f"{rx['malformed']} malformed, {r['foreign']} foreign; peer sent "
             f"{r['peer_sent'] if r['peer_sent'] is not None else 'unknown (no end packet)'}",
             f"  one-way latency ms: mean {lat['mean']:.3f}, median {lat['median']:.3f}, "
             f"p99 {lat['p99']:.3f}, max {lat['max']:.3f}"]
    if r["peer_sent"] is not None:
        lost = r["peer_sent"] - rx["accepted"] - rx["stale"]
        lines.append(f"  from the peer: sent {r['peer_sent']} = received {rx['accepted'] + rx['stale']} "
                     f"+ lost {lost}")
    return "\n".join(lines)


def cmd_serve_top(a: argparse.Namespace) -> int:
    pc, fc = _codecs_of(a)
    end = _rs.UdpEnd(f"{a.host}:{a.port}")
    print(f"kinred serve-top: listening on {end.address}", flush=True)
    r = _rs.serve_top(end, material=a.material, position_codec=pc, force_codec=fc,
                      channel=_channel_of(a).to_dict(), linger_s=a.wait, max_seconds=a.max_seconds,
                      refresh_ms=a.refresh_ms)
    print(json.dumps(r) if a.json else _summary("serve-top", r), flush=True)
    return 0


def cmd_run_op(a: argparse.Namespace) -> int:
    pc, fc = _codecs_of(a)
    rec = read_recording(a.input) if a.input else simulate(a.material, a.motion, a.seconds or 5.0, a.seed)
    x, v = _track(rec)
    if a.input and a.seconds is not None:
        n = max(1, int(round(a.seconds / rec.sample_interval())))
        x, v = np.ascontiguousarray(x[:n]), np.ascontiguousarray(v[:n])
    end = _rs.UdpEnd(f"{a.host}:0")
    r = _rs.run_op(end, a.connect, x, v, position_codec=pc, force_codec=fc, channel=_channel_of(a).to_dict(),
                   hand=a.hand, linger_s=a.wait, refresh_ms=a.refresh_ms)
    if r["received"]["accepted"] == 0:
        # a live teleoperator sends at least its first force sample and its end packet
        raise _rs.ConfigError(f"invalid peer: no packet from the teleoperator at {a.connect} "
                              f"({r['sent']} sent, {r['received']['malformed']} malformed received)")
    print(json.dumps(r) if a.json else _summary("run-op", r), flush=True)
    return 0


def add_commands(sub: Any) -> None:
    """``kinred serve-top`` and ``kinred run-op``."""
    from .recording import MATERIALS, MOTIONS

    t = sub.add_parser("serve-top", help="the teleoperator end over UDP: waits for an operator, runs its loop at "
                                         "1 kHz until the operator's end packet, prints packets and latency")
    t.add_argument("--host", default="127.0.0.1")
    t.add_argument("--port", type=int, default=0, help="UDP port (0: a free one, printed)")
    t.add_argument("--material", choices=list(MATERIALS), default="marble")
    t.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the operator (default 30)")
    t.add_argument("--max-seconds", type=float, default=3600.0)
    t.add_argument("--json", action="store_true")
    _codec_args(t)
    _channel_args(t)
    t.set_defaults(func=cmd_serve_top)

    o = sub.add_parser("run-op", help="the operator end over UDP: follows a track (simulated, or --input) at "
                                      "1 kHz against a serve-top, prints packets and latency")
    o.add_argument("--connect", required=True, help="the serve-top's host:port")
    o.add_argument("--host", default="127.0.0.1", help="local address to bind")
    o.add_argument("--input", help="a recording with a 3-DoF position track (default: simulate)")
    o.add_argument("--material", choices=list(MATERIALS), default="marble", help="simulated track's material")
    o.add_argument("--motion", choices=list(MOTIONS), default="tap")
    o.add_argument("--seconds", type=float, help="track length (default 5 s simulated, or the whole --input)")
    o.add_argument("--seed", type=int, default=0)
    o.add_argument("--hand", choices=["track", "impedance"], default="track")
    o.add_argument("--wait", type=float, default=2.0, help="seconds to wait for the TOP's end packet")
    o.add_argument("--json", action="store_true")
    _codec_args(o)
    _channel_args(o)
    o.set_defaults(func=cmd_run_op)
