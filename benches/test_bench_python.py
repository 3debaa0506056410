"""pytest-benchmark of the hot path through the binding, each beside its Python peer in the same run.

Run with ``make bench`` (or ``pytest -q benches --benchmark-only``); pyproject's addopts skip
benchmarks otherwise. Every benchmark records in ``extra_info``:

- ``impl``: who implements it and how (the table's implementation column);
- ``short``: a short name for the ratio column (``kinred_rs``, ``numba``, ...);
- ``elements``: samples processed per call, so ``benches/table.py`` can report per sample;
- ``reference``: True for the binding row the peers of its group are compared with.

The signal is the criterion benches' (``benches/hot_path.rs``): the simulator's foam/tap force,
60 s at 1 kHz, seed 0, N = 60 000 rows of 3 DoF. Speed is reported, never asserted; the peers'
results are asserted equal to kinred's (after the timing, so a correctness failure still leaves
the numbers to look at).
"""

import math
from typing import Optional

import numpy as np
import pytest
from numba import njit

import kinred_rs as kr

#: Force deadband of Table 2.1, the k of the criterion benches.
K = 0.1
#: The criterion benches' signal: foam/tap, 60 s at 1 kHz, seed 0.
N = 60_000
DOF = 3
#: Samples of the per-sample numpy loop: 60 000 would take seconds per round.
NUMPY_LOOP_N = 2_000
#: Iterations per round and rounds of the single-call benches: one call is far below the
#: timer's resolution, so each round times many calls and the median is over rounds.
SINGLE_ITERATIONS = 1_000
SINGLE_ROUNDS = 1_000


@pytest.fixture(scope="module")
def force() -> np.ndarray:
    """(60 000, 3) C-contiguous float64 force of the simulated foam/tap recording, N."""
    rec = kr.simulate("foam", "tap", 60.0, seed=0)
    x = np.ascontiguousarray(rec.force, dtype=np.float64)
    assert x.shape == (N, DOF)
    return x


@pytest.fixture(scope="module")
def reconstruction(force: np.ndarray) -> np.ndarray:
    """What a loss-free receiver displays for ``force`` under PD + ZOH with k = 0.1."""
    return np.ascontiguousarray(kr.deadband_codec(force, K)[1])


def info(benchmark, impl: str, short: str, elements: int, reference: bool = False) -> None:
    benchmark.extra_info.update(impl=impl, short=short, elements=elements, reference=reference)


# --- PD + ZOH over a whole signal ---------------------------------------------------------


@njit(cache=False)
def pd_zoh_numba(x, k):
    """PD + ZOH as a user would write it for any DoF: flags and the receiver's output."""
    n, d = x.shape
    flags = np.empty(n, np.bool_)
    rec = np.empty_like(x)
    ref = np.zeros(d)
    for i in range(n):
        if i == 0:
            send = True
        else:
            d2 = 0.0
            n2 = 0.0
            for j in range(d):
                e = x[i, j] - ref[j]
                d2 += e * e
                n2 += ref[j] * ref[j]
            send = math.sqrt(d2) > k * math.sqrt(n2)
        flags[i] = send
        if send:
            for j in range(d):
                ref[j] = x[i, j]
        for j in range(d):
            rec[i, j] = ref[j]
    return flags, rec


@njit(cache=False)
def pd_zoh_numba_3dof(x, k):
    """The same, hand-specialised to 3 DoF: the reference in scalars, its radius cached."""
    n = x.shape[0]
    flags = np.empty(n, np.bool_)
    rec = np.empty_like(x)
    a, b, c = x[0, 0], x[0, 1], x[0, 2]
    r = k * math.sqrt(a * a + b * b + c * c)
    flags[0] = True
    rec[0, 0], rec[0, 1], rec[0, 2] = a, b, c
    for i in range(1, n):
        u, v, w = x[i, 0] - a, x[i, 1] - b, x[i, 2] - c
        send = math.sqrt(u * u + v * v + w * w) > r
        flags[i] = send
        if send:
            a, b, c = x[i, 0], x[i, 1], x[i, 2]
            r = k * math.sqrt(a * a + b * b + c * c)
        rec[i, 0], rec[i, 1], rec[i, 2] = a, b, c
    return flags, rec


