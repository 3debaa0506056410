"""The GBDT benchmark fixture: the issue's size, 3 force regressors × 1000 trees × 31 leaves
(lr 0.05), trained with the shipped model's recipe on the first 20 000 ticks of simulated marble
tapping (seed 0). Deterministic; written to DIR (default target/gbdt_fixture) as a force-model
manifest with its LightGBM dumps (kinred's format) and LightGBM's own model text files
(`force.{x,y,z}.txt`, for lleaves), plus `rows.npy`: the 10 000 feature rows the benches use
(ticks 30 000–40 000, unseen). Too large to commit (about 20 MB), so `make bench` makes it.

    python benches/make_gbdt_fixture.py [DIR]
"""

import sys
from pathlib import Path

import numpy as np

import kinred_rs as kr
from kinred_rs.predictive import features
from kinred_rs.training import train_gbdt


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv else "target/gbdt_fixture")
    out.mkdir(parents=True, exist_ok=True)
    rec = kr.simulate("marble", "tap", 60.0, seed=0)
    x = features(rec.position, rec.velocity)
    f = np.ascontiguousarray(rec.force)
    boosters = train_gbdt.train(x[:20_000], f[:20_000], rounds=1000, num_leaves=31, learning_rate=0.05)
    rows = np.ascontiguousarray(x[30_000:40_000])
    train_gbdt.export(boosters, out / "force.json", golden_rows=rows[:200],
                      trainer={"bench_fixture": True, "rounds": 1000, "num_leaves": 31, "learning_rate": 0.05})
    for a, b in zip("xyz", boosters, strict=True):
        b.save_model(str(out / f"force.{a}.txt"))
    np.save(out / "rows.npy", rows)
    print(f"wrote {out}: 3 × {boosters[0].num_trees()} trees")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
