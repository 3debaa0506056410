"""Whole-signal codec runs and their measures: the library calls behind ``kinred encode`` and
``kinred evaluate``.

A codec is a :class:`CodecSpec` (the core's one vocabulary, ``kinred codecs``). Each run is one
:func:`kinred_rs.evaluate` of the core — the codec, then rate (eq. 3.5), bits (eq. 4.11),
HPW-PSNR (eq. 3.2–3.4) and the rest; this module picks the signal, loads the models the spec
names (:func:`parts`) and fits here what the core does not (scikit-learn's clusters and PCA,
umap-learn).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Optional, Union

import numpy as np

from . import _kinred_rs as _rs
from . import jsonio
from ._kinred_rs import CodecSpec
from .arrays import matrix
from .recording import Recording

#: Every codec's canonical name and its older names (the core's catalogue; ``kinred codecs``).
CODECS: tuple[str, ...] = tuple(c["name"] for c in _rs.codec_catalogue())
ALIASES: tuple[str, ...] = tuple(a["name"] for c in _rs.codec_catalogue() for a in c["aliases"])
RECOVERIES = ("hold", "velocity")


@dataclass
class CodecResult:
    """What a codec did to one signal: one :func:`kinred_rs.evaluate` of the core (flags, what
    the receiver showed, HPW-PSNR per sample, rate, bits, packets), with the name the codec was
    asked by and the settings reported beside the measures."""

    signal: str
    #: the name the codec was asked by (``pd-folp``, ``kmeans``, ...); ``spec`` is its canonical form
    codec: str
    k: float
    reference: np.ndarray
    evaluation: dict[str, Any]
    #: codec-specific settings reported beside the measures
    extra: Optional[dict[str, Any]] = None
    #: the HPW-PSNR window of ``hpw`` (None: the whole signal is one window); t and c of eq. 3.3
    window: Optional[int] = None
    t: float = 0.1
    c: float = 1.0

    @property
    def spec(self) -> CodecSpec:
        return self.evaluation["spec"]

    @property
    def flags(self) -> np.ndarray:
        return self.evaluation["flags"]

    @property
    def reconstruction(self) -> np.ndarray:
        return self.evaluation["reconstruction"]

    @property
    def hpw(self) -> np.ndarray:
        return self.evaluation["hpw"]

    @property
    def n(self) -> int:
        return int(self.evaluation["n"])

    @property
    def dof(self) -> int:
        return int(self.evaluation["dof"])

    @property
    def transmitted(self) -> int:
        return int(self.evaluation["transmitted"])

    @property
    def rate(self) -> float:
        return float(self.evaluation["rate"])

    @property
    def bits(self) -> int:
        return int(self.evaluation["bits"])

    @property
    def packets(self) -> Optional[int]:
        """Ticks with a packet, when that differs from the transmitted samples (clustering's
        centroid receiver sends an index for a skipped sample)."""
        return self.evaluation["packets"]

    @property
    def hpw_psnr_mean(self) -> float:
        return float(self.evaluation["hpw_mean"])

    def windows(self, window: int) -> dict[str, Any]:
        """HPW-PSNR over consecutive windows of ``window`` samples (the thesis's N = 500 or
        1000, §3.3.1): the summary of :func:`kinred_rs.hpw_psnr_windows` (``median``,
        ``mean_finite``, ``windows``, ``perfect``, ``flat``), without the per-window array."""
        w = self.evaluation["windows"]
        if w is None or w["window"] != window:
            return window_summary(self.reference, self.reconstruction, window, self.t, self.c)
        return {key: val for key, val in w.items() if key != "means"}

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary; infinite dB values become the strings "inf" / "-inf" (:mod:`kinred_rs.jsonio`)."""
        e = self.evaluation
        out = {
            "signal": self.signal,
            "codec": self.codec,
            "k": self.k,
            "dof": self.dof,
            "n": self.n,
            "transmitted": self.transmitted,
            "rate": self.rate,
            "bits": self.bits,
            "hpw_psnr_mean": self.hpw_psnr_mean,
            "hpw_psnr_min": float(e["hpw_min"]),
        }
        if self.packets is not None:
            out["packets"] = self.packets
            out["packet_rate"] = self.packets / self.n
        if self.window is not None:
            out["hpw_window"] = self.window
            out["hpw_windows"] = self.windows(self.window)
        out.update(self.extra or {})
        return jsonio.encode(out)