def pd_zoh_numpy_loop(x: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """PD + ZOH one numpy row at a time, in the interpreter."""
    n = len(x)
    flags = np.zeros(n, dtype=bool)
    rec = np.empty_like(x)
    ref = x[0].copy()
    flags[0] = True
    rec[0] = ref
    for i in range(1, n):
        xi = x[i]
        d = xi - ref
        if np.sqrt(np.sum(d * d)) > k * np.sqrt(np.sum(ref * ref)):
            ref = xi.copy()
            flags[i] = True
        rec[i] = ref
    return flags, rec


def test_pd_zoh_kinred(benchmark, force):
    benchmark.group = "pd_zoh_whole/3dof_60k"
    info(benchmark, "kinred_rs.deadband_codec", "kinred_rs", N, reference=True)
    flags, rec = benchmark(kr.deadband_codec, force, K)
    assert flags.shape == (N,) and rec.shape == (N, DOF)


def test_pd_zoh_numba(benchmark, force):
    benchmark.group = "pd_zoh_whole/3dof_60k"
    info(benchmark, "numba @njit loop (any DoF)", "numba", N)
    pd_zoh_numba(force[:10], K)  # compile before timing
    flags, rec = benchmark(pd_zoh_numba, force, K)
    want_flags, want_rec = kr.deadband_codec(force, K)
    np.testing.assert_array_equal(flags, want_flags)
    np.testing.assert_array_equal(rec, want_rec)


def test_pd_zoh_numba_3dof(benchmark, force):
    benchmark.group = "pd_zoh_whole/3dof_60k"
    info(benchmark, "numba @njit loop (3-DoF unrolled)", "numba 3-DoF", N)
    pd_zoh_numba_3dof(force[:10], K)
    flags, rec = benchmark(pd_zoh_numba_3dof, force, K)
    want_flags, want_rec = kr.deadband_codec(force, K)
    np.testing.assert_array_equal(flags, want_flags)
    np.testing.assert_array_equal(rec, want_rec)


def test_pd_zoh_numpy_loop(benchmark, force):
    benchmark.group = "pd_zoh_whole/3dof_60k"
    x = np.ascontiguousarray(force[:NUMPY_LOOP_N])
    info(benchmark, f"numpy per-sample Python loop ({NUMPY_LOOP_N} samples)", "numpy loop", NUMPY_LOOP_N)
    flags, rec = benchmark(pd_zoh_numpy_loop, x, K)
    want_flags, want_rec = kr.deadband_codec(x, K)
    np.testing.assert_array_equal(flags, want_flags)
    np.testing.assert_array_equal(rec, want_rec)


# --- one push per 1 kHz tick --------------------------------------------------------------


class PyDeadband:
    """One pure-Python PD + ZOH step on 3-DoF tuples (the peer of ``DeadbandEncoder.push``)."""

    __slots__ = ("k", "ref", "radius")

    def __init__(self, k: float) -> None:
        self.k = k
        self.ref: Optional[tuple[float, float, float]] = None
        self.radius = 0.0

    def push(self, x: tuple[float, float, float]) -> bool:
        r = self.ref
        if r is not None:
            d0, d1, d2 = x[0] - r[0], x[1] - r[1], x[2] - r[2]
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) <= self.radius:
                return False
        self.ref = x
        self.radius = self.k * math.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        return True


def contact_sample(force: np.ndarray) -> np.ndarray:
    """A row in contact (all three components non-zero), so every norm is real work."""
    i = int(np.flatnonzero(np.all(force != 0.0, axis=1))[0])
    return force[i].copy()


