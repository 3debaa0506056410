"""Training of the GBDT force predictor (thesis §2.6, §5.5) with LightGBM: one regressor per
force axis from the 6 features (position, velocity), exported as LightGBM's own JSON model dump,
which the Rust core loads directly (``kinred_rs.TreeEnsemble.load_lightgbm``).

A force model is a small manifest (``kind = "kinred.gbdt.force"``) naming three dump files
beside it (``<stem>.x.json``, ``.y.json``, ``.z.json``) and a golden file (``<stem>.golden.json``:
raw feature rows and LightGBM's own predictions per axis). The dumps are LightGBM's
``dump_model()`` with the statistics prediction does not read removed (``split_gain``,
``internal_*``, ``leaf_weight``, ``leaf_count``), which keeps the shipped files small; every
field the core reads is LightGBM's, unchanged.

Data: by default the thesis's set-up, simulated — marble tapping, 60 s at 1 kHz, seed 0; the
first ``train_ticks`` (20 000, "about 20,000 samples") train, the rest (ticks 30 000 on) is the
later, unseen stretch; foam tapping (seed 5) is the other material. Library: :func:`train`,
:func:`export`; command line: ``kinred train gbdt --help``.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import lightgbm as lgb
import numpy as np

import kinred_rs as kr
from kinred_rs import weights

from ..predictive import features

KIND = "kinred.gbdt.force"
FORMAT_VERSION = 1
AXES = ("x", "y", "z")
FEATURE_NAMES = ["position_x", "position_y", "position_z", "velocity_x", "velocity_y", "velocity_z"]
#: Dump fields prediction does not read (removed from the shipped files).
STATS = {"split_gain", "internal_value", "internal_weight", "internal_count", "leaf_weight", "leaf_count"}

DEFAULTS: dict[str, Any] = {"rounds": 100, "num_leaves": 31, "learning_rate": 0.1, "train_ticks": 20_000,
                            "min_data_in_leaf": 20, "seed": 0}

PathLike = Union[str, Path]


def lgb_params(num_leaves: int, learning_rate: float, min_data_in_leaf: int, seed: int) -> dict[str, Any]:
    return {"objective": "regression", "num_leaves": num_leaves, "learning_rate": learning_rate,
            "min_data_in_leaf": min_data_in_leaf, "seed": seed, "deterministic": True, "num_threads": 1,
            "force_row_wise": True, "verbose": -1}


def train(x: np.ndarray, force: np.ndarray, *, rounds: int = DEFAULTS["rounds"],
          num_leaves: int = DEFAULTS["num_leaves"], learning_rate: float = DEFAULTS["learning_rate"],
          min_data_in_leaf: int = DEFAULTS["min_data_in_leaf"], seed: int = DEFAULTS["seed"]) -> list[lgb.Booster]:
    """One LightGBM regressor per force axis on the (N, 6) features."""
    x = np.asarray(x, dtype=np.float64)
    force = np.asarray(force, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 6 or force.shape != (len(x), 3):
        raise ValueError(f"features must be (N, 6) and force (N, 3), got {x.shape} and {force.shape}")
    if rounds < 1 or num_leaves < 2:
        raise ValueError("rounds must be >= 1 and num_leaves >= 2")
    params = lgb_params(num_leaves, learning_rate, min_data_in_leaf, seed)
    return [lgb.train(params, lgb.Dataset(x, force[:, a], feature_name=FEATURE_NAMES), num_boost_round=rounds)
            for a in range(3)]


def _strip(node: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in node.items() if k not in STATS}
    for child in ("left_child", "right_child"):
        if child in out:
            out[child] = _strip(out[child])
    return out


def stripped_dump(booster: lgb.Booster, start_iteration: int = 0) -> dict[str, Any]:
    """``dump_model()`` without the statistics prediction does not read; ``start_iteration``
    leaves out the trees of the earlier boosting rounds (one tree per round here)."""
    d = booster.dump_model(start_iteration=start_iteration)
    d.pop("feature_importances", None)
    d["tree_info"] = [{**t, "tree_structure": _strip(t["tree_structure"])} for t in d["tree_info"]]
    return d


def paths(out: PathLike) -> dict[str, Path]:
    out = Path(out)
    stem = out.name[:-5] if out.name.endswith(".json") else out.name
    base = out.parent
    return {"manifest": base / f"{stem}.json", "golden": base / f"{stem}.golden.json",
            **{a: base / f"{stem}.{a}.json" for a in AXES}}


def export(boosters: Sequence[lgb.Booster], out: PathLike, *, golden_rows: np.ndarray,
           trainer: dict[str, Any]) -> Path:
    """Write the manifest, the three dumps and the golden file; returns the manifest's path."""
    if len(boosters) != 3:
        raise ValueError("a force model has one booster per axis (3)")
    p = paths(out)
    p["manifest"].parent.mkdir(parents=True, exist_ok=True)
    files = {}
    for a, b in zip(AXES, boosters, strict=True):
        weights.write_dump(p[a], stripped_dump(b))
        files[a] = p[a].name
    rows = np.ascontiguousarray(golden_rows, dtype=np.float64)
    golden = {"kind": KIND + ".golden", "format_version": FORMAT_VERSION, "model": p["manifest"].name,
              # a missing feature (LightGBM's NaN) is JSON's null: kinred writes no NaN
              "inputs": [[None if np.isnan(v) else v for v in r] for r in rows.tolist()],
              "outputs": {a: b.predict(rows, num_threads=1).tolist() for a, b in zip(AXES, boosters, strict=True)},
              "tolerance_rel": 1e-9}
    weights.write(p["golden"], golden)
    manifest = {"kind": KIND, "format_version": FORMAT_VERSION, "features": FEATURE_NAMES, "axes": files,
                "golden": p["golden"].name, "trainer": trainer}
    weights.write(p["manifest"], manifest)
    return p["manifest"]


