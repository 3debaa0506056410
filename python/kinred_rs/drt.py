"""Dimensionality-reduction codecs (the thesis's §2.4, chapter 4), scikit-learn style: every
sample is sent in fewer dimensions (position + velocity 6 → 3, force 3 → 2) and rebuilt on the
far side. The projections, the networks and the quantiser run in the Rust core
(``kinred_core::drt``, ``nn::mlp``); this module fits (PCA with scikit-learn, the autoencoder
with torch) and orchestrates. docs/drt.md has the details.

- :class:`PCACodec` — per block of M samples: mean, basis, projections (eq. 2.26–2.33).
- :class:`SAECodec` — the stacked autoencoder (Fig. 2.10), a shipped or trained
  ``kinred.autoencoder`` file.

Both give a :class:`DrtResult`: the embedding, the reconstruction, and the bits by eq. 4.11
and by a real 8-bit quantiser (``quantize=True`` also rebuilds from the quantised values).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from os import PathLike
from typing import Any, Optional, Union

import numpy as np

from . import _kinred_rs as _rs

#: Embedding size per signal (the thesis: position + velocity 6 → 3, force 3 → 2).
TARGET_DIMS = {"position_velocity": 3, "force": 2, "velocity": 2, "position": 2}
DEFAULT_BLOCK = 1000


def _matrix(x: Any, name: str = "samples") -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] == 0:
        raise _rs.InputError(f"{name} must be a non-empty (N, D) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise _rs.InputError(f"{name} has a non-finite value")
    return np.ascontiguousarray(a)


@dataclass
class DrtResult:
    embedding: np.ndarray
    reconstruction: np.ndarray
    bits_eq_4_11: int
    bits_quantized: int


@dataclass
class PCACodec:
    """PCA per block of ``block`` samples to ``n_components`` dimensions (scikit-learn's PCA
    fits; the projection and the inverse run in Rust). ``fit`` stores each block's mean and
    basis; ``transform`` / ``inverse_transform`` apply them; ``encode`` runs the codec."""

    n_components: int = 2
    block: int = DEFAULT_BLOCK
    quantize: bool = False
    means_: Optional[np.ndarray] = field(default=None, repr=False)
    bases_: Optional[np.ndarray] = field(default=None, repr=False)

    def fit(self, x: Any) -> "PCACodec":
        from sklearn.decomposition import PCA

        x = _matrix(x)
        d = self.n_components
        if not 1 <= d <= x.shape[1]:
            raise _rs.ConfigError(f"invalid n_components: {d} for {x.shape[1]}-D samples")
        if self.block < 1:
            raise _rs.ConfigError(f"invalid block: {self.block}")
        means, bases = [], []
        for s in range(0, len(x), self.block):
            part = x[s : s + self.block]
            if len(part) < d:
                raise _rs.ConfigError(f"a block of {len(part)} samples cannot be reduced to {d} dimensions")
            p = PCA(n_components=d, svd_solver="full").fit(part)
            means.append(p.mean_)
            bases.append(p.components_.T)  # D × d
        self.means_ = np.ascontiguousarray(means)
        self.bases_ = np.ascontiguousarray(bases)
        return self

    def encode(self, x: Any) -> DrtResult:
        x = _matrix(x)
        if self.means_ is None or len(self.means_) != -(-len(x) // self.block):
            self.fit(x)
        emb, rec, info = _rs.pca_codec(x, self.means_, self.bases_, self.block, self.quantize)
        return DrtResult(emb, rec, int(info["bits_eq_4_11"]), int(info["bits_quantized"]))

    def transform(self, x: Any) -> np.ndarray:
        return self.encode(x).embedding

    def fit_transform(self, x: Any) -> np.ndarray:
        return self.fit(x).encode(x).embedding


def default_sae_path(signal: str) -> Any:
    name = {"force": "sae_force.json", "position_velocity": "sae_position_velocity.json"}.get(signal)
    if name is None:
        raise _rs.ConfigError(f"no shipped autoencoder for {signal!r} (force or position_velocity)")
    return resources.files("kinred_rs") / "models" / name


@dataclass
class SAECodec:
    """The stacked autoencoder codec: ``autoencoder`` is a :class:`Autoencoder`, a path, or
    None for the shipped one of ``signal``. ``fit`` trains a new one (torch, the ``train``
    extra)."""

    signal: str = "force"
    autoencoder: Any = None
    block: int = DEFAULT_BLOCK
    quantize: bool = False
    epochs: int = 60
    seed: int = 0

    def _model(self) -> _rs.Autoencoder:
        a = self.autoencoder
        if isinstance(a, _rs.Autoencoder):
            return a
        path: Union[str, PathLike[str], Any] = a if a is not None else default_sae_path(self.signal)
        self.autoencoder = _rs.Autoencoder.load(str(path))
        return self.autoencoder

    def fit(self, x: Any) -> "SAECodec":
        import json

        from .training.train_drt import train_sae

        doc, _ = train_sae(_matrix(x), self.signal, epochs=self.epochs, seed=self.seed)
        self.autoencoder = _rs.Autoencoder.from_json(json.dumps(doc), "trained")
        return self

    def encode(self, x: Any) -> DrtResult:
        m = self._model()
        x = _matrix(x)
        if x.shape[1] != m.input_size:
            raise _rs.ConfigError(f"the autoencoder takes {m.input_size}-D samples, got {x.shape[1]}")
        emb, rec, info = _rs.network_codec(x, autoencoder=m, block=self.block, quantize=self.quantize)
        return DrtResult(emb, rec, int(info["bits_eq_4_11"]), int(info["bits_quantized"]))

    def transform(self, x: Any) -> np.ndarray:
        return self._model().encode(_matrix(x))

    def inverse_transform(self, y: Any) -> np.ndarray:
        return self._model().decode(_matrix(y, "embedding"))
