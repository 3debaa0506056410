"""The bilateral loop, closed (issue 7): the operator side codes position and velocity, the
network carries packets, the teleoperator side recovers the command (eq. 2.7), follows it under a
position controller, touches the simulator's material and codes the force back.

Everything per tick runs in the Rust core (``kinred_core::teleop``); this module describes
codecs and channels, runs the loop in simulated time (:func:`run_loop`), runs many sessions
across cores (:func:`run_sessions`), and holds the CLI's ``kinred serve-top`` and
``kinred run-op`` (the two ends as processes over UDP). The report's delay/loss study is in
:mod:`kinred_rs.report.loop`, with its table and figure. See
docs/teleop.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import asdict, dataclass
from typing import Any, Optional

import numpy as np

from . import _kinred_rs as _rs
from . import jsonio
from ._kinred_rs import CodecSpec
from .codecs import SpecLike, parts, spec_of
from .recording import PathLike, Recording, read_recording, simulate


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


@dataclass
class Tdpa:
    """Settings of the time-domain passivity approach (kinred_core::teleop::tdpa, docs/teleop.md):
    the OP controller's largest damping (N·s/m), the input-energy growth that sends a packet for
    the energy alone (J), and the TOP's drift compensation gain (1/s, 0: off). None keeps the
    core's default (100 N·s/m, 0.1 mJ, 5 /s)."""

    max_damping: Optional[float] = None
    energy_step_j: Optional[float] = None
    drift_gain: Optional[float] = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


PASSIVITY = ("none", "tdpa")


def _passivity(passivity: Optional[str], tdpa: Optional[Tdpa]) -> tuple[str, Optional[dict[str, Any]]]:
    name = passivity or "none"
    if tdpa is not None and name != "tdpa":
        raise _rs.ConfigError(f"invalid passivity: TDPA settings given with passivity={name!r}")
    return name, tdpa.to_dict() if tdpa is not None else None


def codec(name: SpecLike, k: Optional[float] = None, *, signal: str = "force",
          model: Optional[_rs.LstmModel] = None, codebook: Optional[_rs.Codebook] = None,
          floor: Optional[float] = None, autoencoder: Optional[_rs.Autoencoder] = None, force_model: Any = None,
          alpha: Optional[float] = None) -> dict[str, Any]:
    """A codec for one stream of the loop: its spec (``name``: a :class:`CodecSpec`, its text
    form or an older name; ``kinred codecs``) and the models it needs. ``k`` and ``floor`` set
    PD's deadband (and ``floor`` the predictive scheme's tolerance), ``alpha`` the predictive
    scheme's α_f (eq. 2.66). ``lstm`` defaults to the shipped streaming model of ``signal``
    (velocity for the OP→TOP stream, force for the TOP→OP one); ``cluster`` needs a codebook
    (hold or FOLP receiver); ``sae`` defaults to the shipped force autoencoder; ``gbdt`` (the
    predictive scheme) to the shipped force model. The OP→TOP receiver is eq. 2.7, which holds
    velocity: the FOLP receivers, ``sae`` and ``gbdt`` are for force."""
    spec = CodecSpec(name) if not isinstance(name, CodecSpec) else name
    spec = spec_of(spec, k=k if spec.name == "pd" else None, floor=floor,
                   alpha=alpha if spec.name == "predictive" else None)
    if spec.name == "cluster" and codebook is None and spec.params["codebook"] == "none":
        raise _rs.ConfigError("invalid codec: the cluster codec needs a codebook (kinred train codebook)")
    return {"spec": spec, **parts(spec, signal, context="loop", model=model, codebook=codebook,
                                  autoencoder=autoencoder, force_model=force_model)}


