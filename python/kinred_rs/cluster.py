"""Clustering codecs (the thesis's §2.5, §5.3–5.4): fitting with scikit-learn / scipy, choosing
K, and the scikit-learn-style codec objects. The codecs themselves (which samples are sent,
what the receiver shows, the bits) run in the Rust core (``kinred_core::cluster``); see
docs/clustering.md.

- :class:`BlockClusterCodec` — the thesis's form: each block of M samples is clustered on its
  own (k-means, or agglomerative with average linkage), the samples of the ``n_sent`` largest
  clusters are sent. Needs the whole block before it can decide: a delay of up to M ticks.
- :class:`StreamingClusterCodec` — a codebook fitted once on training data; each new sample is
  assigned to its nearest centroid (Rust) and sent iff its cluster is a sent one. Causal.
- :func:`k_scores` and :func:`choose_k` — inertia, silhouette (SC), Calinski–Harabasz (CHI) and
  Davies–Bouldin (DBI) over a range of K, and the documented rule that picks K.
- :func:`rate_at_quality_scorer` — a scikit-learn scorer: the lowest rate at HPW-PSNR ≥ a floor,
  for ``GridSearchCV`` over ``n_clusters`` / ``n_sent`` (the codecs have ``get_params`` /
  ``set_params`` and clone with ``sklearn.base.clone``: :mod:`kinred_rs.estimator`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from os import PathLike
from typing import Any, Optional, Sequence, Union

import numpy as np

from . import _kinred_rs as _rs
from . import weights
from .arrays import matrix
from .estimator import Params
from .types import Evaluation

METHODS = ("kmeans", "hierarchical")
RECEIVERS = ("centroid", "hold", "folp")
#: The thesis's choices (§5.3–5.4): K and TC per method and signal.
THESIS_K = {("kmeans", "velocity"): 6, ("kmeans", "force"): 7,
            ("hierarchical", "velocity"): 10, ("hierarchical", "force"): 14}
THESIS_TC = {"kmeans": 2, "hierarchical": 4}
DEFAULT_BLOCK = 1000
CODEBOOK_KIND = "kinred.codebook"
CODEBOOK_FORMAT_VERSION = 1


def require() -> None:
    """Raises ConfigError (one line, with the install hint) when scikit-learn or scipy is missing."""
    try:
        import scipy.cluster.hierarchy  # noqa: F401
        import sklearn.cluster  # noqa: F401
    except ImportError as e:
        raise _rs.ConfigError(f"the clustering codecs need scikit-learn and scipy: "
                              f"pip install 'kinred-rs[cluster]' ({e})") from e


def _check(method: str, k: int, n_sent: int, receiver: str) -> None:
    if method not in METHODS:
        raise _rs.ConfigError(f"unknown clustering method {method!r} (expected kmeans or hierarchical)")
    if receiver not in RECEIVERS:
        raise _rs.ConfigError(f"unknown receiver {receiver!r} (expected centroid, hold or folp)")
    if not isinstance(k, (int, np.integer)) or k < 1:
        raise _rs.ConfigError(f"invalid clusters: {k!r} (expected an integer ≥ 1)")
    if not isinstance(n_sent, (int, np.integer)) or not 0 <= n_sent <= k:
        raise _rs.ConfigError(f"invalid sent: {n_sent!r} (expected 0 ≤ sent ≤ clusters = {k})")


def fit_labels(x: np.ndarray, method: str, k: int, seed: int = 0) -> np.ndarray:
    """Cluster labels (0 … K′−1) of the rows of ``x``.

    k-means: scikit-learn's ``KMeans(n_clusters=k, n_init=4, random_state=seed)``. Hierarchical:
    scipy's average-linkage tree (``linkage(x, "average")``) cut into ``k`` clusters
    (``fcluster(…, "maxclust")``), the same clustering as scikit-learn's
    ``AgglomerativeClustering(linkage="average")``.

    K larger than the number of rows is a ConfigError. With fewer distinct rows than K (a
    constant stretch, say) K′ is the number of distinct rows: every row then sits exactly on
    its centroid (documented behaviour, tested).
    """
    require()
    x = matrix(x)
    if k > len(x):
        raise _rs.ConfigError(f"invalid clusters: {k} clusters for a block of {len(x)} samples")
    distinct = len(np.unique(x, axis=0))
    k = min(k, distinct)
    if k == 1:
        return np.zeros(len(x), dtype=np.int64)
    if method == "kmeans":
        from sklearn.cluster import KMeans

        return KMeans(n_clusters=k, n_init=4, random_state=seed).fit(x).labels_.astype(np.int64)
    from scipy.cluster.hierarchy import fcluster, linkage

    return (fcluster(linkage(x, "average"), k, "maxclust") - 1).astype(np.int64)


def block_labels(x: np.ndarray, method: str, k: int, block: int = DEFAULT_BLOCK, seed: int = 0) -> np.ndarray:
    """Each sample's label within its block of ``block`` samples (the last block may be shorter;
    a last block with fewer samples than K is clustered into as many clusters as it has rows)."""
    x = matrix(x)
    if block < 1:
        raise _rs.ConfigError(f"invalid block: {block} (expected ≥ 1)")
    if k > min(block, len(x)):
        raise _rs.ConfigError(f"invalid clusters: {k} clusters for blocks of {min(block, len(x))} samples")
    out = np.empty(len(x), dtype=np.int64)
    for start in range(0, len(x), block):
        part = x[start : start + block]
        out[start : start + len(part)] = fit_labels(part, method, min(k, len(part)), seed)
    return out


@dataclass
class ClusterResult:
    """A clustering codec's run over one signal."""

    flags: np.ndarray
    clusters: np.ndarray
    reconstruction: np.ndarray
    bits: int
    index_bits: int
    centroids_sent: int
    packets: int


