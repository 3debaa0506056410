"""The report's table of our numbers beside the thesis's claims (:data:`kinred_rs.claims.CLAIMS`,
k = 0.1), why our rates differ from the thesis's (its Fig. 3.3 rows), and the thesis's numbers
that ``results.json`` carries for the sentences of the later sections."""

from __future__ import annotations

from typing import Any

from ..claims import CLAIMS
from .cluster import CLUSTER_CLAIMS
from .common import HPW_WINDOW, Context, db, first, pct, pick, wdb
from .lstm import of_run
from .pd import PdRows


def thesis_numbers() -> dict[str, Any]:
    """``results["claims"]``: the thesis's clustering (§5.4) and reconstruction (§4.5) claims."""
    return {"cluster": {"kmeans_velocity_rate": CLUSTER_CLAIMS[("kmeans", "velocity")],
                        "kmeans_force_rate": CLUSTER_CLAIMS[("kmeans", "force")], "kmeans_force_hpw_psnr": 30.0},
            "drt": {"test_samples": 1000, "force_umap": 28.58, "force_pca": 28.28, "velocity_pca": -5.58,
                    "velocity_umap": -5.53}}


def markdown(pd: PdRows, ctx: Context) -> str:
    """The claims table; then, from PD's rates and the force jitter, why ours differ."""
    F = ctx.facts
    rows, jitter = pd.rows, pd.jitter
    lrows, _ = of_run(ctx)
    L = ["## Our numbers beside the thesis's claims (k = 0.1)\n",
         f"HPW-PSNR over windows of N = {HPW_WINDOW} (median window; *whole*: the recording as one window). "
         "*Ours, same codec* is the codec the claim is about: PD + ZOH for `pd` claims, the LSTM in window mode "
         "(the thesis's) for `lstm` claims.\n",
         "| claim | thesis: codec | thesis rate | thesis HPW-PSNR | ours, same codec: rate | HPW-PSNR N = 500 | "
         "whole | PD+ZOH rate | PD+ZOH N = 500 | PD+FOLP rate | PD+FOLP N = 500 | LSTM streaming rate | "
         "N = 500 | source |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for c in CLAIMS:
        z = first(rows, dataset=c.dataset, signal=c.signal, codec="pd", k=c.k)
        f = first(rows, dataset=c.dataset, signal=c.signal, codec="pd-folp", k=c.k)
        lw = first(lrows, dataset=c.dataset, signal=c.signal, mode="window")
        ls = first(lrows, dataset=c.dataset, signal=c.signal, mode="streaming")
        same: Any = z if c.codec == "pd" else lw
        L.append(f"| {c.what} | {c.codec} | {pct(c.rate)} | {db(c.hpw_psnr_db)} | "
                 f"{pct(same.rate) if same else '—'} | {wdb(same)} | "
                 f"{db(same.hpw_psnr_mean) if same else '—'} | "
                 f"{pct(z.rate) if z else '—'} | {wdb(z)} | {pct(f.rate) if f else '—'} | {wdb(f)} | "
                 f"{pct(ls.rate) if ls else '—'} | {wdb(ls)} | "
                 f"{c.source}{'; ' + c.note if c.note else ''} |")
    L.append("")
    L.append("How to read it: the thesis's datasets are its own CHAI3D recordings, which are not public; ours "
             "are simulated (docs/simulator.md), so only the shape of the results can agree, not the digits. "
             "The LSTM columns are the shipped models at α = 0.1 (see the LSTM section for what they were "
             "trained on).\n")

    ft = first(rows, dataset="foam_tap", signal="force", codec="pd", k=0.1)
    vt = first(rows, dataset="foam_tap", signal="velocity", codec="pd", k=0.1)
    lever = [r.rate for r in pick(rows, kind="real", signal="force", codec="pd", k=0.1)]
    th, ours = jitter.get("thesis_fig_3_3"), jitter.get("foam_tap")
    if ft and vt and lever and th and ours:
        drag = jitter.get("foam_drag") or ours
        L.append(f"**Why our rates differ from the thesis's.** PD at k = 0.1 sends {F(ft, 'rate', 'pct')} of our "
                 f"simulated foam-tapping force and {F(vt, 'rate', 'pct')} of its velocity. The thesis's own sample "
                 f"rows (its Fig. 3.3: {F(th, 'ticks', 'int')} ticks of tapping on foam, shipped as "
                 "`data/thesis_fig_3_3.txt`) show why its force rates are far higher: in contact the force moves "
                 f"by a median {F(th, 'rel_change_median', 'pct')} of its size from one millisecond to the next "
                 f"(quartiles {F(th, 'rel_change_q1', 'pct')}–{F(th, 'rel_change_q3', 'pct')}, at a median "
                 f"{F(th, 'median_contact_force', 'f2')} N), so a deadband of k = 0.1 fires on "
                 f"{F(th, 'over_k', 'pct')} of those ticks and PD at k = 0.1 sends {F(th, 'pd_rate', 'pct')} of the "
                 "rows. Our simulated force is rendered CHAI3D-style from an Omni-like encoder (docs/simulator.md); "
                 f"in contact (‖F‖ above {F(F.results['config'], 'contact_n', 'g')} N) it moves by a median "
                 f"{F(ours, 'rel_change_median', 'pct2')} (quartiles {F(ours, 'rel_change_q1', 'pct2')}–"
                 f"{F(ours, 'rel_change_q3', 'pct2')}) in foam tapping and {F(drag, 'rel_change_median', 'pct2')} "
                 f"in foam dragging, and its change alone exceeds k = 0.1 of it on {F(ours, 'over_k', 'pct')} of "
                 "contact ticks, so PD sends when the operator's force changes, not on noise. We did not add noise "
                 "to reach the thesis's figure. The real lever logs fall between the two "
                 f"({F.derive('lever_pd_rate_min', min(lever), 'pct')} to "
                 f"{F.derive('lever_pd_rate_max', max(lever), 'pct')}). Velocity is the backward difference of an "
                 "encoder-quantised position (eq. 3.1): at rest it reads exactly zero and any single encoder count "
                 "is a change of its whole size, so velocity rates are high.\n")
    return "\n".join(L)