def _track(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    if rec.position is None or rec.velocity is None or rec.position.shape[1] != 3:
        raise _rs.InputError("the loop needs a 3-DoF position track (and its velocity) in the recording")
    return np.ascontiguousarray(rec.position), np.ascontiguousarray(rec.velocity)


def run_loop(track: Recording, material: str, *, position_codec: Optional[dict[str, Any]] = None,
             force_codec: Optional[dict[str, Any]] = None, forward: Optional[Channel] = None,
             backward: Optional[Channel] = None, hand: str = "track", hand_stiffness: Optional[float] = None,
             drift_m: float = math.inf, refresh_ms: Optional[float] = None, uncoded: bool = False,
             passivity: Optional[str] = None, tdpa: Optional[Tdpa] = None,
             mcap: Optional[PathLike] = None) -> dict[str, Any]:
    """The closed loop over ``track``'s position/velocity against ``material``, in simulated
    time. Returns per-tick arrays (master, command, probe, force, felt; flags), ``stats``
    (packets, receivers, channels, latency), ``energy`` (the passivity observers' books per
    tick) and ``metrics`` (packet rates, HPW-PSNR of the felt force against the TOP's, tracking
    error, the channel's generated energy, oscillation, drift). Codecs default to raw (every
    tick), channels to transparent; ``hand`` is ``track`` (a position source), ``impedance``
    or ``light`` (a light grip); ``refresh_ms`` makes both streams send at least that often
    (for lossy links; the thesis has no refresh); ``passivity="tdpa"`` runs the time-domain
    passivity approach on both sides (settings in ``tdpa``); ``uncoded=True`` is the reference
    loop with no codec, packet or channel. ``mcap`` (a path) also writes the run as an MCAP
    file for Foxglove and PlotJuggler after it (:func:`kinred_rs.mcapio.write_loop`, topics in
    docs/mcap.md; needs the ``ros`` extra); the result is the same."""
    x, v = _track(track)
    fwd = forward or Channel()
    bwd = backward or Channel(seed=fwd.seed + 1)
    name, settings = _passivity(passivity, tdpa)
    if mcap is not None:
        from .mcapio import McapWriter

        McapWriter(mcap)  # the extra and the directory, checked before the run
    pc, fc = position_codec or codec("raw"), force_codec or codec("raw")
    run = _rs.teleop_loop(x, v, material=material, position_codec=pc, force_codec=fc, forward=fwd.to_dict(),
                          backward=bwd.to_dict(), hand=hand, hand_stiffness=hand_stiffness, drift_m=drift_m,
                          refresh_ms=refresh_ms, uncoded=uncoded, passivity=name, tdpa=settings)
    if mcap is not None:
        from .mcapio import write_loop

        info = {"material": material, "position_codec": str(pc["spec"]), "force_codec": str(fc["spec"]),
                "forward": fwd.to_dict(), "backward": bwd.to_dict(), "hand": hand, "uncoded": uncoded,
                "passivity": name, "refresh_ms": refresh_ms, "drift_m": "inf" if math.isinf(drift_m) else drift_m}
        write_loop(mcap, run, info=info)
    return run


def run_sessions(name: SpecLike, signal: np.ndarray, sessions: int, ticks: int, threads: int = 1,
                 k: Optional[float] = None, model: Optional[_rs.LstmModel] = None, stride: int = 3) -> dict[str, Any]:
    """``sessions`` independent coded force streams (``pd`` or ``lstm``, streaming) advanced
    tick by tick on ``threads`` threads (the GIL released); session i reads ``signal`` from
    sample ``i * stride`` on. Returns the throughput and the 1 kHz sessions one core sustains
    in real time."""
    spec = codec(name, k, signal="force", model=model)
    return _rs.run_sessions(spec, np.ascontiguousarray(signal, dtype=np.float64), sessions, ticks, threads, stride)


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
    g.add_argument("--position-codec", default="pd", metavar="SPEC",
                   help="the OP->TOP stream's codec (raw, pd, lstm; `kinred codecs` lists the options)")
    g.add_argument("--force-codec", default="pd", metavar="SPEC",
                   help="the TOP->OP stream's codec (raw, pd, pd-folp, lstm, cluster, sae, gbdt, ...)")
    g.add_argument("--k-position", type=float, default=None, help="PD deadband on velocity (default 0.1)")
    g.add_argument("--k-force", type=float, default=None, help="PD deadband on force (default 0.1)")
    g.add_argument("--codebook", help="codebook file for --force-codec cluster (kinred train codebook)")
    g.add_argument("--alpha", type=float, default=None, help="--force-codec gbdt: the force JND alpha_f (default 0.1)")
    g.add_argument("--refresh-ms", type=float,
                   help="send at least this often whatever the codec says (for lossy links; default: never)")
    g.add_argument("--passivity", choices=list(PASSIVITY), default="none",
                   help="tdpa: the time-domain passivity approach on this end (both ends must agree; docs/teleop.md)")


def _tail_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("the 1 kHz tail (docs/teleop.md)")
    g.add_argument("--spin-us", type=float, default=0.0, metavar="US",
                   help="sleep until US µs before each deadline, then busy-wait (default 0: sleep all the way; "
                        "the spin takes a core for US µs every period)")
    g.add_argument("--realtime", nargs="?", const="try", default="off", choices=["off", "try", "require"],
                   help="SCHED_FIFO for this end's thread and mlockall for the process; `--realtime` alone (try) "
                        "warns and goes on without what is refused, `--realtime=require` fails instead")
    g.add_argument("--rt-priority", type=int, default=_rs.REALTIME_PRIORITY, metavar="P",
                   help=f"the SCHED_FIFO priority, 1-99 (default {_rs.REALTIME_PRIORITY})")


def _tail_of(role: str, a: argparse.Namespace) -> dict[str, Any]:
    """The tail options as keyword arguments of the ends; under ``--realtime`` (try), what the
    system refuses is said on stderr before the run, not only in its report."""
    if a.realtime == "try":
        for line in _rs.realtime_refusals(a.rt_priority):
            print(f"kinred {role}: warning: {line}; going on without it", file=sys.stderr, flush=True)
    return {"spin_us": a.spin_us, "realtime": a.realtime, "realtime_priority": a.rt_priority}


def _channel_of(a: argparse.Namespace) -> Channel:
    return Channel(delay_ms=a.delay_ms, jitter_ms=a.jitter_ms, loss=a.loss,
                   gilbert=tuple(a.gilbert) if a.gilbert else None, reorder=a.reorder,
                   reorder_gap_ms=a.reorder_gap_ms, duplicate=a.duplicate, bandwidth_bps=a.bandwidth_bps,
                   seed=a.channel_seed)


def _codecs_of(a: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    book = _rs.Codebook.load(a.codebook) if a.codebook else None
    if CodecSpec(a.position_codec).name == "cluster":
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
    lines += _tail_lines(r)
    e = r["energy"]
    lines.append(f"  energy mJ (passivity {r['passivity']}): in {1e3 * e['input_j']:.3f}, "
                 f"out {1e3 * e['output_j']:.3f}, dissipated {1e3 * e['dissipated_j']:.3f}; "
                 f"the peer reported {1e3 * e['peer_input_j']:.3f} in")
    return "\n".join(lines)


def _tail_lines(r: dict[str, Any]) -> list[str]:
    t, rt = r["tail"], r["realtime"]

    def fig(h: dict[str, Any]) -> str:
        return f"p50 {h['p50']}, p99 {h['p99']}, p99.9 {h['p99_9']}, max {h['max']}"

    late, work = t["lateness_us"], t["work_us"]
    if rt["mode"] == "off":
        how = "default scheduler"
    else:
        got = [f"SCHED_FIFO {rt['fifo_priority']}"] if rt["fifo_priority"] is not None else []
        got += ["memory locked"] if rt["memory_locked"] else []
        how = f"realtime {rt['mode']}: " + (", ".join(got) or "nothing granted")
        how += f" ({len(rt['refused'])} refused)" if rt["refused"] else ""
    return [f"  tick timing µs over {late['count']} scheduled ticks of {t['period_us']:g}: "
            f"lateness {fig(late)}; work {fig(work)}",
            f"  {t['overruns']} started more than a period late, {t['work_overruns']} worked longer than a period; "
            f"spin {r['spin_us']:g} µs, {how}"]


def cmd_serve_top(a: argparse.Namespace) -> int:
    pc, fc = _codecs_of(a)
    tail = _tail_of("serve-top", a)
    end = _rs.UdpEnd(f"{a.host}:{a.port}")
    print(f"kinred serve-top: listening on {end.address}", flush=True)
    r = _rs.serve_top(end, material=a.material, position_codec=pc, force_codec=fc,
                      channel=_channel_of(a).to_dict(), linger_s=a.wait, max_seconds=a.max_seconds,
                      refresh_ms=a.refresh_ms, passivity=a.passivity, **tail)
    r["passivity"] = a.passivity
    print(jsonio.dumps(r) if a.json else _summary("serve-top", r), flush=True)
    return 0


def cmd_run_op(a: argparse.Namespace) -> int:
    pc, fc = _codecs_of(a)
    tail = _tail_of("run-op", a)
    rec = read_recording(a.input) if a.input else simulate(a.material, a.motion, a.seconds or 5.0, a.seed)
    x, v = _track(rec)
    if a.input and a.seconds is not None:
        n = max(1, int(round(a.seconds / rec.sample_interval())))
        x, v = np.ascontiguousarray(x[:n]), np.ascontiguousarray(v[:n])
    end = _rs.UdpEnd(f"{a.host}:0")
    r = _rs.run_op(end, a.connect, x, v, position_codec=pc, force_codec=fc, channel=_channel_of(a).to_dict(),
                   hand=a.hand, linger_s=a.wait, refresh_ms=a.refresh_ms, passivity=a.passivity, **tail)
    r["passivity"] = a.passivity
    if r["received"]["accepted"] == 0:
        # a live teleoperator sends at least its first force sample and its end packet
        why = r["received"]["mismatch"]
        raise _rs.ConfigError(f"invalid peer: no packet from the teleoperator at {a.connect} "
                              f"({r['sent']} sent, {r['received']['malformed']} malformed received"
                              + (f"; its packets were refused: {why})" if why else ")"))
    print(jsonio.dumps(r) if a.json else _summary("run-op", r), flush=True)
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
    _tail_args(t)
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
    o.add_argument("--hand", choices=["track", "impedance", "light"], default="track",
                   help="the operator's hand: a position source, an arm impedance, or a light grip (docs/teleop.md)")
    o.add_argument("--wait", type=float, default=2.0, help="seconds to wait for the TOP's end packet")
    o.add_argument("--json", action="store_true")
    _codec_args(o)
    _channel_args(o)
    _tail_args(o)
    o.set_defaults(func=cmd_run_op)
