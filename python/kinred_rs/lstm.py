"""The LSTM transmit-flag codec (thesis §2.3, chapter 3): a trained model looks at the recent
samples and says whether to send (eq. 3.6: send iff output > 0); the receiver runs ZOH or FOLP.

Inference runs in the Rust core (``crates/kinred-core/src/nn``); training is in
:mod:`kinred_rs.training` (torch, the ``train`` extra). Weights files: docs/weights.md.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path
from typing import Union

import numpy as np

from . import _kinred_rs as _rs
from ._kinred_rs import LstmEncoder, LstmModel

PathLike = Union[str, "os.PathLike[str]"]
MODES = ("window", "streaming")


def load(path: PathLike) -> LstmModel:
    """Load and validate an LSTM weights file; raises :class:`WeightsError` naming the field."""
    return LstmModel.load(os.fspath(path))


def default_model_path(signal: str, mode: str = "window") -> Path:
    """The shipped model for ``signal`` (velocity, force) and ``mode`` (window, streaming),
    trained on the simulated datasets at α = 0.1 (docs/lstm.md)."""
    if signal not in ("velocity", "force"):
        raise _rs.ConfigError(f"no default LSTM model for signal {signal!r} (velocity or force)")
    if mode not in MODES:
        raise _rs.ConfigError(f"unknown LSTM mode {mode!r} (expected window or streaming)")
    return Path(str(resources.files("kinred_rs") / "models" / f"lstm_{signal}_{mode}.json"))


def default_model(signal: str, mode: str = "window") -> LstmModel:
    return load(default_model_path(signal, mode))


def model_path_for(signal: str, mode: str, alpha: float) -> Path:
    """The shipped model trained at ``alpha``: the default at α = 0.1, else one of the α-sweep
    models (``models/sweep/``, trained like the default with only α changed; docs/lstm.md).
    :class:`ConfigError` names the α that ship when there is none for ``alpha``."""
    default = default_model_path(signal, mode)
    if abs(alpha - 0.1) < 1e-9:
        return default
    path = default.parent / "sweep" / f"lstm_{signal}_{mode}_a{alpha:g}.json"
    if not path.is_file():
        have = sorted({0.1, *(float(p.stem.rsplit("_a", 1)[1]) for p in
                              (default.parent / "sweep").glob(f"lstm_{signal}_{mode}_a*.json")
                              if not p.stem.endswith(".golden"))})
        raise _rs.ConfigError(f"no shipped {signal} {mode} LSTM model for alpha {alpha:g} "
                              f"(shipped: {', '.join(f'{a:g}' for a in have)})")
    return path


def model_for(signal: str, mode: str, alpha: float) -> LstmModel:
    return load(model_path_for(signal, mode, alpha))


def lstm_codec(
    samples: np.ndarray, model: LstmModel, predictor: str = "zoh"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whole signal: (flags, raw model outputs, what a loss-free ZOH/FOLP receiver shows)."""
    x = np.ascontiguousarray(samples, dtype=np.float64)
    flags, outputs = LstmEncoder(model).encode(x)
    return flags, outputs, _rs.reconstruct(x, flags, predictor)
