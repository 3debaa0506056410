"""Typed dictionaries of what the Rust extension takes and returns (for type checkers; the
extension's stub, ``_kinred_rs.pyi``, refers to them)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Optional, TypedDict

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from ._kinred_rs import Autoencoder, Codebook, CodecSpec, LstmModel, TreeEnsemble


class StreamCodec(TypedDict, total=False):
    """One stream's codec in the loop (:func:`kinred_rs.teleop.codec`): its spec and the models
    it needs."""

    spec: "CodecSpec | str | dict[str, Any]"
    model: "LstmModel"
    codebook: "Codebook"
    autoencoder: "Autoencoder"
    force_models: "tuple[TreeEnsemble, TreeEnsemble, TreeEnsemble]"


class Windows(TypedDict):
    """HPW-PSNR over consecutive windows (:func:`kinred_rs.hpw_psnr_windows`)."""

    window: int
    windows: int
    median: float
    mean_finite: float
    perfect: int
    flat: int
    means: npt.NDArray[np.float64]


class DrtNumbers(TypedDict):
    embedding: npt.NDArray[np.float64]
    dims: int
    bits_eq_4_11: int
    bits_quantized: int


class PredictiveNumbers(TypedDict):
    top_prediction: npt.NDArray[np.float64]
    op_prediction: npt.NDArray[np.float64]
    command_flags: npt.NDArray[np.bool_]
    predictive_rate: float
    prediction_rate: float


class Evaluation(TypedDict):
    """Everything one codec did to one signal (:func:`kinred_rs._kinred_rs.evaluate`)."""

    spec: "CodecSpec"
    n: int
    dof: int
    flags: npt.NDArray[np.bool_]
    reconstruction: npt.NDArray[np.float64]
    hpw: npt.NDArray[np.float64]
    hpw_mean: float
    hpw_min: float
    windows: Optional[Windows]
    transmitted: int
    rate: float
    bits: int
    values_per_packet: int
    packets: Optional[int]
    tracking_rms: float
    tracking_max: float
    misses_outside: Optional[float]
    misses_worst_ratio: Optional[float]
    lstm_outputs: Optional[npt.NDArray[np.float64]]
    alpha: Optional[float]
    drt: Optional[DrtNumbers]
    predictive: Optional[PredictiveNumbers]


class ParamInfo(TypedDict):
    name: str
    values: str
    default: str
    doc: str


class AliasInfo(TypedDict):
    name: str
    means: str


class CodecInfo(TypedDict):
    """One codec of :func:`kinred_rs.codec_catalogue`."""

    name: str
    summary: str
    runs_on: str
    packet_id: int
    params: list[ParamInfo]
    aliases: list[AliasInfo]


class Channel(TypedDict, total=False):
    """One direction of the channel emulator (:class:`kinred_rs.teleop.Channel`)."""

    delay_ms: float
    jitter_ms: float
    loss: float
    gilbert: Optional[tuple[float, float, float, float]]
    reorder: float
    reorder_gap_ms: float
    duplicate: float
    bandwidth_bps: Optional[float]
    seed: int


class ReceiverStats(TypedDict):
    accepted: int
    stale: int
    duplicate: int
    malformed: int
    gaps: int
    mismatch: Optional[str]


class ChannelStats(TypedDict):
    sent: int
    lost: int
    duplicated: int
    delivered: int


class LoopStats(TypedDict):
    ticks: int
    position_sent: int
    force_sent: int
    position_received: ReceiverStats
    force_received: ReceiverStats
    forward: ChannelStats
    backward: ChannelStats
    position_latency_ms: float
    force_latency_ms: float
    first_command: Optional[int]


class LoopMetrics(TypedDict):
    position_rate: float
    force_rate: float
    hpw_psnr: float
    hpw_psnr_aligned: float
    lag_ticks: int
    tracking_rms_mm: float
    tracking_max_mm: float
    finite: bool
    channel_energy_j: float
    peak_generated_j: float
    hand_work_j: float
    material_work_j: float
    dissipated_j: float
    controller_duty: float
    drift_final_mm: float
    drift_max_mm: float
    oscillation_n: float
    contacts: int


class EnergyLog(TypedDict):
    """The passivity observers' books per tick (J; docs/teleop.md): each side's input, output,
    its controller's share and the peer's input as last received; the OP's kept energy; the
    controllers' gains; the TOP reference's drift (N, 3); the two-port's energy; the force
    decoded before the OP's controller (N, 3)."""

    decoded_force: npt.NDArray[np.float64]
    op_input: npt.NDArray[np.float64]
    op_output: npt.NDArray[np.float64]
    op_dissipated: npt.NDArray[np.float64]
    op_peer: npt.NDArray[np.float64]
    op_kept: npt.NDArray[np.float64]
    top_input: npt.NDArray[np.float64]
    top_output: npt.NDArray[np.float64]
    top_dissipated: npt.NDArray[np.float64]
    top_peer: npt.NDArray[np.float64]
    alpha: npt.NDArray[np.float64]
    gain: npt.NDArray[np.float64]
    drift: npt.NDArray[np.float64]
    two_port: npt.NDArray[np.float64]


