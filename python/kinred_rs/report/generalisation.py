"""The generalisation study (issue 13): the shipped models on recordings unlike their training
data, and a model fitted to one held-back recording, as :mod:`kinred_rs.generalisation`
computes them on :mod:`kinred_rs.heldout`'s recordings. Its rows are that module's: JSON-ready
dicts (its ``--json`` output)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from ..cluster import require as require_cluster
from .common import Context, Study, db, pct, require_lightgbm, require_torch


@dataclass
class GeneralisationRows:
    rows: list[dict[str, Any]]
    #: :func:`kinred_rs.generalisation.training_demo` on the circling recording
    demo: dict[str, Any]


def demo_markdown(d: dict[str, Any], ctx: Context) -> str:
    """A model fitted to one held-back recording, as a user would with ``kinred train``."""
    F = ctx.facts
    g, ls, cb, pd = d["gbdt"], d["lstm"], d["codebook"], d["pd"]
    L = [f"### Fitting the models to a user's own recording: {d['recording']}\n",
         f"The first {F(d, 'n_train', 'int')} ticks train (what `kinred train gbdt`, "
         "`kinred train lstm --mode streaming` "
         f"and `kinred train codebook` do with a user's file), the last {F(d, 'n_test', 'int')} are measured; "
         "the shipped "
         "model on the same stretch beside it, and PD at k = 0.1.\n",
         "| model | shipped: rate (GBDT: updates) | HPW-PSNR N = 500 | fitted here: rate | HPW-PSNR N = 500 | "
         "training s |",
         "|---|---|---|---|---|---|",
         f"| PD k = 0.1 (no model) | {pct(pd['rate'])} | {db(pd['hpw_psnr_median_500'])} | | | |",
         f"| GBDT, α_f = 0.1 (ZOH: {pct(g['zoh']['update_rate'])} updates) | {pct(g['shipped']['update_rate'])} | "
         f"{db(g['shipped']['hpw_psnr_median_500'])} | {pct(g['retrained']['update_rate'])} | "
         f"{db(g['retrained']['hpw_psnr_median_500'])} | {g['train_seconds']:g} |",
         f"| streaming LSTM {ls['size']}, force | {pct(ls['shipped']['rate'])} | "
         f"{db(ls['shipped']['hpw_psnr_median_500'])} | {pct(ls['retrained']['rate'])} | "
         f"{db(ls['retrained']['hpw_psnr_median_500'])} | {ls['train_seconds']:g} |",
         f"| k-means codebook K = 7, TC = 2 | {pct(cb['shipped']['rate'])} | "
         f"{db(cb['shipped']['hpw_psnr_median_500'])} | {pct(cb['retrained']['rate'])} | "
         f"{db(cb['retrained']['hpw_psnr_median_500'])} | {cb['train_seconds']:g} |", ""]
    return "\n".join(L)


class Generalisation(Study[GeneralisationRows]):
    """The shipped models outside their training data (docs/generalisation.md)."""

    name = "generalisation"
    title = "The shipped models outside their training data"

    requires = (require_cluster, require_lightgbm, require_torch)

    def run(self, ctx: Context) -> GeneralisationRows:
        from ..generalisation import generalisation_rows, training_demo
        from ..heldout import heldout_sets

        sets = heldout_sets(ctx.seconds, ctx.seed)
        rows = generalisation_rows(sets, quiet=ctx.quiet, seconds=ctx.seconds, seed=ctx.seed)
        demo_set = next((h for h in sets if "circl" in h.name), sets[-1])
        return GeneralisationRows(rows, training_demo(demo_set.recording, demo_set.name, quiet=ctx.quiet))

    def markdown(self, rows: GeneralisationRows, ctx: Context) -> str:
        from ..generalisation import markdown

        L = [f"## {self.title}\n",
             "Each shipped learned model on recordings unlike its training set (other seeds and materials of our "
             "simulator, and an independent contact model with other operator motions; docs/generalisation.md), "
             "beside PD at k = 0.1 on the same signal.\n", markdown(rows.rows), "", demo_markdown(rows.demo, ctx)]
        return "\n".join(L)

    def results(self, rows: Optional[GeneralisationRows]) -> dict[str, Any]:
        return {"generalisation": rows.rows if rows else [], "generalisation_demo": rows.demo if rows else None}
