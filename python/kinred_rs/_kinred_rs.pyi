"""Typed stubs of the Rust extension ``kinred_rs._kinred_rs`` (kept honest by mypy.stubtest)."""

from os import PathLike
from typing import Any, NoReturn, Optional, Sequence, Union, final

import numpy as np
import numpy.typing as npt

from .types import Channel, CodecInfo, EndReport, Evaluation, LoopRun, Sessions, StreamCodec, Windows

__all__ = [
    "Autoencoder",
    "CodecSpec",
    "ClusterDecoder",
    "ClusterEncoder",
    "Codebook",
    "ConfigError",
    "DeadbandDecoder",
    "DeadbandEncoder",
    "InputError",
    "KinredError",
    "LstmEncoder",
    "LstmModel",
    "Mlp",
    "PacketError",
    "PacketHeader",
    "PacketReceiver",
    "PositionRecovery",
    "REALTIME_PRIORITY",
    "RecordingError",
    "TreeEnsemble",
    "UdpEnd",
    "WeightsError",
    "__version__",
    "bits",
    "block_cluster_codec",
    "build_recording_raw",
    "codebook_codec",
    "codec_catalogue",
    "deadband_codec",
    "evaluate",
    "hpw_psnr",
    "hpw_psnr_mean",
    "hpw_psnr_windows",
    "instruction_set",
    "load_force_model",
    "materials",
    "motions",
    "network_codec",
    "parse_recording_raw",
    "pca_codec",
    "pca_inverse",
    "position_velocity_codec",
    "predictive_rate",
    "predictive_scheme",
    "read_recording_raw",
    "read_packet",
    "realtime_refusals",
    "reconstruct",
    "run_op",
    "run_sessions",
    "serve_top",
    "simulate_raw",
    "teleop_loop",
    "transmission_rate",
    "write_packet",
    "write_recording_raw",
]

__version__: str
REALTIME_PRIORITY: int

_Sample = Union[npt.NDArray[np.float64], Sequence[float]]
_Matrix = npt.NDArray[np.float64]
_Flags = npt.NDArray[np.bool_]

class KinredError(ValueError):
    """Base class of kinred's errors (a ValueError)."""

class ConfigError(KinredError):
    """A configuration value is out of range."""

class InputError(KinredError):
    """An input array has the wrong shape or a non-finite value."""

class RecordingError(KinredError):
    """A recording file is malformed; the message names file, line and problem."""

class WeightsError(KinredError):
    """A weights file is malformed; the message names file, field and problem."""

class PacketError(KinredError):
    """A datagram is not a well-formed packet; the message names the field that is wrong."""

@final
class LstmModel:
    """A validated LSTM transmit-flag model (docs/weights.md); immutable, shareable. Equal models
    have the same document; a model pickles as it (docs/pickling.md)."""

    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> LstmModel:
        """Load and validate a weights file (WeightsError names the field that is wrong)."""
    @staticmethod
    def from_json(text: str, name: str = "<string>") -> LstmModel:
        """Parse a weights document held in memory."""
    def to_json(self) -> str:
        """The weights document, which ``from_json`` reads back to an equal model."""
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    @property
    def input_size(self) -> int: ...
    @property
    def hidden_size(self) -> int: ...
    @property
    def num_layers(self) -> int: ...
    @property
    def timestep(self) -> int: ...
    @property
    def mode(self) -> str:
        """"window" (re-run the last timestep samples each tick) or "streaming" (carry h, c)."""
    @property
    def signal(self) -> str: ...
    @property
    def alpha(self) -> float:
        """The deadband parameter of the PD labels it was trained on."""

