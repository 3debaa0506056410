"""The GBDT force predictor (thesis §2.6): three LightGBM regressors, one per force axis, on the
features (position, velocity), evaluated by the Rust core (:class:`TreeEnsemble`).

A force model on disk is a manifest (``kind = "kinred.gbdt.force"``, written by
:mod:`kinred_rs.training.train_gbdt`) naming three LightGBM JSON dumps beside it. The shipped
default (``models/gbdt_force.json``) was trained on simulated marble tapping (docs/gbdt.md).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Union

import numpy as np

from . import _kinred_rs as _rs
from ._kinred_rs import TreeEnsemble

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


def load_force_model(path: PathLike) -> ForceModel:
    """Read a force-model manifest and its three dumps (the core's ``ForceModel::load``);
    WeightsError names the file and field that is wrong, FileNotFoundError a missing file."""
    path = Path(os.fspath(path))
    x, y, z, trainer = _rs.load_force_model(path)
    return ForceModel(path, (x, y, z), trainer)


def default_force_model_path() -> Path:
    return Path(str(resources.files("kinred_rs") / "models" / "gbdt_force.json"))


def default_force_model() -> ForceModel:
    return load_force_model(default_force_model_path())
