"""JSON as kinred writes it: strict JSON that any parser reads.

JSON has no infinities. HPW-PSNR is +∞ for a perfect reconstruction and −∞ for a constant
reference with an error (eq. 3.4), so every JSON document kinred writes (``kinred evaluate
--json``, ``results.json`` of ``kinred reproduce``, the loop's ``--json`` reports, weights
files) encodes them the same way: **the strings ``"inf"`` and ``"-inf"``**. NaN is never
written (kinred never produces it; a NaN reaching the writer is an error). Python's
``json.dumps`` would write the bare tokens ``Infinity`` / ``NaN``, which strict parsers reject;
:func:`dumps` refuses to.

Read a value back with :func:`number` (``"inf"`` → ``math.inf``), or a whole document with
:func:`decode`.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any, Union

import numpy as np

INF, NEG_INF = "inf", "-inf"


def encode(obj: Any) -> Any:
    """``obj`` with every float ±∞ replaced by ``"inf"`` / ``"-inf"`` (recursively through dicts,
    lists and tuples; a dataclass instance becomes the dict of its fields, in their order; numpy
    scalars and arrays become Python numbers and lists). A NaN raises ValueError naming where it
    was."""
    return _encode(obj, "")


def _encode(obj: Any, where: str) -> Any:
    if isinstance(obj, dict):
        return {k: _encode(v, f"{where}.{k}") for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _encode(getattr(obj, f.name), f"{where}.{f.name}") for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [_encode(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, np.ndarray):
        return _encode(obj.tolist(), where)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isnan(v):
            raise ValueError(f"NaN in a JSON document at {where or '(top)'}")
        if math.isinf(v):
            return INF if v > 0 else NEG_INF
        return v
    return obj


def dumps(obj: Any, **kwargs: Any) -> str:
    """``json.dumps`` of :func:`encode` (``obj``), refusing any non-finite number."""
    return json.dumps(encode(obj), allow_nan=False, **kwargs)


def decode(obj: Any) -> Any:
    """The inverse of :func:`encode` on a JSON-ready document: every ``"inf"`` / ``"-inf"``
    back to a float, recursively through dicts and lists."""
    if isinstance(obj, dict):
        return {k: decode(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [decode(v) for v in obj]
    if isinstance(obj, str) and obj in (INF, NEG_INF):
        return number(obj)
    return obj


def number(v: Union[str, float, int, None]) -> float:
    """A number as kinred writes it, back to a float: ``"inf"`` → +∞, ``"-inf"`` → −∞."""
    if isinstance(v, str):
        if v == INF:
            return math.inf
        if v == NEG_INF:
            return -math.inf
        raise ValueError(f"not a kinred number: {v!r}")
    if v is None:
        raise ValueError("not a kinred number: None")
    return float(v)