@final
class TreeEnsemble:
    """A LightGBM regression model read from its JSON dump, evaluated with LightGBM's decision
    semantics; immutable, shareable; it pickles as a dump of its trees (docs/pickling.md)."""

    @staticmethod
    def load_lightgbm(path: Union[str, PathLike[str]]) -> TreeEnsemble:
        """Load a ``Booster.dump_model()`` JSON file (WeightsError names the field that is wrong)."""
    @staticmethod
    def from_lightgbm_json(text: str, name: str = "<string>") -> TreeEnsemble:
        """Parse a LightGBM JSON model dump held in memory."""
    @property
    def num_features(self) -> int: ...
    @property
    def num_trees(self) -> int: ...
    @property
    def num_nodes(self) -> int: ...
    @property
    def num_leaves(self) -> int: ...
    @property
    def objective(self) -> str: ...
    @property
    def feature_names(self) -> list[str]: ...
    @property
    def uses_avx512(self) -> bool:
        """Whether predictions run the AVX-512 kernels (else the portable walk; same results)."""
    @property
    def isa(self) -> str:
        """The kernels' instruction set: "avx512", "avx2+fma" or "baseline" (the portable walk)."""
    def with_isa(self, isa: str) -> TreeEnsemble:
        """The same model on the kernels of `isa` (same bits); ConfigError if this CPU lacks it."""
    def portable(self) -> TreeEnsemble:
        """The same model evaluated by the portable walk only (bit-identical results)."""
    def predict_one(self, sample: _Sample) -> float:
        """One sample of num_features values (NaN is a missing value)."""
    def predict(self, samples: _Matrix) -> npt.NDArray[np.float64]:
        """(N, num_features) float64 in, N predictions out."""
    def extended(self, delta: TreeEnsemble) -> TreeEnsemble:
        """This ensemble with the trees of ``delta`` appended (an update that shipped new trees)."""
    def to_lightgbm_json(self) -> str:
        """A LightGBM dump of these trees and this metadata (the fields kinred reads)."""
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...

@final
class LstmEncoder:
    """Sending side of the LSTM codec: send iff the model output > 0 (eq. 3.6); first sample sent."""

    def __new__(cls, model: LstmModel) -> LstmEncoder: ...
    def push(self, sample: _Sample) -> bool:
        """One tick: True when the sample is transmitted."""
    def encode(self, samples: _Matrix) -> tuple[_Flags, npt.NDArray[np.float64]]:
        """Many ticks: (flags, raw model outputs); same decisions as N pushes."""
    def reset(self) -> None: ...
    @property
    def last_output(self) -> float: ...
    @property
    def dof(self) -> int: ...
    @property
    def seen(self) -> int: ...
    @property
    def sent(self) -> int: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], bytes]: ...
    def __getstate__(self) -> bytes:
        """The running state (docs/pickling.md)."""
    def __setstate__(self, state: bytes) -> None:
        """Continue from the state of an encoder of a model of this mode and these sizes; other
        bytes raise ConfigError."""

@final
class DeadbandEncoder:
    """Sending side of the perceptual-deadband codec (eq. 2.2), optionally predictive (ZOH/FOLP).

    ``magnitude``: "reference" (k·‖x̂‖, default) or "current" (k·‖x‖); ``comparison``: "strict"
    (``>``, first sample sent), "tum" (the TUM library's ``‖x − x̂‖ / (‖x̂‖ + 1e-5) >= k``,
    reference starting at 10s), "toolbox" or "toolbox-f32" (the haptic-toolbox crate's
    ``‖x̂ − x‖ > k‖x̂‖`` in f64 or f32, reference starting at 0s); ``initial``: tum and toolbox,
    the starting reference (None: the mode's own); ``floor``: absolute minimum radius;
    ``predictor``: "zoh" or "folp". docs/deadband.md.
    """

    def __new__(
        cls,
        k: float,
        dof: int,
        *,
        magnitude: str = "reference",
        comparison: str = "strict",
        floor: float = 0.0,
        predictor: str = "zoh",
        initial: Optional[float] = None,
    ) -> DeadbandEncoder: ...
    def push(self, sample: _Sample) -> bool:
        """One tick: True when the sample is transmitted."""
    def encode(self, samples: _Matrix) -> _Flags:
        """Many ticks: (N, dof) float64 in, N flags out; same decisions as N pushes."""
    def reset(self) -> None:
        """Back to a fresh encoder."""
    def get_config(self) -> dict[str, Any]:
        """The configuration as a dict that :meth:`from_config` (or the constructor) accepts."""
    @staticmethod
    def from_config(cfg: dict[str, Any]) -> DeadbandEncoder:
        """A fresh encoder from a :meth:`get_config` dict; unknown keys raise ConfigError."""
    @property
    def k(self) -> float: ...
    @property
    def dof(self) -> int: ...
    @property
    def seen(self) -> int: ...
    @property
    def sent(self) -> int: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], bytes]: ...
    def __getstate__(self) -> bytes:
        """The running state (docs/pickling.md)."""
    def __setstate__(self, state: bytes) -> None:
        """Continue from the state of an encoder of this configuration; other bytes raise ConfigError."""

