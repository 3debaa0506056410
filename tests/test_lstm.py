"""The LSTM codec through the binding: golden parity with torch (both modes), its streaming
properties, the codec end to end, and every kind of bad weights file."""

import json
from pathlib import Path

import numpy as np
import pytest

import kinred_rs as kr
from kinred_rs.lstm import lstm_codec

from reference import pd_flags_and_zoh

FIX = Path(__file__).parent / "fixtures"
MODES = ["window", "streaming"]


@pytest.fixture(params=MODES)
def mode(request):
    return request.param


def model_and_golden(mode):
    model = kr.LstmModel.load(FIX / f"lstm_{mode}.json")
    golden = json.loads((FIX / f"lstm_{mode}.golden.json").read_text())
    return model, golden


def test_golden_parity_with_torch(mode):
    model, golden = model_and_golden(mode)
    assert model.mode == mode
    x = np.array(golden["inputs"], dtype=np.float64)
    want = np.array(golden["outputs"])
    _, outputs = kr.LstmEncoder(model).encode(x)
    np.testing.assert_allclose(outputs, want, rtol=0, atol=1e-5)
    enc = kr.LstmEncoder(model)
    pushed = []
    for s in x:
        enc.push(s)
        pushed.append(enc.last_output)
    np.testing.assert_allclose(pushed, want, rtol=0, atol=1e-5)


def test_decisions_are_eq_3_6_and_first_sample_is_sent(mode):
    model, golden = model_and_golden(mode)
    x = np.array(golden["inputs"])
    flags, outputs = kr.LstmEncoder(model).encode(x)
    assert flags[0]
    np.testing.assert_array_equal(flags[1:], outputs[1:] > 0)


def test_push_equals_encode_chunking_and_reset(mode, foam_tap):
    model, _ = model_and_golden(mode)
    x = foam_tap.velocity[:400]
    whole, _ = kr.LstmEncoder(model).encode(x)
    enc = kr.LstmEncoder(model)
    np.testing.assert_array_equal([enc.push(tuple(s)) for s in x], whole)
    assert enc.seen == 400 and enc.sent == int(whole.sum())
    enc.reset()
    parts = np.concatenate([enc.encode(x[:33])[0], enc.encode(x[33:250])[0], enc.encode(x[250:])[0]])
    np.testing.assert_array_equal(parts, whole)


def test_recording_shorter_than_the_window():
    model, golden = model_and_golden("window")
    assert model.timestep == 20
    x = np.array(golden["inputs"])[:5]  # 5 < timestep: the model runs over the samples so far
    _, outputs = kr.LstmEncoder(model).encode(x)
    np.testing.assert_allclose(outputs, np.array(golden["outputs"])[:5], atol=1e-5)
    one = kr.LstmEncoder(model).encode(x[:1])[0]
    assert one.tolist() == [True]


@pytest.mark.parametrize("predictor", ["zoh", "folp"])
def test_codec_end_to_end_on_a_simulated_recording(foam_tap, predictor):
    model, _ = model_and_golden("window")
    x = foam_tap.velocity[:2000]
    flags, outputs, recon = lstm_codec(x, model, predictor)
    np.testing.assert_array_equal(recon, kr.reconstruct(x, flags, predictor))
    if predictor == "zoh":
        # ZOH: the receiver shows the last sample the LSTM sent
        last = np.maximum.accumulate(np.where(flags, np.arange(len(x)), 0))
        np.testing.assert_array_equal(recon, x[last])
    res = kr.encode(foam_tap, signal="velocity", codec="lstm" if predictor == "zoh" else "lstm-folp",
                    model=FIX / "lstm_window.json")
    assert res.n == len(foam_tap) and 0 < res.rate <= 1 and np.isfinite(res.hpw_psnr_mean)
    # the PD labels the model imitates, for comparison (an independent numpy computation)
    pd_flags, _ = pd_flags_and_zoh(x, model.alpha, current=True)
    assert pd_flags.shape == flags.shape