class Books(TypedDict):
    """One end's passivity observer at the end of a UDP run, J."""

    input_j: float
    output_j: float
    dissipated_j: float
    peer_input_j: float


class LoopRun(TypedDict):
    """The closed loop's run (:func:`kinred_rs.teleop.run_loop`): per-tick (N, 3) arrays, the
    packet flags, when each force sample was decoded (µs, −1: never), stats and metrics."""

    master: npt.NDArray[np.float64]
    command: npt.NDArray[np.float64]
    probe: npt.NDArray[np.float64]
    force: npt.NDArray[np.float64]
    felt: npt.NDArray[np.float64]
    position_flags: npt.NDArray[np.bool_]
    force_flags: npt.NDArray[np.bool_]
    force_decoded_us: npt.NDArray[np.int64]
    energy: EnergyLog
    stats: LoopStats
    metrics: LoopMetrics


class Sessions(TypedDict):
    """Many sessions' throughput (:func:`kinred_rs.teleop.run_sessions`)."""

    sessions: int
    ticks: int
    threads: int
    stride: int
    seconds: float
    session_ticks_per_second: float
    sessions_per_core: float
    packets: int
    accepted: int
    compact: bool
    checksum: float


class TickHistogram(TypedDict):
    """One series of per-tick durations, µs (kinred_core::teleop::tail): nearest-rank
    percentiles (the upper edge of their bin, exact below 128 µs, within 1/64 above), the exact
    maximum, and the non-empty bins as [lowest, highest, count]."""

    count: int
    mean: float
    p50: int
    p99: int
    p99_9: int
    max: int
    bins: list[tuple[int, int, int]]


class Tail(TypedDict):
    """An end's tick timing: lateness (work start - deadline) and work time of every scheduled
    tick, the overruns (started more than a period late) and the ticks that worked longer."""

    period_us: float
    overruns: int
    work_overruns: int
    lateness_us: TickHistogram
    work_us: TickHistogram


class RealtimeState(TypedDict):
    """What was in effect: the mode asked for, the SCHED_FIFO priority granted (None: the default
    scheduler), whether memory was locked, one line per refusal."""

    mode: str
    fifo_priority: Optional[int]
    memory_locked: bool
    refused: list[str]


class EndReport(TypedDict):
    """What one UDP end did (``kinred serve-top`` / ``kinred run-op``)."""

    ticks: int
    sent: int
    channel: ChannelStats
    datagrams_out: int
    send_errors: int
    received: ReceiverStats
    foreign: int
    peer_ended: bool
    peer_sent: Optional[int]
    latency_ms: dict[str, float]
    overruns: int
    max_late_ms: float
    seconds: float
    energy: Books
    tail: Tail
    spin_us: float
    realtime: RealtimeState
