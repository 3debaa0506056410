"""The GBDT force predictor (thesis §2.6): three LightGBM regressors, one per force axis, on the
features (position, velocity), evaluated by the Rust core (:class:`TreeEnsemble`).

A force model on disk is a manifest (``kind = "kinred.gbdt.force"``, written by
:mod:`kinred_rs.training.train_gbdt`) naming three LightGBM JSON dumps beside it. The shipped
default (``models/gbdt_force.json``) was trained on simulated marble tapping (docs/gbdt.md).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Union

import numpy as np

from . import _kinred_rs as _rs
from ._kinred_rs import TreeEnsemble

KIND = "kinred.gbdt.force"
FORMAT_VERSION = 1
AXES = ("x", "y", "z")
FEATURES = ["position_x", "position_y", "position_z", "velocity_x", "velocity_y", "velocity_z"]

PathLike = Union[str, "os.PathLike[str]"]


@dataclass(frozen=True)
class ForceModel:
    """The three per-axis ensembles and the manifest they came from."""

    path: Path
    models: tuple[TreeEnsemble, TreeEnsemble, TreeEnsemble]
    trainer: dict[str, Any]

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(N, 6) features → (N, 3) force."""
        x = np.ascontiguousarray(features, dtype=np.float64)
        return np.stack([m.predict(x) for m in self.models], axis=1)


def _bad(path: Path, field: str, reason: str) -> _rs.WeightsError:
    return _rs.WeightsError(f"{path}: field {field}: {reason}")


def load_force_model(path: PathLike) -> ForceModel:
    """Read a force-model manifest and its three dumps; WeightsError names what is wrong."""
    path = Path(os.fspath(path))
    text = path.read_text()  # FileNotFoundError as is
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise _bad(path, "(document)", f"{'truncated' if e.pos >= len(text) - 1 else 'invalid'} JSON: {e}") from None
    if not isinstance(doc, dict):
        raise _bad(path, "(document)", "expected a JSON object")
    if doc.get("kind") != KIND:
        raise _bad(path, "kind", f"expected {KIND!r}, got {doc.get('kind')!r}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise _bad(path, "format_version", f"this reader knows {FORMAT_VERSION}, got {doc.get('format_version')!r}")
    if doc.get("features") != FEATURES:
        raise _bad(path, "features", f"expected {FEATURES}, got {doc.get('features')!r}")
    axes = doc.get("axes")
    if not isinstance(axes, dict) or sorted(axes) != sorted(AXES) or not all(isinstance(v, str) for v in axes.values()):
        raise _bad(path, "axes", "expected file names for x, y and z")
    models = []
    for a in AXES:
        m = TreeEnsemble.load_lightgbm(path.parent / axes[a])
        if m.num_features != len(FEATURES):
            raise _bad(path, f"axes.{a}", f"the dump takes {m.num_features} features, a force model {len(FEATURES)}")
        models.append(m)
    trainer = doc.get("trainer") if isinstance(doc.get("trainer"), dict) else {}
    return ForceModel(path, (models[0], models[1], models[2]), trainer)


def default_force_model_path() -> Path:
    return Path(str(resources.files("kinred_rs") / "models" / "gbdt_force.json"))


def default_force_model() -> ForceModel:
    return load_force_model(default_force_model_path())
