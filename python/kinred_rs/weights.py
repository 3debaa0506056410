"""The one writer of kinred's weights files (docs/weights.md): LSTM models and their golden
files (``kinred.lstm``, ``kinred.lstm.golden``), dense networks and autoencoders
(``kinred.mlp``, ``kinred.autoencoder``), codebooks (``kinred.codebook``), force-model
manifests and their golden files (``kinred.gbdt.force``, ``kinred.gbdt.force.golden``), and the
LightGBM dumps a manifest names. The Rust core reads them all (``crates/kinred-core/src/weights.rs``).

Every document is strict JSON with no NaN or infinity (a value that is not finite is refused,
naming its place; a LightGBM golden row's missing feature is ``null``), one top-level key per
line with compact values, and written atomically (a temporary file, then a rename).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping, Union

from . import _kinred_rs as _rs

#: Each kind kinred writes, with its format version.
KINDS: dict[str, int] = {"kinred.lstm": 1, "kinred.lstm.golden": 1, "kinred.mlp": 1, "kinred.autoencoder": 1,
                         "kinred.codebook": 1, "kinred.gbdt.force": 1, "kinred.gbdt.force.golden": 1}

PathLike = Union[str, "os.PathLike[str]"]


def _finite(v: Any, where: str) -> None:
    if isinstance(v, float) and not math.isfinite(v):
        raise _rs.WeightsError(f"non-finite value at {where or '(document)'}: a weights file holds finite numbers "
                               f"only, got {v}")
    if isinstance(v, (list, tuple)):
        for i, e in enumerate(v):
            _finite(e, f"{where}[{i}]")
    elif isinstance(v, Mapping):
        for k, e in v.items():
            _finite(e, f"{where}.{k}" if where else str(k))


def _compact(v: Any) -> str:
    return json.dumps(v, separators=(",", ":"), allow_nan=False)


def check(doc: Mapping[str, Any]) -> None:
    """WeightsError unless ``doc`` is a kind kinred writes, at its ``format_version``, with
    finite numbers only (the message names the first place that is not)."""
    kind = doc.get("kind")
    if kind not in KINDS or doc.get("format_version") != KINDS[str(kind)]:
        raise _rs.WeightsError(f"kind: kinred writes {', '.join(KINDS)} at format_version 1, got {kind!r} "
                               f"version {doc.get('format_version')!r}")
    _finite(doc, "")


def text(doc: Mapping[str, Any]) -> str:
    """The file's text: ``doc`` checked (:func:`check`), one top-level key per line."""
    check(doc)
    return "{\n" + ",\n".join(f" {json.dumps(k)}: {_compact(v)}" for k, v in doc.items()) + "\n}\n"


def _replace(path: PathLike, body: str) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(body, encoding="utf-8")
    os.replace(tmp, p)
    return p


def write(path: PathLike, doc: Mapping[str, Any]) -> Path:
    """Writes ``doc`` (see :func:`text`) to ``path``; returns the path."""
    return _replace(path, text(doc))


def write_dump(path: PathLike, dump: Mapping[str, Any]) -> Path:
    """Writes a LightGBM model dump (``Booster.dump_model``, stripped to what the core reads)
    compactly, as a force-model manifest names it."""
    _finite(dump, "")
    return _replace(path, _compact(dump))