def _result(out: tuple) -> ClusterResult:
    flags, clusters, recon, info = out
    return ClusterResult(flags, clusters, recon, int(info["bits"]), int(info["index_bits"]),
                         int(info["centroids_sent"]), int(info["packets"]))


@dataclass
class BlockClusterCodec(Params):
    """The thesis's block codec, scikit-learn style: ``fit(x)`` clusters each block of ``x``,
    ``encode(x)`` (fitting first if needed) runs the codec in Rust. The parameters are the
    dataclass fields but ``labels_`` (``get_params`` / ``set_params``, ``sklearn.base.clone``);
    ``labels_`` is what ``fit`` learns (absent before)."""

    method: str = "kmeans"
    n_clusters: int = 6
    n_sent: int = 2
    block: int = DEFAULT_BLOCK
    receiver: str = "centroid"
    random_state: int = 0
    labels_: Optional[np.ndarray] = field(default=None, init=False, repr=False)

    def fit(self, x: Any, y: Any = None) -> "BlockClusterCodec":
        """Clusters each block of ``x`` (``y`` is ignored: scikit-learn's signature)."""
        _check(self.method, self.n_clusters, self.n_sent, self.receiver)
        self.labels_ = block_labels(matrix(x), self.method, self.n_clusters, self.block, self.random_state)
        return self

    def fit_predict(self, x: Any, y: Any = None) -> np.ndarray:
        """Each sample's label within its block."""
        labels = self.fit(x).labels_
        assert labels is not None
        return labels

    def encode(self, x: Any, bits_per_value: int = 8) -> ClusterResult:
        x = matrix(x)
        if self.labels_ is None or len(self.labels_) != len(x):
            self.fit(x)
        return _result(_rs.block_cluster_codec(x, self.labels_, self.block, self.n_sent, self.receiver,
                                               bits_per_value))

    def spec(self) -> _rs.CodecSpec:
        """This codec in the core's vocabulary (``kinred codecs``)."""
        return _rs.CodecSpec("cluster").replace(method=self.method, clusters=self.n_clusters, sent=self.n_sent,
                                                 block=self.block, receiver=self.receiver, seed=self.random_state)

    def evaluate(self, x: Any, bits_per_value: int = 8) -> Evaluation:
        """The codec on ``x`` (fitting first if needed) and every measure, in one core call
        (:func:`kinred_rs._kinred_rs.evaluate`)."""
        x = matrix(x)
        if self.labels_ is None or len(self.labels_) != len(x):
            self.fit(x)
        return _rs.evaluate(self.spec(), x, labels=self.labels_, bits_per_value=bits_per_value)