@final
class DeadbandDecoder:
    """Receiving side: one output sample per tick (the received sample, else the prediction)."""

    def __new__(cls, dof: int, predictor: str = "zoh") -> DeadbandDecoder: ...
    def decode(self, received: Optional[_Sample] = None) -> npt.NDArray[np.float64]:
        """One tick; pass the received sample or None."""
    def reset(self) -> None: ...
    @property
    def dof(self) -> int: ...
    @property
    def predictor(self) -> str: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], bytes]: ...
    def __getstate__(self) -> bytes:
        """The running state (docs/pickling.md)."""
    def __setstate__(self, state: bytes) -> None:
        """Continue from the state of a decoder of this DoF and predictor; other bytes raise ConfigError."""

@final
class PositionRecovery:
    """Velocity-assisted position recovery (eq. 2.7); ``ts`` is the sampling interval in s."""

    def __new__(cls, dof: int, ts: float = 0.001) -> PositionRecovery: ...
    def decode(
        self, position: Optional[_Sample] = None, velocity: Optional[_Sample] = None
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """One tick; pass both of a received packet, or neither. Returns (position, velocity)."""
    def reset(self) -> None: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], bytes]: ...
    def __getstate__(self) -> bytes:
        """The running state (docs/pickling.md)."""
    def __setstate__(self, state: bytes) -> None:
        """Continue from the state of a recovery of this DoF and ts; other bytes raise ConfigError."""

def deadband_codec(
    samples: _Matrix,
    k: float,
    *,
    magnitude: str = "reference",
    comparison: str = "strict",
    floor: float = 0.0,
    predictor: str = "zoh",
    initial: Optional[float] = None,
) -> tuple[_Flags, _Matrix]:
    """Whole signal: (flags, reconstruction) of the PD codec with a loss-free receiver."""

def position_velocity_codec(
    position: _Matrix,
    velocity: _Matrix,
    k: float,
    ts: float = 0.001,
    *,
    magnitude: str = "reference",
    comparison: str = "strict",
    floor: float = 0.0,
    predictor: str = "zoh",
    initial: Optional[float] = None,
) -> tuple[_Flags, _Matrix]:
    """Velocity deadband decides; position recovered by eq. 2.7. Returns (flags, position)."""

def reconstruct(samples: _Matrix, flags: _Flags, predictor: str = "zoh") -> _Matrix:
    """What a loss-free receiver running ``predictor`` (zoh, folp) shows when the samples marked
    in ``flags`` are transmitted: the sample on a packet, else the prediction."""

def hpw_psnr(
    reference: _Matrix, reconstruction: _Matrix, t: float = 0.1, c: float = 1.0, window: Optional[int] = None
) -> npt.NDArray[np.float64]:
    """Per-sample HPW-PSNR (dB) of ``reconstruction`` against ``reference`` (eq. 3.2–3.4).
    +inf for a perfect window, -inf for a constant reference with an error; never NaN."""

def hpw_psnr_mean(series: npt.NDArray[np.float64]) -> float:
    """Mean of a per-sample series: -inf if any -inf, +inf if any +inf, else the mean."""

