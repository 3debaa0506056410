"""The GBDT force predictor's predictive scheme (thesis §2.6.2, eq. 2.64–2.66) on a recording.

The operator (OP) side predicts the force from its own position and velocity and feels the
prediction; the teleoperator (TOP) side predicts it from the command it reconstructed (PD on
velocity with eq. 2.7 position recovery, deadband ``k_command``) and triggers an update when
its prediction is noticeably off the measured force (‖F − F″‖ > α_f ‖F‖). At an update the true
sample is sent back and felt (the thesis's accounting). ZOH and FOLP run under the same rule.
The loop itself runs in the Rust core (``crates/kinred-core/src/predictive_scheme.rs``).

The recording's force stands for the force the TOP measures: a recording is open loop, so it is
the force of the true motion, not of the reconstructed command (the closed loop is issue 7).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Optional, Sequence

import numpy as np

from . import _kinred_rs as _rs
from . import jsonio
from ._kinred_rs import CodecSpec, TreeEnsemble
from .recording import Recording

if TYPE_CHECKING:
    from .gbdt import ForceModel

PREDICTORS = ("gbdt", "zoh", "folp")


def features(position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """The force model's 6 features per tick: position (3) then velocity (3), float64 (N, 6)."""
    return np.ascontiguousarray(np.hstack([np.asarray(position, float), np.asarray(velocity, float)]))


