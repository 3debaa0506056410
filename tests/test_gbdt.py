"""The tree-ensemble evaluation (core `gbdt`) against LightGBM's own `Booster.predict`, on
models trained here: the prediction of every sample agrees to 1e-9 relative (in practice
exactly: the same comparisons and the same f64 sum in the same order).

lightgbm is imported plainly: without it this module fails to import and the run fails."""

import json
import subprocess
import sys

import lightgbm as lgb
import numpy as np
import pytest

import kinred_rs as kr

PARAMS = {"objective": "regression", "verbose": -1, "seed": 0, "num_threads": 1, "deterministic": True}


def features(rec: kr.Recording) -> np.ndarray:
    return np.ascontiguousarray(np.hstack([rec.position, rec.velocity]))


def train(x, y, rounds=50, **params):
    return lgb.train({**PARAMS, **params}, lgb.Dataset(x, y), num_boost_round=rounds)


def ours(booster: lgb.Booster) -> kr.TreeEnsemble:
    return kr.TreeEnsemble.from_lightgbm_json(json.dumps(booster.dump_model()), "dump.json")


def assert_parity(booster, model, x):
    want = booster.predict(x, num_threads=1)
    got = model.predict(np.ascontiguousarray(x, dtype=np.float64))
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=0)
    # one sample at a time as well
    for row, w in zip(x[:50], want[:50], strict=True):
        assert model.predict_one(row) == pytest.approx(w, rel=1e-9, abs=0)
    # every kernel this CPU runs (the portable walk always) gives the same bits
    portable = model.portable()
    assert not portable.uses_avx512 and portable.isa == "baseline"
    xc = np.ascontiguousarray(x, dtype=np.float64)
    for isa in available_isas():
        forced = model.with_isa(isa)
        assert forced.isa == (isa if model.num_features <= 16 else "baseline")
        np.testing.assert_array_equal(forced.predict(xc).view(np.int64), got.view(np.int64), err_msg=isa)
        for row in x[:50]:
            assert forced.predict_one(row) == model.predict_one(row), isa
    return float(np.mean(got == want))


def _cpu_flags() -> list[str]:
    with open("/proc/cpuinfo") as f:
        return next((line.split() for line in f if line.startswith("flags")), [])


def available_isas() -> list[str]:
    """The instruction sets this CPU runs, read from /proc/cpuinfo (not from kinred)."""
    flags = _cpu_flags()
    isas = ["baseline"]
    if "avx2" in flags and "fma" in flags:
        isas.append("avx2+fma")
        if "avx512f" in flags and "avx512bw" in flags:
            isas.append("avx512")
    return isas


def test_the_widest_kernels_run_by_default_and_narrower_ones_when_asked(force_data):
    x, f, _, _ = force_data
    m = ours(train(x, f[:, 2], rounds=20))
    assert m.isa == available_isas()[-1]
    assert m.uses_avx512 == (m.isa == "avx512")
    assert m.portable() == m  # equality is about the trees
    for isa in available_isas():
        assert m.with_isa(isa).isa == isa
        assert m.with_isa(isa) == m
    with pytest.raises(kr.ConfigError, match="isa"):
        m.with_isa("sse9")
    missing = [i for i in ("avx2+fma", "avx512") if i not in available_isas()]
    for isa in missing:
        with pytest.raises(kr.ConfigError, match="cannot run"):
            m.with_isa(isa)


@pytest.fixture(scope="module")
def force_data():
    train_rec = kr.simulate("foam", "tap", 20.0, seed=11)
    later = kr.simulate("foam", "tap", 10.0, seed=12)
    other = kr.simulate("wood", "drag", 10.0, seed=13)
    return features(train_rec), train_rec.force, features(later), features(other)


def test_force_regressors_match_lightgbm(force_data):
    x, f, x_later, x_other = force_data
    for axis in range(3):
        b = train(x, f[:, axis], rounds=200, num_leaves=31)
        m = ours(b)
        assert (m.num_features, m.num_trees) == (6, 200) and m.objective == "regression"
        assert m.num_leaves == sum(t["num_leaves"] for t in b.dump_model()["tree_info"])
        for xs in (x[:5000], x_later, x_other):
            exact = assert_parity(b, m, xs)
            assert exact > 0.99  # the same sum in the same order: bit-identical but for rare ties