@dataclass
class StreamingClusterCodec(Params):
    """A codebook fitted once (``fit`` on training data): K centroids and the ``n_sent``
    clusters with the most training samples. ``predict`` assigns samples to their nearest
    centroid (Rust); ``encode`` runs the streaming codec. For the hierarchical method the
    centroids are the means of the clusters, and new samples go to the nearest mean. The
    parameters are the dataclass fields but ``codebook_``, what ``fit`` (or :meth:`load`) sets."""

    method: str = "kmeans"
    n_clusters: int = 6
    n_sent: int = 2
    receiver: str = "centroid"
    random_state: int = 0
    signal: str = ""
    codebook_: Optional[_rs.Codebook] = field(default=None, init=False, repr=False)

    def fit(self, x: Any, y: Any = None) -> "StreamingClusterCodec":
        """Fits the codebook on ``x`` (``y`` is ignored: scikit-learn's signature)."""
        _check(self.method, self.n_clusters, self.n_sent, self.receiver)
        require()
        x = matrix(x)
        if self.n_clusters > len(x):
            raise _rs.ConfigError(f"invalid clusters: {self.n_clusters} clusters for {len(x)} training samples")
        if self.method == "kmeans" and len(np.unique(x, axis=0)) >= self.n_clusters:
            from sklearn.cluster import KMeans

            km = KMeans(n_clusters=self.n_clusters, n_init=4, random_state=self.random_state).fit(x)
            centroids = km.cluster_centers_
            k = self.n_clusters
            # the sizes that rank the clusters come from the assignment the codec makes
            labels = np.asarray(_rs.Codebook(np.ascontiguousarray(centroids), [True] * k).assign(x), np.int64)
        else:
            labels = fit_labels(x, self.method, self.n_clusters, self.random_state)
            k = int(labels.max()) + 1
            centroids = np.stack([x[labels == c].mean(axis=0) for c in range(k)])
        sizes = np.bincount(labels, minlength=k)
        order = sorted(range(k), key=lambda c: (-sizes[c], c))
        sent = [False] * k
        for c in order[: self.n_sent]:
            sent[c] = True
        self.codebook_ = _rs.Codebook(np.ascontiguousarray(centroids), sent, self.method, self.signal)
        return self

    def _book(self) -> _rs.Codebook:
        if self.codebook_ is None:
            raise _rs.ConfigError("the codec is not fitted (call fit or load a codebook)")
        return self.codebook_

    def predict(self, x: Any) -> np.ndarray:
        """The nearest centroid of each sample."""
        return self._book().assign(matrix(x))

    def encode(self, x: Any, bits_per_value: int = 8) -> ClusterResult:
        return _result(_rs.codebook_codec(matrix(x), self._book(), self.receiver, bits_per_value))

    def evaluate(self, x: Any, bits_per_value: int = 8) -> Evaluation:
        """The streaming codec on ``x`` and every measure, in one core call."""
        spec = _rs.CodecSpec("cluster").replace(method=self.method, receiver=self.receiver)
        return _rs.evaluate(spec, matrix(x), codebook=self._book(), bits_per_value=bits_per_value)

    def to_dict(self) -> dict[str, Any]:
        """The codebook file's document (``kind = "kinred.codebook"``, docs/weights.md)."""
        b = self._book()
        return {"kind": CODEBOOK_KIND, "format_version": CODEBOOK_FORMAT_VERSION, "method": b.method,
                "signal": b.signal, "dim": b.dim, "centroids": b.centroids.tolist(), "sent": b.sent,
                "trainer": {"n_sent": self.n_sent, "random_state": self.random_state}}

    def to_json(self) -> str:
        return weights.text(self.to_dict())

    def save(self, path: Union[str, PathLike[str]]) -> None:
        weights.write(path, self.to_dict())

    @classmethod
    def load(cls, path: Union[str, PathLike[str]], receiver: str = "centroid") -> "StreamingClusterCodec":
        """A codec from a codebook file (WeightsError names the field that is wrong)."""
        b = _rs.Codebook.load(path)
        method = b.method if b.method in METHODS else "kmeans"
        codec = cls(method, b.num_clusters, sum(b.sent), receiver, signal=b.signal)
        codec.codebook_ = b
        return codec


# -- scikit-learn: a scorer for model selection ------------------------------------------


def rate_at_quality_score(rate: float, hpw_psnr_db: float, floor_db: float) -> float:
    """The score of a codec run with transmission rate ``rate`` (eq. 3.5, 0 … 1) and mean
    HPW-PSNR ``hpw_psnr_db`` (dB) against the quality floor ``floor_db``; higher is better::

        score = −rate                 if HPW-PSNR ≥ floor   (in [−1, 0])
        score = −1 − d / (1 + d)      otherwise, d = floor − HPW-PSNR in dB   (in [−2, −1))

    So every run that meets the floor beats every run that misses it, the lowest rate wins among
    those that meet it, and among those that miss it the one closest to the floor ranks first.
    HPW-PSNR = +∞ (a perfect reconstruction) meets any floor; −∞ (or NaN) gives −2, the lowest
    score (so do shortfalls too large for d / (1 + d) to differ from 1 in floating point)."""
    if hpw_psnr_db >= floor_db:
        return -float(rate)
    d = floor_db - hpw_psnr_db
    return -2.0 if not np.isfinite(d) else -1.0 - d / (1.0 + d)


@dataclass(frozen=True)
class RateAtQualityScorer:
    """A scikit-learn scorer, ``scorer(codec, x, y=None) -> float``: the codec's
    :meth:`evaluate` on ``x`` (the test fold, in time order) scored by
    :func:`rate_at_quality_score` with ``rate`` = ``e["rate"]`` and HPW-PSNR = ``e["hpw_mean"]``,
    the figures the report's tables give. Pass it as ``scoring=`` to ``GridSearchCV`` or
    ``cross_val_score``; made by :func:`rate_at_quality_scorer`.

    A :class:`StreamingClusterCodec` is scored as fitted (its codebook from the training fold).
    A :class:`BlockClusterCodec` clusters the very samples it sends, so a fresh copy with the
    same parameters is fitted on the test fold itself; its training fold is not used."""

    floor_db: float

    def __call__(self, estimator: Any, x: Any, y: Any = None) -> float:
        x = matrix(x)
        if isinstance(estimator, BlockClusterCodec):
            estimator = type(estimator)(**estimator.get_params(deep=False))
        e = estimator.evaluate(x)
        return rate_at_quality_score(e["rate"], e["hpw_mean"], self.floor_db)


