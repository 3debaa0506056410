"""The LSTM weights format (docs/weights.md) and its golden files, from a torch model (written
by :mod:`kinred_rs.weights`, the one writer of every weights file).

``export_lstm`` writes ``kind = "kinred.lstm"``, ``format_version = 1``: the torch
``nn.LSTM`` + ``nn.Linear(H, 1)`` parameters as float64 JSON numbers (``repr`` precision, so
the float32 weights of training cross exactly), the scaler, the label rule and what trained
it. ``export_golden`` writes ``<model>.golden.json``: raw input samples and torch's outputs for
them, computed in float64, which cargo test and pytest compare with the Rust inference.

The model object only needs two attributes: ``lstm`` (an ``nn.LSTM`` with ``batch_first=True``,
no projection, unidirectional) and ``head`` (an ``nn.Linear(hidden_size, 1)``).
"""

from __future__ import annotations

import copy
import hashlib
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Union

import numpy as np
import torch
from torch import nn

from .. import weights
from .labels import Scaler

KIND = "kinred.lstm"
GOLDEN_KIND = "kinred.lstm.golden"
FORMAT_VERSION = 1
MODES = ("window", "streaming")
GOLDEN_TOLERANCE = 1e-5
#: Windows evaluated per torch call when computing window-mode outputs.
_BATCH = 4096

PathLike = Union[str, "os.PathLike[str]"]


def data_fingerprint(arrays: Iterable[np.ndarray]) -> str:
    """sha256 over the training arrays, in order: for each, its shape as text, then its float64
    little-endian C-order bytes. Same arrays, same fingerprint, on any machine."""
    h = hashlib.sha256()
    for a in arrays:
        m = np.ascontiguousarray(np.asarray(a, dtype="<f8"))
        h.update(repr(tuple(m.shape)).encode())
        h.update(m.tobytes())
    return h.hexdigest()


def _check_model(model: nn.Module) -> tuple[nn.LSTM, nn.Linear]:
    lstm = getattr(model, "lstm", None)
    head = getattr(model, "head", None)
    if not isinstance(lstm, nn.LSTM) or not isinstance(head, nn.Linear):
        raise TypeError("the model needs an nn.LSTM `lstm` and an nn.Linear `head`")
    if not lstm.batch_first or lstm.bidirectional or lstm.proj_size or not lstm.bias:
        raise ValueError("only batch_first, unidirectional LSTMs with biases and no projection are exported")
    if head.in_features != lstm.hidden_size or head.out_features != 1:
        raise ValueError(f"the head must be Linear({lstm.hidden_size}, 1)")
    return lstm, head


def _floats(t: torch.Tensor) -> list:
    return t.detach().cpu().double().tolist()


def model_dict(
    model: nn.Module,
    *,
    mode: str,
    signal: str,
    timestep: int,
    scaler: Scaler,
    labels: Mapping[str, Any],
    trainer_info: Mapping[str, Any],
) -> dict[str, Any]:
    """The weights file as a dict (what :func:`export_lstm` writes)."""
    lstm, head = _check_model(model)
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r} (expected window or streaming)")
    if int(timestep) < 1:
        raise ValueError("timestep must be >= 1")
    if scaler.dof != lstm.input_size:
        raise ValueError(f"the scaler has {scaler.dof} axes, the LSTM input_size is {lstm.input_size}")
    for k in ("alpha", "magnitude"):
        if k not in labels:
            raise ValueError(f"labels needs {k!r}")
    layers = []
    for i in range(lstm.num_layers):
        layers.append(
            {
                "weight_ih": _floats(getattr(lstm, f"weight_ih_l{i}")),
                "weight_hh": _floats(getattr(lstm, f"weight_hh_l{i}")),
                "bias_ih": _floats(getattr(lstm, f"bias_ih_l{i}")),
                "bias_hh": _floats(getattr(lstm, f"bias_hh_l{i}")),
            }
        )
    trainer = {"torch": torch.__version__}
    trainer.update(trainer_info)
    d = {
        "kind": KIND,
        "format_version": FORMAT_VERSION,
        "mode": mode,
        "signal": str(signal),
        "input_size": int(lstm.input_size),
        "hidden_size": int(lstm.hidden_size),
        "num_layers": int(lstm.num_layers),
        "timestep": int(timestep),
        "scaler": scaler.to_dict(),
        "labels": {
            "alpha": float(labels["alpha"]),
            "magnitude": str(labels["magnitude"]),
            "comparison": str(labels.get("comparison", "strict")),
        },
        "layers": layers,
        "head": {"weight": _floats(head.weight), "bias": _floats(head.bias)},
        "trainer": trainer,
    }
    weights.check(d)
    return d


