"""The scikit-learn protocol of the learned codecs (issue 16, part 3; docs/clustering.md, section
"scikit-learn"): get_params / set_params, sklearn.base.clone, scikit-learn's own checks of the
protocol, the rate-at-quality scorer, and the GridSearchCV example of the docs, run from the
docs and checked against a brute-force loop over the same grid, folds and scorer.

scikit-learn, torch and umap-learn are imported plainly: without them this module fails. UMAP
is not fitted here (its first fit compiles numba for about 30 s; tests/test_drt.py fits it);
its clone is checked on fitted attributes set by hand."""

import ast
import copy
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sklearn  # noqa: F401
import torch  # noqa: F401  (SAECodec.fit)
import umap  # noqa: F401
from sklearn.base import clone
from sklearn.exceptions import NotFittedError
from sklearn.model_selection import TimeSeriesSplit
from sklearn.utils import estimator_checks
from sklearn.utils.validation import check_is_fitted

import kinred_rs as kr
from kinred_rs.cluster import (
    BlockClusterCodec,
    StreamingClusterCodec,
    rate_at_quality_score,
    rate_at_quality_scorer,
)
from kinred_rs.drt import PCACodec, SAECodec, UMAPCodec, default_sae_path
from kinred_rs.recording import simulate

DOCS = Path(__file__).resolve().parents[1] / "docs" / "clustering.md"

#: Each codec with every parameter away from its default, given positionally as the report and
#: the README do, and the names those positions must land on (the parameters, sorted).
CODECS = {
    "block": (lambda: BlockClusterCodec("hierarchical", 5, 1, 500, "hold", 3),
              {"method": "hierarchical", "n_clusters": 5, "n_sent": 1, "block": 500, "receiver": "hold",
               "random_state": 3}),
    "streaming": (lambda: StreamingClusterCodec("kmeans", 7, 3, "folp", 1, "force"),
                  {"method": "kmeans", "n_clusters": 7, "n_sent": 3, "receiver": "folp", "random_state": 1,
                   "signal": "force"}),
    "pca": (lambda: PCACodec(3, 500, True), {"n_components": 3, "block": 500, "quantize": True}),
    "sae": (lambda: SAECodec("position_velocity", "some.json", 500, True, 3, 1),
            {"signal": "position_velocity", "autoencoder": "some.json", "block": 500, "quantize": True,
             "epochs": 3, "seed": 1}),
    "umap": (lambda: UMAPCodec(3, 10, 0.1, 20, 500, True, 4, 2),
             {"n_components": 3, "n_neighbors": 10, "min_dist": 0.1, "n_epochs": 20, "block": 500,
              "quantize": True, "recon_epochs": 4, "random_state": 2}),
}
FITTED = {"block": ["labels_"], "streaming": ["codebook_"], "pca": ["means_", "bases_"], "sae": ["autoencoder_"],
          "umap": ["umap_", "decoder_", "decoder_doc_"]}


@pytest.fixture(scope="module")
def force():
    return simulate("foam", "tap", 10.0, 0).force


# ------------------------------------------------------------------ get_params / set_params


@pytest.mark.parametrize("name", CODECS)
def test_get_params_are_the_init_arguments(name):
    make, want = CODECS[name]
    c = make()
    p = c.get_params()
    assert p == want and list(p) == sorted(want)
    assert c.get_params(deep=False) == p  # no parameter is itself an estimator
    assert type(c)(**p).get_params() == p  # keywords give the same codec as positions


@pytest.mark.parametrize("name", CODECS)
def test_set_params_round_trip(name):
    make, want = CODECS[name]
    cls = type(make())
    c = cls()
    assert c.get_params() != want
    assert c.set_params(**want) is c
    assert c.get_params() == want
    assert c.set_params() is c and c.get_params() == want
    for key, value in cls().get_params().items():  # one at a time, back to the defaults
        c.set_params(**{key: value})
        assert getattr(c, key) == value
    assert c.get_params() == cls().get_params()


