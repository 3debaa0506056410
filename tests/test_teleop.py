"""The closed loop, the packet format, the UDP ends and the many-sessions run (issue 7)."""

import json
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib

import numpy as np
import pytest
from cli_run import kinred

import kinred_rs as kr
from kinred_rs import teleop as tp


@pytest.fixture(scope="module")
def marble_tap() -> kr.Recording:
    return kr.simulate("marble", "tap", 8.0, seed=11)


# ---------------------------------------------------------------- the loop in simulated time

def test_k_zero_over_a_transparent_channel_is_the_uncoded_loop(marble_tap, marble_drag):
    for rec, material in ((marble_tap, "marble"), (marble_drag, "wood")):
        ref = tp.run_loop(rec, material, uncoded=True)
        assert ref["force"][:, 2].max() > 0.5, "the probe presses"
        raw = tp.run_loop(rec, material)
        k0 = tp.run_loop(rec, material, position_codec=tp.codec("pd", 0.0), force_codec=tp.codec("pd", 0.0),
                         drift_m=0.0)
        for run in (raw, k0):
            for a in ("master", "command", "probe", "force", "felt"):
                assert np.array_equal(run[a], ref[a]), a
        assert tp.uncoded_check(rec, material)


def test_the_uncoded_loop_against_numpy(marble_tap):
    # An independent computation of the probe's controller and the felt lag: a point mass under
    # Kp = 3000 N/m, Kd = 30 N*s/m, m = 0.1 kg, pushed by the force the TOP measured (within the
    # 1 mN the sensor rounds to), semi-implicit Euler; the operator feels it one tick later.
    ref = tp.run_loop(marble_tap, "marble", uncoded=True)
    x, v = marble_tap.position, marble_tap.velocity
    probe = ref["probe"]
    assert np.array_equal(ref["felt"][1:], ref["force"][:-1]) and not ref["felt"][0].any()
    pv = np.diff(probe, axis=0) / 1e-3  # the Euler step's velocity after each tick
    acc = (3000.0 * (x[1:-1] - probe[1:-1]) + 30.0 * (v[1:-1] - pv[:-1]) + ref["force"][1:-1]) / 0.1
    predicted = probe[1:-1] + 1e-3 * (pv[:-1] + 1e-3 * acc)
    # the sensor's 0.5 mN rounding moves the probe by at most Ts^2 * 0.5e-3 / m = 5e-9 m
    assert np.abs(predicted - probe[2:]).max() < 6e-9


def test_a_loss_free_pd_loop_keeps_every_received_sample_in_its_deadband(marble_drag):
    k = 0.1
    r = tp.run_loop(marble_drag, "marble", position_codec=tp.codec("pd", k), force_codec=tp.codec("pd", k))
    felt, force = r["felt"][1:], r["force"][:-1]
    err = np.linalg.norm(force - felt, axis=1)
    assert (err <= k * np.linalg.norm(felt, axis=1)).all()
    m = r["metrics"]
    assert 0 < m["force_rate"] < 0.5 and 0 < m["position_rate"] < 1 and m["finite"]


def test_twenty_percent_loss_with_reordering_and_duplicates_stays_finite_and_resyncs(marble_tap):
    bad = dict(delay_ms=15.0, jitter_ms=4.0, loss=0.2, reorder=0.2, reorder_gap_ms=5.0, duplicate=0.1)
    for fc, hand in ((tp.codec("pd", 0.1), "track"), (tp.codec("pd-folp", 0.1), "impedance"),
                     (tp.codec("lstm"), "track")):
        r = tp.run_loop(marble_tap, "marble", position_codec=tp.codec("pd", 0.1), force_codec=fc,
                        forward=tp.Channel(**bad, seed=3), backward=tp.Channel(**bad, seed=4), hand=hand)
        m, s = r["metrics"], r["stats"]
        assert m["finite"] and np.isfinite(m["hpw_psnr"]) and np.isfinite(r["felt"]).all()
        for rx in (s["position_received"], s["force_received"]):
            assert rx["stale"] > 0 and rx["gaps"] > 0 and rx["malformed"] == 0
        assert s["forward"]["lost"] / s["forward"]["sent"] == pytest.approx(0.2, abs=0.05)
        # on each tick a force packet is decoded, the operator feels the TOP's force of its tick
        ticks = np.flatnonzero(r["force_decoded_us"] >= 0)
        assert len(ticks) > 10
        src = r["force_decoded_us"][ticks] // 1000
        assert np.array_equal(r["felt"][ticks], r["force"][src])