def hpw_psnr_windows(series: npt.NDArray[np.float64], window: int) -> Windows:
    """Per-window means of a series computed with ``hpw_psnr(..., window=window)`` and their
    summary: ``window``, ``windows`` (count; the last holds the remainder), ``median`` (of the
    window means, ±inf sorted to the ends), ``mean_finite`` (mean over finite windows; -inf when
    none), ``perfect`` (+inf windows: exact reconstruction), ``flat`` (-inf windows: constant
    reference with an error), ``means`` (float64 array, time order)."""

def load_force_model(
    path: Union[str, PathLike[str]],
) -> tuple[TreeEnsemble, TreeEnsemble, TreeEnsemble, dict[str, Any]]:
    """Read a force-model manifest (``kind = "kinred.gbdt.force"``) and the three LightGBM dumps
    it names: (the F_x, F_y and F_z ensembles, the manifest's ``trainer`` dict). WeightsError
    names the file and field that is wrong; a missing file is FileNotFoundError."""

def predictive_scheme(
    force: _Matrix,
    op_features: _Matrix,
    top_features: _Matrix,
    predictor: str,
    alpha_f: float = 0.1,
    models: Optional[Sequence[TreeEnsemble]] = None,
    floor: float = 0.0,
) -> tuple[_Flags, _Matrix, _Matrix, _Matrix]:
    """Eq. 2.64–2.66 over N ticks: (updates, felt, TOP prediction, OP prediction); gbdt (3 models), zoh, folp."""

@final
class Codebook:
    """K centroids of D values and which clusters' samples are sent (the streaming clustering
    codec); immutable. Equal codebooks have the same centroids, flags and names; a codebook
    pickles as its document (docs/pickling.md)."""

    def __new__(cls, centroids: _Matrix, sent: Sequence[bool], method: str = "", signal: str = "") -> Codebook: ...
    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> Codebook:
        """Load a codebook file (WeightsError names the field that is wrong)."""
    @staticmethod
    def from_json(text: str, name: str = "<string>") -> Codebook:
        """Parse a codebook document held in memory."""
    def to_json(self) -> str:
        """The codebook document, which ``from_json`` reads back to an equal codebook."""
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    @property
    def dim(self) -> int: ...
    @property
    def num_clusters(self) -> int: ...
    @property
    def centroids(self) -> npt.NDArray[np.float64]: ...
    @property
    def sent(self) -> list[bool]: ...
    @property
    def method(self) -> str: ...
    @property
    def signal(self) -> str: ...
    def assign_one(self, sample: _Sample) -> int:
        """The nearest centroid of one sample (squared Euclidean distance, lowest index on a tie)."""
    def assign(self, samples: _Matrix) -> npt.NDArray[np.uint32]:
        """The nearest centroid of each row of an (N, dim) float64 array."""

@final
class ClusterEncoder:
    """The sending side of the streaming clustering codec."""

    def __new__(cls, codebook: Codebook, receiver: str = "centroid") -> ClusterEncoder: ...
    def push(self, sample: _Sample) -> tuple[bool, int]:
        """One tick: (sent, cluster) for the sample."""
    def reset(self) -> None: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], bytes]: ...
    def __getstate__(self) -> bytes:
        """The running state (docs/pickling.md)."""
    def __setstate__(self, state: bytes) -> None:
        """Continue from the state of an encoder of a codebook of this shape and this receiver;
        other bytes raise ConfigError."""

@final
class ClusterDecoder:
    """The receiving side of the streaming clustering codec."""

    def __new__(cls, codebook: Codebook, receiver: str = "centroid") -> ClusterDecoder: ...
    def decode(self, sample: Optional[_Sample] = None, cluster: Optional[int] = None) -> npt.NDArray[np.float64]:
        """One tick: the sample that arrived, else the skipped sample's cluster (centroid receiver)."""
    def reset(self) -> None: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], bytes]: ...
    def __getstate__(self) -> bytes:
        """The running state (docs/pickling.md)."""
    def __setstate__(self, state: bytes) -> None:
        """Continue from the state of a decoder of a codebook of this shape and this receiver;
        other bytes raise ConfigError."""

_ClusterRun = tuple[npt.NDArray[np.bool_], npt.NDArray[np.uint32], npt.NDArray[np.float64], dict[str, int]]

