"""Training labels, input scaling and windows of the LSTM transmit-flag codec (thesis §2.3.3).

Labels follow eq. 2.17 and Table 2.2: perceptual deadband (PD) runs over the training signal
and every sample gets +0.5 (sent) or −0.5 (skipped); the first sample is always sent. The
thesis scales the deadband by the magnitude of the *current* sample, ‖x_t − V‖ > α‖x_t‖,
written as a product so that a zero sample never divides; the classic PD form of eq. 2.2,
‖x_t − V‖ > α‖V‖, is offered as ``magnitude="reference"``. The decisions come from the Rust
core (``kinred_rs.deadband_codec``), the same code the PD codec ships with.

Inputs are scaled per axis to [−0.5, 0.5] (Table 2.2, step 1): x' = (x − min)/(max − min) − 0.5
with min and max of the training data. The input of label t is the window of normalised
samples t − timestep + 1 … t (Table 2.2, step 3: X̄[i − timestep : i] ↔ H[i − 1]).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

import kinred_rs as kr

from ..arrays import matrix

#: Label of a sent sample and of a skipped one (Table 2.2).
SEND = 0.5
SKIP = -0.5
MAGNITUDES = ("current", "reference")


def pd_flags(x: np.ndarray, alpha: float, magnitude: str = "current") -> np.ndarray:
    """PD's transmit decisions over ``x`` (N, D): True where a sample is sent (eq. 2.17)."""
    if magnitude not in MAGNITUDES:
        raise ValueError(f"unknown magnitude {magnitude!r} (expected current or reference)")
    x = matrix(x, empty=True, finite=False)
    flags, _ = kr.deadband_codec(x, float(alpha), magnitude=magnitude, comparison="strict")
    return np.asarray(flags, dtype=bool)


def pd_labels(x: np.ndarray, alpha: float, magnitude: str = "current") -> np.ndarray:
    """Labels of Table 2.2: +0.5 where PD sends the sample, −0.5 where it skips it; (N,) float64."""
    return np.where(pd_flags(x, alpha, magnitude), SEND, SKIP)


@dataclass(frozen=True)
class Scaler:
    """Per-axis min/max scaling to [−0.5, 0.5]: x' = (x − min)/(max − min) − 0.5 (Table 2.2)."""

    min: np.ndarray
    max: np.ndarray

    @classmethod
    def fit(cls, arrays: Iterable[np.ndarray]) -> "Scaler":
        """Min and max per axis over all ``arrays`` (each (N, D)). An axis that never changes
        (max == min) is widened to [v − w/2, v + w/2] with w = max(|v|, 1), so it scales to 0
        instead of dividing by zero."""
        mats = [matrix(a, empty=True, finite=False) for a in arrays]
        if not mats or sum(len(m) for m in mats) == 0:
            raise ValueError("no training samples to fit the scaler on")
        if len({m.shape[1] for m in mats}) != 1:
            raise ValueError("the training arrays have different numbers of axes")
        allx = np.concatenate(mats, axis=0)
        if not np.all(np.isfinite(allx)):
            raise ValueError("the training data holds NaN or Inf")
        lo = allx.min(axis=0)
        hi = allx.max(axis=0)
        flat = hi - lo <= 0.0
        width = np.maximum(np.abs(lo), 1.0)
        lo = np.where(flat, lo - 0.5 * width, lo)
        hi = np.where(flat, hi + 0.5 * width, hi)
        return cls(lo.astype(np.float64), hi.astype(np.float64))

    @classmethod
    def from_dict(cls, d: Mapping[str, Sequence[float]]) -> "Scaler":
        return cls(np.asarray(d["min"], dtype=np.float64), np.asarray(d["max"], dtype=np.float64))

    def to_dict(self) -> dict[str, Any]:
        return {"min": [float(v) for v in self.min], "max": [float(v) for v in self.max]}

    @property
    def dof(self) -> int:
        return int(self.min.shape[0])

    def transform(self, x: np.ndarray) -> np.ndarray:
        """Scale ``x`` (N, D) in float64; samples outside the training range land outside ±0.5."""
        a = matrix(x, empty=True, finite=False)
        if a.shape[1] != self.dof:
            raise ValueError(f"samples have {a.shape[1]} axes, the scaler {self.dof}")
        return (a - self.min) / (self.max - self.min) - 0.5


def window_ends(n: int, timestep: int, stride: int = 1) -> np.ndarray:
    """The ticks t that have a full window (t ≥ timestep − 1), every ``stride``-th one:
    Table 2.2's loop i = timestep … N, label H[i − 1]."""
    if timestep < 1 or stride < 1:
        raise ValueError("timestep and stride must be >= 1")
    return np.arange(timestep - 1, n, stride, dtype=np.int64)


def windows(xn: np.ndarray, labels: np.ndarray, timestep: int, ends: np.ndarray | None = None):
    """Materialise the training pairs of Table 2.2: for each end tick t, the window
    ``xn[t − timestep + 1 : t + 1]`` (timestep, D) and the label ``labels[t]``.

    Returns ``(X, y)`` with X of shape (M, timestep, D). For large data the trainer gathers
    windows per batch instead of materialising them all.
    """
    xn = matrix(xn, "xn", empty=True, finite=False)
    labels = np.asarray(labels, dtype=np.float64)
    if labels.shape != (len(xn),):
        raise ValueError(f"labels must be ({len(xn)},), got {labels.shape}")
    if ends is None:
        ends = window_ends(len(xn), timestep)
    ends = np.asarray(ends, dtype=np.int64)
    if ends.size and (ends.min() < timestep - 1 or ends.max() >= len(xn)):
        raise ValueError("a window end lies outside the signal")
    offs = np.arange(-timestep + 1, 1, dtype=np.int64)
    return xn[ends[:, None] + offs[None, :]], labels[ends]


def time_split(x: np.ndarray, train_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Split a recording by time: the first ``train_fraction`` of the samples train, the rest
    test. Nothing is shuffled across the boundary."""
    if not 0.0 < train_fraction <= 1.0:
        raise ValueError("train_fraction must be in (0, 1]")
    a = matrix(x, empty=True, finite=False)
    cut = int(round(len(a) * train_fraction))
    return a[:cut], a[cut:]
