"""pytest-benchmark of the GBDT force predictor's evaluation through the binding, beside
LightGBM's own `Booster.predict` on the same models in the same run (lleaves, which needs an
older llvmlite than numba here, runs in its own environment: benches/test_bench_lleaves.py).

Models: the issue's size (`fixture`: 3 × 1000 trees × 31 leaves, benches/make_gbdt_fixture.py)
and the shipped default (`shipped`: 3 × 100 trees). A call predicts all three force axes: one
row (a (6,) float64 array for kinred, a (1, 6) array for LightGBM, built before the timing) or
the 10 000 unseen rows at once, in time order (`gbdt_batch`) and shuffled
(`gbdt_batch_shuffled`: consecutive samples no longer close, which the block kernel and branch
predictors gain from). LightGBM runs with `num_threads=1`. kinred runs its default evaluation
(the widest kernels the CPU has) and, on the fixture, the AVX2 kernels forced
(`TreeEnsemble.with_isa("avx2+fma")`: what an AVX2-only CPU runs) and the portable walk
(`TreeEnsemble.portable()`). After the timing the outputs are asserted equal (kinred is
bit-identical to LightGBM; asserted to 1e-9 relative).
"""

import lightgbm as lgb
import numpy as np
import pytest

import kinred_rs as kr

from gbdt_common import MODELS, info, rows, shuffled, time_batch, time_single

IDS = list(MODELS)


@pytest.fixture(scope="module")
def xs() -> np.ndarray:
    return np.ascontiguousarray(rows(), dtype=np.float64)


@pytest.fixture(scope="module", params=IDS)
def model(request):
    d, stem = MODELS[request.param]
    ours = [kr.TreeEnsemble.load_lightgbm(d / f"{stem}.{a}.json") for a in "xyz"]
    return request.param, d, stem, ours


@pytest.fixture(scope="module")
def fixture_pair():
    """The fixture in kinred and in LightGBM (the shipped model has no LightGBM text files: its
    peer rows are the fixture's)."""
    d, stem = MODELS["fixture"]
    ours = [kr.TreeEnsemble.load_lightgbm(d / f"{stem}.{a}.json") for a in "xyz"]
    return ours, [lgb.Booster(model_file=str(d / f"{stem}.{a}.txt")) for a in "xyz"]


def both(benchmark, ours, bs, xs):
    want = np.stack([b.predict(xs, num_threads=1) for b in bs], 1)
    check(benchmark, np.stack([m.predict(xs) for m in ours], 1), want)


def check(benchmark, got, want):
    rel = float(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-300)))
    benchmark.extra_info["max_rel_diff"] = rel
    assert rel <= 1e-9


KIND = {"avx512": "AVX-512", "avx2+fma": "AVX2", "baseline": "portable walk"}


def _kind(ours) -> str:
    return KIND[ours[0].isa]


@pytest.fixture(scope="module")
def avx2_fixture(fixture_pair):
    """The fixture on the AVX2 kernels, forced (on an AVX-512 CPU: the row an AVX2-only CPU
    runs by default)."""
    if kr.instruction_set() == "baseline":
        pytest.skip("this CPU has no AVX2: only the portable walk runs here")
    return [m.with_isa("avx2+fma") for m in fixture_pair[0]]


def test_kinred_single(benchmark, model, xs):
    name, _, _, ours = model
    benchmark.group = f"gbdt_single/{name}"
    info(benchmark, f"kinred_rs TreeEnsemble.predict_one × 3 axes ({_kind(ours)})", "kinred_rs", 1, reference=True)
    time_single(benchmark, lambda r: [m.predict_one(r) for m in ours], xs[:2000])


def test_kinred_batch(benchmark, model, xs):
    name, _, _, ours = model
    benchmark.group = f"gbdt_batch/{name}"
    info(benchmark, f"kinred_rs TreeEnsemble.predict (10 000 × 6) × 3 axes ({_kind(ours)})", "kinred_rs", len(xs),
         reference=True)
    time_batch(benchmark, lambda x: [m.predict(x) for m in ours], xs)