def test_the_learned_force_codecs_plug_in(marble_tap):
    # the autoencoder: a code every tick, decoded at the OP (one tick later, loss-free)
    sae = tp.run_loop(marble_tap, "marble", position_codec=tp.codec("pd"), force_codec=tp.codec("sae"))
    assert sae["metrics"]["force_rate"] == 1.0
    ae = kr.Autoencoder.load(str(kr.drt.default_sae_path("force")))
    back = ae.decode(ae.encode(np.ascontiguousarray(sae["force"][:-1])))
    assert np.allclose(sae["felt"][1:], back, rtol=0, atol=1e-12)
    # the predictive scheme: on a tick without an update the operator feels the shipped model's
    # prediction from the master's previous state (LightGBM's dumps evaluated by the core)
    g = tp.run_loop(marble_tap, "marble", position_codec=tp.codec("pd"), force_codec=tp.codec("gbdt", floor=0.3))
    fm = kr.gbdt.default_force_model()
    pred = fm.predict(np.hstack([g["master"][:-1], marble_tap.velocity[:-1]]))
    quiet = ~g["force_flags"][:-1]
    assert 0.05 < quiet.mean() < 0.99, quiet.mean()
    assert np.allclose(g["felt"][1:][quiet], pred[quiet], rtol=0, atol=1e-12)
    for name in ("sae", "gbdt"):
        with pytest.raises(kr.ConfigError, match="force only"):
            tp.run_loop(marble_tap, "marble", position_codec=tp.codec(name))


def test_a_refresh_bounds_the_silence(marble_tap):
    r = tp.run_loop(marble_tap, "marble", position_codec=tp.codec("pd"), force_codec=tp.codec("pd-folp"),
                    refresh_ms=15)
    for flags in (r["position_flags"], r["force_flags"]):
        gaps = np.diff(np.flatnonzero(flags))
        assert gaps.max() <= 15
    with pytest.raises(kr.ConfigError, match="refresh"):
        tp.run_loop(marble_tap, "marble", refresh_ms=0)


def test_the_channel_is_seeded(marble_tap):
    ch = dict(delay_ms=5.0, jitter_ms=2.0, loss=0.1, reorder=0.1, duplicate=0.05)
    runs = [tp.run_loop(marble_tap, "marble", position_codec=tp.codec("pd"), force_codec=tp.codec("pd"),
                        forward=tp.Channel(**ch, seed=s), backward=tp.Channel(**ch, seed=s + 1)) for s in (1, 1, 2)]
    assert np.array_equal(runs[0]["felt"], runs[1]["felt"])
    assert not np.array_equal(runs[0]["felt"], runs[2]["felt"])


def test_bad_loop_settings_are_clear_errors(marble_tap):
    with pytest.raises(kr.ConfigError, match="position codec"):
        tp.run_loop(marble_tap, "marble", position_codec=tp.codec("pd-folp"))
    with pytest.raises(kr.ConfigError, match="unknown codec"):
        tp.codec("zip")
    with pytest.raises(kr.ConfigError, match="codebook"):
        tp.codec("cluster")
    with pytest.raises(kr.ConfigError, match="loss"):
        tp.run_loop(marble_tap, "marble", forward=tp.Channel(loss=1.5))
    with pytest.raises(kr.ConfigError, match="material"):
        tp.run_loop(marble_tap, "granite")
    with pytest.raises(kr.ConfigError, match="hand"):
        tp.run_loop(marble_tap, "marble", hand="robot")
    bad = kr.Recording(marble_tap.time, None, marble_tap.velocity, marble_tap.position.copy())
    bad.position[5, 1] = np.nan
    with pytest.raises(kr.InputError):
        tp.run_loop(bad, "marble")
    lever = kr.read_lever_log("foam")
    with pytest.raises(kr.InputError, match="3-DoF"):
        tp.run_loop(lever, "marble")


# ---------------------------------------------------------------- packets

