"""pytest-benchmark of lleaves (LLVM-compiled LightGBM models) on the GBDT fixture, the peer the
issue names. lleaves 1.3.0 needs llvmlite 0.44, numba 0.68 (the PD benches' peer) needs 0.50,
so this runs in its own environment (benches/requirements-lleaves.txt; `make bench` builds it
under ~/.cache/kinred, keyed by its pins) in the same `make bench` run; kinred's rows are in
test_bench_gbdt.py. Compiled once per model before the timing (not timed), `n_jobs=1`; after
the timing its outputs are checked against LightGBM's (1e-9 relative).
"""

from importlib.metadata import version

import lightgbm as lgb
import lleaves
import numpy as np
import pytest

from gbdt_common import MODELS, info, rows, shuffled, time_batch, time_single


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    d, stem = MODELS["fixture"]
    out = []
    for a in "xyz":
        m = lleaves.Model(model_file=str(d / f"{stem}.{a}.txt"))
        m.compile(cache=str(tmp_path_factory.mktemp("ll") / f"{a}.o"))
        out.append(m)
    return out, [lgb.Booster(model_file=str(d / f"{stem}.{a}.txt")) for a in "xyz"]


@pytest.fixture(scope="module")
def xs():
    return np.ascontiguousarray(rows(), dtype=np.float64)


def check(benchmark, models, bs, xs):
    got = np.stack([m.predict(xs, n_jobs=1) for m in models], 1)
    want = np.stack([b.predict(xs, num_threads=1) for b in bs], 1)
    rel = float(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-300)))
    benchmark.extra_info["max_rel_diff"] = rel
    assert rel <= 1e-9


def test_lleaves_single(benchmark, compiled, xs):
    models, bs = compiled
    benchmark.group = "gbdt_single/fixture"
    info(benchmark, f"lleaves {version('lleaves')} predict((1, 6), n_jobs=1) × 3 axes", "lleaves", 1)
    one = [np.ascontiguousarray(xs[i : i + 1]) for i in range(2000)]
    time_single(benchmark, lambda r: [m.predict(r, n_jobs=1) for m in models], one)
    check(benchmark, models, bs, xs)


def test_lleaves_batch(benchmark, compiled, xs):
    models, bs = compiled
    benchmark.group = "gbdt_batch/fixture"
    info(benchmark, f"lleaves {version('lleaves')} predict((10 000, 6), n_jobs=1) × 3 axes", "lleaves", len(xs))
    time_batch(benchmark, lambda x: [m.predict(x, n_jobs=1) for m in models], xs)
    check(benchmark, models, bs, xs)


def test_lleaves_batch_shuffled(benchmark, compiled, xs):
    models, bs = compiled
    benchmark.group = "gbdt_batch_shuffled/fixture"
    info(benchmark, f"lleaves {version('lleaves')} predict, shuffled rows, n_jobs=1", "lleaves", len(xs))
    time_batch(benchmark, lambda x: [m.predict(x, n_jobs=1) for m in models], shuffled(xs))
    check(benchmark, models, bs, shuffled(xs))
