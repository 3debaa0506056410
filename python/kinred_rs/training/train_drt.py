"""Training of the dimensionality-reduction networks (torch), and their export in the
``kinred.autoencoder`` / ``kinred.mlp`` formats (docs/weights.md) that the Rust core runs.

- The stacked autoencoder (Fig. 2.10): 6-4-3 encoder and 3-4-6 decoder for position +
  velocity, 3-2 / 2-3 for force; tanh (default) or sigmoid hidden layers, identity on the
  embedding and the output. Inputs are min-max scaled to [0, 1] on the training data (the
  scaler is in the file), and the decoder's output is scaled back.
- The UMAP reconstruction network (Fig. 2.11): a dense d-128-256-512-128-D network from the
  UMAP embedding back to the sample.

Training is full-batch-free minibatch Adam on MSE, seeded, on CPU. ``export_*`` writes the
float32 weights as float64 JSON numbers, plus golden inputs and torch's float64 outputs
(``golden``), which the tests compare with the Rust inference to 1e-5.

    python -m kinred_rs.training.train_drt sae --signal force -o sae_force.json [FILES ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import torch
from torch import nn

from .. import weights

SAE_SHAPES = {"position_velocity": (6, 4, 3), "force": (3, 2)}
GOLDEN_TOLERANCE = 1e-5
_ACT = {"tanh": nn.Tanh, "sigmoid": nn.Sigmoid, "relu": nn.ReLU}


def _dense(sizes: Sequence[int], hidden: str, last: str = "identity") -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        act = hidden if i < len(sizes) - 2 else last
        if act != "identity":
            layers.append(_ACT[act]())
    return nn.Sequential(*layers)


def _scaler(x: np.ndarray) -> dict[str, list[float]]:
    return {"min": x.min(axis=0).tolist(), "max": x.max(axis=0).tolist()}


def _scale(x: np.ndarray, s: dict[str, list[float]]) -> np.ndarray:
    lo, hi = np.asarray(s["min"]), np.asarray(s["max"])
    span = np.where(hi > lo, hi - lo, 1.0)
    return np.where(hi > lo, (x - lo) / span, 0.0)


def _fit(model: nn.Module, inputs: np.ndarray, targets: np.ndarray, epochs: int, seed: int, lr: float = 3e-3,
         batch: int = 256) -> float:
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    xi = torch.tensor(inputs, dtype=torch.float32)
    xt = torch.tensor(targets, dtype=torch.float32)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    loss_fn = nn.MSELoss()
    loss = float("nan")
    for _ in range(epochs):
        order = rng.permutation(len(xi))
        for s in range(0, len(order), batch):
            idx = order[s : s + batch]
            opt.zero_grad()
            out = model(xi[idx])
            lv = loss_fn(out, xt[idx])
            lv.backward()
            opt.step()
        with torch.no_grad():
            loss = float(loss_fn(model(xi), xt))
    return loss


def _layers(seq: nn.Sequential) -> list[dict[str, Any]]:
    out = []
    mods = list(seq)
    for i, m in enumerate(mods):
        if isinstance(m, nn.Linear):
            nxt = mods[i + 1] if i + 1 < len(mods) else None
            act = {nn.Tanh: "tanh", nn.Sigmoid: "sigmoid", nn.ReLU: "relu"}.get(type(nxt), "identity")
            out.append({"weight": m.weight.detach().double().tolist(), "bias": m.bias.detach().double().tolist(),
                        "activation": act})
    return out


def _forward64(seq: nn.Sequential, x: np.ndarray) -> np.ndarray:
    m = _copy64(seq)
    with torch.no_grad():
        return m(torch.tensor(x, dtype=torch.float64)).numpy()


def _copy64(seq: nn.Sequential) -> nn.Sequential:
    import copy

    return copy.deepcopy(seq).double()


def train_sae(x: np.ndarray, signal: str, hidden: str = "tanh", epochs: int = 60, seed: int = 0
              ) -> tuple[dict[str, Any], float]:
    """Trains the stacked autoencoder for ``signal`` ("position_velocity": 6-4-3, "force":
    3-2) on the rows of ``x``; returns the ``kinred.autoencoder`` document and the final MSE
    (on the scaled data)."""
    sizes = SAE_SHAPES[signal]
    if x.shape[1] != sizes[0]:
        raise ValueError(f"{signal} samples have {sizes[0]} values, got {x.shape[1]}")
    scaler = _scaler(x)
    xs = _scale(x, scaler)
    torch.manual_seed(seed)  # the initial weights too
    enc = _dense(sizes, hidden)
    dec = _dense(sizes[::-1], hidden)
    model = nn.Sequential(enc, dec)
    # one thread: these nets are tiny, threads do not help. (Training is seeded, but float32
    # kernels are not bit-reproducible from run to run; on a few thousand samples the final
    # loss varies by up to 2x, on the 30 000 of the shipped models by under 1e-6.)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        loss = _fit(model, xs, xs, epochs, seed)
    finally:
        torch.set_num_threads(threads)
    golden_x = x[np.linspace(0, len(x) - 1, 50).astype(int)]
    gy = _forward64(enc, _scale(golden_x, scaler))
    gr = _forward64(dec, gy)
    lo, hi = np.asarray(scaler["min"]), np.asarray(scaler["max"])
    doc = {
        "kind": "kinred.autoencoder", "format_version": 1, "signal": signal,
        "encoder": {"input_scaler": scaler, "layers": _layers(enc)},
        "decoder": {"output_scaler": scaler, "layers": _layers(dec)},
        "golden": {"inputs": golden_x.tolist(), "embedding": gy.tolist(),
                   "reconstruction": (lo + gr * (hi - lo)).tolist(), "tolerance": GOLDEN_TOLERANCE},
        "trainer": {"torch": torch.__version__, "epochs": epochs, "seed": seed, "hidden": hidden,
                    "loss": "mse on min-max scaled samples", "final_loss": loss, "samples": int(len(x))},
    }
    return doc, loss


def train_reconstruction(y: np.ndarray, x: np.ndarray, epochs: int = 40, seed: int = 0,
                         hidden: Sequence[int] = (128, 256, 512, 128)) -> tuple[dict[str, Any], float]:
    """Trains the UMAP reconstruction network (Fig. 2.11: d-128-256-512-128-D, ReLU) from the
    embedding ``y`` to the samples ``x``; returns the ``kinred.mlp`` document and the final MSE."""
    ys, xs = _scaler(y), _scaler(x)
    torch.manual_seed(seed)
    net = _dense([y.shape[1], *hidden, x.shape[1]], "relu")
    loss = _fit(net, _scale(y, ys), _scale(x, xs), epochs, seed, lr=1e-3)
    gi = y[np.linspace(0, len(y) - 1, 50).astype(int)]
    go = _forward64(net, _scale(gi, ys))
    lo, hi = np.asarray(xs["min"]), np.asarray(xs["max"])
    doc = {
        "kind": "kinred.mlp", "format_version": 1, "role": "umap-reconstruction",
        "input_scaler": ys, "output_scaler": xs, "layers": _layers(net),
        "golden": {"inputs": gi.tolist(), "outputs": (lo + go * (hi - lo)).tolist(), "tolerance": GOLDEN_TOLERANCE},
        "trainer": {"torch": torch.__version__, "epochs": epochs, "seed": seed, "final_loss": loss,
                    "samples": int(len(x))},
    }
    return doc, loss


def main(argv: Optional[Sequence[str]] = None) -> int:
    from ..recording import read_recording, simulate

    p = argparse.ArgumentParser(prog="kinred train sae", description="train the stacked autoencoder")
    p.add_argument("files", nargs="*", type=Path, help="training recordings (default: simulated foam tapping)")
    p.add_argument("--signal", choices=["position_velocity", "force"], default="force")
    p.add_argument("--hidden", choices=["tanh", "sigmoid"], default="tanh")
    p.add_argument("--epochs", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--output", required=True, type=Path)
    a = p.parse_args(argv)
    recs = [read_recording(f) for f in a.files] or [simulate("foam", "tap", 30.0, seed=300)]
    x = np.concatenate([np.hstack([r.position, r.velocity]) if a.signal == "position_velocity" else r.force
                        for r in recs])
    doc, loss = train_sae(np.ascontiguousarray(x), a.signal, a.hidden, a.epochs, a.seed)
    weights.write(a.output, doc)
    print(f"wrote {a.output}: {a.signal} SAE, final scaled MSE {loss:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
