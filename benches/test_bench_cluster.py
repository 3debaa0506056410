"""pytest-benchmark of the clustering codecs' nearest-centroid assignment through the binding,
beside scikit-learn's ``KMeans.predict``, a numpy argmin and a pure-Python loop, same run, same
centroids: K = 7 k-means centres (scikit-learn, fitted on the signal) of 6-D position +
velocity, the simulated foam tapping (seed 0, 60 s, 60 000 samples).

A single call assigns one sample (kinred: a (6,) float64 array; scikit-learn: a (1, 6) array;
built before the timing); a round times a Python ``for`` loop of such calls over 2 000 rows, so
the per-sample time includes the loop's own cost (about 15 ns), as in a user's loop. A batch
call assigns all 60 000. After the
timing the labels are asserted equal to kinred's (scikit-learn computes ‖c‖² − 2x·c, so a
near-tie may differ: at most 1 in 10 000 is allowed, each checked to be a tie within rounding).
"""

import numpy as np
import pytest
from sklearn.cluster import KMeans

import kinred_rs as kr

SINGLE_ROWS, SINGLE_ROUNDS = 2_000, 200
BATCH_ROUNDS = 30


@pytest.fixture(scope="module")
def data():
    rec = kr.simulate("foam", "tap", 60.0, seed=0)
    x = np.ascontiguousarray(np.hstack([rec.position, rec.velocity]))
    km = KMeans(n_clusters=7, n_init=4, random_state=0).fit(x)
    book = kr.Codebook(np.ascontiguousarray(km.cluster_centers_), [True, True] + [False] * 5)
    return x, km, book


def info(benchmark, impl, short, elements, reference=False):
    benchmark.extra_info.update(impl=impl, short=short, elements=elements, reference=reference)


def same_labels(got, want, x, centres):
    differ = np.flatnonzero(np.asarray(got) != np.asarray(want))
    assert len(differ) <= len(x) // 10_000
    for i in differ:
        d = ((x[i] - centres) ** 2).sum(1)
        assert abs(d[got[i]] - d[want[i]]) <= 1e-12 * d.max()


def single(benchmark, call, rows):
    assert len(rows) == SINGLE_ROWS

    def loop():
        for r in rows:
            call(r)

    benchmark.pedantic(loop, iterations=1, rounds=SINGLE_ROUNDS, warmup_rounds=2)


def test_kinred_single(benchmark, data):
    x, _, book = data
    benchmark.group = "cluster_assign/single"
    info(benchmark, "kinred_rs Codebook.assign_one((6,) array), in a Python loop", "kinred_rs", SINGLE_ROWS,
         reference=True)
    single(benchmark, book.assign_one, list(x[:2000]))


def test_sklearn_single(benchmark, data):
    x, km, book = data
    benchmark.group = "cluster_assign/single"
    info(benchmark, "scikit-learn KMeans.predict((1, 6)), in a Python loop", "scikit-learn", SINGLE_ROWS)
    rows = [np.ascontiguousarray(x[i : i + 1]) for i in range(2000)]
    single(benchmark, km.predict, rows)
    same_labels(book.assign(x), km.predict(x), x, km.cluster_centers_)


def test_numpy_single(benchmark, data):
    x, km, book = data
    c = km.cluster_centers_
    benchmark.group = "cluster_assign/single"
    info(benchmark, "numpy argmin(((x − C)²).sum(1)), in a Python loop", "numpy", SINGLE_ROWS)
    single(benchmark, lambda r: int(np.argmin(((r - c) ** 2).sum(1))), list(x[:2000]))


def test_python_single(benchmark, data):
    x, km, book = data
    cs = [tuple(map(float, c)) for c in km.cluster_centers_]

    def nearest(r):
        best, bi = float("inf"), 0
        for i, c in enumerate(cs):
            d = sum((a - b) * (a - b) for a, b in zip(r, c, strict=True))
            if d < best:
                best, bi = d, i
        return bi

    benchmark.group = "cluster_assign/single"
    info(benchmark, "pure Python over the centroids (tuples), in a Python loop", "Python", SINGLE_ROWS)
    rows = [tuple(map(float, r)) for r in x[:2000]]
    single(benchmark, nearest, rows)
    assert [nearest(r) for r in rows] == book.assign(x[:2000]).tolist()


def test_kinred_batch(benchmark, data):
    x, _, book = data
    benchmark.group = "cluster_assign/batch"
    info(benchmark, "kinred_rs Codebook.assign((60 000, 6))", "kinred_rs", len(x), reference=True)
    benchmark.pedantic(book.assign, args=(x,), iterations=1, rounds=BATCH_ROUNDS, warmup_rounds=1)


def test_sklearn_batch(benchmark, data):
    x, km, book = data
    benchmark.group = "cluster_assign/batch"
    info(benchmark, "scikit-learn KMeans.predict((60 000, 6))", "scikit-learn", len(x))
    got = benchmark.pedantic(km.predict, args=(x,), iterations=1, rounds=BATCH_ROUNDS, warmup_rounds=1)
    same_labels(book.assign(x), got, x, km.cluster_centers_)


def test_numpy_batch(benchmark, data):
    x, km, book = data
    c = km.cluster_centers_
    benchmark.group = "cluster_assign/batch"
    info(benchmark, "numpy argmin(((X[:, None] − C)²).sum(2), 1)", "numpy", len(x))
    got = benchmark.pedantic(lambda: np.argmin(((x[:, None, :] - c[None]) ** 2).sum(2), 1), iterations=1,
                             rounds=BATCH_ROUNDS, warmup_rounds=1)
    same_labels(book.assign(x), got, x, c)
