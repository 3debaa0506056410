"""pytest-benchmark of the stacked autoencoder (encode then decode) through the binding, beside
torch and onnxruntime running the same weights, same run: the shipped position + velocity model
(6-4-3 encoder, 3-4-6 decoder, tanh, min-max scaling in and out), the simulated foam tapping
(seed 0, 60 s, 60 000 samples of 6 values).

Single: one sample per call, timed in a Python ``for`` loop over 2 000 rows per round (the loop's
own cost, about 15 ns, included, as in a user's loop). kinred: ``Autoencoder.roundtrip_one`` on
a (6,) array; torch: the float32 module on a (1, 6) tensor under ``inference_mode``;
onnxruntime: the graph exported from it (float32) on a (1, 6) array. Batch: all 60 000 rows
(kinred: ``encode`` then ``decode``). One thread each. After the timing the outputs are asserted
close to kinred's (float64): 1e-4 relative to the signal's range for the float32 peers.
"""

import warnings

import numpy as np
import onnxruntime as ort
import pytest
import torch
from torch import nn

import kinred_rs as kr
from kinred_rs import drt

ROWS, ROUNDS, BATCH_ROUNDS = 2_000, 100, 20


class Sae(nn.Module):
    def __init__(self, doc):
        super().__init__()
        enc, dec = doc["encoder"], doc["decoder"]

        def seq(layers):
            mods = []
            for lay in layers:
                w = torch.tensor(lay["weight"], dtype=torch.float32)
                lin = nn.Linear(w.shape[1], w.shape[0])
                with torch.no_grad():
                    lin.weight.copy_(w)
                    lin.bias.copy_(torch.tensor(lay["bias"], dtype=torch.float32))
                mods.append(lin)
                if lay["activation"] == "tanh":
                    mods.append(nn.Tanh())
            return nn.Sequential(*mods)

        self.enc, self.dec = seq(enc["layers"]), seq(dec["layers"])
        lo = torch.tensor(enc["input_scaler"]["min"], dtype=torch.float32)
        hi = torch.tensor(enc["input_scaler"]["max"], dtype=torch.float32)
        self.register_buffer("lo", lo)
        self.register_buffer("span", hi - lo)

    def forward(self, x):
        return self.lo + self.dec(self.enc((x - self.lo) / self.span)) * self.span


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    import json

    torch.set_num_threads(1)
    rec = kr.simulate("foam", "tap", 60.0, seed=0)
    x = np.ascontiguousarray(np.hstack([rec.position, rec.velocity]))
    path = drt.default_sae_path("position_velocity")
    ours = kr.Autoencoder.load(str(path))
    module = Sae(json.loads(path.read_text())).eval()
    onnx_path = tmp_path_factory.mktemp("onnx") / "sae.onnx"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (torch.zeros(1, 6),), str(onnx_path), input_names=["x"], output_names=["y"],
                          dynamic_shapes={"x": {0: torch.export.Dim("n")}}, external_data=False, verbose=False)
    so = ort.SessionOptions()
    so.intra_op_num_threads = so.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(onnx_path), so, providers=["CPUExecutionProvider"])
    return x, ours, module, sess


def info(benchmark, impl, short, elements, reference=False):
    benchmark.extra_info.update(impl=impl, short=short, elements=elements, reference=reference)


def loop(benchmark, call, rows):
    def run():
        for r in rows:
            call(r)

    benchmark.pedantic(run, iterations=1, rounds=ROUNDS, warmup_rounds=2)


def close(got, x, ours):
    want = ours.decode(ours.encode(x))
    scale = x.max(0) - x.min(0)
    assert np.all(np.abs(np.asarray(got, float) - want) <= 1e-4 * scale + 1e-9)


def test_kinred_single(benchmark, setup):
    x, ours, _, _ = setup
    benchmark.group = "sae_roundtrip/single"
    info(benchmark, "kinred_rs Autoencoder.roundtrip_one((6,) array), in a Python loop", "kinred_rs", ROWS, True)
    loop(benchmark, ours.roundtrip_one, list(x[:ROWS]))


def test_torch_single(benchmark, setup):
    x, ours, module, _ = setup
    benchmark.group = "sae_roundtrip/single"
    info(benchmark, "torch float32 module((1, 6)), inference_mode, in a Python loop", "torch", ROWS)
    rows = [torch.tensor(r[None], dtype=torch.float32) for r in x[:ROWS]]
    with torch.inference_mode():
        loop(benchmark, module, rows)
        close(np.concatenate([module(r).numpy() for r in rows[:200]]), x[:200], ours)


def test_onnxruntime_single(benchmark, setup):
    x, ours, _, sess = setup
    benchmark.group = "sae_roundtrip/single"
    info(benchmark, "onnxruntime run((1, 6) float32), in a Python loop", "onnxruntime", ROWS)
    rows = [r[None].astype(np.float32) for r in x[:ROWS]]
    loop(benchmark, lambda r: sess.run(None, {"x": r}), rows)
    close(np.concatenate([sess.run(None, {"x": r})[0] for r in rows[:200]]), x[:200], ours)


def test_kinred_batch(benchmark, setup):
    x, ours, _, _ = setup
    benchmark.group = "sae_roundtrip/batch"
    info(benchmark, "kinred_rs Autoencoder.encode then decode (60 000 × 6)", "kinred_rs", len(x), True)
    benchmark.pedantic(lambda: ours.decode(ours.encode(x)), iterations=1, rounds=BATCH_ROUNDS, warmup_rounds=1)


def test_torch_batch(benchmark, setup):
    x, ours, module, _ = setup
    benchmark.group = "sae_roundtrip/batch"
    info(benchmark, "torch float32 module((60 000, 6)), inference_mode", "torch", len(x))
    xt = torch.tensor(x, dtype=torch.float32)
    with torch.inference_mode():
        got = benchmark.pedantic(lambda: module(xt), iterations=1, rounds=BATCH_ROUNDS, warmup_rounds=1)
    close(got.numpy(), x, ours)


def test_onnxruntime_batch(benchmark, setup):
    x, ours, _, sess = setup
    benchmark.group = "sae_roundtrip/batch"
    info(benchmark, "onnxruntime run((60 000, 6) float32)", "onnxruntime", len(x))
    x32 = x.astype(np.float32)
    got = benchmark.pedantic(lambda: sess.run(None, {"x": x32})[0], iterations=1, rounds=BATCH_ROUNDS,
                             warmup_rounds=1)
    close(got, x, ours)