def fingerprint(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a, dtype="<f8")
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def default_data(seconds: float = 60.0) -> tuple[kr.Recording, str]:
    return kr.simulate("marble", "tap", seconds, seed=0), "marble-tap-seed0"


def train_and_export(rec: kr.Recording, name: str, out: PathLike, *, quiet: bool = False,
                     **options: Any) -> Path:
    cfg = {**DEFAULTS, **{k: v for k, v in options.items() if v is not None}}
    if rec.position is None or rec.velocity is None or rec.force is None:
        raise ValueError("training needs position, velocity and force")
    n = min(int(cfg["train_ticks"]), len(rec))
    x = features(rec.position, rec.velocity)[:n]
    f = np.ascontiguousarray(rec.force)[:n]
    t0 = time.monotonic()
    boosters = train(x, f, rounds=int(cfg["rounds"]), num_leaves=int(cfg["num_leaves"]),
                     learning_rate=float(cfg["learning_rate"]), min_data_in_leaf=int(cfg["min_data_in_leaf"]),
                     seed=int(cfg["seed"]))
    seconds = time.monotonic() - t0
    # golden rows: 200 training rows spread over the stretch plus rows with missing values
    idx = np.linspace(0, n - 1, 200).astype(int)
    rows = x[idx].copy()
    rows[::17, 2] = np.nan
    trainer = {"lightgbm": lgb.__version__, "data": name, "train_ticks": n, "data_sha256": fingerprint(x, f),
               "train_seconds": round(seconds, 2),
               **{k: cfg[k] for k in ("rounds", "num_leaves", "learning_rate", "min_data_in_leaf", "seed")}}
    path = export(boosters, out, golden_rows=rows, trainer=trainer)
    if not quiet:
        print(f"trained 3 × {cfg['rounds']} trees in {seconds:.1f} s on {n} ticks of {name}; wrote {path}")
    return path


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="kinred train gbdt", description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", metavar="FILE",
                    help="a recording with position, velocity and force (default: simulated marble tapping)")
    ap.add_argument("-o", "--out", required=True, help="manifest path (the dumps and the golden file go beside it)")
    ap.add_argument("--rounds", type=int)
    ap.add_argument("--num-leaves", type=int)
    ap.add_argument("--learning-rate", type=float)
    ap.add_argument("--min-data-in-leaf", type=int)
    ap.add_argument("--train-ticks", type=int, help="the first this many ticks train (default 20000)")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        if len(a.files) > 1:
            raise ValueError("one recording (its first --train-ticks ticks train)")
        if a.files:
            rec, name = kr.read_recording(a.files[0]), Path(a.files[0]).name
        else:
            rec, name = default_data()
        train_and_export(rec, name, a.out, quiet=a.quiet, rounds=a.rounds, num_leaves=a.num_leaves,
                         learning_rate=a.learning_rate, min_data_in_leaf=a.min_data_in_leaf,
                         train_ticks=a.train_ticks, seed=a.seed)
    except (ValueError, OSError, kr.KinredError) as e:
        print(f"kinred train gbdt: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
