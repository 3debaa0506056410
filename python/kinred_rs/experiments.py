"""The experiments behind ``kinred reproduce``: datasets, sweeps over the deadband parameter,
and the rows the report is made of. Plotting lives in :mod:`kinred_rs.report`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Optional, Sequence

import numpy as np

from . import _kinred_rs as _rs
from ._progress import progress
from .codecs import encode
from .recording import LEVER_LOGS, MATERIALS, MOTIONS, Recording, read_lever_log, simulate

#: The deadband parameters of the thesis's Fig. 3.8/3.9: 0.02, 0.03, ..., 0.20.
K_SWEEP: tuple[float, ...] = tuple(round(0.02 + 0.01 * i, 2) for i in range(19))
CODEC_NAMES = ("pd", "pd-folp")


@dataclass
class Dataset:
    name: str
    kind: str  # "simulated" or "real"
    recording: Recording
    material: str = ""
    motion: str = ""


def simulated_datasets(seconds: float = 60.0, seed: int = 0) -> list[Dataset]:
    """The eight datasets of §3.2: four materials × two motions; dataset i uses seed + i."""
    out = []
    i = 0
    for material in MATERIALS:
        for motion in MOTIONS:
            rec = simulate(material, motion, seconds, seed + i)
            out.append(Dataset(f"{material}_{motion}", "simulated", rec, material, motion))
            i += 1
    return out


def lever_datasets() -> list[Dataset]:
    """The real 1-DoF lever logs shipped with the package (force = F_e_Nm)."""
    return [Dataset(f"lever_{n}", "real", read_lever_log(n)) for n in LEVER_LOGS]


def sweep(
    datasets: Sequence[Dataset],
    signals: Sequence[str] = ("velocity", "force"),
    codecs: Sequence[str] = CODEC_NAMES,
    ks: Iterable[float] = K_SWEEP,
    quiet: bool = False,
    label: str = "sweep",
) -> list[dict[str, Any]]:
    """Rate, bits and HPW-PSNR of each codec at each k, per dataset and signal."""
    ks = list(ks)
    jobs = [(d, s, c, k) for d in datasets for s in signals if getattr(d.recording, s) is not None
            for c in codecs for k in ks]
    rows = []
    for d, s, c, k in progress(jobs, len(jobs), label, quiet):
        r = encode(d.recording, signal=s, codec=c, k=k)
        rows.append({"dataset": d.name, "kind": d.kind, "material": d.material, "motion": d.motion,
                     **r.to_dict()})
    return rows


def position_rows(datasets: Sequence[Dataset], k: float = 0.1) -> list[dict[str, Any]]:
    """Position sent on its own deadband (ZOH) against position+velocity decided by the velocity
    deadband and recovered by eq. 2.7; both measured by RMS position error."""
    rows = []
    for d in datasets:
        rec = d.recording
        if rec.position is None or rec.velocity is None:
            continue
        for codec, recovery in (("pd", "hold"), ("pd", "velocity")):
            r = encode(rec, signal="position", codec=codec, k=k, recovery=recovery)
            err = np.sqrt(np.mean(np.sum((r.reference - r.reconstruction) ** 2, axis=1)))
            rows.append({"dataset": d.name, "codec": r.codec, "k": k, "rate": r.rate, "bits": r.bits,
                         "rms_error_mm": 1e3 * float(err), "max_error_mm": 1e3 * float(
                             np.max(np.linalg.norm(r.reference - r.reconstruction, axis=1)))})
    return rows


def lstm_rows(datasets: Sequence[Dataset], signals: Sequence[str] = ("velocity", "force"),
              modes: Sequence[str] = ("window", "streaming"), quiet: bool = False) -> list[dict[str, Any]]:
    """The shipped LSTM models on every dataset, beside PD at the α they were trained for:
    rate, HPW-PSNR, how often the LSTM's decision differs from PD's (same input, each codec
    with its own history), and the perceptual errors it lets through — skipped samples that
    leave the deadband of what the receiver shows (‖x − x̂‖ > α‖x̂‖)."""
    from .lstm import default_model, lstm_codec

    models = {(s, m): default_model(s, m) for s in signals for m in modes}
    jobs = [(d, s, m) for d in datasets for s in signals for m in modes if getattr(d.recording, s) is not None]
    rows = []
    for d, s, m in progress(jobs, len(jobs), "lstm", quiet):
        model = models[(s, m)]
        x = np.ascontiguousarray(d.recording.signal(s))
        flags, _, recon = lstm_codec(x, model, "zoh")
        pd = encode(d.recording, signal=s, codec="pd", k=model.alpha, magnitude="reference")
        pd_cur = encode(d.recording, signal=s, codec="pd", k=model.alpha, magnitude="current")
        hpw = _rs.hpw_psnr(x, recon)
        err = np.linalg.norm(x - recon, axis=1)
        ref = np.linalg.norm(recon, axis=1)
        outside = (~flags) & (err > model.alpha * ref)
        ratio = np.where(ref > 0, err / np.maximum(ref, 1e-300), np.where(err > 0, np.inf, 0.0))
        worst = float(np.max(ratio[~flags])) if np.any(~flags) else 0.0
        rows.append({"dataset": d.name, "signal": s, "mode": m, "alpha": model.alpha, "n": len(x),
                     "rate": float(np.mean(flags)), "hpw_psnr_mean": _json(_rs.hpw_psnr_mean(hpw)),
                     "pd_rate": pd.rate, "pd_hpw_psnr_mean": _json(pd.hpw_psnr_mean),
                     "pd_current_rate": pd_cur.rate,
                     "disagree_pd_current": float(np.mean(flags != pd_cur.flags)),
                     "skipped_outside_deadband": float(np.mean(outside)),
                     "worst_skipped_ratio": _json(worst)})
    return rows


def _json(v: float) -> Any:
    if np.isinf(v):
        return "inf" if v > 0 else "-inf"
    return float(v)


def pick(rows: Sequence[dict[str, Any]], **where: Any) -> list[dict[str, Any]]:
    """The rows whose fields equal ``where`` (k compared to 1e-9)."""
    out = []
    for r in rows:
        ok = True
        for key, val in where.items():
            v = r.get(key)
            if key == "k":
                ok = ok and v is not None and abs(float(v) - float(val)) < 1e-9
            else:
                ok = ok and v == val
        if ok:
            out.append(r)
    return out


def busiest_window(x: np.ndarray, length: int = 500, prefer: Optional[np.ndarray] = None) -> int:
    """Start of the ``length``-sample excerpt with the most variation (for the per-axis plots)."""
    sig = x if prefer is None else prefer
    n = len(sig)
    if n <= length:
        return 0
    best, start = -1.0, 0
    for s in range(0, n - length, length // 2):
        v = float(np.sum(np.var(sig[s:s + length], axis=0)))
        if v > best:
            best, start = v, s
    return start