def rate_at_quality_scorer(floor_db: float) -> RateAtQualityScorer:
    """The scorer that makes ``GridSearchCV`` pick the lowest transmission rate whose HPW-PSNR is
    at least ``floor_db`` dB (:class:`RateAtQualityScorer`, :func:`rate_at_quality_score`); a
    floor that is not a finite number is a ConfigError."""
    if not np.isfinite(floor_db):
        raise _rs.ConfigError(f"invalid floor_db: {floor_db!r} (expected a finite number of dB)")
    return RateAtQualityScorer(float(floor_db))


# -- choosing K ---------------------------------------------------------------------------


def k_scores(x: Any, method: str, ks: Sequence[int] = tuple(range(2, 21)), block: int = DEFAULT_BLOCK,
             blocks: int = 5, seed: int = 0) -> dict[str, list[float]]:
    """Inertia (within-cluster sum of squares), SC, CHI and DBI for each K, each the mean over the
    first ``blocks`` blocks of ``x`` (scikit-learn's ``silhouette_score``,
    ``calinski_harabasz_score``, ``davies_bouldin_score``)."""
    require()
    from sklearn.metrics import calinski_harabasz_score, davies_bouldin_score, silhouette_score

    x = matrix(x)
    parts = [x[s : s + block] for s in range(0, len(x), block)][:blocks]
    parts = [p for p in parts if len(p) > max(ks)] or [x]
    out: dict[str, list[float]] = {"k": [float(k) for k in ks], "inertia": [], "sc": [], "chi": [], "dbi": []}
    for k in ks:
        vals = {"inertia": [], "sc": [], "chi": [], "dbi": []}
        for p in parts:
            labels = fit_labels(p, method, k, seed)
            if labels.max() < 1:
                continue
            centres = np.stack([p[labels == c].mean(axis=0) for c in range(labels.max() + 1)])
            vals["inertia"].append(float(np.sum((p - centres[labels]) ** 2)))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                vals["sc"].append(float(silhouette_score(p, labels)))
                vals["chi"].append(float(calinski_harabasz_score(p, labels)))
                vals["dbi"].append(float(davies_bouldin_score(p, labels)))
        for key, v in vals.items():
            out[key].append(float(np.mean(v)) if v else float("nan"))
    return out


def elbow(ks: Sequence[float], inertia: Sequence[float]) -> int:
    """The K farthest below the chord from the first to the last point of the inertia curve,
    both axes scaled to [0, 1] (the "knee")."""
    k = np.asarray(ks, float)
    y = np.asarray(inertia, float)
    kn = (k - k[0]) / (k[-1] - k[0])
    yn = (y - y[-1]) / (y[0] - y[-1]) if y[0] != y[-1] else np.zeros_like(y)
    return int(k[int(np.argmax((1 - kn) - yn))])


def choose_k(scores: dict[str, list[float]], width: int = 10) -> dict[str, Any]:
    """The documented rule (docs/clustering.md): the elbow of the inertia curve starts a range of
    ``width`` + 1 values of K (the thesis's ranges: 5–15, 10–20); within it each K is ranked by SC
    (high is good), CHI (high) and DBI (low), and the K with the smallest sum of the three ranks
    wins (a tie: the smaller K)."""
    ks = [int(k) for k in scores["k"]]
    knee = elbow(ks, scores["inertia"])
    cand = [i for i, k in enumerate(ks) if knee <= k <= knee + width]

    def ranks(key: str, high_is_good: bool) -> dict[int, int]:
        vals = [(-scores[key][i] if high_is_good else scores[key][i], ks[i]) for i in cand]
        return {k: r for r, (_, k) in enumerate(sorted(vals))}

    sc, chi, dbi = ranks("sc", True), ranks("chi", True), ranks("dbi", False)
    best = min((sc[ks[i]] + chi[ks[i]] + dbi[ks[i]], ks[i]) for i in cand)[1]
    return {"k": best, "elbow": knee, "range": [ks[cand[0]], ks[cand[-1]]],
            "best_sc": ks[int(np.nanargmax(scores["sc"]))], "best_chi": ks[int(np.nanargmax(scores["chi"]))],
            "best_dbi": ks[int(np.nanargmin(scores["dbi"]))]}
