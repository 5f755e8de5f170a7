"""Offline evaluation: a model beside two baselines on the same samples, as tables and JSON.

Baselines: zero motion (predict (0, 0, 0)) and the action prior (each action's mean
displacement on a training split: dead reckoning with the commanded action). The figures are
the paper's loss (eq. 1) and per-component mean absolute error (eq. 2), per apartment and
broken down by action and by collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import Action
from .metrics import COMPONENTS, EvalResult, GroupResult, summarise

METHODS = ("model", "zero", "prior")


def action_prior(store) -> np.ndarray:
    """Mean target per action id (4, 3) over a store's pairs with known targets (0 if none)."""
    prior = np.zeros((len(Action), 3))
    known = np.isfinite(store.target).all(1)
    for a in Action:
        mask = known & (store.action == int(a))
        if mask.any():
            prior[int(a)] = store.target[mask].astype(np.float64).mean(0)
    return prior


def prior_to_meta(prior: np.ndarray) -> dict:
    return {a.name.lower(): [float(v) for v in prior[int(a)]] for a in Action}


def prior_from_meta(meta: dict) -> np.ndarray | None:
    raw = meta.get("action_prior")
    if not isinstance(raw, dict):
        return None
    return np.array([raw.get(a.name.lower(), [0.0, 0.0, 0.0]) for a in Action], np.float64)


@dataclass(frozen=True)
class ApartmentReport:
    apartment: str
    split: str
    count: int
    results: dict[str, EvalResult]   # METHODS -> figures on the same samples


def evaluate_store(model_predictions: np.ndarray, store, prior: np.ndarray, *, apartment: str,
                   split: str) -> ApartmentReport:
    """The model's predictions (N, 3) on ``store`` beside the zero and prior baselines."""
    args = (store.target, store.action, store.collision)
    results = {
        "model": summarise(model_predictions, *args),
        "zero": summarise(np.zeros((len(store), 3)), *args),
        "prior": summarise(prior[store.action.astype(np.int64)], *args),
    }
    return ApartmentReport(apartment, split, len(store), results)


def _group_json(g: GroupResult) -> dict:
    return {"count": g.count, "loss": _num(g.loss), "mae": dict(zip(COMPONENTS, map(_num, g.mae)))}


def _num(v) -> float | None:
    v = float(v)
    return None if np.isnan(v) else v


def result_json(r: EvalResult) -> dict:
    return {
        "count": r.count, "loss": _num(r.loss),
        "mae": dict(zip(COMPONENTS, map(_num, r.mae))), "rmse": dict(zip(COMPONENTS, map(_num, r.rmse))),
        "by_action": {k: _group_json(g) for k, g in r.by_action.items()},
        "by_collision": {k: _group_json(g) for k, g in r.by_collision.items()},
    }


def report_json(reports: list[ApartmentReport], *, overall: ApartmentReport | None = None, **extra) -> dict:
    doc = {**extra, "apartments": {
        r.apartment: {"split": r.split, "count": r.count, **{m: result_json(res) for m, res in r.results.items()}}
        for r in reports}}
    if overall is not None:
        doc["overall"] = {"count": overall.count, **{m: result_json(res) for m, res in overall.results.items()}}
    return doc


def combine(reports: list[ApartmentReport], stores) -> ApartmentReport:
    """All apartments' samples as one report (predictions concatenated, figures recomputed)."""
    stores = list(stores)
    target = np.concatenate([s.target for s in stores]).reshape(-1, 3)
    action = np.concatenate([s.action for s in stores])
    collision = np.concatenate([s.collision for s in stores])
    results = {m: summarise(np.concatenate([r.results[m].predictions for r in reports]).reshape(-1, 3),
                            target, action, collision) for m in METHODS}
    split = ",".join(sorted({r.split for r in reports}))
    return ApartmentReport("all", split, len(target), results)


