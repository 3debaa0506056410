"""Arrays at the boundary of the core: the one conversion of user input into the C-contiguous
float64 (N, D) matrices the Rust extension reads without a copy."""

from __future__ import annotations

from typing import Any

import numpy as np

from . import _kinred_rs as _rs


def matrix(x: Any, name: str = "samples", *, empty: bool = False, finite: bool = True) -> np.ndarray:
    """``x`` as a C-contiguous float64 (N, D) array (a 1-D array is one column): InputError
    naming ``name`` for another shape, for no rows (unless ``empty``) and for a NaN or infinity
    (unless ``finite`` is False, when the core's own check names the sample)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2 or (a.shape[0] == 0 and not empty):
        raise _rs.InputError(f"{name} must be a non-empty (N, D) array, got shape {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise _rs.InputError(f"{name} has a non-finite value (NaN or Inf)")
    return np.ascontiguousarray(a)
