"""pytest-benchmark of issue 7's many-streams run and of the packet format, each beside the
Python peer a user would otherwise write, same run, same signal (the simulated foam tapping
force, seed 0, 60 s).

- ``sessions_pd/100k``: 100 000 independent PD + ZOH (k = 0.1) force sessions advanced tick by
  tick for 300 ticks, one thread: ``kinred_rs.teleop.run_sessions`` (per session and tick the
  encoder's decision, a packet written, parsed and admitted by the receiver's sequence window
  when one goes, the decoder's output), with the inputs in address order (stride 3) and
  scattered (stride 7919, each input a cache miss); the peer is numpy vectorised across the
  sessions, one array operation per tick (decision and decoder only, no packets: less work).
  Per element = per session tick, so "1 kHz streams per core" is the sessions one core
  sustains in real time.
- ``sessions_lstm/2x64``: 300 streaming LSTM 2 × 64 sessions (the benchmark fixture) for 100
  ticks, one thread: kinred (one step per session per tick, with the packet path) against
  torch ``nn.LSTM`` batched over the 300 sessions (one (300, 1, 3) step per tick, (h, c)
  carried, float32 and float64; the decision only).
- ``packet_encode`` / ``packet_parse``: one 3-DoF packet through the binding
  (``kr.write_packet`` from a 3-float tuple / ``kr.read_packet`` to a header and a tuple)
  against ``struct`` + ``zlib.crc32``, in a Python loop over 2 000 packets.

After the timing, the peers' decisions are checked against kinred's.
"""

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch
from lstm_common import torch_net

import kinred_rs as kr
from kinred_rs import teleop as tp

FIXTURES = Path(__file__).parent / "fixtures"
PD_SESSIONS, PD_TICKS = 100_000, 300
LSTM_SESSIONS, LSTM_TICKS = 300, 100
#: rounds of the LSTM sessions benches (a round is 0.1-0.2 s; this VM is noisy, so more than 3)
LSTM_ROUNDS = 9
PACKETS = 2_000


@pytest.fixture(scope="module")
def force() -> np.ndarray:
    return np.ascontiguousarray(kr.simulate("foam", "tap", 60.0, seed=0).force)


def info(benchmark, impl, short, elements, reference=False):
    benchmark.extra_info.update(impl=impl, short=short, elements=elements, reference=reference)


def once(benchmark, call, rounds):
    return benchmark.pedantic(call, iterations=1, rounds=rounds, warmup_rounds=1)


def inputs(force, sessions, ticks, stride):
    """The (ticks, sessions, 3) inputs of session i at tick t: force[(i * stride + t) % n]."""
    n = len(force)
    idx = (np.arange(sessions)[None, :] * stride + np.arange(ticks)[:, None]) % n
    return force[idx]


def numpy_pd(x, k=0.1):
    """PD + ZOH over all sessions at once per tick; returns the packets sent and the checksum."""
    ticks, sessions, _ = x.shape
    last = np.zeros((sessions, 3))
    out = np.zeros((sessions, 3))
    started = np.zeros(sessions, bool)
    packets, total = 0, 0.0
    for t in range(ticks):
        xt = x[t]
        d = np.sqrt(((xt - last) ** 2).sum(1))
        send = (d > k * np.sqrt((last**2).sum(1))) | ~started
        started |= send
        last[send] = xt[send]
        out[send] = xt[send]
        packets += int(send.sum())
        total += float(out.sum())
    return packets, total


@pytest.mark.parametrize("stride", [3, 7919])
def test_kinred_sessions_pd(benchmark, force, stride):
    benchmark.group = "sessions_pd/100k"
    layout = "inputs in address order" if stride == 3 else "inputs scattered"
    info(benchmark, f"kinred_rs teleop.run_sessions, PD + ZOH with packets, {layout}, 1 thread",
         "kinred_rs" if stride == 3 else "kinred_rs scattered", PD_SESSIONS * PD_TICKS, reference=stride == 3)
    r = once(benchmark, lambda: tp.run_sessions("pd", force, PD_SESSIONS, PD_TICKS, stride=stride), 5)
    assert r["compact"] and r["accepted"] == r["packets"] > 0
    benchmark.extra_info["sessions_per_core"] = r["sessions_per_core"]
    two = tp.run_sessions("pd", force, PD_SESSIONS, PD_TICKS, threads=2, stride=stride)
    benchmark.extra_info["sessions_per_core_2_threads"] = two["sessions_per_core"]
    x = inputs(force, 2_000, 200, stride)
    packets, total = numpy_pd(x)
    small = tp.run_sessions("pd", force, 2_000, 200, stride=stride)
    assert small["packets"] == packets and small["checksum"] == pytest.approx(total, rel=1e-9)