def format_table(reports: list[ApartmentReport], overall: ApartmentReport | None = None) -> str:
    """A plain-text table: loss x 1e-3 and MAE (mm, mm, mrad) of model / zero / prior."""
    lines = [f"{'apartment':<14} {'split':<6} {'pairs':>6}  "
             f"{'model':>8} {'prior':>8} {'zero':>8}  {'dx mm':>7} {'dy mm':>7} {'dyaw mrad':>9}",
             "-" * 86]

    def row(name, split, r: ApartmentReport | None, res=None):
        res = res or r.results
        mae = res["model"].mae * 1000.0
        n = res["model"].count
        return (f"{name:<14} {split:<6} {n:>6}  {res['model'].loss * 1e3:>8.3f} {res['prior'].loss * 1e3:>8.3f} "
                f"{res['zero'].loss * 1e3:>8.3f}  {mae[0]:>7.2f} {mae[1]:>7.2f} {mae[2]:>9.2f}")

    for r in reports:
        lines.append(row(r.apartment, r.split, r))
    if overall is not None:
        lines.append("-" * 86)
        lines.append(row("all", overall.split, overall))
        lines.append("")
        lines.append("breakdown (all apartments), loss x 1e-3:")
        lines.append(f"  {'group':<12} {'pairs':>6}  {'model':>8} {'prior':>8} {'zero':>8}")
        res = overall.results
        groups = [("action", k) for k in res["model"].by_action] + [("collision", k) for k in ("collision", "free")]
        for kind, key in groups:
            g = {m: getattr(res[m], f"by_{kind}")[key] for m in METHODS}
            if g["model"].count == 0:
                continue
            lines.append(f"  {key:<12} {g['model'].count:>6}  {g['model'].loss * 1e3:>8.3f} "
                         f"{g['prior'].loss * 1e3:>8.3f} {g['zero'].loss * 1e3:>8.3f}")
    lines.append("")
    lines.append("loss: paper eq. 1 (x 1e-3); MAE of the model per component; prior = per-action mean "
                 "displacement of the training split (dead reckoning); zero = no motion")
    return "\n".join(lines)


def evaluate_checkpoint(checkpoint, data, *, split: str = "test", apartments=None, batch_size: int = 64,
                        threads: int | None = None, progress: bool = False) -> dict:
    """``cvo eval``: a checkpoint on the ``split`` of every apartment of the data sets ``data``.

    Predictions come from the ``Estimator`` (the VO node's inference path). The action prior is
    the mean displacement per action on the training splits of the evaluated apartments.
    Returns the JSON document (see ``report_json``) plus the printed ``table``.
    """
    from ..dataset import load_dataset
    from ..errors import DatasetError
    from .data import PairStore, load_apartment
    from .inference import Estimator

    estimator = Estimator.from_checkpoint(checkpoint, threads=threads)
    reports, tests, trains = [], [], []
    for folder in data:
        dataset = load_dataset(folder)
        ids = [a for a in dataset.ids if apartments is None or a in apartments]
        for apt in ids:
            stores = load_apartment(dataset, apt, width=estimator.width, height=estimator.height, progress=progress)
            trains.append(stores["train"])
            names = ("train", "val", "test") if split == "all" else (split,)
            store = PairStore.concat([stores[n] for n in names])
            used = split
            if not len(store):
                # Held-out apartments may put every episode in one split: use all of them.
                store, used = PairStore.concat([stores[n] for n in ("train", "val", "test")]), "all"
            tests.append((apt, used, store))
    if not tests:
        raise DatasetError(f"no apartments to evaluate in {', '.join(map(str, data))}")
    train = PairStore.concat(trains)
    prior = action_prior(train) if len(train) else prior_from_meta(estimator.meta)
    if prior is None:
        prior = np.zeros((len(Action), 3))
    for apt, used, store in tests:
        pred = estimator.estimate_store(store, batch_size=batch_size, progress=progress)
        reports.append(evaluate_store(pred, store, prior, apartment=apt, split=used))
    overall = combine(reports, [s for _, _, s in tests])
    table = format_table(reports, overall)
    doc = report_json(reports, overall=overall, checkpoint=str(checkpoint), split=split,
                      data=[str(d) for d in data], action_prior=prior_to_meta(prior),
                      model={k: estimator.meta.get(k) for k in ("width", "height", "action", "backbone", "version")})
    doc["table"] = table
    return doc