def codebook_codec(samples: _Matrix, codebook: Codebook, receiver: str = "centroid",
                   bits_per_value: int = 8) -> _ClusterRun:
    """The streaming clustering codec over a whole signal: (flags, clusters, reconstruction,
    {bits, index_bits, centroids_sent, packets})."""

def block_cluster_codec(samples: _Matrix, labels: npt.NDArray[np.int64], block: int, sent: int,
                        receiver: str = "centroid", bits_per_value: int = 8) -> _ClusterRun:
    """The block clustering codec: ``labels[i]`` is sample i's cluster within its block."""

@final
class Mlp:
    """A dense network (``kinred.mlp``, e.g. the UMAP reconstruction network); immutable. Equal
    networks have the same layers and scalers; a network pickles as its document."""

    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> Mlp:
        """Load a ``kinred.mlp`` file (WeightsError names the field that is wrong)."""
    @staticmethod
    def from_json(text: str, name: str = "<string>") -> Mlp: ...
    def to_json(self) -> str:
        """The ``kinred.mlp`` document, which ``from_json`` reads back to an equal network."""
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    @property
    def input_size(self) -> int: ...
    @property
    def output_size(self) -> int: ...
    def forward(self, x: _Matrix) -> npt.NDArray[np.float64]:
        """(N, input_size) float64 in, (N, output_size) out."""

@final
class Autoencoder:
    """An encoder + decoder pair (``kinred.autoencoder``, the stacked autoencoder); immutable.
    Equal pairs have equal networks; a pair pickles as its document."""

    @staticmethod
    def load(path: Union[str, PathLike[str]]) -> Autoencoder:
        """Load a ``kinred.autoencoder`` file (WeightsError names the field that is wrong)."""
    @staticmethod
    def from_json(text: str, name: str = "<string>") -> Autoencoder: ...
    def to_json(self) -> str:
        """The ``kinred.autoencoder`` document, which ``from_json`` reads back to an equal pair."""
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...
    def __eq__(self, value: object, /) -> bool: ...
    def __hash__(self) -> int: ...
    @property
    def input_size(self) -> int: ...
    @property
    def embedding_size(self) -> int: ...
    def encode(self, x: _Matrix) -> npt.NDArray[np.float64]:
        """(N, D) → (N, d)."""
    def decode(self, y: _Matrix) -> npt.NDArray[np.float64]:
        """(N, d) → (N, D)."""
    def roundtrip_one(self, sample: _Sample) -> list[float]:
        """One sample encoded and decoded: its reconstruction."""

_DrtRun = tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], dict[str, int]]

def pca_codec(samples: _Matrix, means: _Matrix, bases: npt.NDArray[np.float64], block: int = 1000,
              quantize: bool = False) -> _DrtRun:
    """The PCA block codec: (embedding, reconstruction, {bits_eq_4_11, bits_quantized})."""

def pca_inverse(y: _Matrix, means: _Matrix, bases: npt.NDArray[np.float64], block: int = 1000
                ) -> npt.NDArray[np.float64]:
    """PCA's inverse per block: Y Pᵀ + μ."""

def network_codec(samples: _Matrix, autoencoder: Optional[Autoencoder] = None, decoder: Optional[Mlp] = None,
                  block: int = 1000, quantize: bool = False) -> _DrtRun:
    """An autoencoder's encoder then decoder, or a decoder on an embedding made elsewhere (UMAP)."""

def predictive_rate(felt: _Matrix, reference: _Matrix, alpha_f: float = 0.1, floor: float = 0.0) -> float:
    """Eq. 5.15–5.16: fraction of samples with ||felt - reference|| <= max(alpha_f ||reference||, floor)."""

def transmission_rate(flags: _Flags) -> float:
    """Fraction of samples transmitted (eq. 3.5)."""

def bits(transmitted: int, dof: int, bits_per_value: int = 8) -> int:
    """Bits by eq. 4.11."""

