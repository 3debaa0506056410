#!/usr/bin/env python3
"""Compare two ``results.json`` files of ``kinred reproduce`` number by number.

    python scripts/compare_results.py BEFORE/results.json AFTER/results.json [--rel 1e-12] [--ignore PATH ...]

Walks both documents together and reports every path whose value differs: a number beyond the
relative tolerance ``--rel`` (default 0: bit for bit), a string, a boolean, a key or a list
length. The parts of a run that measure wall-clock time or real sockets (the UDP ends, the
sessions' throughput, the training demo's seconds, Python's version) differ from run to run by
nature and are ignored by default; ``--ignore`` adds path prefixes (``loop.3.hpw_psnr``), ``--no-default-ignores`` drops
the defaults. Exit status 0 when nothing differs, 1 otherwise (the differences are listed,
the first ``--show`` of them in full).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import math
import sys
from typing import Any, Iterator

#: Paths that measure the machine, not the codecs: real UDP over loopback, wall-clock seconds,
#: the interpreter's version. A ``*`` stands for one part of a path.
DEFAULT_IGNORES = ("udp", "python", "elapsed_s", "generalisation_demo.*.train_seconds")


def _number(v: Any) -> Any:
    """JSON numbers as floats; the strict-JSON spellings of ±∞ back to floats."""
    if isinstance(v, bool):
        return v
    if isinstance(v, (int, float)):
        return float(v)
    if v in ("inf", "-inf"):
        return float(v)
    return v


def _ignored(path: str, ignores: tuple[str, ...]) -> bool:
    parts = path.split(".")
    for pattern in ignores:
        want = pattern.split(".")
        head = parts[: len(want)]
        if len(head) == len(want) and all(fnmatch.fnmatchcase(a, b) for a, b in zip(head, want, strict=True)):
            return True
    return False


def diff(a: Any, b: Any, rel: float, ignores: tuple[str, ...], path: str = "") -> Iterator[str]:
    """Every difference between ``a`` and ``b`` below ``path``, one line each."""
    if path and _ignored(path, ignores):
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            p = f"{path}.{key}" if path else str(key)
            if _ignored(p, ignores):
                continue
            if key not in a:
                yield f"{p}: only in the second"
            elif key not in b:
                yield f"{p}: only in the first"
            else:
                yield from diff(a[key], b[key], rel, ignores, p)
        return
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            yield f"{path}: {len(a)} items against {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=False)):  # a length difference is reported above
            yield from diff(x, y, rel, ignores, f"{path}.{i}")
        return
    x, y = _number(a), _number(b)
    if isinstance(x, float) and isinstance(y, float) and not isinstance(a, bool) and not isinstance(b, bool):
        if x == y or (math.isnan(x) and math.isnan(y)):
            return
        if math.isfinite(x) and math.isfinite(y) and abs(x - y) <= rel * max(abs(x), abs(y)):
            return
        yield f"{path}: {a!r} against {b!r}"
        return
    if a != b:
        yield f"{path}: {a!r} against {b!r}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Compare two results.json files of kinred reproduce.")
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--rel", type=float, default=0.0, help="relative tolerance on numbers (default 0: exact)")
    p.add_argument("--ignore", action="append", default=[], metavar="PATH", help="a path prefix to leave out")
    p.add_argument("--no-default-ignores", action="store_true", help=f"compare {', '.join(DEFAULT_IGNORES)} too")
    p.add_argument("--show", type=int, default=40, help="differences listed in full (default 40)")
    args = p.parse_args(argv)
    with open(args.before, encoding="utf-8") as f:
        a = json.load(f)
    with open(args.after, encoding="utf-8") as f:
        b = json.load(f)
    ignores = tuple(args.ignore) + (() if args.no_default_ignores else DEFAULT_IGNORES)
    found = list(diff(a, b, args.rel, ignores))
    for line in found[: args.show]:
        print(line)
    if len(found) > args.show:
        print(f"... and {len(found) - args.show} more")
    print(f"{len(found)} difference(s) between {args.before} and {args.after}"
          f" (relative tolerance {args.rel:g}; ignored: {', '.join(ignores) or 'nothing'})")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