def window_summary(reference: np.ndarray, reconstruction: np.ndarray, window: int, t: float = 0.1,
                   c: float = 1.0) -> dict[str, Any]:
    """HPW-PSNR over consecutive windows of ``window`` samples: the summary of
    :func:`kinred_rs.hpw_psnr_windows` (``median``, ``mean_finite``, ``windows``, ``perfect``,
    ``flat``), without the per-window array."""
    w = _rs.hpw_psnr_windows(_rs.hpw_psnr(reference, reconstruction, t, c, window), window)
    w.pop("means")
    return w


SpecLike = Union[str, CodecSpec, dict]


def spec_of(codec: SpecLike, **options: Any) -> CodecSpec:
    """The spec of ``codec`` (a :class:`CodecSpec`, its text form such as ``"pd:k=0.05"``, an
    older name such as ``"pd-folp"``, or its JSON form) with ``options`` set; an option that is
    None keeps the spec's value, one the codec does not have is ignored."""
    spec = codec if isinstance(codec, CodecSpec) else CodecSpec(codec)
    given = {key: val for key, val in options.items() if val is not None and key in spec.params}
    return spec.replace(**given) if given else spec


def parts(spec: CodecSpec, signal: str = "force", *, context: str = "recording", model: Any = None,
          codebook: Any = None, autoencoder: Any = None, force_model: Any = None) -> dict[str, Any]:
    """The models ``spec`` needs, loaded: ``{"model": LstmModel}``, ``{"codebook": Codebook}``,
    ``{"autoencoder": Autoencoder}`` or ``{"force_models": (x, y, z)}``, from the objects given,
    else the files the spec names, else what ships for ``signal``. ``context`` (recording or
    loop) settles an LSTM ``mode`` of auto: the thesis's window mode on a recording, streaming in
    the loop."""
    p = spec.params
    if spec.name == "lstm":
        from .lstm import load, model_for

        if model is None and p["model"] != "shipped":
            model = p["model"]
        if model is None:
            mode = p["mode"] if p["mode"] != "auto" else ("window" if context == "recording" else "streaming")
            return {"model": model_for(signal, mode, float(p["alpha"]))}
        return {"model": model if isinstance(model, _rs.LstmModel) else load(model)}
    if spec.name == "cluster":
        book = codebook if codebook is not None else (None if p["codebook"] == "none" else p["codebook"])
        if book is None:
            return {}
        return {"codebook": book if isinstance(book, _rs.Codebook) else _rs.Codebook.load(os.fspath(book))}
    if spec.name == "sae":
        from .drt import default_sae_path

        ae = autoencoder if autoencoder is not None else model
        if ae is None:
            ae = p["model"] if p["model"] != "shipped" else default_sae_path(signal)
        return {"autoencoder": ae if isinstance(ae, _rs.Autoencoder) else _rs.Autoencoder.load(str(ae))}
    if spec.name == "predictive" and p["predictor"] == "gbdt":
        from .gbdt import default_force_model, load_force_model

        fm = force_model if force_model is not None else model
        if fm is None:
            fm = default_force_model() if p["model"] == "shipped" else load_force_model(p["model"])
        elif not hasattr(fm, "models"):
            fm = load_force_model(fm)
        return {"force_models": tuple(fm.models)}
    return {}