@pytest.mark.parametrize("params", [{"use_missing": True}, {"zero_as_missing": True}, {"use_missing": False}],
                         ids=["nan-missing", "zero-as-missing", "no-missing"])
def test_missing_values_follow_lightgbm(params, rng):
    x = rng.normal(size=(4000, 4))
    x[rng.random(x.shape) < 0.1] = np.nan
    x[rng.random(x.shape) < 0.1] = 0.0
    y = np.nan_to_num(x[:, 0]) * 2 + np.sin(np.nan_to_num(x[:, 1])) + np.isnan(x[:, 2]) + 0.1 * rng.normal(size=4000)
    b = train(x, y, rounds=60, num_leaves=15, **params)
    dump = b.dump_model()
    kinds = {n for t in dump["tree_info"] for n in _missing_types(t["tree_structure"])}
    m = ours(b)
    probe = rng.normal(size=(3000, 4))
    probe[rng.random(probe.shape) < 0.2] = np.nan
    probe[rng.random(probe.shape) < 0.2] = 0.0
    probe[rng.random(probe.shape) < 0.05] = 1e-36  # within kZeroThreshold
    assert_parity(b, m, probe)
    assert kinds  # the model has splits
    if params.get("zero_as_missing"):
        assert "Zero" in kinds
    elif params.get("use_missing", True):
        assert "NaN" in kinds


def _missing_types(node):
    if "split_feature" in node:
        yield node["missing_type"]
        yield from _missing_types(node["left_child"])
        yield from _missing_types(node["right_child"])


def test_random_forest_and_constant_trees(rng):
    x = rng.normal(size=(3000, 3))
    y = x[:, 0] - x[:, 1] ** 2 + 0.1 * rng.normal(size=3000)
    rf = train(x, y, rounds=30, boosting="rf", bagging_fraction=0.6, bagging_freq=1, feature_fraction=0.8)
    assert rf.dump_model()["average_output"] is True
    assert_parity(rf, ours(rf), rng.normal(size=(2000, 3)))
    # min_data_in_leaf beyond the data: every tree is a single leaf
    const = train(x, y, rounds=5, min_data_in_leaf=10_000, min_data_in_bin=1)
    m = ours(const)
    assert m.num_nodes == 0 and m.num_trees == const.num_trees() >= 1  # LightGBM stops once nothing splits
    assert_parity(const, m, x[:100])


