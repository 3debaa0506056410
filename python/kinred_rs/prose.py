"""Numbers in the report's sentences, each read from the run's ``results.json``.

Every number a sentence of ``report.md`` states is written by :class:`Facts`: the caller hands
it the dict, list or dataclass row of the results that holds the value (a row of a table, the
run's ``config``, the thesis's ``claims``) and the key, and gets the formatted text back. ``Facts``
knows where that container sits in the results, so it records the value's path (a JSON
pointer as a list) and its format. A number worked out from the tables (a difference, a range,
a share) is :meth:`Facts.derive`-d: stored under ``results["derived"]`` first, then formatted.
The report writes the record to ``prose.json``; ``tests/test_report_prose.py`` looks every path
up in ``results.json``, formats it independently, and checks that no other number is left in
the report's sentences (references such as eq. 2.66 and settings written ``k = 0.1`` aside).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Sequence, Union

from . import jsonio

Pointer = list[Union[str, int]]


def _db(v: Any) -> str:
    v = jsonio.number(v) if isinstance(v, str) else float(v)
    if v == float("inf"):
        return "+∞"
    if v == float("-inf"):
        return "−∞"
    return f"{v:.1f}"


#: The formats a sentence may use, by name (the test has its own copy of each).
FORMATS: dict[str, Callable[[Any], str]] = {
    "pct": lambda v: f"{100 * float(v):.1f} %",
    "pct2": lambda v: f"{100 * float(v):.2f} %",
    "db": _db,
    "f1": lambda v: f"{float(v):.1f}",
    "f2": lambda v: f"{float(v):.2f}",
    "int": lambda v: f"{int(v)}",
    "g": lambda v: f"{float(v):g}",
    "str": lambda v: str(v),
}


class Facts:
    """The numbers of one report's prose, with where in ``results`` each came from. ``results``
    is the document before it is written: dicts, lists and dataclass rows, ±∞ as floats
    (:func:`kinred_rs.jsonio.encode` makes it JSON)."""

    def __init__(self, results: dict[str, Any]):
        self.results = results
        results.setdefault("derived", {})
        self.used: list[dict[str, Any]] = []
        self._where: dict[int, Pointer] = {}
        self._index(results, [])

    def _index(self, obj: Any, at: Pointer) -> None:
        if isinstance(obj, dict):
            self._where[id(obj)] = at
            for k, v in obj.items():
                self._index(v, [*at, k])
        elif isinstance(obj, list):
            self._where[id(obj)] = at
            for i, v in enumerate(obj):
                self._index(v, [*at, i])
        elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            self._where[id(obj)] = at
            for f in dataclasses.fields(obj):
                self._index(getattr(obj, f.name), [*at, f.name])

    def __call__(self, container: Union[dict[str, Any], Sequence[Any], Any], key: Union[str, int],
                 fmt: str = "g") -> str:
        """The formatted ``container[key]`` (a dataclass row: its field ``key``); ``container``
        must be part of the results."""
        where = self._where.get(id(container))
        if where is None:
            raise KeyError(f"a number for the report's prose that is not in results.json: {key!r}")
        if dataclasses.is_dataclass(container):
            value = getattr(container, str(key))
        else:
            value = container[key]  # type: ignore[index]
        text = FORMATS[fmt](value)
        self.used.append({"path": [*where, key], "format": fmt, "text": text})
        return text

    def derive(self, name: str, value: Any, fmt: str = "g") -> str:
        """Store a number worked out from the tables under ``results["derived"][name]`` and
        format it."""
        derived = self.results["derived"]
        derived[name] = value
        return self(derived, name, fmt)

    def record(self) -> list[dict[str, Any]]:
        return self.used
