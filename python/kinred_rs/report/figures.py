"""The figure helpers the studies share: matplotlib on Agg, dB values on a capped axis, the
rate/HPW-PSNR pair of panels of the thesis's Fig. 3.8/3.9, and the per-axis excerpt of a real
against a transmitted signal (Fig. 3.5-3.7)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .common import busiest_window

UNITS = {"force": "N", "velocity": "m/s", "position": "m"}
#: HPW-PSNR above this is drawn at the top edge as "off scale" (near-perfect reconstructions of
#: quantised signals reach hundreds of dB, and +inf when exact).
DB_CAP = 100.0


def plt():  # type: ignore[no-untyped-def]
    """matplotlib's pyplot on the Agg backend."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as pyplot
    except ImportError as e:  # pragma: no cover - exercised only without the plot extra
        raise RuntimeError("kinred reproduce needs matplotlib: pip install 'kinred-rs[plot]'") from e
    return pyplot


def save(fig: Any, path: Path, dpi: int = 110) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt().close(fig)


def finite(v: float) -> float:
    """A dB value for plotting: +∞ and values above DB_CAP are drawn at the cap, −∞ not at all."""
    return math.nan if v == -math.inf else min(float(v), DB_CAP)


def cap_axis(ax: Any) -> None:
    lo, hi = ax.get_ylim()
    if hi >= DB_CAP - 1e-9:
        ax.set_ylim(lo, DB_CAP + 2)
        ax.axhline(DB_CAP, color="0.6", lw=0.8, ls=":")
        ax.text(ax.get_xlim()[0], DB_CAP, " off scale (≥ 100 dB or +∞)", va="bottom", fontsize=7, color="0.4")


@dataclass
class Curve:
    """One line of :func:`rate_psnr_figure`: rate (fraction) and HPW-PSNR (dB) against x."""

    label: str
    style: str
    x: list[float]
    rate: list[float]
    db: list[float]
    kw: dict[str, Any] = field(default_factory=dict)


def curve(label: str, style: str, rows: Sequence[Any], x: str = "k", **kw: Any) -> Curve:
    """The curve of ``rows`` (each with ``rate`` and ``hpw_psnr_mean``) against their field ``x``."""
    return Curve(label, style, [getattr(r, x) for r in rows], [r.rate for r in rows],
                 [r.hpw_psnr_mean for r in rows], kw)


def rate_psnr_figure(curves: Sequence[Curve], xlabel: str, title: str, path: Path) -> None:
    """Rate (left) and HPW-PSNR (right) against x, one line per curve (Fig. 3.8/3.9)."""
    fig, (a, b) = plt().subplots(1, 2, figsize=(10, 3.6))
    for c in curves:
        a.plot(c.x, [100 * r for r in c.rate], c.style, label=c.label, **c.kw)
        b.plot(c.x, [finite(v) for v in c.db], c.style, label=c.label, **c.kw)
    for ax, ylabel in ((a, "transmission rate [%]"), (b, "HPW-PSNR [dB]")):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    cap_axis(b)
    a.legend(fontsize=8)
    fig.suptitle(title)
    save(fig, path)


def transmitted_axes(time: np.ndarray, x: np.ndarray, shown: np.ndarray, flags: np.ndarray, signal: str,
                     sent_label: str, length: int = 500, extra_rows: int = 0,
                     panel_height: float = 2.3) -> tuple[Any, Any, slice, np.ndarray, float]:
    """Real against received (ZOH) signal per axis over the ``length``-tick excerpt with the
    most variation, transmitted samples marked (Fig. 3.5-3.7), with ``extra_rows`` free panels
    below. Returns the figure, its axes, the excerpt (a slice of the ticks, and its time in ms),
    and the share sent in it; the caller labels the time axis and saves."""
    start = busiest_window(x, length)
    sl = slice(start, start + length)
    t_ms = 1e3 * (time[sl] - time[start])
    dof = x.shape[1]
    rows = dof + extra_rows
    fig, axes = plt().subplots(rows, 1, figsize=(9, panel_height * rows), sharex=True, squeeze=False)
    sent = flags[sl]
    for j in range(dof):
        ax = axes[j][0]
        ax.plot(t_ms, x[sl, j], color="0.35", lw=1.0, label="real")
        ax.step(t_ms, shown[sl, j], where="post", color="tab:blue", lw=1.0, label="received (ZOH)")
        ax.plot(t_ms[sent], x[sl, j][sent], "o", ms=2.5, color="tab:purple", label=sent_label)
        ax.set_ylabel(f"{signal} {'xyz'[j] if dof == 3 else j} [{UNITS[signal]}]")
    axes[0][0].legend(loc="upper right", fontsize=8, ncol=3)
    return fig, axes, sl, t_ms, float(np.mean(sent))
