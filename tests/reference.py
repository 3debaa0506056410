"""Independent numpy implementations of the thesis's equations, written from the text (not
from the Rust code), that the tests compare the core against."""

from __future__ import annotations

import numpy as np


def pd_flags_and_zoh(x: np.ndarray, k: float, current: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2.2 with ZOH (eq. 2.4): send iff ||x - ref|| > k ||ref|| (or k ||x||); first sent."""
    n = len(x)
    flags = np.zeros(n, dtype=bool)
    recon = np.empty_like(x)
    ref = x[0]
    flags[0] = True
    recon[0] = x[0]
    for i in range(1, n):
        mag = np.linalg.norm(x[i]) if current else np.linalg.norm(ref)
        if np.linalg.norm(x[i] - ref) > k * mag:
            ref = x[i]
            flags[i] = True
        recon[i] = ref
    return flags, recon


def pd_folp(x: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """Predictive PD with FOLP (eq. 2.5-2.6): the deadband is centred on the line through the
    last two sent samples; with one sent sample it is ZOH."""
    n = len(x)
    flags = np.zeros(n, dtype=bool)
    recon = np.empty_like(x)
    sent_t: list[int] = []
    sent_x: list[np.ndarray] = []
    for i in range(n):
        if not sent_t:
            pred = None
        elif len(sent_t) == 1:
            pred = sent_x[-1]
        else:
            t1, t0 = sent_t[-1], sent_t[-2]
            pred = sent_x[-1] + (sent_x[-1] - sent_x[-2]) / (t1 - t0) * (i - t1)
        if pred is None or np.linalg.norm(x[i] - pred) > k * np.linalg.norm(pred):
            flags[i] = True
            sent_t.append(i)
            sent_x.append(x[i].copy())
            recon[i] = x[i]
        else:
            recon[i] = pred
    return flags, recon


def hpw_psnr(x: np.ndarray, y: np.ndarray, t: float = 0.1, c: float = 1.0) -> np.ndarray:
    """Eq. 3.2-3.4 over one window (the whole signal)."""
    e = np.linalg.norm(x - y, axis=1)
    nx = np.linalg.norm(x, axis=1)
    mse = np.mean(e**2)
    peak = np.linalg.norm(x[np.argmax(nx)] - x[np.argmin(nx)])
    w = np.where(e <= t * nx, 1.0, c * (e - t * nx) + 1.0)
    with np.errstate(divide="ignore"):
        return 10 * np.log10(peak**2 / (mse * w))


def velocity_recovery(flags: np.ndarray, pos: np.ndarray, vel: np.ndarray, ts: float) -> np.ndarray:
    """Eq. 2.7: x'(i+m) = x(i) + v(i) m Ts between packets at i and the next one."""
    out = np.empty_like(pos)
    last = -1
    for j in range(len(pos)):
        if flags[j]:
            last = j
            out[j] = pos[j]
        else:
            out[j] = pos[last] + vel[last] * (j - last) * ts
    return out