def encode(
    source: Union[Recording, np.ndarray],
    *,
    signal: str = "force",
    codec: SpecLike = "pd",
    k: Optional[float] = None,
    magnitude: Optional[str] = None,
    comparison: Optional[str] = None,
    floor: Optional[float] = None,
    recovery: Optional[str] = None,
    t: float = 0.1,
    c: float = 1.0,
    window: Optional[int] = None,
    summary_window: Optional[int] = None,
    bits_per_value: int = 8,
    model: Any = None,
    lstm_mode: Optional[str] = None,
    clusters: Optional[int] = None,
    sent: Optional[int] = None,
    block: Optional[int] = None,
    receiver: Optional[str] = None,
    codebook: Any = None,
    seed: Optional[int] = None,
    dims: Optional[int] = None,
    quantize: Optional[bool] = None,
) -> CodecResult:
    """Run ``codec`` over one signal of ``source`` (a Recording or an ``(N, D)`` array): one
    :func:`kinred_rs.evaluate` of the core, after any fitting the codec needs here.

    ``codec`` is a :class:`CodecSpec`, its text form (``"pd:k=0.05,predictor=folp"``), an older
    name (``"pd-folp"``, ``"kmeans"``) or its JSON form; ``kinred codecs`` lists them all. The
    keyword options below set the spec's options of the same meaning (None keeps the spec's;
    defaults in ``kinred codecs``). ``recovery="velocity"`` (position only) sends position and
    velocity together when the velocity leaves its deadband and recovers position between
    packets by eq. 2.7. HPW-PSNR uses the original signal as the reference, with ``t``, ``c``
    and ``window``; ``summary_window`` adds the summary over windows of that many samples
    (default: ``window``).
    The LSTM codecs take ``model`` (an :class:`LstmModel` or a path); without one they use the
    shipped model for the signal, ``lstm_mode`` (window or streaming) and α = ``k`` (0.1, or
    one of the α-sweep models; ConfigError lists the α that ship). The model's own α is reported.
    The clustering codecs (``kmeans``, ``hierarchical``) cluster each ``block`` of samples into
    ``clusters`` clusters (default: the thesis's K for the method and signal) and send the
    samples of the ``sent`` largest (default: the thesis's TC); ``receiver`` is centroid, hold
    or folp. With ``codebook`` (a :class:`Codebook` or a path) they run the streaming codec on
    that codebook instead. ``k`` is not used by them (reported as 0).
    The dimensionality-reduction codecs (``pca``, ``sae``) send every sample in ``dims``
    dimensions (default: force 2, position_velocity 3) and report rate 1.0 with the bits of
    eq. 4.11, or, with ``quantize``, of a real 8-bit quantiser (the reconstruction then uses the
    quantised values). ``signal="position_velocity"`` is the 6-D position + velocity vector; the
    ``sae`` codec takes ``model`` (an :class:`Autoencoder` or a path; default the shipped one).
    ``umap`` fits UMAP and its reconstruction network on the first 3000 samples (3/4 of a
    shorter signal) and encodes the rest, which is what its result covers (``trained_on``
    says how many were used to fit); umap-learn's transform costs milliseconds per sample.
    """
    name = codec if isinstance(codec, str) else str(codec)
    spec = CodecSpec(codec) if not isinstance(codec, CodecSpec) else codec
    if spec.name == "predictive":
        raise _rs.ConfigError("the predictive scheme runs on a recording: kinred_rs.predictive.run (kinred evaluate "
                              "--predictor)")
    book_path = os.fspath(codebook) if spec.name == "cluster" and isinstance(codebook, (str, os.PathLike)) else None
    spec = spec_of(spec, k=k if spec.name == "pd" else None, alpha=k if spec.name == "lstm" else None,
                   magnitude=magnitude, comparison=comparison, floor=floor, recovery=recovery, mode=lstm_mode,
                   clusters=clusters, sent=sent, block=block, receiver=receiver, seed=seed, dims=dims,
                   quantize=quantize, codebook=book_path)
    if isinstance(source, Recording) and signal == "position_velocity":
        x = matrix(np.hstack([source.signal("position"), source.signal("velocity")]), signal, empty=True, finite=False)
    elif isinstance(source, Recording):
        x = matrix(source.signal(signal), signal, empty=True, finite=False)
    else:
        x = matrix(source, "samples", empty=True, finite=False)
    if len(x) == 0:
        raise _rs.InputError("the signal is empty")
    opts: dict[str, Any] = dict(t=t, c=c, window=window, summary_window=summary_window,
                                bits_per_value=bits_per_value)
    p = spec.params
    extra: dict[str, Any] = {}
    if spec.name == "pd" and p["recovery"] == "velocity":
        if signal != "position" or not isinstance(source, Recording):
            raise _rs.ConfigError("recovery='velocity' needs a Recording and signal='position'")
        opts.update(velocity=matrix(source.signal("velocity"), "velocity", finite=False), ts=source.sample_interval)
        name = f"{name}+velocity-recovery"
    elif spec.name == "lstm" and recovery not in (None, "hold"):
        raise _rs.ConfigError("the LSTM codecs support recovery='hold' only")
    elif spec.name == "cluster":
        spec, x, opts, extra = _cluster_fit(spec, x, signal, opts, codebook)
    elif spec.name in ("pca", "sae", "umap"):
        spec, x, opts, extra = _drt_fit(spec, x, signal, opts, model)
    models = parts(spec, signal, model=model, codebook=codebook) if spec.name in ("lstm", "sae") else {}
    e = _rs.evaluate(spec, x, **opts, **models)
    if spec.name in ("pca", "sae", "umap"):
        extra.update(dims=e["drt"]["dims"], bits_eq_4_11=e["drt"]["bits_eq_4_11"],
                     bits_quantized=e["drt"]["bits_quantized"])
    reported_k = float(p["k"]) if spec.name == "pd" else float(e["alpha"]) if spec.name == "lstm" else 0.0
    return CodecResult(signal, name, reported_k, x, e, extra or None, window=window, t=t, c=c)


