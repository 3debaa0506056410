"""Shared by the GBDT pytest benches (the main environment's and lleaves's): the fixture's
location, its rows, the timing helpers. See benches/make_gbdt_fixture.py and benches/README.md."""

import itertools
import os
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = Path(os.environ.get("KINRED_GBDT_FIXTURE", ROOT / "target" / "gbdt_fixture"))
SHIPPED = ROOT / "python" / "kinred_rs" / "models"
#: (directory, stem of the LightGBM text / dump files) of each model
MODELS = {"fixture": (FIXTURE, "force"), "shipped": (SHIPPED, "gbdt_force")}
SINGLE_ITERATIONS, SINGLE_ROUNDS = 100, 200
BATCH_ROUNDS = 15


def rows() -> np.ndarray:
    path = FIXTURE / "rows.npy"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: run python benches/make_gbdt_fixture.py first (make bench does)")
    return np.load(path)


def shuffled(xs: np.ndarray) -> np.ndarray:
    """The rows in a fixed random order (consecutive samples no longer close)."""
    return np.ascontiguousarray(xs[np.random.default_rng(1).permutation(len(xs))])


def info(benchmark, impl: str, short: str, elements: int, reference: bool = False) -> None:
    benchmark.extra_info.update(impl=impl, short=short, elements=elements, reference=reference)


def time_single(benchmark, call, xs) -> None:
    """One sample per call, walking through the rows."""
    nxt = itertools.cycle(list(xs)).__next__
    benchmark.pedantic(lambda: call(nxt()), iterations=SINGLE_ITERATIONS, rounds=SINGLE_ROUNDS, warmup_rounds=2)


def time_batch(benchmark, call, xs) -> None:
    benchmark.pedantic(lambda: call(xs), iterations=1, rounds=BATCH_ROUNDS, warmup_rounds=1)