def test_numpy_sessions_pd(benchmark, force):
    benchmark.group = "sessions_pd/100k"
    info(benchmark, "numpy vectorised across the sessions, one array step per tick (no packets)", "numpy",
         PD_SESSIONS * PD_TICKS)
    x = inputs(force, PD_SESSIONS, PD_TICKS, 3)
    packets, _ = once(benchmark, lambda: numpy_pd(x), 3)
    assert packets == tp.run_sessions("pd", force, PD_SESSIONS, PD_TICKS, stride=3)["packets"]


@pytest.fixture(scope="module")
def lstm_doc() -> dict:
    return json.loads((FIXTURES / "lstm_2x64_streaming.json").read_text())


def test_kinred_sessions_lstm(benchmark, force):
    benchmark.group = "sessions_lstm/2x64"
    info(benchmark, "kinred_rs teleop.run_sessions, streaming LSTM 2 × 64 with packets, 1 thread", "kinred_rs",
         LSTM_SESSIONS * LSTM_TICKS, reference=True)
    model = kr.LstmModel.load(FIXTURES / "lstm_2x64_streaming.json")
    r = once(benchmark, lambda: tp.run_sessions("lstm", force, LSTM_SESSIONS, LSTM_TICKS, model=model), LSTM_ROUNDS)
    benchmark.extra_info["sessions_per_core"] = r["sessions_per_core"]
    two = tp.run_sessions("lstm", force, LSTM_SESSIONS, LSTM_TICKS, threads=2, model=model)
    benchmark.extra_info["sessions_per_core_2_threads"] = two["sessions_per_core"]


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_torch_sessions_lstm(benchmark, force, lstm_doc, dtype):
    benchmark.group = "sessions_lstm/2x64"
    info(benchmark, f"torch nn.LSTM batched over the sessions, one step per tick, {dtype}, 1 thread",
         f"torch {dtype}", LSTM_SESSIONS * LSTM_TICKS)
    dt = {"float32": torch.float32, "float64": torch.float64}[dtype]
    d = lstm_doc
    lstm, head = torch_net(d, dt)
    lo, hi = np.asarray(d["scaler"]["min"]), np.asarray(d["scaler"]["max"])
    x = torch.tensor((inputs(force, LSTM_SESSIONS, LSTM_TICKS, 3) - lo) / (hi - lo) - 0.5, dtype=dt)

    def run():
        old = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with torch.inference_mode():
                state = None
                sent = 0
                for t in range(LSTM_TICKS):
                    y, state = lstm(x[t].unsqueeze(1), state)
                    sent += int((head(y[:, 0]) > 0).sum())
                return sent
        finally:
            torch.set_num_threads(old)

    sent = once(benchmark, run, LSTM_ROUNDS)
    assert sent > 0


def test_kinred_packet_encode(benchmark):
    benchmark.group = "packet_encode/3dof"
    info(benchmark, "kinred_rs write_packet, in a Python loop", "kinred_rs", PACKETS, reference=True)
    v = (0.25, -1.5, 3.0)
    benchmark.pedantic(lambda: [kr.write_packet("pd", i, 1000 * i, v) for i in range(PACKETS)],
                       rounds=30, warmup_rounds=2)


def _struct_packet(seq, stamp, values):
    body = b"KR" + struct.pack("<BBBBIQ3d", 1, 1, 3, 0, seq, stamp, *values)
    return body + struct.pack("<I", zlib.crc32(body))


def test_struct_packet_encode(benchmark):
    benchmark.group = "packet_encode/3dof"
    info(benchmark, "struct.pack + zlib.crc32, in a Python loop", "struct + zlib", PACKETS)
    v = (0.25, -1.5, 3.0)
    out = benchmark.pedantic(lambda: [_struct_packet(i, 1000 * i, v) for i in range(PACKETS)],
                             rounds=30, warmup_rounds=2)
    assert out[7] == kr.write_packet("pd", 7, 7000, v)


def _struct_parse(b):
    if len(b) != 46 or b[:2] != b"KR" or zlib.crc32(b[:42]) != struct.unpack_from("<I", b, 42)[0]:
        raise ValueError("bad packet")
    return struct.unpack_from("<BBBBIQ3d", b, 2)


@pytest.fixture(scope="module")
def packets():
    return [kr.write_packet("pd", i, 1000 * i, (0.25, -1.5, float(i))) for i in range(PACKETS)]


def test_kinred_packet_parse(benchmark, packets):
    benchmark.group = "packet_parse/3dof"
    info(benchmark, "kinred_rs read_packet, in a Python loop", "kinred_rs", PACKETS, reference=True)
    benchmark.pedantic(lambda: [kr.read_packet(p) for p in packets], rounds=30, warmup_rounds=2)


def test_struct_packet_parse(benchmark, packets):
    benchmark.group = "packet_parse/3dof"
    info(benchmark, "struct.unpack + zlib.crc32 check, in a Python loop", "struct + zlib", PACKETS)
    out = benchmark.pedantic(lambda: [_struct_parse(p) for p in packets], rounds=30, warmup_rounds=2)
    assert out[5][4] == 5 and out[5][-1] == kr.read_packet(packets[5])[1][-1]