def _reference_packet(codec_id, seq, stamp, values, flags=0):
    """The packet of docs/packet.md built with struct and zlib, independently of the core."""
    body = b"KR" + struct.pack("<BBBBIQ", 1, codec_id, len(values) // (2 if flags & 1 else 1), flags, seq, stamp)
    body += struct.pack(f"<{len(values)}d", *values)
    return body + struct.pack("<I", zlib.crc32(body))


def test_packets_match_an_independent_encoder():
    v = np.array([0.25, -1.5, 3.0])
    assert kr.write_packet("pd", 7, 123456, v) == _reference_packet(1, 7, 123456, v)
    pv = np.arange(6.0)
    got = kr.write_packet("raw", 2**32 - 1, 5, pv, with_velocity=True, end=True)
    assert got == _reference_packet(7, 2**32 - 1, 5, pv, flags=3)
    h, values = kr.read_packet(got)
    assert (h.codec, h.dof, h.with_velocity, h.end, h.sequence, h.timestamp_us) == ("raw", 3, True, True,
                                                                                 2**32 - 1, 5)
    assert values == tuple(pv) and "sequence=4294967295" in repr(h)
    assert kr.write_packet("pd", 7, 123456, (0.25, -1.5, 3.0)) == _reference_packet(1, 7, 123456, v)


@pytest.mark.parametrize("mutate, field", [
    (lambda b: b[:10], "length"),
    (lambda b: b"XX" + b[2:], "magic"),
    (lambda b: b[:2] + b"\x09" + b[3:], "version"),
    (lambda b: b[:3] + b"\x63" + b[4:], "codec"),
    (lambda b: b[:4] + b"\x00" + b[5:], "dof"),
    (lambda b: b[:5] + b"\x80" + b[6:], "flags"),
    (lambda b: b + b"\x00", "length"),
    (lambda b: b[:20] + bytes([b[20] ^ 1]) + b[21:], "crc"),
])
def test_malformed_packets_raise_packet_error_naming_the_field(mutate, field):
    good = kr.write_packet("pd", 1, 1000, np.array([1.0, 2.0, 3.0]))
    with pytest.raises(kr.PacketError, match=field):
        kr.read_packet(mutate(good))
    nan = _reference_packet(1, 1, 0, [1.0, float("nan"), 0.0])
    with pytest.raises(kr.PacketError, match="payload"):
        kr.read_packet(nan)
    with pytest.raises(kr.PacketError, match="not finite"):
        kr.write_packet("pd", 0, 0, np.array([np.inf, 0.0, 0.0]))


def test_the_receiver_drops_and_counts(rng):
    r = kr.PacketReceiver("pd")
    pkt = {s: kr.write_packet("pd", s, s * 1000, np.array([s, 0.0, 0.0])) for s in range(6)}
    got = [r.accept(pkt[s]) for s in (0, 2, 1, 2, 5, 4)]
    assert [g[0].sequence if g else None for g in got] == [0, 2, None, None, 5, None]
    for _ in range(1000):
        assert r.accept(rng.integers(0, 256, rng.integers(0, 80), dtype=np.uint8).tobytes()) is None
    assert r.accept(kr.write_packet("lstm", 9, 0, np.zeros(3))) is None  # another stream's codec
    assert r.stats == {"accepted": 3, "stale": 2, "duplicate": 1, "malformed": 1001, "gaps": 3,
                       "mismatch": "another codec"}


# ---------------------------------------------------------------- many sessions

def test_sessions_decode_as_one_stream_for_any_thread_count(foam_tap):
    f = foam_tap.force
    one = tp.run_sessions("pd", f, 1, len(f))
    flags, recon = kr.deadband_codec(f, 0.1)
    assert one["packets"] == flags.sum() == one["accepted"]
    assert one["checksum"] == pytest.approx(recon.sum(), rel=1e-12)
    a, b = (tp.run_sessions("pd", f, 501, 300, threads=t) for t in (1, 2))
    assert a["compact"] and a["packets"] == b["packets"]
    assert a["checksum"] == pytest.approx(b["checksum"], rel=1e-12)
    folp = kr._kinred_rs.run_sessions(tp.codec("pd-folp"), f, 10, 100, 1)
    assert not folp["compact"] and folp["packets"] > 0
    lstm = tp.run_sessions("lstm", f, 3, 200)
    assert lstm["packets"] > 0 and not lstm["compact"]
    with pytest.raises(kr.ConfigError):
        tp.run_sessions("pd", f, 0, 10)


# ---------------------------------------------------------------- two processes over UDP

def _serve(*args):
    p = subprocess.Popen([sys.executable, "-m", "kinred_rs.cli", "serve-top", "--port", "0", "--json", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = p.stdout.readline()
    assert "listening on" in first, p.stderr.read()
    return p, first.split()[-1]


def test_the_udp_pair_accounts_for_every_packet_each_way():
    lossy = ["--loss", "0.1", "--delay-ms", "5", "--jitter-ms", "1", "--reorder", "0.05", "--duplicate", "0.05"]
    top, addr = _serve("--material", "marble", "--channel-seed", "1", *lossy)
    host, port = addr.rsplit(":", 1)
    stop = threading.Event()

    def garbage():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            while not stop.is_set():
                s.sendto(b"KR\x01\x01\x03\x00 garbage", (host, int(port)))
                time.sleep(0.05)

    g = threading.Thread(target=garbage)
    g.start()
    try:
        op = kinred("run-op", "--connect", addr, "--material", "marble", "--motion", "tap", "--seconds", "3",
                    "--json", "--channel-seed", "2", *lossy)
    finally:
        stop.set()
        g.join()
    out, err = top.communicate(timeout=30)
    assert top.returncode == 0, err
    o, t = json.loads(op.stdout), json.loads(out.strip().splitlines()[-1])
    assert o["ticks"] == 3001 and t["ticks"] > 2900
    for tx, rx in ((o, t), (t, o)):
        assert rx["peer_sent"] == tx["sent"]
        received = rx["received"]["accepted"] + rx["received"]["stale"]
        assert tx["sent"] == received + tx["channel"]["lost"], (tx, rx)
        assert tx["channel"]["lost"] > 0 and rx["latency_ms"]["median"] >= 4.0
    assert t["foreign"] + t["received"]["malformed"] > 0
    check_tail(o, scheduled=o["ticks"] - 1)
    check_tail(t, scheduled=t["ticks"])
    for r in (o, t):
        assert r["spin_us"] == 0.0
        assert r["realtime"] == {"mode": "off", "fifo_priority": None, "memory_locked": False, "refused": []}


def check_tail(r, scheduled):
    """An end's tick timing agrees with itself: one lateness and one work time per scheduled
    tick (every tick but the OP's end tick), percentiles in order, the bins summing to the
    count and holding the maximum, overruns only when the worst exceeds the period."""
    tail = r["tail"]
    assert tail["period_us"] == 1000.0
    for h in (tail["lateness_us"], tail["work_us"]):
        assert h["count"] == scheduled
        assert 0 <= h["p50"] <= h["p99"] <= h["p99_9"] <= h["max"]
        assert sum(c for _, _, c in h["bins"]) == scheduled
        assert all(lo <= hi for lo, hi, _ in h["bins"]) and h["bins"][-1][0] <= h["max"] <= h["bins"][-1][1]
        # the bins are ordered and disjoint
        assert all(a[1] < b[0] for a, b in zip(h["bins"], h["bins"][1:], strict=False))
    assert r["max_late_ms"] == tail["lateness_us"]["max"] / 1e3
    assert (tail["overruns"] > 0) == (tail["lateness_us"]["max"] > 1000) and r["overruns"] == tail["overruns"]
    assert (tail["work_overruns"] > 0) == (tail["work_us"]["max"] > 1000)


def test_the_human_summary_has_the_tail_block():
    top, addr = _serve("--spin-us", "150")
    op = kinred("run-op", "--connect", addr, "--seconds", "0.5", "--spin-us", "150")
    out, err = top.communicate(timeout=30)
    assert top.returncode == 0, err
    t = json.loads(out.strip().splitlines()[-1])
    check_tail(t, scheduled=t["ticks"])
    assert t["spin_us"] == 150.0
    lines = op.stdout.splitlines()
    timing = next(line for line in lines if line.strip().startswith("tick timing µs over 500 scheduled ticks"))
    for word in ("lateness p50", "p99 ", "p99.9", "max", "work p50"):
        assert word in timing, timing
    assert any("started more than a period late" in line and "spin 150 µs, default scheduler" in line
               for line in lines), lines


@pytest.mark.parametrize("args, says", [
    (["--spin-us", "-5"], "invalid spin_us: must be >= 0 and below the period (1000 µs), got -5"),
    (["--spin-us", "1000"], "invalid spin_us: must be >= 0 and below the period (1000 µs), got 1000"),
    (["--spin-us", "nan"], "invalid spin_us"),
    (["--realtime", "--rt-priority", "0"], "invalid realtime_priority: must be in [1, 99], got 0"),
    (["--realtime=require", "--rt-priority", "100"], "invalid realtime_priority: must be in [1, 99], got 100"),
])
def test_bad_tail_options_are_one_line(args, says):
    for cmd in (["serve-top", "--port", "0", "--wait", "0.3"],
                ["run-op", "--connect", "127.0.0.1:9", "--seconds", "0.2"]):
        p = kinred(*cmd, *args, ok=False)
        assert p.returncode == 2 and p.stderr.strip().count("\n") == 0, p.stderr
        assert p.stderr.startswith(f"kinred: error: {says}"), p.stderr
        assert "Traceback" not in p.stderr


def _unprivileged():
    """A command prefix that runs a child without CAP_SYS_NICE and CAP_IPC_LOCK (root: dropped
    from the bounding set by util-linux's setpriv) and with RLIMIT_RTPRIO 0 and RLIMIT_MEMLOCK
    64 KiB (prlimit): the kernel then refuses SCHED_FIFO and mlockall for real."""
    import os
    import shutil

    if not (shutil.which("setpriv") and shutil.which("prlimit")):
        pytest.skip("needs util-linux's setpriv and prlimit")
    drop = ["setpriv", "--bounding-set", "-sys_nice,-ipc_lock"] if os.geteuid() == 0 else []
    return [*drop, "prlimit", "--rtprio=0", "--memlock=65536"]


def test_realtime_refused_says_why_and_how_to_permit_it():
    cli = [*_unprivileged(), sys.executable, "-m", "kinred_rs.cli"]
    # require: one line, exit 2, before anything runs
    p = subprocess.run([*cli, "run-op", "--connect", "127.0.0.1:9", "--seconds", "0.2", "--realtime=require"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0, p.stderr
    assert p.stderr.startswith("kinred: error: invalid realtime: SCHED_FIFO priority 40 refused (Operation not "
                               "permitted"), p.stderr
    for part in ("CAP_SYS_NICE (missing)", "ulimit -r is 0", "setcap cap_sys_nice+ep", "; mlockall refused (",
                 "CAP_IPC_LOCK (missing)", "ulimit -l is 64 KiB", "ulimit -l"):
        assert part in p.stderr, part
    # try: a warning line per refusal before the run, the run goes on, the report says what was in effect
    top = subprocess.Popen([*cli, "serve-top", "--port", "0", "--json", "--realtime", "--rt-priority", "20"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = top.stdout.readline()
    assert "listening on" in first, top.stderr.read()
    kinred("run-op", "--connect", first.split()[-1], "--seconds", "0.3")
    out, err = top.communicate(timeout=30)
    assert top.returncode == 0, err
    warnings = err.strip().splitlines()
    assert len(warnings) == 2, err
    assert warnings[0].startswith("kinred serve-top: warning: SCHED_FIFO priority 20 refused")
    assert warnings[1].startswith("kinred serve-top: warning: mlockall refused")
    assert all(w.endswith("; going on without it") for w in warnings)
    t = json.loads(out.strip().splitlines()[-1])
    rt = t["realtime"]
    assert (rt["mode"], rt["fifo_priority"], rt["memory_locked"], len(rt["refused"])) == ("try", None, False, 2)
    check_tail(t, scheduled=t["ticks"])


def test_realtime_granted_where_permitted():
    import os

    if os.geteuid() != 0:
        pytest.skip("SCHED_FIFO and mlockall need root (or CAP_SYS_NICE and CAP_IPC_LOCK) here")
    top, addr = _serve("--realtime=require", "--rt-priority", "10")
    o = json.loads(kinred("run-op", "--connect", addr, "--seconds", "0.5", "--json", "--realtime=require").stdout)
    out, err = top.communicate(timeout=30)
    assert top.returncode == 0 and err == "", err
    t = json.loads(out.strip().splitlines()[-1])
    assert t["realtime"] == {"mode": "require", "fifo_priority": 10, "memory_locked": True, "refused": []}
    assert o["realtime"] == {"mode": "require", "fifo_priority": 40, "memory_locked": True, "refused": []}
    check_tail(o, scheduled=o["ticks"] - 1)


def test_udp_ends_fail_with_one_line():
    p = kinred("serve-top", "--port", "0", "--wait", "0.3", ok=False)
    assert p.returncode == 2 and p.stderr.strip().count("\n") == 0 and "no packet from an operator" in p.stderr
    p = kinred("run-op", "--connect", "not-an-address", "--seconds", "0.2", ok=False)
    assert p.returncode == 2 and "peer" in p.stderr and p.stderr.strip().count("\n") == 0
    # nobody listening: the operator runs, never hears from a teleoperator, and says so
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        free = s.getsockname()[1]
    p = kinred("run-op", "--connect", f"127.0.0.1:{free}", "--seconds", "0.3", "--wait", "0.2", ok=False)
    assert "no packet from the teleoperator" in p.stderr and p.stderr.strip().count("\n") == 0
    # mismatched codecs: the TOP drops every packet as another stream's and gives up
    top, addr = _serve("--wait", "1.5", "--position-codec", "raw")
    kinred("run-op", "--connect", addr, "--seconds", "0.3", "--wait", "0.2", ok=False)
    _, err = top.communicate(timeout=30)
    assert top.returncode == 2 and "no packet from an operator" in err
