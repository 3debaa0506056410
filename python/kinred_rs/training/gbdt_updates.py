"""Real model updates for the GBDT predictive scheme (thesis §2.6.2, issue 4 item 3b).

The scheme runs as in :func:`kinred_rs.predictive.run`. An update happens when
‖F − F″‖ > α_f ‖F‖; at an update the true sample is felt and is kept by the TOP. Every
``refresh_every`` updates, the TOP continues training its LightGBM boosters on the samples it
kept since the last refresh (LightGBM's continued training, ``init_model``: ``rounds`` new
trees per axis, fitted to what the current model gets wrong on them). It ships **only the new
trees** (their LightGBM JSON dump) over the backward channel. The OP appends them to its
ensembles (:meth:`kinred_rs.TreeEnsemble.extended`). From then on both sides predict with the
refreshed model.

The thesis retrains at each update on all data ("Λ_1: {X_train, (X_r[k], Ẋ_r[k], F_k)}"). Here
a refresh happens every ``refresh_every`` updates, with new trees on the new samples only, so
that a refresh costs one short LightGBM call and a few kB on the wire. With ``refresh_every = 1``
it is a refresh per update.

Needs lightgbm (the ``train`` extra). The loop between refreshes runs in the Rust core.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Sequence

import lightgbm as lgb
import numpy as np

import kinred_rs as kr

from ..predictive import command_features, features
from .train_gbdt import FEATURE_NAMES, lgb_params, stripped_dump


@dataclass
class UpdateRun:
    updates: np.ndarray
    felt: np.ndarray
    #: ticks at which the OP received new trees (after the update that completed the batch)
    refresh_ticks: list[int] = field(default_factory=list)
    #: bytes of each refresh's delta (the JSON of the new trees, all three axes)
    refresh_bytes: list[int] = field(default_factory=list)
    #: the same deltas in a plain binary form: 15 bytes a split (threshold f64, feature u16,
    #: flags u8, two u16 child indices), 8 bytes a leaf (f64)
    refresh_binary_bytes: list[int] = field(default_factory=list)
    #: the OP's ensembles at the end (per axis)
    op_models: list[kr.TreeEnsemble] = field(default_factory=list)
    #: the TOP's boosters at the end (per axis)
    top_boosters: list[lgb.Booster] = field(default_factory=list)
    predictive_rate: float = 0.0
    prediction_rate: float = 0.0
    hpw_psnr_mean: float = 0.0

    @property
    def num_updates(self) -> int:
        return int(np.count_nonzero(self.updates))

    def to_dict(self) -> dict[str, Any]:
        return {"updates": self.num_updates, "refreshes": len(self.refresh_ticks),
                "update_bytes": int(sum(self.refresh_bytes)),
                "update_binary_bytes": int(sum(self.refresh_binary_bytes)), "predictive_rate": self.predictive_rate,
                "prediction_rate": self.prediction_rate, "hpw_psnr_mean": self.hpw_psnr_mean}


def delta_dump(booster: lgb.Booster, first_tree: int) -> dict[str, Any]:
    """The JSON dump of ``booster`` with only its trees from ``first_tree`` on: what crosses the
    network at a refresh."""
    d = stripped_dump(booster)
    d["tree_info"] = d["tree_info"][first_tree:]
    return d


def run_with_updates(rec: kr.Recording, boosters: Sequence[lgb.Booster], alpha_f: float = 0.1,
                     k_command: float = 0.1, *, refresh_every: int = 100, rounds: int = 10,
                     num_leaves: int = 15, learning_rate: float = 0.1, floor: float = 0.0,
                     seed: int = 0) -> UpdateRun:
    """The scheme over ``rec`` with real model refreshes (see the module). ``boosters``: the
    TOP's starting models, one per force axis; they are copied, not changed."""
    if len(boosters) != 3 or refresh_every < 1 or rounds < 1:
        raise ValueError("three boosters, refresh_every >= 1 and rounds >= 1 are needed")
    force = np.ascontiguousarray(rec.force, dtype=np.float64)
    top_x, _ = command_features(rec, k_command)
    op_x = features(rec.position, rec.velocity)
    top = [lgb.Booster(model_str=b.model_to_string()) for b in boosters]
    op = [kr.TreeEnsemble.from_lightgbm_json(json.dumps(stripped_dump(b))) for b in top]
    params = lgb_params(num_leaves, learning_rate, 1, seed)
    n = len(force)
    updates = np.zeros(n, dtype=bool)
    felt = np.zeros((n, 3))
    predicted = np.zeros((n, 3))
    out = UpdateRun(updates, felt)
    t = 0
    while t < n:
        u, f, _, p = kr.predictive_scheme(force[t:], op_x[t:], top_x[t:], "gbdt", alpha_f, op, floor)
        hits = np.flatnonzero(u)
        end = n - t if len(hits) < refresh_every else int(hits[refresh_every - 1]) + 1
        updates[t:t + end], felt[t:t + end], predicted[t:t + end] = u[:end], f[:end], p[:end]
        if end == n - t and len(hits) < refresh_every:
            break
        # the TOP learns from the samples of this batch's updates, then ships the new trees
        rows = t + hits[:refresh_every]
        x_new, f_new = top_x[rows], force[rows]
        size = binary = 0
        for a in range(3):
            before = top[a].num_trees()
            data = lgb.Dataset(x_new, f_new[:, a], feature_name=FEATURE_NAMES)
            top[a] = lgb.train(params, data, num_boost_round=rounds, init_model=top[a], keep_training_booster=True)
            text = json.dumps(delta_dump(top[a], before), separators=(",", ":"))
            size += len(text.encode())
            delta = kr.TreeEnsemble.from_lightgbm_json(text, f"delta.{a}")
            binary += 15 * delta.num_nodes + 8 * delta.num_leaves
            op[a] = op[a].extended(delta)
        t += end
        out.refresh_ticks.append(t)
        out.refresh_bytes.append(size)
        out.refresh_binary_bytes.append(binary)
    out.op_models, out.top_boosters = op, top
    out.predictive_rate = kr.predictive_rate(felt, force, alpha_f, floor)
    out.prediction_rate = kr.predictive_rate(predicted, force, alpha_f, floor)
    out.hpw_psnr_mean = kr.hpw_psnr_mean(kr.hpw_psnr(force, felt))
    return out