def command_features(rec: Recording, k_command: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """What the TOP reconstructs of the OP's command, as features (N, 6), and the command's
    transmit flags: the velocity deadband decides (k_command), position and velocity travel
    together, position is recovered between packets by eq. 2.7 and velocity held (ZOH)."""
    if rec.position is None or rec.velocity is None:
        raise _rs.ConfigError("the predictive scheme needs a recording with position and velocity")
    p = np.ascontiguousarray(rec.position, dtype=np.float64)
    v = np.ascontiguousarray(rec.velocity, dtype=np.float64)
    flags, p_rec = _rs.position_velocity_codec(p, v, k_command, rec.sample_interval)
    v_rec = _rs.reconstruct(v, flags, "zoh")
    return features(p_rec, v_rec), flags


@dataclass
class PredictiveResult:
    predictor: str
    alpha_f: float
    k_command: float
    #: eq. 2.66 per tick: an update (the true force sent back)
    updates: np.ndarray
    #: what the OP feels (N, 3)
    felt: np.ndarray
    #: the TOP's prediction F″ (N, 3)
    top_prediction: np.ndarray
    #: the OP's prediction F′ (N, 3), before an update replaces it
    op_prediction: np.ndarray
    #: the forward channel's transmit flags (the command)
    command_flags: np.ndarray
    #: eq. 5.15–5.16 of the felt force (updates shown) against the true force
    predictive_rate: float
    #: eq. 5.15–5.16 of the OP's prediction alone, every tick (the quality of the predictor;
    #: about 1 − the update rate, which is how the thesis's figures behave)
    prediction_rate: float
    hpw_psnr_mean: float
    floor: float = 0.0
    #: HPW-PSNR of the felt force over windows (:func:`kinred_rs.hpw_psnr_windows`), when asked
    hpw_windows: Optional[dict] = None

    @property
    def num_updates(self) -> int:
        return int(np.count_nonzero(self.updates))

    def to_dict(self) -> dict:
        return jsonio.encode({"predictor": self.predictor, "alpha_f": self.alpha_f, "k_command": self.k_command,
                "n": int(len(self.updates)), "updates": self.num_updates,
                "update_rate": float(np.mean(self.updates)) if len(self.updates) else 0.0,
                "command_rate": float(np.mean(self.command_flags)) if len(self.command_flags) else 0.0,
                "floor": self.floor, "predictive_rate": self.predictive_rate,
                "prediction_rate": self.prediction_rate, "hpw_psnr_mean": self.hpw_psnr_mean,
                **({"hpw_window": self.hpw_windows["window"], "hpw_windows": self.hpw_windows}
                   if self.hpw_windows is not None else {})})


def run(rec: Recording, predictor: str = "gbdt", alpha_f: float = 0.1, k_command: float = 0.1,
        models: Optional[Sequence[TreeEnsemble]] = None, floor: float = 0.0,
        window: Optional[int] = None) -> PredictiveResult:
    """The scheme over the whole recording with one predictor (gbdt needs ``models``: one
    :class:`TreeEnsemble` per force axis on the 6 features): one :func:`kinred_rs.evaluate` of
    the spec ``predictive``. ``floor`` (N, default 0 as the thesis) is an absolute tolerance in
    the update rule and the rates: max(α_f‖F‖, floor). ``window`` adds HPW-PSNR over windows of
    that many samples (the thesis's N)."""
    if predictor not in PREDICTORS:
        raise _rs.ConfigError(f"unknown predictor {predictor!r} (expected {', '.join(PREDICTORS)})")
    if rec.force is None or rec.position is None or rec.velocity is None:
        raise _rs.ConfigError("the predictive scheme needs a recording with position, velocity and force")
    if models is not None and len(models) != 3:
        raise _rs.ConfigError(f"predictor 'gbdt' needs models: one per force axis (3), got {len(models)}")
    spec = CodecSpec("predictive").replace(predictor=predictor, alpha=alpha_f, k_command=k_command, floor=floor)
    force = np.ascontiguousarray(rec.force, dtype=np.float64)
    e = _rs.evaluate(spec, force, position=np.ascontiguousarray(rec.position, dtype=np.float64),
                     velocity=np.ascontiguousarray(rec.velocity, dtype=np.float64), ts=rec.sample_interval,
                     summary_window=window, force_models=tuple(models) if models is not None else None)
    p = e["predictive"]
    windows = None if e["windows"] is None else {k: v for k, v in e["windows"].items() if k != "means"}
    return PredictiveResult(predictor, alpha_f, k_command, e["flags"], e["reconstruction"], p["top_prediction"],
                            p["op_prediction"], p["command_flags"], p["predictive_rate"], p["prediction_rate"],
                            e["hpw_mean"], floor, windows)


#: Default updates per refresh of :func:`retrain_run`, per mode (a full retrain costs a
#: LightGBM training of the whole model, a continued one 10 trees on the new samples).
REFRESH_EVERY = {"full": 25, "continue": 100}


def retrain_run(rec: Recording, model: ForceModel, train_rec: Optional[Recording] = None, *,
                mode: str = "full", alpha_f: float = 0.1, k_command: float = 0.1,
                refresh_every: Optional[int] = None, floor: float = 0.0, window: Optional[int] = None) -> Any:
    """The GBDT scheme with real model updates (thesis §2.6.2; :mod:`kinred_rs.training.gbdt_updates`):
    ``mode="full"`` retrains from scratch on the training set plus the update samples (the
    thesis's Λ_n) after every ``refresh_every`` updates, ``"continue"`` adds 10 trees per axis on
    the new samples. The starting boosters are trained again from ``train_rec`` (default: the
    shipped model's own data, regenerated) with the model's recipe, and must reproduce
    ``model`` bit for bit (ConfigError otherwise). Needs lightgbm (the ``train`` extra);
    returns a :class:`~kinred_rs.training.gbdt_updates.UpdateRun`."""
    try:
        import lightgbm  # noqa: F401  (the `train` extra)
    except ImportError as e:
        raise _rs.ConfigError(f"real model updates need lightgbm: pip install 'kinred-rs[train]' ({e})") from e
    from .training import gbdt_updates, train_gbdt

    if refresh_every is None:
        refresh_every = REFRESH_EVERY.get(mode, 1)
    if train_rec is None:
        train_rec, _ = train_gbdt.default_data()
    if train_rec.position is None or train_rec.velocity is None or train_rec.force is None:
        raise _rs.ConfigError("the training recording needs position, velocity and force")
    n = min(int(model.trainer.get("train_ticks", train_gbdt.DEFAULTS["train_ticks"])), len(train_rec))
    tx = features(train_rec.position, train_rec.velocity)[:n]
    tf = np.ascontiguousarray(train_rec.force, dtype=np.float64)[:n]
    boosters = gbdt_updates.starting_boosters(model, tx, tf)
    return gbdt_updates.run_with_updates(rec, boosters, alpha_f, k_command, mode=mode, refresh_every=refresh_every,
                                         train_x=tx, train_f=tf, model_recipe=gbdt_updates.recipe(model),
                                         floor=floor, window=window)