def test_model_dof_must_match_the_signal(foam_tap):
    with pytest.raises(kr.InputError, match="values"):
        kr.LstmEncoder(kr.LstmModel.load(FIX / "lstm_window.json")).push([1.0, 2.0])
    with pytest.raises(kr.ConfigError, match="3-DoF"):
        kr.encode(kr.read_lever_log("foam"), signal="force", codec="lstm", model=FIX / "lstm_window.json")


def _write(tmp_path, doc, name="bad.json"):
    p = tmp_path / name
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return p


def _base():
    return json.loads((FIX / "lstm_window.json").read_text())


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.update(format_version=99), "format_version"),
        (lambda d: d.update(kind="kinred.gbdt"), "kind"),
        (lambda d: d.update(mode="bidirectional"), "mode"),
        (lambda d: d["layers"][1].pop("weight_hh"), "layers[1].weight_hh"),
        (lambda d: d["layers"][0]["weight_ih"].pop(), "layers[0].weight_ih"),
        (lambda d: d["layers"][0]["bias_ih"].append(0.0), "layers[0].bias_ih"),
        (lambda d: d["head"]["weight"][0].pop(), "head.weight"),
        (lambda d: d["scaler"].update(max=d["scaler"]["min"]), "scaler.max"),
        (lambda d: d.update(num_layers=3), "layers"),
        (lambda d: d.update(hidden_size=0), "hidden_size"),
        (lambda d: d.pop("scaler"), "scaler"),
        (lambda d: d["layers"][0]["weight_hh"][2].__setitem__(1, "x"), "(document): unexpected JSON content"),
    ],
)
def test_bad_weights_name_the_field(tmp_path, mutate, field):
    d = _base()
    mutate(d)
    p = _write(tmp_path, d)
    with pytest.raises(kr.WeightsError) as e:
        kr.LstmModel.load(p)
    msg = str(e.value)
    assert "bad.json" in msg and field in msg, msg
    assert isinstance(e.value, ValueError) and "\n" not in msg


def test_non_finite_and_truncated_weights(tmp_path):
    text = (FIX / "lstm_window.json").read_text()
    d = _base()
    d["layers"][0]["bias_hh"][3] = float("nan")
    p = _write(tmp_path, json.dumps(d))  # Python writes NaN, which JSON does not allow
    with pytest.raises(kr.WeightsError, match="bad.json"):
        kr.LstmModel.load(p)
    d = _base()
    d["layers"][0]["bias_hh"][3] = 1e400  # parses to inf
    p = _write(tmp_path, json.dumps(d).replace("Infinity", "1e400"))
    with pytest.raises(kr.WeightsError, match="number out of range|non-finite"):
        kr.LstmModel.load(p)
    p = _write(tmp_path, text[: len(text) // 2])
    with pytest.raises(kr.WeightsError, match="bad.json"):
        kr.LstmModel.load(p)
    p = _write(tmp_path, "")
    with pytest.raises(kr.WeightsError):
        kr.LstmModel.load(p)
    with pytest.raises(FileNotFoundError):
        kr.LstmModel.load(tmp_path / "missing.json")
    with pytest.raises(kr.WeightsError):
        kr.LstmModel.from_json("[1, 2, 3]", "list.json")


def test_shipped_models_per_alpha():
    from kinred_rs.lstm import default_model_path, model_for, model_path_for

    for signal in ("velocity", "force"):
        for mode in ("window", "streaming"):
            for alpha in (0.02, 0.05, 0.1, 0.15, 0.2):
                m = model_for(signal, mode, alpha)
                assert (m.mode, m.alpha) == (mode, alpha)
    assert model_path_for("force", "window", 0.1) == default_model_path("force", "window")
    with pytest.raises(kr.ConfigError, match=r"alpha 0.3 \(shipped: 0.02, 0.05, 0.1, 0.15, 0.2\)"):
        model_path_for("force", "window", 0.3)