def export_lstm(
    model: nn.Module,
    path: PathLike,
    *,
    mode: str,
    signal: str,
    timestep: int,
    scaler: Scaler,
    labels: Mapping[str, Any],
    trainer_info: Mapping[str, Any],
) -> Path:
    """Write the model to ``path`` in the format of docs/weights.md and return the path.

    ``labels``: ``{"alpha", "magnitude", "comparison"}`` of the PD run that labelled the data;
    ``trainer_info``: epochs, loss, data fingerprint and anything else worth keeping (the torch
    version is added here).
    """
    return weights.write(path, model_dict(model, mode=mode, signal=signal, timestep=timestep, scaler=scaler,
                                          labels=labels, trainer_info=trainer_info))


def golden_path(model_path: PathLike) -> Path:
    """``x.json`` → ``x.golden.json`` (a path already ending in ``.golden.json`` is kept)."""
    p = Path(model_path)
    if p.name.endswith(".golden.json"):
        return p
    stem = p.name[:-5] if p.name.endswith(".json") else p.name
    return p.with_name(stem + ".golden.json")


@torch.no_grad()
def torch_outputs(model: nn.Module, xn: np.ndarray, mode: str, timestep: int, *, double: bool = True) -> np.ndarray:
    """The model's output at every tick of the normalised signal ``xn`` (N, D), as the Rust
    codec computes it.

    ``window``: tick t runs the LSTM from a zero state over xn[max(0, t − timestep + 1) … t]
    (before a full window: the samples so far). ``streaming``: one run over the whole signal,
    (h, c) carried from tick to tick. ``double`` evaluates a float64 copy of the model (the
    golden outputs); otherwise float32 (faster, for evaluation).
    """
    lstm, _ = _check_model(model)
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}")
    dtype = torch.float64 if double else torch.float32
    m = copy.deepcopy(model).to(dtype).eval()
    x = torch.as_tensor(np.asarray(xn, dtype=np.float64), dtype=dtype)
    n = x.shape[0]
    if n == 0:
        return np.zeros(0)

    def head(h: torch.Tensor) -> torch.Tensor:
        return m.head(h).squeeze(-1)

    if mode == "streaming":
        out, _ = m.lstm(x.unsqueeze(0))
        return head(out[0]).double().numpy()
    # Ticks 0 … timestep − 1: the window is the whole prefix, i.e. one run from a zero state.
    first = min(n, timestep)
    out, _ = m.lstm(x[:first].unsqueeze(0))
    res = [head(out[0])]
    if n > timestep:
        wins = x.unfold(0, timestep, 1).transpose(1, 2)[1:]  # window ending at tick t = timestep … n − 1
        for s in range(0, wins.shape[0], _BATCH):
            o, _ = m.lstm(wins[s : s + _BATCH].contiguous())
            res.append(head(o[:, -1, :]))
    return torch.cat(res).double().numpy()


def export_golden(
    model: nn.Module,
    path: PathLike,
    inputs_raw: np.ndarray,
    *,
    mode: str,
    timestep: int,
    scaler: Scaler,
    model_name: Optional[str] = None,
    tolerance: float = GOLDEN_TOLERANCE,
) -> Path:
    """Write the golden file beside the model at ``path`` (``<model>.golden.json``, see
    :func:`golden_path`): the raw inputs and torch's float64 outputs at every tick, including
    the first (which the codec sends regardless)."""
    raw = np.ascontiguousarray(np.asarray(inputs_raw, dtype=np.float64))
    if raw.ndim != 2 or raw.shape[1] != scaler.dof:
        raise ValueError(f"inputs_raw must be (T, {scaler.dof}), got {raw.shape}")
    if not np.all(np.isfinite(raw)):
        raise ValueError("inputs_raw holds NaN or Inf")
    outputs = torch_outputs(model, scaler.transform(raw), mode, timestep, double=True)
    gp = golden_path(path)
    name = model_name if model_name is not None else Path(path).name
    if name.endswith(".golden.json"):
        name = name[: -len(".golden.json")] + ".json"
    weights.write(
        gp,
        {
            "kind": GOLDEN_KIND,
            "format_version": FORMAT_VERSION,
            "model": name,
            "inputs": raw.tolist(),
            "outputs": [float(v) for v in outputs],
            "tolerance": float(tolerance),
        },
    )
    return gp
