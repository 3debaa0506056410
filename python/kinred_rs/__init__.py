"""kinred_rs — kinesthetic data reduction for bilateral teleoperation, with a Rust core.

Streaming codecs (:class:`DeadbandEncoder`, :class:`DeadbandDecoder`,
:class:`PositionRecovery`, :class:`LstmEncoder` with an :class:`LstmModel`, see
:mod:`kinred_rs.lstm`), tree ensembles (:class:`TreeEnsemble`, a LightGBM model dump),
clustering codebooks (:class:`Codebook`; fitting and the codec objects in :mod:`kinred_rs.cluster`),
dense networks for the dimensionality-reduction codecs (:class:`Autoencoder`, :class:`Mlp`; the codec
objects in :mod:`kinred_rs.drt`),
whole-signal runs (:func:`deadband_codec`, :func:`encode`),
metrics (:func:`hpw_psnr`, :func:`transmission_rate`, :func:`bits`), recordings
(:func:`read_recording`, :func:`write_recording`, :func:`simulate`).

Errors: every error of kinred is a :class:`KinredError` (a ``ValueError``):
:class:`ConfigError` (bad parameter), :class:`InputError` (bad array shape, NaN or Inf),
:class:`RecordingError` (malformed file: names file, line and problem), :class:`WeightsError`
(malformed weights file: names file, field and problem). Missing files raise
``FileNotFoundError``, other OS failures ``OSError``.
"""

from ._kinred_rs import (
    Autoencoder,
    Codebook,
    ConfigError,
    DeadbandDecoder,
    DeadbandEncoder,
    InputError,
    KinredError,
    LstmEncoder,
    LstmModel,
    Mlp,
    PositionRecovery,
    RecordingError,
    TreeEnsemble,
    WeightsError,
    __version__,
    bits,
    block_cluster_codec,
    codebook_codec,
    deadband_codec,
    hpw_psnr,
    hpw_psnr_mean,
    network_codec,
    pca_codec,
    pca_inverse,
    position_velocity_codec,
    predictive_rate,
    predictive_scheme,
    reconstruct,
    transmission_rate,
)
from .codecs import CODECS, CodecResult, encode, evaluate
from .recording import (
    LEVER_LOGS,
    MATERIALS,
    MOTIONS,
    Recording,
    lever_log_path,
    parse_recording,
    read_lever_log,
    read_recording,
    simulate,
    write_recording,
)

__all__ = [
    "Autoencoder",
    "CODECS",
    "LEVER_LOGS",
    "MATERIALS",
    "MOTIONS",
    "Codebook",
    "CodecResult",
    "ConfigError",
    "DeadbandDecoder",
    "DeadbandEncoder",
    "InputError",
    "KinredError",
    "LstmEncoder",
    "LstmModel",
    "Mlp",
    "PositionRecovery",
    "Recording",
    "RecordingError",
    "TreeEnsemble",
    "WeightsError",
    "__version__",
    "bits",
    "block_cluster_codec",
    "codebook_codec",
    "deadband_codec",
    "encode",
    "evaluate",
    "hpw_psnr",
    "hpw_psnr_mean",
    "lever_log_path",
    "network_codec",
    "parse_recording",
    "pca_codec",
    "pca_inverse",
    "position_velocity_codec",
    "predictive_rate",
    "predictive_scheme",
    "read_lever_log",
    "read_recording",
    "reconstruct",
    "simulate",
    "transmission_rate",
    "write_recording",
]