@pytest.mark.parametrize("name", CODECS)
def test_set_params_bad_name_raises_and_sets_nothing(name):
    make, _ = CODECS[name]
    c = make()
    before = c.get_params()
    first = next(iter(before))
    for bad in ("no_such_param", FITTED[name][0], "no_such_param__deep"):
        with pytest.raises(kr.ConfigError, match="invalid parameter") as e:
            c.set_params(**{first: None, bad: 1})
        assert isinstance(e.value, ValueError)  # as scikit-learn's BaseEstimator.set_params raises
        assert c.get_params() == before


PROTOCOL_CHECKS = ["check_get_params_invariance", "check_set_params", "check_no_attributes_set_in_init",
                   "check_parameters_default_constructible"]


@pytest.mark.parametrize("check", PROTOCOL_CHECKS)
@pytest.mark.parametrize("name", CODECS)
def test_scikit_learns_own_protocol_checks(name, check):
    c = CODECS[name][0]()
    getattr(estimator_checks, check)(type(c).__name__, c)


@pytest.mark.parametrize("name", ["block", "streaming", "pca", "sae"])
def test_fit_does_not_change_parameters(name):
    """scikit-learn's check (fits on 20 random 3-D samples; UMAP needs more than its 50 neighbours)."""
    c = {"block": BlockClusterCodec(n_clusters=3, n_sent=1, block=10),
         "streaming": StreamingClusterCodec(n_clusters=3, n_sent=1), "pca": PCACodec(block=10),
         "sae": SAECodec(epochs=2)}[name]
    estimator_checks.check_dont_overwrite_parameters(type(c).__name__, c)


# ------------------------------------------------------------------ clone


def _fitted(name, force):
    x = force[:2000]
    if name == "block":
        return BlockClusterCodec("kmeans", 5, 2, block=500).fit(x[:1000]), x[:1000]
    if name == "streaming":
        return StreamingClusterCodec("kmeans", 5, 2, signal="force").fit(x), x
    if name == "pca":
        return PCACodec(2, 500).fit(x), x
    if name == "sae":
        return SAECodec("force", epochs=2).fit(x[:300]), x[:300]
    c = UMAPCodec(2, recon_epochs=2)  # "fitted" by hand: see the module's docstring
    c.umap_, c.decoder_, c.decoder_doc_ = object(), object(), {"kind": "kinred.mlp"}
    return c, x


@pytest.mark.parametrize("name", CODECS)
def test_clone_of_a_fitted_codec_is_unfitted_with_equal_params(name, force):
    c, x = _fitted(name, force)
    check_is_fitted(c)
    for attr in FITTED[name]:
        assert getattr(c, attr) is not None
    params = c.get_params()
    d = clone(c)
    assert type(d) is type(c) and d is not c
    assert d.get_params() == params and c.get_params() == params
    with pytest.raises(NotFittedError):
        check_is_fitted(d)
    for attr in FITTED[name]:
        assert getattr(d, attr) is None and attr not in vars(d)
    if name == "streaming":  # an exact clone (integer random_state): it fits to the same codebook
        np.testing.assert_array_equal(d.fit(x).codebook_.centroids, c.codebook_.centroids)
        assert d.codebook_.sent == c.codebook_.sent
    if name == "block":
        np.testing.assert_array_equal(d.fit(x).labels_, c.labels_)
    if name == "pca":
        np.testing.assert_array_equal(d.fit(x).bases_, c.bases_)
    if name == "sae":
        assert c.autoencoder is None  # fit trained into autoencoder_, the parameter is as it was


def test_clone_shares_an_immutable_autoencoder():
    a = kr.Autoencoder.load(default_sae_path("force"))
    b = copy.deepcopy(a)  # a deep copy (through pickle) is an equal model, not the same object
    assert b == a and b is not a
    c = SAECodec("force", a, block=500)
    d = clone(c)  # the codec's clone shares the immutable model instead
    assert d.autoencoder is a and d.get_params() == c.get_params()