def _cluster_fit(spec: CodecSpec, x: np.ndarray, signal: str, opts: dict[str, Any], codebook: Any
                 ) -> tuple[CodecSpec, np.ndarray, dict[str, Any], dict[str, Any]]:
    """The block codec's labels (scikit-learn / scipy, per block) or the streaming codec's
    codebook, and the settings reported beside the measures."""
    from . import cluster as cl

    p = spec.params
    method, receiver = p["method"], ("centroid" if p["receiver"] == "auto" else p["receiver"])
    book = parts(spec, signal, codebook=codebook).get("codebook")
    if book is not None:
        if book.dim != x.shape[1]:
            raise _rs.ConfigError(f"the codebook takes {book.dim}-D samples, the {signal} signal has {x.shape[1]}")
        opts["codebook"] = book
        return spec, x, opts, {"form": "streaming", "clusters": book.num_clusters, "sent": sum(book.sent),
                               "receiver": receiver}
    k = int(p["clusters"]) if p["clusters"] != "auto" else cl.THESIS_K.get((method, signal), 6)
    tc = int(p["sent"]) if p["sent"] != "auto" else cl.THESIS_TC[method]
    block = int(p["block"])
    cl._check(method, k, tc, receiver)
    opts["labels"] = cl.block_labels(x, method, k, block, int(p["seed"]))
    spec = spec.replace(clusters=k, sent=tc, receiver=receiver)
    return spec, x, opts, {"form": "block", "clusters": k, "sent": tc, "block": block, "receiver": receiver}


def _drt_fit(spec: CodecSpec, x: np.ndarray, signal: str, opts: dict[str, Any], model: Any
             ) -> tuple[CodecSpec, np.ndarray, dict[str, Any], dict[str, Any]]:
    """PCA's bases per block (scikit-learn), or UMAP and its reconstruction network fitted on
    the first samples (umap-learn, torch) and the embedding of the rest; the SAE needs nothing
    fitted here."""
    from . import drt

    p = spec.params
    block, quantize = int(p["block"]), p["quantize"] == "true"
    extra: dict[str, Any] = {}
    if spec.name != "sae":
        d = int(p["dims"]) if p["dims"] != "auto" else drt.TARGET_DIMS.get(signal, max(1, x.shape[1] - 1))
    if spec.name == "pca":
        pca = drt.PCACodec(d, block).fit(x)
        opts.update(pca_means=pca.means_, pca_bases=pca.bases_)
    elif spec.name == "umap":
        n_train = min(int(p["train"]), len(x) * 3 // 4)
        u = drt.UMAPCodec(d, block=block).fit(x[:n_train])
        x = np.ascontiguousarray(x[n_train:])
        opts.update(embedding=u.transform(x), decoder=u.decoder_)
        extra["trained_on"] = n_train
    extra.update(block=block, quantized=quantize)
    return spec, x, opts, extra


def evaluate(source: Union[Recording, np.ndarray], **kwargs: Any) -> dict[str, Any]:
    """:func:`encode` and return only the JSON-ready summary."""
    return encode(source, **kwargs).to_dict()
