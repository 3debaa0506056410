"""A minimal progress bar on stderr (no dependency), silent when not a terminal or quiet."""

from __future__ import annotations

import sys
import time
from typing import Iterable, Iterator, Optional, TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], total: int, label: str, quiet: bool = False) -> Iterator[T]:
    """Yield ``items`` while drawing ``label [#####.....] i/total  elapsed``."""
    show = not quiet
    tty = sys.stderr.isatty()
    start = time.monotonic()
    last: Optional[float] = None
    for i, item in enumerate(items):
        yield item
        if not show:
            continue
        now = time.monotonic()
        done = i + 1
        if tty and (last is None or now - last > 0.1 or done == total):
            width = 30
            fill = int(width * done / max(total, 1))
            bar = "#" * fill + "." * (width - fill)
            sys.stderr.write(f"\r{label} [{bar}] {done}/{total}  {now - start:5.1f}s")
            if done == total:
                sys.stderr.write("\n")
            sys.stderr.flush()
            last = now
    if show and not tty:
        sys.stderr.write(f"{label}: {total} done in {time.monotonic() - start:.1f}s\n")
