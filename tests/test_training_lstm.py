"""The LSTM training pipeline: labels (eq. 2.17, Table 2.2), scaler and windows, the weights
format of docs/weights.md, golden outputs against torch and against an independent numpy LSTM,
a training smoke test in both modes, and the shipped models and fixtures.

torch is imported plainly: without it this module fails to import and the run fails.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

import kinred_rs as kr
from kinred_rs import lstm as kr_lstm
from kinred_rs.lstm import lstm_codec
from kinred_rs.training import export, labels, train_lstm

ROOT = Path(__file__).resolve().parents[1]

FIXTURES = ROOT / "tests" / "fixtures"
MODELS = ROOT / "python" / "kinred_rs" / "models"


# ---------------------------------------------------------------------------------------------
# independent references


def labels_loop(x: np.ndarray, alpha: float, magnitude: str = "current") -> np.ndarray:
    """Table 2.2 step 2 / eq. 2.17 written out: X[0] is sent (H = 0.5, V = X[0]); then
    H[k] = 0.5 and V ← X[k] iff ‖X[k] − V‖ > α‖X[k]‖ (current) or > α‖V‖ (reference)."""
    h = np.empty(len(x))
    v = x[0].copy()
    h[0] = 0.5
    for k in range(1, len(x)):
        d = math.sqrt(sum((a - b) ** 2 for a, b in zip(x[k], v, strict=True)))
        m = x[k] if magnitude == "current" else v
        if d > alpha * math.sqrt(sum(a * a for a in m)):
            h[k] = 0.5
            v = x[k].copy()
        else:
            h[k] = -0.5
    return h


def _sigmoid(z: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-z))


def numpy_lstm_outputs(model: dict, raw: np.ndarray) -> np.ndarray:
    """docs/weights.md read literally: scale, then per layer and tick gates = W_ih x + b_ih +
    W_hh h + b_hh split i, f, g, o; c' = f c + i g; h' = o tanh(c'); output = head · h_L + b.
    Window mode reruns the last `timestep` samples (fewer at the start) from zero state."""
    lo, hi = np.array(model["scaler"]["min"]), np.array(model["scaler"]["max"])
    xn = (raw - lo) / (hi - lo) - 0.5
    layers = [{k: np.array(v) for k, v in layer.items()} for layer in model["layers"]]
    hw, hb = np.array(model["head"]["weight"]), np.array(model["head"]["bias"])
    hsz = model["hidden_size"]

    def run(seq: np.ndarray, state):
        for x in seq:
            inp = x
            new = []
            for layer, (h, c) in zip(layers, state, strict=True):
                z = layer["weight_ih"] @ inp + layer["bias_ih"] + layer["weight_hh"] @ h + layer["bias_hh"]
                i, f, g, o = (z[j * hsz : (j + 1) * hsz] for j in range(4))
                c = _sigmoid(f) * c + _sigmoid(i) * np.tanh(g)
                h = _sigmoid(o) * np.tanh(c)
                new.append((h, c))
                inp = h
            state = new
        return float((hw @ state[-1][0] + hb)[0]), state

    zero = [(np.zeros(hsz), np.zeros(hsz)) for _ in layers]
    out = []
    if model["mode"] == "streaming":
        state = zero
        for t in range(len(xn)):
            y, state = run(xn[t : t + 1], state)
            out.append(y)
    else:
        ts = model["timestep"]
        for t in range(len(xn)):
            y, _ = run(xn[max(0, t - ts + 1) : t + 1], zero)
            out.append(y)
    return np.array(out)


def check_schema(d: dict) -> None:
    """Every field of docs/weights.md, with its shape."""
    assert d["kind"] == "kinred.lstm" and d["format_version"] == 1
    assert d["mode"] in ("window", "streaming")
    assert isinstance(d["signal"], str)
    dof, hs, nl, ts = d["input_size"], d["hidden_size"], d["num_layers"], d["timestep"]
    assert all(isinstance(v, int) and v >= 1 for v in (dof, hs, nl, ts))
    assert len(d["scaler"]["min"]) == dof and len(d["scaler"]["max"]) == dof
    assert all(b > a for a, b in zip(d["scaler"]["min"], d["scaler"]["max"], strict=True))
    assert set(d["labels"]) == {"alpha", "magnitude", "comparison"}
    assert d["labels"]["magnitude"] in ("current", "reference") and d["labels"]["comparison"] == "strict"
    assert len(d["layers"]) == nl
    for i, layer in enumerate(d["layers"]):
        assert set(layer) == {"weight_ih", "weight_hh", "bias_ih", "bias_hh"}
        inp = dof if i == 0 else hs
        assert np.array(layer["weight_ih"]).shape == (4 * hs, inp)
        assert np.array(layer["weight_hh"]).shape == (4 * hs, hs)
        assert np.array(layer["bias_ih"]).shape == (4 * hs,)
        assert np.array(layer["bias_hh"]).shape == (4 * hs,)
        assert all(np.all(np.isfinite(np.array(v))) for v in layer.values())
    assert np.array(d["head"]["weight"]).shape == (1, hs)
    assert np.array(d["head"]["bias"]).shape == (1,)
    tr = d["trainer"]
    assert {"torch", "epochs", "loss", "data"} <= set(tr)
    assert len(tr["data"]) == 64 and int(tr["data"], 16) >= 0


def torch_from_json(d: dict) -> train_lstm.LstmFlag:
    m = train_lstm.LstmFlag(d["input_size"], d["hidden_size"], d["num_layers"])
    with torch.no_grad():
        for i, layer in enumerate(d["layers"]):
            for k, v in layer.items():
                getattr(m.lstm, f"{k}_l{i}").copy_(torch.tensor(v))
        m.head.weight.copy_(torch.tensor(d["head"]["weight"]))
        m.head.bias.copy_(torch.tensor(d["head"]["bias"]))
    return m


def check_golden(model_path: Path, *, numpy_too: bool = True) -> dict:
    d = json.loads(model_path.read_text())
    g = json.loads(export.golden_path(model_path).read_text())
    assert set(g) == {"kind", "format_version", "model", "inputs", "outputs", "tolerance"}
    assert g["kind"] == "kinred.lstm.golden" and g["format_version"] == 1
    assert g["model"] == model_path.name and g["tolerance"] == 1e-5
    raw = np.array(g["inputs"])
    want = np.array(g["outputs"])
    assert raw.shape == (len(want), d["input_size"])
    m = torch_from_json(d).double()
    xn = labels.Scaler.from_dict(d["scaler"]).transform(raw)
    got = export.torch_outputs(m, xn, d["mode"], d["timestep"])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    if numpy_too:
        np.testing.assert_allclose(numpy_lstm_outputs(d, raw), want, rtol=0, atol=1e-9)
    return d


# ---------------------------------------------------------------------------------------------
# labels, scaler, windows


@pytest.mark.parametrize("magnitude", ["current", "reference"])
@pytest.mark.parametrize("signal", ["velocity", "force"])
def test_labels_match_the_equation(signal, magnitude, foam_tap, marble_drag):
    for rec in (foam_tap, marble_drag):
        x = rec.signal(signal)[:4000]
        got = labels.pd_labels(x, 0.1, magnitude)
        want = labels_loop(x, 0.1, magnitude)
        assert got.dtype == np.float64 and set(np.unique(got)) <= {-0.5, 0.5}
        np.testing.assert_array_equal(got, want)
        assert got[0] == 0.5 and 0 < np.mean(got > 0) < 1


def test_labels_zero_samples_never_divide():
    x = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [1.05, 0.0], [0.0, 0.0], [0.0, 0.0]])
    # current magnitude: 0 after 0 stays inside (0 > 0 is false); 0 after 1 leaves it.
    np.testing.assert_array_equal(labels.pd_labels(x, 0.1), [0.5, -0.5, 0.5, -0.5, 0.5, -0.5])
    np.testing.assert_array_equal(labels.pd_labels(x, 0.1), labels_loop(x, 0.1))
    np.testing.assert_array_equal(labels.pd_labels(x, 0.1, "reference"), labels_loop(x, 0.1, "reference"))
    with pytest.raises(ValueError, match="magnitude"):
        labels.pd_labels(x, 0.1, "peak")


def test_scaler_maps_training_range_and_widens_flat_axes():
    x = np.array([[0.0, 2.0, 5.0], [1.0, 4.0, 5.0], [0.5, 3.0, 5.0]])
    s = labels.Scaler.fit([x[:2], x[2:]])
    xn = s.transform(x)
    np.testing.assert_allclose(xn[:, :2].min(axis=0), -0.5)
    np.testing.assert_allclose(xn[:, :2].max(axis=0), 0.5)
    np.testing.assert_allclose(xn[:, 2], 0.0)  # flat axis widened to [2.5, 7.5]
    assert s.min[2] == 2.5 and s.max[2] == 7.5
    assert labels.Scaler.from_dict(s.to_dict()).to_dict() == s.to_dict()
    with pytest.raises(ValueError, match="NaN"):
        labels.Scaler.fit([np.array([[np.nan, 1.0]])])


def test_windows_follow_table_2_2():
    n, ts = 12, 4
    xn = np.arange(n * 2, dtype=float).reshape(n, 2)
    lab = np.where(np.arange(n) % 3 == 0, 0.5, -0.5)
    xw, yw = labels.windows(xn, lab, ts)
    # Table 2.2: for i = timestep … N, window X̄[i − timestep : i] and label H[i − 1].
    assert xw.shape == (n - ts + 1, ts, 2)
    for j, i in enumerate(range(ts, n + 1)):
        np.testing.assert_array_equal(xw[j], xn[i - ts : i])
        assert yw[j] == lab[i - 1]
    a, b = labels.time_split(xn, 0.75)
    assert len(a) == 9 and len(b) == 3 and np.array_equal(np.concatenate([a, b]), xn)


# ---------------------------------------------------------------------------------------------
# weights format and golden files


@pytest.mark.parametrize("mode", ["window", "streaming"])
def test_parity_fixtures(mode):
    d = check_golden(FIXTURES / f"lstm_{mode}.json")
    check_schema(d)
    assert (d["input_size"], d["hidden_size"], d["num_layers"], d["timestep"]) == (3, 8, 2, 20)
    g = json.loads((FIXTURES / f"lstm_{mode}.golden.json").read_text())
    out = np.array(g["outputs"])
    assert len(out) == 60 and (out > 0).any() and (out <= 0).any()


def test_window_and_streaming_outputs_differ_after_the_window_fills():
    """Window mode equals streaming over the prefix while the window is not full, then differs."""
    d = json.loads((FIXTURES / "lstm_window.json").read_text())
    raw = np.array(json.loads((FIXTURES / "lstm_window.golden.json").read_text())["inputs"])
    m = torch_from_json(d).double()
    xn = labels.Scaler.from_dict(d["scaler"]).transform(raw)
    w = export.torch_outputs(m, xn, "window", 20)
    s = export.torch_outputs(m, xn, "streaming", 20)
    np.testing.assert_allclose(w[:20], s[:20], atol=1e-12)
    assert np.max(np.abs(w[20:] - s[20:])) > 1e-4


def test_export_refuses_bad_models(tmp_path):
    m = train_lstm.LstmFlag(3, 4, 1)
    sc = labels.Scaler(np.zeros(3), np.ones(3))
    kw = dict(signal="force", timestep=10, scaler=sc, labels={"alpha": 0.1, "magnitude": "current"},
              trainer_info={"epochs": 1, "loss": "mse", "data": "0" * 64})
    with pytest.raises(ValueError, match="mode"):
        export.export_lstm(m, tmp_path / "a.json", mode="batch", **kw)
    with pytest.raises(ValueError, match="axes"):
        export.export_lstm(m, tmp_path / "a.json", mode="window", **{**kw, "scaler": labels.Scaler(np.zeros(2),
                                                                                                    np.ones(2))})
    with torch.no_grad():
        m.head.bias.fill_(float("nan"))
    with pytest.raises(ValueError, match=r"non-finite value at head\.bias"):
        export.export_lstm(m, tmp_path / "a.json", mode="window", **kw)
    assert not (tmp_path / "a.json").exists()


def test_fingerprint_depends_on_values_and_shapes():
    a = np.arange(6.0).reshape(3, 2)
    f = export.data_fingerprint([a])
    assert f == export.data_fingerprint([a.copy()])
    assert f != export.data_fingerprint([a.reshape(2, 3)])
    b = a.copy()
    b[1, 1] += 1e-12
    assert f != export.data_fingerprint([b])


# ---------------------------------------------------------------------------------------------
# training smoke test


@pytest.mark.parametrize("mode", ["window", "streaming"])
def test_train_smoke_export_reload_and_reproduce(mode, tmp_path):
    rec = kr.simulate("foam", "tap", 2.0, seed=5)
    kw = dict(mode=mode, layers=1, hidden=4, timestep=10, chunk=50, piece=300, epochs=2, windows_per_epoch=1000,
              seed=3, quiet=True, golden_ticks=80)
    p1 = train_lstm.train([rec], "force", 0.1, out_path=tmp_path / "a.json", **kw)
    p2 = train_lstm.train([rec], "force", 0.1, out_path=tmp_path / "b.json", **kw)
    d = check_golden(p1)
    check_schema(d)
    assert d["mode"] == mode and d["signal"] == "force" and d["labels"]["alpha"] == 0.1
    assert d["timestep"] == (10 if mode == "window" else 50)
    tr = d["trainer"]
    assert tr["epochs"] == 2 and tr["torch"] == torch.__version__
    assert tr["loss"] == "mse-balanced"  # SIGNAL_DEFAULTS for force
    train_part = rec.force[: int(round(0.7 * len(rec)))]
    assert tr["data"] == export.data_fingerprint([train_part])
    sc = labels.Scaler.fit([train_part])
    np.testing.assert_array_equal(d["scaler"]["min"], sc.min)
    np.testing.assert_array_equal(d["scaler"]["max"], sc.max)
    assert 0 <= tr["heldout"]["agreement"] <= 1 and tr["heldout"]["n"] == len(rec) - len(train_part)
    # Seeded: a second run writes the same weights and the same golden outputs.
    d2 = json.loads(p2.read_text())
    assert d2["layers"] == d["layers"] and d2["head"] == d["head"]
    g1 = json.loads(export.golden_path(p1).read_text())
    g2 = json.loads(export.golden_path(p2).read_text())
    assert g1["outputs"] == g2["outputs"] and g2["model"] == "b.json"


def test_losses_agree_on_the_decision_threshold():
    y = torch.tensor([-1.0, -0.1, 0.2, 0.7])
    lab = torch.tensor([-0.5, 0.5, 0.5, -0.5])
    for name in train_lstm.LOSSES:
        f = train_lstm.make_loss(name, 0.25)
        # Moving an output towards its label's side lowers every loss.
        better = y.clone()
        better[1] = 0.5
        assert f(better, lab) < f(y, lab), name
    with pytest.raises(ValueError, match="loss"):
        train_lstm.make_loss("hinge", 0.5)


def test_zoh_and_decide():
    x = np.arange(10.0).reshape(5, 2)
    f = train_lstm.decide(np.array([-1.0, 0.3, 0.0, -0.2, 1e-9]))
    np.testing.assert_array_equal(f, [True, True, False, False, True])
    np.testing.assert_array_equal(train_lstm.zoh(x, f), x[[0, 1, 1, 1, 4]])


def test_cli_trains(tmp_path, capsys):
    f = tmp_path / "rec.txt"
    kr.write_recording(kr.simulate("wood", "drag", 1.5, seed=2), f)
    out = tmp_path / "m.json"
    rc = train_lstm.main(["--signal", "velocity", "--alpha", "0.1", "-o", str(out), "--epochs", "1", "--hidden", "4",
                          "--layers", "1", "--timestep", "10", "--windows-per-epoch", "500", "--quiet", str(f)])
    assert rc == 0
    d = check_golden(out, numpy_too=False)
    assert d["trainer"]["datasets"] == ["rec.txt"]
    assert train_lstm.main(["--signal", "velocity", "--alpha", "-1", "-o", str(out), "--quiet", str(f)]) == 1
    assert "alpha" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# the shipped models


SHIPPED = [f"lstm_{s}_{m}.json" for s in ("velocity", "force") for m in ("window", "streaming")]
SWEEP = [f"sweep/lstm_{s}_{m}_a{a}.json" for s in ("velocity", "force") for m in ("window", "streaming")
         for a in ("0.02", "0.05", "0.15", "0.2")]


@pytest.mark.parametrize("name", SHIPPED + SWEEP)
def test_shipped_models(name):
    """Every shipped model: the schema, torch (float64) reproducing its golden outputs, the Rust
    kernel matching them to the golden tolerance, and what it was trained on."""
    d = check_golden(MODELS / name, numpy_too=False)
    check_schema(d)
    stem = Path(name).stem
    signal, mode = stem.split("_")[1:3]
    alpha = 0.1 if "_a" not in stem else float(stem.rsplit("_a", 1)[1])
    assert d["signal"] == signal and d["mode"] == mode and d["labels"]["alpha"] == alpha
    assert d["trainer"]["datasets"] == [f"{a}-{b}" for a in kr.MATERIALS for b in kr.MOTIONS]
    g = json.loads(export.golden_path(MODELS / name).read_text())
    assert len(g["outputs"]) == 300
    _, got, _ = lstm_codec(np.array(g["inputs"]), kr_lstm.load(MODELS / name), "zoh")
    assert np.max(np.abs(got - np.array(g["outputs"]))) < 1e-5


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_models_follow_torch_over_a_whole_recording(name, marble_drag):
    """The Rust kernel (f32) against torch in float64 over a recording none of them saw (10 s,
    seed 4), every tick: the outputs stay within the golden tolerance and the decisions are
    the same wherever torch's output is not within that tolerance of 0."""
    d = json.loads((MODELS / name).read_text())
    x = np.ascontiguousarray(marble_drag.signal(d["signal"]))
    if d["mode"] == "window":
        x = x[:3000]  # 3000 windows of 100 steps in torch
    m = torch_from_json(d)
    want = export.torch_outputs(m, labels.Scaler.from_dict(d["scaler"]).transform(x), d["mode"], d["timestep"])
    flags, got, _ = lstm_codec(x, kr_lstm.load(MODELS / name), "zoh")
    assert np.max(np.abs(got - want)) < 1e-5
    clear = np.abs(want) > 1e-5
    clear[0] = False  # the first sample is always sent
    np.testing.assert_array_equal(flags[clear], want[clear] > 0)