def read_recording_raw(
    path: Union[str, PathLike[str]],
    *,
    format: str = "auto",
    columns: Optional[dict[str, Any]] = None,
    time_unit: Optional[str] = None,
    derive_velocity: bool = True,
) -> dict[str, Any]: ...
def parse_recording_raw(
    data: bytes,
    name: str = "<bytes>",
    *,
    format: str = "auto",
    columns: Optional[dict[str, Any]] = None,
    time_unit: Optional[str] = None,
    derive_velocity: bool = True,
) -> dict[str, Any]: ...
def write_recording_raw(
    path: Union[str, PathLike[str]],
    time: npt.NDArray[np.float64],
    force: Optional[_Matrix] = None,
    velocity: Optional[_Matrix] = None,
    position: Optional[_Matrix] = None,
    header: list[str] = ...,
    velocity_derived: bool = False,
    format: str = "thesis",
) -> None: ...
def build_recording_raw(
    time: npt.NDArray[np.float64],
    force: Optional[_Matrix] = None,
    velocity: Optional[_Matrix] = None,
    position: Optional[_Matrix] = None,
    header: list[str] = ...,
    derive_velocity: bool = True,
) -> dict[str, Any]: ...
def simulate_raw(
    material: str, motion: str, seconds: float, seed: int = 0, rate_hz: float = 1000.0
) -> dict[str, Any]: ...
def instruction_set() -> str: ...
def materials() -> list[str]: ...
def motions() -> list[str]: ...


# ---------------------------------------------------------------- the closed loop (core teleop)

def teleop_loop(position: _Matrix, velocity: _Matrix, *, material: str, position_codec: StreamCodec,
                force_codec: StreamCodec, forward: Channel, backward: Channel,
                hand: str = "track", hand_stiffness: Optional[float] = None, drift_m: float = ...,
                refresh_ms: Optional[float] = None, rate_hz: float = 1000.0,
                uncoded: bool = False, passivity: str = "none",
                tdpa: Optional[dict[str, Optional[float]]] = None) -> LoopRun:
    """The closed bilateral loop in simulated time (see kinred_rs.teleop.run_loop)."""

def run_sessions(codec: StreamCodec, signal: _Matrix, sessions: int, ticks: int,
                 threads: int = 1, stride: int = 3) -> Sessions:
    """Many coded 3-DoF force sessions across threads; the sessions one core sustains at 1 kHz."""

def write_packet(codec: str, sequence: int, timestamp_us: int, values: Sequence[float], *, dof: int = 3,
                 with_velocity: bool = False, end: bool = False, energy: Optional[float] = None) -> bytes:
    """One packet's bytes (docs/packet.md); ``energy`` (J) makes it a version-2 packet."""

@final
class PacketHeader:
    """A packet's header fields; equal by them, it pickles by them."""

    def __new__(cls, codec: str, dof: int, with_velocity: bool, end: bool, sequence: int, timestamp_us: int,
                energy: Optional[float] = None) -> PacketHeader: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

    @property
    def codec(self) -> str: ...
    @property
    def dof(self) -> int: ...
    @property
    def with_velocity(self) -> bool: ...
    @property
    def end(self) -> bool: ...
    @property
    def sequence(self) -> int: ...
    @property
    def timestamp_us(self) -> int: ...
    @property
    def energy(self) -> Optional[float]: ...

def read_packet(data: bytes) -> tuple[PacketHeader, tuple[float, ...]]:
    """Parse one datagram: (header, values); a malformed one raises PacketError naming the field."""

@final
class PacketReceiver:
    """The defensive receiving end of one stream: drops malformed, stale and duplicate
    datagrams and counts them."""

    def __new__(cls, codec: str, dof: int = 3) -> PacketReceiver: ...
    def accept(self, data: bytes) -> Optional[tuple[PacketHeader, tuple[float, ...]]]:
        """(header, values) when accepted, None when dropped (counted in ``stats``)."""
    @property
    def stats(self) -> dict[str, int]: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...], bytes]: ...
    def __getstate__(self) -> bytes:
        """The running state (docs/pickling.md)."""
    def __setstate__(self, state: bytes) -> None:
        """Continue from the state of a receiver of this codec and DoF; other bytes raise ConfigError."""

