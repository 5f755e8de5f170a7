"""How good a model's displacements are: the paper's loss and component errors, and predict.

``summarise`` turns predictions (N, 3) and their targets into the paper's loss (eq. 1: per
sample the squared error summed over (dx, dy, dyaw), mean over samples) and component errors
(eq. 2: mean absolute error per component), overall and broken down by action and by
collision; the network and the ``baselines`` are scored by this one function. ``predict`` runs
a model over every pair of a store; ``evaluate`` is both together.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..types import Action

COMPONENTS = ("dx", "dy", "dyaw")


@dataclass(frozen=True)
class GroupResult:
    count: int
    loss: float
    mae: np.ndarray              # (3,)


@dataclass(frozen=True)
class EvalResult:
    loss: float                  # paper eq. 1
    mae: np.ndarray              # (3,) paper eq. 2, (dx, dy, dyaw)
    by_action: dict[str, GroupResult]
    by_collision: dict[str, GroupResult]
    predictions: np.ndarray      # (N, 3)
    rmse: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    count: int = 0


def _group(err: np.ndarray, mask: np.ndarray) -> GroupResult:
    e = err[mask]
    if not len(e):
        return GroupResult(0, float("nan"), np.full(3, np.nan))
    return GroupResult(int(len(e)), float((e ** 2).sum(1).mean()), np.abs(e).mean(0))


def summarise(predictions: np.ndarray, target: np.ndarray, action: np.ndarray,
              collision: np.ndarray) -> EvalResult:
    """Eq. 1 / eq. 2 figures of ``predictions`` (N, 3) against ``target`` (N, 3), overall and
    by action and by collision; shared by the network and the baselines of ``cvo eval``. A
    pair without ground truth (a NaN target: a bag whose poses have gaps) is not scored;
    ``count`` counts the pairs scored."""
    predictions = np.asarray(predictions, np.float64).reshape(-1, 3)
    target = np.asarray(target, np.float64).reshape(-1, 3)
    known = np.isfinite(target).all(1)
    err = (predictions - target)[known]
    n = len(err)
    action = np.asarray(action)[known]
    collision = np.asarray(collision, bool)[known]
    by_action = {a.name.lower(): _group(err, action == int(a)) for a in Action if (action == int(a)).any()}
    by_collision = {"collision": _group(err, collision), "free": _group(err, ~collision)}
    if n:
        loss, mae, rmse = float((err ** 2).sum(1).mean()), np.abs(err).mean(0), np.sqrt((err ** 2).mean(0))
    else:
        loss, mae, rmse = float("nan"), np.full(3, np.nan), np.full(3, np.nan)
    return EvalResult(loss=loss, mae=mae, by_action=by_action, by_collision=by_collision,
                      predictions=predictions.astype(np.float32), rmse=rmse, count=n)


def baselines(action, prior: np.ndarray) -> dict[str, np.ndarray]:
    """What a robot predicts without learning, for pairs with the actions ``action`` (N,):
    ``zero`` motion, and the action ``prior`` ((4, 3), each action's mean displacement: dead
    reckoning with calibrated steps, the floor a learned VO must beat)."""
    action = np.asarray(action).astype(np.int64)
    return {"zero": np.zeros((len(action), 3)), "prior": np.asarray(prior)[action]}


def predict(model, store, *, batch_size: int = 64, device="cpu", progress: bool = False) -> np.ndarray:
    """The model's outputs (N, 3) on every pair of ``store``, in eval mode."""
    import torch

    was_training = model.training
    model.eval()
    out = np.zeros((len(store), 3), np.float32)
    starts = range(0, len(store), batch_size)
    if progress:
        from tqdm import tqdm

        starts = tqdm(starts, desc="eval", unit="batch", leave=False)
    try:
        with torch.inference_mode():
            for start in starts:
                idx = np.arange(start, min(start + batch_size, len(store)))
                batch = store.batch(idx, device=device)
                out[idx] = model(batch.x, batch.action).float().cpu().numpy()
    finally:
        model.train(was_training)
    return out


def evaluate(model, store, *, batch_size: int = 64, device="cpu", predictions: bool = True,
             progress: bool = False) -> EvalResult:
    """Loss (eq. 1), MAE (eq. 2), RMSE, by action and by collision of ``model`` on ``store``."""
    pred = predict(model, store, batch_size=batch_size, device=device, progress=progress)
    result = summarise(pred, store.target, store.action, store.collision)
    if not predictions:
        result = EvalResult(result.loss, result.mae, result.by_action, result.by_collision,
                            np.zeros((0, 3), np.float32), result.rmse, result.count)
    return result