def single_call(benchmark, push, sample) -> bool:
    first = push(sample)  # the first push sends; the timed ones are the steady "inside" case
    benchmark.pedantic(push, args=(sample,), iterations=SINGLE_ITERATIONS, rounds=SINGLE_ROUNDS, warmup_rounds=5)
    return bool(first) and not push(sample)


def test_push_kinred_tuple(benchmark, force):
    benchmark.group = "push/single"
    info(benchmark, "kinred_rs DeadbandEncoder.push(tuple)", "push(tuple)", 1, reference=True)
    sample = tuple(float(v) for v in contact_sample(force))
    assert single_call(benchmark, kr.DeadbandEncoder(K, DOF).push, sample)


def test_push_kinred_list(benchmark, force):
    benchmark.group = "push/single"
    info(benchmark, "kinred_rs DeadbandEncoder.push(list)", "push(list)", 1)
    sample = [float(v) for v in contact_sample(force)]
    assert single_call(benchmark, kr.DeadbandEncoder(K, DOF).push, sample)


def test_push_kinred_ndarray(benchmark, force):
    benchmark.group = "push/single"
    info(benchmark, "kinred_rs DeadbandEncoder.push(ndarray)", "push(ndarray)", 1)
    sample = contact_sample(force)
    assert sample.ndim == 1 and sample.dtype == np.float64 and sample.flags["C_CONTIGUOUS"]
    assert single_call(benchmark, kr.DeadbandEncoder(K, DOF).push, sample)


def test_push_python(benchmark, force):
    benchmark.group = "push/single"
    info(benchmark, "pure-Python step (tuple, math.sqrt)", "Python", 1)
    sample = tuple(float(v) for v in contact_sample(force))
    assert single_call(benchmark, PyDeadband(K).push, sample)
    # same decisions as the binding over a stretch of the signal
    rows = [tuple(map(float, r)) for r in force[:5_000]]
    py, rs = PyDeadband(K), kr.DeadbandEncoder(K, DOF)
    assert [py.push(r) for r in rows] == [rs.push(r) for r in rows]


# --- HPW-PSNR over a whole signal ---------------------------------------------------------


def hpw_psnr_numpy(x: np.ndarray, y: np.ndarray, t: float = 0.1, c: float = 1.0) -> np.ndarray:
    """Eq. 3.2–3.4 vectorised: MSE = mean ‖x−y‖², P = ‖x_a − x_b‖ (a, b = argmax, argmin of
    ‖x‖), w = 1 if ‖x−y‖ ≤ t‖x‖ else c(‖x−y‖ − t‖x‖) + 1, 10·log10(P² / (MSE·w))."""
    diff = x - y
    e = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    nx = np.sqrt(np.einsum("ij,ij->i", x, x))
    mse = np.mean(e * e)
    peak = x[np.argmax(nx)] - x[np.argmin(nx)]
    p2 = float(peak @ peak)
    slack = t * nx
    w = np.where(e <= slack, 1.0, c * (e - slack) + 1.0)
    return 10.0 * np.log10(p2 / (mse * w))


def test_hpw_psnr_kinred(benchmark, force, reconstruction):
    benchmark.group = "hpw_psnr/3dof_60k"
    info(benchmark, "kinred_rs.hpw_psnr", "kinred_rs", N, reference=True)
    s = benchmark(kr.hpw_psnr, force, reconstruction)
    assert s.shape == (N,) and np.isfinite(s).all()


def test_hpw_psnr_numpy(benchmark, force, reconstruction):
    benchmark.group = "hpw_psnr/3dof_60k"
    info(benchmark, "numpy vectorised (eq. 3.2–3.4)", "numpy", N)
    s = benchmark(hpw_psnr_numpy, force, reconstruction)
    np.testing.assert_allclose(s, kr.hpw_psnr(force, reconstruction), rtol=0, atol=1e-9)
