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

All three codec classes (with :class:`UMAPCodec`) follow scikit-learn's estimator protocol
(:mod:`kinred_rs.estimator`): the parameters are the dataclass fields that ``__init__`` takes,
with ``get_params`` / ``set_params`` and ``sklearn.base.clone``; what ``fit`` learns is in the
fields ending in ``_``, which ``__init__`` does not take.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Optional

import numpy as np

from . import _kinred_rs as _rs
from . import weights
from .arrays import matrix
from .estimator import Params

#: Embedding size per signal (the thesis: position + velocity 6 → 3, force 3 → 2).
TARGET_DIMS = {"position_velocity": 3, "force": 2, "velocity": 2, "position": 2}
DEFAULT_BLOCK = 1000


@dataclass
class DrtResult:
    embedding: np.ndarray
    reconstruction: np.ndarray
    bits_eq_4_11: int
    bits_quantized: int


@dataclass
class PCACodec(Params):
    """PCA per block of ``block`` samples to ``n_components`` dimensions (scikit-learn's PCA
    fits; the projection and the inverse run in Rust). ``fit`` stores each block's mean and
    basis; ``transform`` / ``inverse_transform`` apply them; ``encode`` runs the codec."""

    n_components: int = 2
    block: int = DEFAULT_BLOCK
    quantize: bool = False
    means_: Optional[np.ndarray] = field(default=None, init=False, repr=False)
    bases_: Optional[np.ndarray] = field(default=None, init=False, repr=False)

    def fit(self, x: Any, y: Any = None) -> "PCACodec":
        """Each block's mean and basis (``y`` is ignored: scikit-learn's signature)."""
        try:
            from sklearn.decomposition import PCA
        except ImportError as e:
            raise _rs.ConfigError(f"the PCA codec needs scikit-learn: pip install 'kinred-rs[drt]' ({e})") from e

        x = matrix(x)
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
        x = matrix(x)
        if self.means_ is None or len(self.means_) != -(-len(x) // self.block):
            self.fit(x)
        emb, rec, info = _rs.pca_codec(x, self.means_, self.bases_, self.block, self.quantize)
        return DrtResult(emb, rec, int(info["bits_eq_4_11"]), int(info["bits_quantized"]))

    def transform(self, x: Any) -> np.ndarray:
        return self.encode(x).embedding

    def fit_transform(self, x: Any, y: Any = None) -> np.ndarray:
        return self.fit(x).encode(x).embedding

    def inverse_transform(self, y: Any) -> np.ndarray:
        """X_R = Y Pᵀ + μ with each block's fitted basis and mean (Rust)."""
        if self.means_ is None or self.bases_ is None:
            raise _rs.ConfigError("the PCA codec is not fitted")
        return _rs.pca_inverse(matrix(y, "embedding"), self.means_, self.bases_, self.block)


def default_sae_path(signal: str) -> Any:
    name = {"force": "sae_force.json", "position_velocity": "sae_position_velocity.json"}.get(signal)
    if name is None:
        raise _rs.ConfigError(f"no shipped autoencoder for {signal!r} (force or position_velocity)")
    return resources.files("kinred_rs") / "models" / name


@dataclass
class SAECodec(Params):
    """The stacked autoencoder codec: ``autoencoder`` is a :class:`Autoencoder`, a path, or
    None for the shipped one of ``signal``. ``fit`` trains a new one (torch, the ``train``
    extra) into ``autoencoder_``, which then takes the place of ``autoencoder`` (the parameter
    itself is left as it was); without ``fit`` the codec runs ``autoencoder``."""

    signal: str = "force"
    autoencoder: Any = None
    block: int = DEFAULT_BLOCK
    quantize: bool = False
    epochs: int = 60
    seed: int = 0
    autoencoder_: Optional[_rs.Autoencoder] = field(default=None, init=False, repr=False)

    def _model(self) -> _rs.Autoencoder:
        if self.autoencoder_ is not None:
            return self.autoencoder_
        a = self.autoencoder
        if isinstance(a, _rs.Autoencoder):
            return a
        path = str(a if a is not None else default_sae_path(self.signal))
        cached = self.__dict__.get("_loaded")  # the file read once; a new path or signal reads anew
        if cached is None or cached[0] != path:
            cached = self.__dict__["_loaded"] = (path, _rs.Autoencoder.load(path))
        return cached[1]

    def fit(self, x: Any, y: Any = None) -> "SAECodec":
        """Trains an autoencoder on ``x`` into ``autoencoder_`` (``y`` is ignored)."""
        try:
            from .training.train_drt import train_sae
        except ImportError as e:
            raise _rs.ConfigError(f"training the autoencoder needs torch: pip install 'kinred-rs[train]' ({e})") from e

        doc, _ = train_sae(matrix(x), self.signal, epochs=self.epochs, seed=self.seed)
        self.autoencoder_ = _rs.Autoencoder.from_json(weights.text(doc), "trained")
        return self

    def encode(self, x: Any) -> DrtResult:
        m = self._model()
        x = matrix(x)
        if x.shape[1] != m.input_size:
            raise _rs.ConfigError(f"the autoencoder takes {m.input_size}-D samples, got {x.shape[1]}")
        emb, rec, info = _rs.network_codec(x, autoencoder=m, block=self.block, quantize=self.quantize)
        return DrtResult(emb, rec, int(info["bits_eq_4_11"]), int(info["bits_quantized"]))

    def transform(self, x: Any) -> np.ndarray:
        return self._model().encode(matrix(x))

    def inverse_transform(self, y: Any) -> np.ndarray:
        return self._model().decode(matrix(y, "embedding"))


def require_umap() -> None:
    """ConfigError (one line, with the install hint) when umap-learn, torch or scikit-learn is missing."""
    try:
        import sklearn.decomposition  # noqa: F401
        import torch  # noqa: F401
        import umap  # noqa: F401
    except ImportError as e:
        raise _rs.ConfigError(f"the UMAP codec needs umap-learn, torch and scikit-learn: "
                              f"pip install 'kinred-rs[drt]' ({e})") from e


@dataclass
class UMAPCodec(Params):
    """UMAP (umap-learn, §2.4.5: ``n_neighbors`` = 50, small ``min_dist``; initialised by PCA,
    since umap-learn's default spectral initialisation gave a different embedding in each
    process on this machine despite ``random_state``) fitted on training samples, with the dense
    reconstruction network of Fig. 2.11 (d-128-256-512-128-D, trained in torch on the training
    embedding) run in Rust. UMAP's own ``transform`` of new samples stays in Python; ``encode``
    transforms, then sends and rebuilds (optionally quantised)."""

    n_components: int = 2
    n_neighbors: int = 50
    min_dist: float = 0.01
    n_epochs: int = 100
    block: int = DEFAULT_BLOCK
    quantize: bool = False
    recon_epochs: int = 20
    random_state: int = 0
    umap_: Any = field(default=None, init=False, repr=False)
    decoder_: Optional[_rs.Mlp] = field(default=None, init=False, repr=False)
    decoder_doc_: Optional[dict[str, Any]] = field(default=None, init=False, repr=False)

    def fit(self, x: Any, y: Any = None) -> "UMAPCodec":
        """UMAP and the reconstruction network on ``x`` (``y`` is ignored)."""
        import warnings

        require_umap()
        import umap

        from .training.train_drt import train_reconstruction

        x = matrix(x)
        if not 1 <= self.n_components < x.shape[1]:
            raise _rs.ConfigError(f"invalid n_components: {self.n_components} for {x.shape[1]}-D samples")
        if len(x) <= self.n_neighbors:
            raise _rs.ConfigError(f"UMAP with {self.n_neighbors} neighbours needs more than {len(x)} samples")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # umap-learn's notes on seeds and layouts
            self.umap_ = umap.UMAP(n_neighbors=self.n_neighbors, min_dist=self.min_dist,
                                   n_components=self.n_components, n_epochs=self.n_epochs,
                                   random_state=self.random_state, init="pca",
                                   compatibility_layout=True).fit(x)
        y = np.asarray(self.umap_.embedding_, dtype=np.float64)
        doc, _ = train_reconstruction(y, x, epochs=self.recon_epochs, seed=self.random_state)
        self.decoder_doc_ = doc
        self.decoder_ = _rs.Mlp.from_json(weights.text(doc), "umap-reconstruction")
        return self

    def transform(self, x: Any) -> np.ndarray:
        import warnings

        if self.umap_ is None:
            raise _rs.ConfigError("the UMAP codec is not fitted")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return np.ascontiguousarray(self.umap_.transform(matrix(x)), dtype=np.float64)

    def inverse_transform(self, y: Any) -> np.ndarray:
        if self.decoder_ is None:
            raise _rs.ConfigError("the UMAP codec is not fitted")
        return self.decoder_.forward(matrix(y, "embedding"))

    def encode(self, x: Any) -> DrtResult:
        return self.send_embedding(self.transform(x))

    def send_embedding(self, y: Any) -> DrtResult:
        """The codec from an embedding already made by :meth:`transform` (its slow part)."""
        if self.decoder_ is None:
            raise _rs.ConfigError("the UMAP codec is not fitted")
        emb, rec, info = _rs.network_codec(matrix(y, "embedding"), decoder=self.decoder_, block=self.block,
                                           quantize=self.quantize)
        return DrtResult(emb, rec, int(info["bits_eq_4_11"]), int(info["bits_quantized"]))