def test_bad_models_and_inputs(tmp_path, rng):
    x = rng.normal(size=(2000, 3))
    y = x[:, 0] + 0.1 * rng.normal(size=2000)
    good = json.dumps(train(x, y, rounds=5).dump_model())
    # truncated file
    p = tmp_path / "cut.json"
    p.write_text(good[: len(good) // 3])
    with pytest.raises(kr.WeightsError, match="truncated"):
        kr.TreeEnsemble.load_lightgbm(p)
    with pytest.raises(FileNotFoundError):
        kr.TreeEnsemble.load_lightgbm(tmp_path / "missing.json")
    # a categorical split: an unknown decision type
    xc = x.copy()
    xc[:, 2] = rng.integers(0, 5, size=2000)
    yc = y + (xc[:, 2] == 3) * 5
    cat = lgb.train({**PARAMS, "min_data_per_group": 5, "cat_smooth": 1}, lgb.Dataset(xc, yc, categorical_feature=[2]),
                    num_boost_round=5)
    with pytest.raises(kr.WeightsError, match="categorical|decision type"):
        ours(cat)
    # a link function (binary) and several trees per iteration (multiclass)
    binary = train(x, (y > 0).astype(float), rounds=3, objective="binary")
    with pytest.raises(kr.WeightsError, match="objective"):
        ours(binary)
    multi = train(x, np.digitize(y, [-0.5, 0.5]).astype(float), rounds=3, objective="multiclass", num_class=3)
    with pytest.raises(kr.WeightsError, match="num_tree_per_iteration"):
        ours(multi)
    # a split on a feature the model does not have
    d = json.loads(good)
    d["tree_info"][0]["tree_structure"]["split_feature"] = 7
    with pytest.raises(kr.WeightsError, match=r"tree_info\[0\].tree_structure.split_feature"):
        kr.TreeEnsemble.from_lightgbm_json(json.dumps(d))
    # a dangling child
    d = json.loads(good)
    d["tree_info"][1]["tree_structure"]["left_child"] = {"leaf_weight": 3}
    with pytest.raises(kr.WeightsError, match="dangling"):
        kr.TreeEnsemble.from_lightgbm_json(json.dumps(d))
    # inputs of the wrong width
    m = kr.TreeEnsemble.from_lightgbm_json(good)
    with pytest.raises(kr.InputError, match="3 features"):
        m.predict(np.zeros((4, 2)))
    with pytest.raises(kr.InputError, match="3 features"):
        m.predict_one([1.0, 2.0])


# ---------------------------------------------------------------------------------------------
# the predictive scheme, eq. 2.64–2.66, and the predictive rate, eq. 5.15–5.16


def scheme_reference(force, op_pred, top_pred, alpha_f, kind):
    """An independent loop: updates, felt force. op_pred/top_pred are LightGBM's predictions
    (gbdt) or None (zoh, folp: the model is the samples sent so far)."""
    n = len(force)
    updates = np.zeros(n, bool)
    felt = np.zeros_like(force)
    predicted = np.zeros_like(force)
    sent = []  # (tick, force)
    for i in range(n):
        f = force[i]
        if kind == "gbdt":
            p_top, p_op = top_pred[i], op_pred[i]
        elif not sent:
            p_top = p_op = None
        elif kind == "zoh" or len(sent) == 1:
            p_top = p_op = sent[-1][1]
        else:
            (ta, a), (tb, b) = sent[-2], sent[-1]
            p_top = p_op = b + (b - a) * (i - tb) / (tb - ta)
        updates[i] = p_top is None or np.linalg.norm(f - p_top) > alpha_f * np.linalg.norm(f)
        felt[i] = f if updates[i] else p_op
        predicted[i] = 0.0 if p_op is None else p_op
        if updates[i]:
            sent.append((i, f.copy()))
    return updates, felt, predicted


@pytest.fixture(scope="module")
def force_models(force_data):
    x, f, _, _ = force_data
    boosters = [train(x, f[:, a], rounds=100, num_leaves=31) for a in range(3)]
    return boosters, [ours(b) for b in boosters]


@pytest.mark.parametrize("kind", ["gbdt", "zoh", "folp"])
def test_predictive_scheme_against_an_independent_loop(kind, force_models):
    from kinred_rs import predictive

    boosters, models = force_models
    rec = kr.simulate("foam", "tap", 3.0, seed=21)  # unseen by the models
    top, _ = predictive.command_features(rec, 0.1)
    op = predictive.features(rec.position, rec.velocity)
    force = np.ascontiguousarray(rec.force)
    if kind == "gbdt":
        op_pred = np.stack([b.predict(op, num_threads=1) for b in boosters], axis=1)
        top_pred = np.stack([b.predict(top, num_threads=1) for b in boosters], axis=1)
    else:
        op_pred = top_pred = None
    for alpha_f in (0.02, 0.1, 0.2):
        want_updates, want_felt, want_pred = scheme_reference(force, op_pred, top_pred, alpha_f, kind)
        r = predictive.run(rec, kind, alpha_f, 0.1, models if kind == "gbdt" else None)
        # LightGBM's predictions and ours agree to 1e-9, so the comparisons only differ at ties
        assert np.mean(r.updates == want_updates) > 0.999
        same = r.updates == want_updates
        np.testing.assert_allclose(r.felt[same], want_felt[same], rtol=1e-9, atol=1e-12)
        err = np.linalg.norm(r.felt - force, axis=1)
        assert r.predictive_rate == pytest.approx(np.mean(err <= alpha_f * np.linalg.norm(force, axis=1)), abs=1e-12)
        assert r.num_updates == int(np.sum(r.updates)) and r.updates.shape == (len(rec),)
        if kind == "gbdt":  # the OP's prediction alone (for zoh/folp it depends on the updates)
            np.testing.assert_allclose(r.op_prediction, want_pred, rtol=1e-9, atol=1e-12)
        err = np.linalg.norm(r.op_prediction - force, axis=1)
        assert r.prediction_rate == pytest.approx(np.mean(err <= alpha_f * np.linalg.norm(force, axis=1)), abs=1e-12)
    # a larger alpha_f never needs more updates for the classic predictors' first ticks
    assert predictive.run(rec, kind, 0.2, 0.1, models if kind == "gbdt" else None).num_updates <= \
        predictive.run(rec, kind, 0.02, 0.1, models if kind == "gbdt" else None).num_updates


def test_predictive_inputs_are_checked(force_models):
    from kinred_rs import predictive

    _, models = force_models
    rec = kr.simulate("foam", "tap", 0.5, seed=2)
    with pytest.raises(kr.ConfigError, match="one per force axis"):
        predictive.run(rec, "gbdt", 0.1, 0.1, models[:2])
    with pytest.raises(kr.ConfigError, match="unknown predictor"):
        predictive.run(rec, "lstm")
    with pytest.raises(kr.ConfigError, match="invalid alpha"):
        predictive.run(rec, "zoh", -1.0)
    z = np.zeros((4, 3))
    with pytest.raises(kr.InputError):
        kr.predictive_scheme(z, np.zeros((4, 5)), np.zeros((4, 6)), "zoh")
    with pytest.raises(kr.InputError):
        kr.predictive_rate(z, np.zeros((3, 3)))


# ---------------------------------------------------------------------------------------------
# training, the force-model files, the shipped model, the CLI


def test_train_export_and_load(tmp_path):
    from kinred_rs.gbdt import load_force_model
    from kinred_rs.predictive import features as force_features
    from kinred_rs.training import train_gbdt

    rec = kr.simulate("wood", "tap", 3.0, seed=4)
    out = tmp_path / "m.json"
    path = train_gbdt.train_and_export(rec, "wood-tap", out, quiet=True, rounds=5, train_ticks=2000)
    fm = load_force_model(path)
    assert [m.num_trees for m in fm.models] == [5, 5, 5] and fm.trainer["train_ticks"] == 2000
    assert fm.trainer["data_sha256"] == train_gbdt.fingerprint(
        force_features(rec.position, rec.velocity)[:2000], rec.force[:2000])
    # the same data and seed give the same files
    again = train_gbdt.train_and_export(rec, "wood-tap", tmp_path / "n.json", quiet=True, rounds=5, train_ticks=2000)
    for a in ("x", "y", "z"):
        assert (tmp_path / f"m.{a}.json").read_bytes() == (tmp_path / f"n.{a}.json").read_bytes()
    assert again.name == "n.json"
    # LightGBM's own predictions (golden) are reproduced from the stripped dumps
    g = json.loads((tmp_path / "m.golden.json").read_text())
    x = np.array(g["inputs"], dtype=float)
    assert np.isnan(x).any()
    for i, a in enumerate("xyz"):
        np.testing.assert_allclose(fm.models[i].predict(x), g["outputs"][a], rtol=1e-9, atol=0)


def test_shipped_force_model_reproduces_lightgbm():
    from kinred_rs.gbdt import default_force_model, default_force_model_path

    fm = default_force_model()
    g = json.loads(default_force_model_path().with_name("gbdt_force.golden.json").read_text())
    x = np.array(g["inputs"], dtype=float)
    for i, a in enumerate("xyz"):
        np.testing.assert_allclose(fm.models[i].predict(x), g["outputs"][a], rtol=1e-9, atol=0)
    assert fm.trainer["lightgbm"] == lgb.__version__ and fm.trainer["train_ticks"] == 20_000


def test_bad_force_model_files(tmp_path):
    import shutil

    from kinred_rs.gbdt import default_force_model_path, load_force_model

    src = default_force_model_path()
    for f in src.parent.glob("gbdt_force*.json"):
        shutil.copy(f, tmp_path / f.name)
    m = tmp_path / "gbdt_force.json"
    doc = json.loads(m.read_text())

    def bad(mutate, match):
        d = json.loads(json.dumps(doc))
        mutate(d)
        m.write_text(json.dumps(d))
        with pytest.raises(kr.WeightsError, match=match):
            load_force_model(m)

    bad(lambda d: d.update(format_version=2), "format_version")
    bad(lambda d: d.update(kind="kinred.lstm"), "kind")
    bad(lambda d: d.update(features=d["features"][:5]), "features")
    bad(lambda d: d["axes"].pop("z"), "axes")
    m.write_text(json.dumps(doc)[:100])
    with pytest.raises(kr.WeightsError, match="truncated|invalid"):
        load_force_model(m)
    # a dump cut short, and one with another feature count
    m.write_text(json.dumps(doc))
    y = tmp_path / "gbdt_force.y.json"
    text = y.read_text()
    y.write_text(text[: len(text) // 2])
    with pytest.raises(kr.WeightsError, match="truncated"):
        load_force_model(m)
    d = json.loads(text)
    d["max_feature_idx"] = 6
    d["feature_names"].append("extra")
    y.write_text(json.dumps(d))
    with pytest.raises(kr.WeightsError, match=r"axes.y.*7 features"):
        load_force_model(m)
    (tmp_path / "gbdt_force.x.json").unlink()
    with pytest.raises(FileNotFoundError):
        load_force_model(m)


def test_cli_predictor_and_train(tmp_path):
    import subprocess
    import sys

    kinred = [sys.executable, "-m", "kinred_rs.cli"]
    src = tmp_path / "r.txt"
    subprocess.run([*kinred, "simulate", "--material", "marble", "--motion", "tap", "--seconds", "2", "--seed", "3",
                    "-o", src, "--quiet"], check=True)
    out = {}
    for p in ("gbdt", "zoh", "folp"):
        r = subprocess.run([*kinred, "evaluate", src, "--predictor", p, "--alpha", "0.1", "--json"],
                           capture_output=True, text=True, check=True)
        out[p] = json.loads(r.stdout)
        assert out[p]["predictor"] == p and out[p]["n"] == 2000 and 0 <= out[p]["prediction_rate"] <= 1
    from kinred_rs import predictive
    from kinred_rs.gbdt import default_force_model

    want = predictive.run(kr.read_recording(src), "gbdt", 0.1, 0.1, default_force_model().models)
    assert out["gbdt"]["updates"] == want.num_updates
    m = tmp_path / "cli.json"
    r = subprocess.run([*kinred, "train", "gbdt", "-o", m, "--rounds", "3", "--train-ticks", "1000", "--quiet", src],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([*kinred, "evaluate", src, "--predictor", "gbdt", "--model", m, "--json"],
                       capture_output=True, text=True, check=True)
    assert json.loads(r.stdout)["n"] == 2000
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    r = subprocess.run([*kinred, "evaluate", src, "--predictor", "gbdt", "--model", bad],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "kinred: error:" in r.stderr


def test_model_updates_ship_new_trees_and_the_op_matches_the_top(force_models):
    from kinred_rs import predictive
    from kinred_rs.training import gbdt_updates, train_gbdt

    boosters, models = force_models
    rec = kr.simulate("marble", "tap", 3.0, seed=31)
    plain = predictive.run(rec, "gbdt", 0.1, 0.1, models)
    r = gbdt_updates.run_with_updates(rec, boosters, 0.1, 0.1, refresh_every=50, rounds=3)
    # one refresh per 50 updates, each shipping 3 new trees per axis
    assert len(r.refresh_ticks) == r.num_updates // 50 > 0
    assert [m.num_trees for m in r.op_models] == [b.num_trees() + 3 * len(r.refresh_ticks) for b in boosters]
    assert all(b > 0 for b in r.refresh_bytes) and all(0 < c < b for c, b in zip(r.refresh_binary_bytes,
                                                                                r.refresh_bytes, strict=True))
    # the OP's appended model is exactly the TOP's model after the updates
    for op, top in zip(r.op_models, r.top_boosters, strict=True):
        assert op == kr.TreeEnsemble.from_lightgbm_json(json.dumps(train_gbdt.stripped_dump(top)))
        x = np.ascontiguousarray(predictive.features(rec.position, rec.velocity))
        np.testing.assert_allclose(op.predict(x), top.predict(x, num_threads=1), rtol=1e-9, atol=0)
    # until the first refresh the run is the plain scheme's; an update shows the true sample
    first = r.refresh_ticks[0]
    np.testing.assert_array_equal(r.updates[:first], plain.updates[:first])
    np.testing.assert_array_equal(r.felt[r.updates], rec.force[r.updates])
    # the starting boosters were not changed
    assert [b.num_trees() for b in boosters] == [100, 100, 100]


def test_full_retraining_is_the_thesis_lambda_n(tmp_path):
    """mode='full': after each refresh the OP's model is LightGBM trained from scratch (here,
    independently) on the training set plus every update sample so far, with the model's
    recipe; the starting model is the shipped one, rebuilt from its own training data."""
    from kinred_rs import predictive
    from kinred_rs.gbdt import default_force_model
    from kinred_rs.training import train_gbdt

    fm = default_force_model()
    rec = kr.simulate("marble", "tap", 1.0, seed=41)
    r = predictive.retrain_run(rec, fm, mode="full", refresh_every=40, window=500)
    plain = predictive.run(rec, "gbdt", 0.1, 0.1, fm.models)
    assert len(r.refresh_ticks) == r.num_updates // 40 > 0
    first = r.refresh_ticks[0]
    np.testing.assert_array_equal(r.updates[:first], plain.updates[:first])
    np.testing.assert_array_equal(r.felt[r.updates], rec.force[r.updates])
    # the last refresh, recomputed: the shipped data, the update samples up to it, from scratch
    train_rec, _ = train_gbdt.default_data()
    tx = predictive.features(train_rec.position, train_rec.velocity)[:20000]
    tf = train_rec.force[:20000]
    top, _ = predictive.command_features(rec, 0.1)
    kept = np.flatnonzero(r.updates[:r.refresh_ticks[-1]])
    x_all, f_all = np.vstack([tx, top[kept]]), np.vstack([tf, rec.force[kept]])
    params = {"objective": "regression", "num_leaves": 31, "learning_rate": 0.1, "min_data_in_leaf": 20,
              "seed": 0, "deterministic": True, "num_threads": 2, "force_row_wise": True, "verbose": -1}
    probe = np.ascontiguousarray(predictive.features(rec.position, rec.velocity))
    for a in range(3):
        b = lgb.train(params, lgb.Dataset(x_all, f_all[:, a]), num_boost_round=100)
        np.testing.assert_array_equal(r.op_models[a].predict(probe), b.predict(probe, num_threads=1))
    d = r.to_dict()
    assert d["retrain"] == "full" and d["refreshes"] == len(r.refresh_ticks) and d["update_bytes"] > 0
    assert d["hpw_windows"]["windows"] == 2


def test_cli_retrain_and_its_errors(tmp_path):
    src = tmp_path / "m.txt"
    kr.write_recording(kr.simulate("marble", "tap", 1.0, seed=42), src)
    kinred = [sys.executable, "-m", "kinred_rs.cli", "evaluate", str(src), "--predictor"]
    r = subprocess.run([*kinred, "gbdt", "--retrain", "continue", "--refresh-every", "30", "--json"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["retrain"] == "continue" and d["refreshes"] == d["updates"] // 30 > 0
    bad = tmp_path / "other.txt"
    kr.write_recording(kr.simulate("wood", "drag", 1.0, seed=1), bad)
    from kinred_rs.gbdt import default_force_model_path

    cases = [(["zoh", "--retrain", "full"], "needs --predictor gbdt"),
             (["gbdt", "--retrain", "full", "--model", default_force_model_path()], "needs --train-data"),
             (["gbdt", "--retrain", "full", "--model", default_force_model_path(), "--train-data", bad],
              "does not reproduce the force model"),
             (["gbdt", "--window", "0"], "--window must be >= 1")]
    for extra, msg in cases:
        r = subprocess.run([*kinred, *map(str, extra)], capture_output=True, text=True)
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and msg in r.stderr, r.stderr