@final
class UdpEnd:
    """A bound UDP socket for one end of the loop; it cannot be pickled (pickle its address)."""

    def __new__(cls, address: str) -> UdpEnd: ...
    @property
    def address(self) -> str: ...
    def __reduce__(self) -> NoReturn:
        """Raises TypeError: a bound socket belongs to its process."""

def serve_top(end: UdpEnd, *, material: str, position_codec: StreamCodec, force_codec: StreamCodec,
              channel: Channel, rate_hz: float = 1000.0, linger_s: float = 10.0,
              max_seconds: float = 3600.0, refresh_ms: Optional[float] = None, passivity: str = "none",
              tdpa: Optional[dict[str, Optional[float]]] = None, spin_us: float = 0.0, realtime: str = "off",
              realtime_priority: int = ...) -> EndReport:
    """The teleoperator end over UDP (blocks; the GIL is released). ``spin_us``: busy-wait that
    long before each deadline (0 to below the period); ``realtime``: ``off``, ``try`` or
    ``require`` SCHED_FIFO at ``realtime_priority`` (1-99) and locked memory for the run."""

def run_op(end: UdpEnd, peer: str, position: _Matrix, velocity: _Matrix, *, position_codec: StreamCodec,
           force_codec: StreamCodec, channel: Channel, hand: str = "track",
           hand_stiffness: Optional[float] = None, drift_m: float = ..., rate_hz: float = 1000.0,
           linger_s: float = 2.0, refresh_ms: Optional[float] = None, passivity: str = "none",
           tdpa: Optional[dict[str, Optional[float]]] = None, spin_us: float = 0.0, realtime: str = "off",
           realtime_priority: int = ...) -> EndReport:
    """The operator end over UDP (blocks; the GIL is released); the tail options as
    :func:`serve_top`'s."""

def realtime_refusals(priority: int = ...) -> list[str]:
    """Asks for SCHED_FIFO at ``priority`` and locked memory on this thread and gives them back at
    once: one line per refusal (what failed, why, how to permit it); empty when both were granted."""

_SpecLike = Union["CodecSpec", str, dict[str, Any]]

@final
class CodecSpec:
    """A codec and its options (``kinred codecs``): the text form ``"pd:k=0.05,predictor=folp"``,
    an older name (``"pd-folp"``) or the JSON form (a dict with ``codec``). ``str()`` is the
    canonical text form; equal specs compare equal and hash alike; it pickles."""

    def __new__(cls, spec: _SpecLike) -> CodecSpec: ...
    @property
    def name(self) -> str: ...
    @property
    def packet_id(self) -> str: ...
    @property
    def params(self) -> dict[str, str]:
        """Every option in the text form, defaults included."""
    def replace(self, **options: Any) -> CodecSpec:
        """The same codec with options changed (None keeps an option)."""
    def to_json(self) -> dict[str, Any]: ...
    def __reduce__(self) -> tuple[Any, tuple[str]]: ...

def codec_catalogue() -> list[CodecInfo]:
    """Every codec: summary, where it runs, packet id, options (values, default, doc), older names."""

def evaluate(spec: _SpecLike, samples: _Matrix, *, velocity: Optional[_Matrix] = None,
             position: Optional[_Matrix] = None, ts: float = 1e-3, t: float = 0.1, c: float = 1.0,
             window: Optional[int] = None, summary_window: Optional[int] = None, bits_per_value: int = 8,
             model: Optional[LstmModel] = None, codebook: Optional[Codebook] = None,
             autoencoder: Optional[Autoencoder] = None,
             force_models: Optional[tuple[TreeEnsemble, TreeEnsemble, TreeEnsemble]] = None,
             labels: Optional[npt.NDArray[np.int64]] = None, pca_means: Optional[_Matrix] = None,
             pca_bases: Optional[npt.NDArray[np.float64]] = None, embedding: Optional[_Matrix] = None,
             decoder: Optional[Mlp] = None) -> Evaluation:
    """One codec over one signal and every measure, in one call (the GIL released)."""