def test_kinred_portable_single(benchmark, fixture_pair, xs):
    ours = [m.portable() for m in fixture_pair[0]]
    benchmark.group = "gbdt_single/fixture"
    info(benchmark, "kinred_rs TreeEnsemble.portable().predict_one × 3 axes", "kinred_rs portable", 1)
    time_single(benchmark, lambda r: [m.predict_one(r) for m in ours], xs[:2000])


def test_kinred_portable_batch(benchmark, fixture_pair, xs):
    ours = [m.portable() for m in fixture_pair[0]]
    benchmark.group = "gbdt_batch/fixture"
    info(benchmark, "kinred_rs TreeEnsemble.portable().predict (10 000 × 6) × 3 axes", "kinred_rs portable", len(xs))
    time_batch(benchmark, lambda x: [m.predict(x) for m in ours], xs)


def test_kinred_batch_shuffled(benchmark, fixture_pair, xs):
    ours = fixture_pair[0]
    benchmark.group = "gbdt_batch_shuffled/fixture"
    info(benchmark, f"kinred_rs TreeEnsemble.predict, shuffled rows ({_kind(ours)})", "kinred_rs", len(xs),
         reference=True)
    time_batch(benchmark, lambda x: [m.predict(x) for m in ours], shuffled(xs))


def test_kinred_avx2_single(benchmark, avx2_fixture, xs):
    benchmark.group = "gbdt_single/fixture"
    info(benchmark, "kinred_rs TreeEnsemble.with_isa(\"avx2+fma\").predict_one × 3 axes", "kinred_rs AVX2", 1)
    time_single(benchmark, lambda r: [m.predict_one(r) for m in avx2_fixture], xs[:2000])


def test_kinred_avx2_batch(benchmark, avx2_fixture, xs):
    benchmark.group = "gbdt_batch/fixture"
    info(benchmark, "kinred_rs TreeEnsemble.with_isa(\"avx2+fma\").predict (10 000 × 6) × 3 axes", "kinred_rs AVX2",
         len(xs))
    time_batch(benchmark, lambda x: [m.predict(x) for m in avx2_fixture], xs)


def test_kinred_avx2_batch_shuffled(benchmark, avx2_fixture, xs):
    benchmark.group = "gbdt_batch_shuffled/fixture"
    info(benchmark, "kinred_rs TreeEnsemble.with_isa(\"avx2+fma\").predict, shuffled rows", "kinred_rs AVX2", len(xs))
    time_batch(benchmark, lambda x: [m.predict(x) for m in avx2_fixture], shuffled(xs))


def test_lightgbm_batch_shuffled(benchmark, fixture_pair, xs):
    ours, bs = fixture_pair
    benchmark.group = "gbdt_batch_shuffled/fixture"
    info(benchmark, "LightGBM Booster.predict, shuffled rows, num_threads=1", "LightGBM", len(xs))
    time_batch(benchmark, lambda x: [b.predict(x, num_threads=1) for b in bs], shuffled(xs))
    both(benchmark, ours, bs, shuffled(xs))


def test_lightgbm_single(benchmark, fixture_pair, xs):
    ours, bs = fixture_pair
    benchmark.group = "gbdt_single/fixture"
    info(benchmark, "LightGBM Booster.predict((1, 6), num_threads=1) × 3 axes", "LightGBM", 1)
    one = [np.ascontiguousarray(xs[i : i + 1]) for i in range(2000)]
    time_single(benchmark, lambda r: [b.predict(r, num_threads=1) for b in bs], one)
    both(benchmark, ours, bs, xs)


def test_lightgbm_batch(benchmark, fixture_pair, xs):
    ours, bs = fixture_pair
    benchmark.group = "gbdt_batch/fixture"
    info(benchmark, "LightGBM Booster.predict((10 000, 6), num_threads=1) × 3 axes", "LightGBM", len(xs))
    time_batch(benchmark, lambda x: [b.predict(x, num_threads=1) for b in bs], xs)
    both(benchmark, ours, bs, xs)