def test_sae_runs_its_parameter_until_fitted(force):
    x = force[:300]
    shipped = SAECodec("force")
    np.testing.assert_array_equal(shipped.transform(x), kr.Autoencoder.load(default_sae_path("force")).encode(x))
    assert shipped.autoencoder is None and shipped.autoencoder_ is None  # loading is not fitting
    with pytest.raises(NotFittedError):
        check_is_fitted(shipped)
    trained = clone(shipped).set_params(epochs=2).fit(x)
    assert trained.autoencoder is None
    np.testing.assert_array_equal(trained.transform(x), trained.autoencoder_.encode(x))
    assert not np.array_equal(trained.transform(x), shipped.transform(x))


def test_loaded_codebook_codec_clones_to_its_parameters(force, tmp_path):
    path = tmp_path / "book.json"
    StreamingClusterCodec("kmeans", 6, 2, signal="force").fit(force[:2000]).save(path)
    c = StreamingClusterCodec.load(path, receiver="hold")
    check_is_fitted(c)
    assert c.get_params() == {"method": "kmeans", "n_clusters": 6, "n_sent": 2, "receiver": "hold",
                              "random_state": 0, "signal": "force"}
    with pytest.raises(NotFittedError):
        check_is_fitted(clone(c))


def test_the_protocol_does_not_import_scikit_learn():
    """scikit-learn is an optional extra: the codecs' get_params / set_params / clone work
    without importing it (only the tags, which scikit-learn itself asks for, import it)."""
    code = """
import sys
import kinred_rs, kinred_rs.cluster as cl, kinred_rs.drt as drt, kinred_rs.estimator
for c in (cl.BlockClusterCodec(), cl.StreamingClusterCodec(), drt.PCACodec(), drt.SAECodec(), drt.UMAPCodec()):
    d = c.__sklearn_clone__().set_params(**c.get_params())
    assert d.get_params() == c.get_params()
print(sorted(m for m in sys.modules if m.split(".")[0] in ("sklearn", "scipy", "umap", "torch")))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]"


# ------------------------------------------------------------------ the scorer


def test_rate_at_quality_score_formula():
    assert rate_at_quality_score(0.3, 31.0, 30.0) == -0.3
    assert rate_at_quality_score(0.3, 30.0, 30.0) == -0.3  # the floor itself meets the floor
    assert rate_at_quality_score(0.0, 29.0, 30.0) == -1.5  # d = 1 dB: −1 − 1/2
    assert rate_at_quality_score(0.1, 20.0, 30.0) == pytest.approx(-1 - 10 / 11)
    assert rate_at_quality_score(1.0, float("inf"), 30.0) == -1.0
    assert rate_at_quality_score(0.0, float("-inf"), 30.0) == -2.0
    assert rate_at_quality_score(0.0, float("nan"), 30.0) == -2.0
    met = [rate_at_quality_score(r, q, 30.0) for r in (0.0, 0.5, 1.0) for q in (30.0, 45.0, float("inf"))]
    missed = [rate_at_quality_score(r, q, 30.0) for r in (0.0, 0.5, 1.0) for q in (29.999, 10.0, -1e300)]
    assert min(met) >= -1.0 > max(missed) and min(missed) == -2.0  # −1e300 dB: d / (1 + d) rounds to 1
    for bad in (float("nan"), float("inf")):
        with pytest.raises(kr.ConfigError, match="floor_db"):
            rate_at_quality_scorer(bad)


def test_scorer_reads_evaluate(force):
    c = StreamingClusterCodec("kmeans", 6, 2).fit(force[:3000])
    e = c.evaluate(force[3000:6000])
    for floor in (e["hpw_mean"] - 1, e["hpw_mean"] + 1):
        assert rate_at_quality_scorer(floor)(c, force[3000:6000]) == rate_at_quality_score(e["rate"], e["hpw_mean"],
                                                                                          floor)


def test_scorer_fits_the_block_codec_on_the_scored_samples(force):
    """Same length as its training fold, the fitted block codec would otherwise run its
    training labels on other samples."""
    train, test = force[:1000], force[1000:2000]
    fitted = BlockClusterCodec("kmeans", 5, 2, block=500).fit(train)
    labels = fitted.labels_.copy()
    want = BlockClusterCodec("kmeans", 5, 2, block=500).evaluate(test)
    score = rate_at_quality_scorer(25.0)(fitted, test)
    assert score == rate_at_quality_score(want["rate"], want["hpw_mean"], 25.0)
    np.testing.assert_array_equal(fitted.labels_, labels)  # the scored codec is left as it was


# ------------------------------------------------------------------ GridSearchCV: the docs' example


def docs_example():
    """The first python code block of docs/clustering.md's section "scikit-learn"."""
    text = DOCS.read_text()
    section = text.split("\n## scikit-learn\n", 1)[1].split("\n## ", 1)[0]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_docs_grid_search_runs_and_equals_brute_force(capsys):
    code = docs_example()
    ns: dict = {}
    exec(compile(code, str(DOCS), "exec"), ns)
    printed = capsys.readouterr().out.strip()
    comment = re.search(r"print\(.*\)\s+# (.*)", code).group(1)
    assert printed == comment  # the result the docs state
    search, x, grid, scorer, cv = ns["search"], ns["x"], ns["grid"], ns["scorer"], ns["cv"]
    assert isinstance(cv, TimeSeriesSplit) and scorer.floor_db == 28.0
    assert ns["codec"].codebook_.num_clusters == search.best_params_["n_clusters"]  # refitted on all of x
    check_is_fitted(ns["codec"])

    # the brute force: every (K, TC) in the grid's order, every fold, a new codec, the same scorer
    folds = list(cv.split(x))
    assert [(len(tr), te[0], te[-1]) for tr, te in folds] == [(2500, 2500, 4999), (5000, 5000, 7499),
                                                              (7500, 7500, 9999)]
    table = {}
    for k in grid["n_clusters"]:
        for s in grid["n_sent"]:
            scores, runs = [], []
            for train, test in folds:
                codec = StreamingClusterCodec("kmeans", k, s, signal="force").fit(x[train])
                scores.append(scorer(codec, x[test]))
                e = codec.evaluate(x[test])
                runs.append((e["rate"], e["hpw_mean"]))
            table[(k, s)] = (float(np.mean(scores)), runs)
    best = max(table, key=lambda ks: table[ks][0])  # the first of equal maxima, as GridSearchCV
    assert search.best_params_ == {"n_clusters": best[0], "n_sent": best[1]}
    assert search.best_score_ == pytest.approx(table[best][0], abs=1e-12)
    got = {(p["n_clusters"], p["n_sent"]): m
           for p, m in zip(search.cv_results_["params"], search.cv_results_["mean_test_score"], strict=True)}
    assert got.keys() == table.keys()
    for ks, m in got.items():
        assert m == pytest.approx(table[ks][0], abs=1e-12)

    # what the docs say of it
    def pick(floor):
        return max(table, key=lambda ks: np.mean([rate_at_quality_score(r, q, floor) for r, q in table[ks][1]]))

    def mean_rate(ks):
        return float(np.mean([r for r, _ in table[ks][1]]))

    assert best == (9, 1) and f"{100 * mean_rate(best):.1f} %" == "30.2 %"
    assert all(q >= 28.0 for _, q in table[best][1])
    assert pick(-np.inf) == (7, 1) and f"{100 * mean_rate((7, 1)):.1f} %" == "20.6 %"
    qs = [q for _, q in table[(7, 1)][1]]
    assert max(qs) < 28.0 and f"{min(qs):.1f}–{max(qs):.1f}" == "21.7–25.5"
    assert pick(30.0) == (9, 1)
    assert f"{np.mean([rate_at_quality_score(r, q, 30.0) for r, q in table[(9, 1)][1]]):.2f}" == "-0.68"
    assert f"{table[(9, 1)][1][-1][1]:.1f}" == "29.2"


def test_docs_example_comment_is_a_literal():
    """The docs' comment is the printed dict and score, nothing else."""
    comment = re.search(r"print\(.*\)\s+# (.*)", docs_example()).group(1)
    params, score = comment.rsplit(" ", 1)
    assert ast.literal_eval(params) == {"n_clusters": 9, "n_sent": 1} and float(score) == -0.3024
