"""Offline evaluation: the estimate modes beside two baselines on the same pairs, as tables and JSON.

Methods: ``learned`` (the network alone), ``hybrid`` (network -> alignment -> verification),
``geometric`` (alignment from the action's expected motion, no network), and the baselines
``prior`` (each action's mean displacement on a training split: dead reckoning with the
commanded action) and ``zero`` (no motion). The figures are the paper's loss (eq. 1) and
per-component mean absolute error (eq. 2), per apartment and broken down by action and by
collision; for the aligning modes also the share of pairs the frames verified, and the error
of the verified and of the unverified pairs separately.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..config import ESTIMATE_MODES as MODE_METHODS
from ..types import Action
from .metrics import COMPONENTS, EvalResult, GroupResult, baselines, summarise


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
    results: dict[str, EvalResult]                        # method -> figures on the same samples
    verified: dict[str, np.ndarray] = field(default_factory=dict)   # aligning mode -> bool (N,)

    @property
    def methods(self) -> tuple[str, ...]:
        return tuple(self.results)


def evaluate_store(predictions: dict[str, np.ndarray], store, prior: np.ndarray, *, apartment: str, split: str,
                   verified: dict[str, np.ndarray] | None = None) -> ApartmentReport:
    """``predictions`` (method -> (N, 3)) on ``store``, beside the prior and zero baselines."""
    args = (store.target, store.action, store.collision)
    results = {m: summarise(p, *args) for m, p in predictions.items()}
    results.update({m: summarise(p, *args) for m, p in baselines(store.action, prior).items()})
    return ApartmentReport(apartment, split, len(store), results, dict(verified or {}))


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


def _subset_loss(r: EvalResult, target: np.ndarray, mask: np.ndarray) -> float | None:
    if not mask.any():
        return None
    return float(((r.predictions[mask].astype(np.float64) - target[mask]) ** 2).sum(1).mean())


def _verified_json(report: ApartmentReport, target: np.ndarray) -> dict:
    out = {}
    for mode, mask in report.verified.items():
        r = report.results[mode]
        out[mode] = {"share": float(mask.mean()) if len(mask) else None,
                     "verified": {"count": int(mask.sum()), "loss": _subset_loss(r, target, mask)},
                     "unverified": {"count": int((~mask).sum()), "loss": _subset_loss(r, target, ~mask)}}
    return out


def report_json(reports: list[ApartmentReport], *, overall: ApartmentReport | None = None, targets=None,
                **extra) -> dict:
    """The JSON document; ``targets`` (apartment -> (N, 3), plus ``all``) adds verified / unverified figures."""
    def one(r: ApartmentReport) -> dict:
        doc = {"split": r.split, "count": r.count, **{m: result_json(res) for m, res in r.results.items()}}
        if r.verified and targets is not None:
            doc["verification"] = _verified_json(r, targets[r.apartment])
        return doc

    doc = {**extra, "apartments": {r.apartment: one(r) for r in reports}}
    if overall is not None:
        doc["overall"] = one(overall)
    return doc


def combine(reports: list[ApartmentReport], stores) -> ApartmentReport:
    """All apartments' samples as one report (predictions concatenated, figures recomputed)."""
    stores = list(stores)
    target = np.concatenate([s.target for s in stores]).reshape(-1, 3)
    action = np.concatenate([s.action for s in stores])
    collision = np.concatenate([s.collision for s in stores])
    results = {m: summarise(np.concatenate([r.results[m].predictions for r in reports]).reshape(-1, 3),
                            target, action, collision) for m in reports[0].methods}
    verified = {m: np.concatenate([r.verified[m] for r in reports]) for m in reports[0].verified}
    split = ",".join(sorted({r.split for r in reports}))
    return ApartmentReport("all", split, len(target), results, verified)


def format_table(reports: list[ApartmentReport], overall: ApartmentReport | None = None, targets=None) -> str:
    """A plain-text table: loss x 1e-3 of every method, and the share of pairs each aligning mode verified."""
    methods = reports[0].methods
    aligning = [m for m in methods if m in reports[0].verified]
    head = f"{'apartment':<14} {'split':<6} {'pairs':>6}  " + " ".join(f"{m:>9}" for m in methods)
    head += "  " + " ".join(f"{m[:3] + ' ver':>8}" for m in aligning)
    lines = [head, "-" * len(head)]

    def row(r: ApartmentReport, name: str):
        text = f"{name:<14} {r.split:<6} {r.count:>6}  " + " ".join(f"{r.results[m].loss * 1e3:>9.3f}" for m in methods)
        return text + "  " + " ".join(f"{100 * r.verified[m].mean():>7.1f}%" for m in aligning)

    lines += [row(r, r.apartment) for r in reports]
    if overall is not None:
        lines += ["-" * len(head), row(overall, "all"), "", "by action (all apartments), loss x 1e-3:",
                  f"  {'group':<12} {'pairs':>6}  " + " ".join(f"{m:>9}" for m in methods)]
        res = overall.results
        first = res[methods[0]]
        groups = [("action", k) for k in first.by_action] + [("collision", k) for k in ("collision", "free")]
        for kind, key in groups:
            g = {m: getattr(res[m], f"by_{kind}")[key] for m in methods}
            if g[methods[0]].count == 0:
                continue
            lines.append(f"  {key:<12} {g[methods[0]].count:>6}  " + " ".join(f"{g[m].loss * 1e3:>9.3f}" for m in methods))
        if aligning and targets is not None:
            lines += ["", "verified and unverified pairs (all apartments), loss x 1e-3:"]
            for m in aligning:
                mask = overall.verified[m]
                v, u = _subset_loss(res[m], targets["all"], mask), _subset_loss(res[m], targets["all"], ~mask)
                lines.append(f"  {m:<10} verified {int(mask.sum()):>5} ({100 * mask.mean():5.1f}%) "
                             f"{'-' if v is None else f'{v * 1e3:.3f}':>8}   unverified {int((~mask).sum()):>5} "
                             f"{'-' if u is None else f'{u * 1e3:.3f}':>8}")
    lines += ["", "loss: paper eq. 1 (x 1e-3); learned = the network alone; hybrid = network -> alignment -> "
              "verification; geometric = alignment from the action's mean motion; prior = per-action mean "
              "displacement of the training split (dead reckoning); zero = no motion"]
    return "\n".join(lines)


def pair_sources(data, *, split: str, apartments=None, sizes, progress: bool = False):
    """(apartment, split used, {size: PairStore}, training PairStore or None) for each data argument.

    A data set folder gives each apartment's ``split`` (all of it for an apartment whose
    episodes all sit in other splits, as held-out ones may); a plain bag gives all its pairs
    (every consecutive pair of frames when it carries no actions: a hand-held stream).
    """
    from pathlib import Path

    from ..bagio import iter_pairs, read_frames
    from ..dataset import DATASET_FILE, load_dataset
    from .data import PairStore, build_stores_at, load_apartment_at

    for item in data:
        path = Path(item)
        if path.is_dir() and (path / DATASET_FILE).is_file():
            dataset = load_dataset(path)
            for apt in dataset.ids:
                if apartments is not None and apt not in apartments:
                    continue
                by_size = load_apartment_at(dataset, apt, sizes=sizes, progress=progress)
                names = ("train", "val", "test") if split == "all" else (split,)
                chosen = {s: PairStore.concat([st[n] for n in names]) for s, st in by_size.items()}
                used = split
                if not len(next(iter(chosen.values()))):
                    chosen = {s: PairStore.concat([st[n] for n in ("train", "val", "test")]) for s, st in by_size.items()}
                    used = "all"
                yield apt, used, chosen, next(iter(by_size.values()))["train"]
        else:
            name = path.stem if path.is_file() else path.name
            if apartments is not None and name not in apartments:
                continue
            pairs = iter_pairs(read_frames(path, pair_all=not _has_actions(path)))
            chosen = {s: by_name["all"] for s, by_name in
                      build_stores_at((("all", p) for p in pairs), ("all",), sizes=sizes).items()}
            for store in chosen.values():
                store.scene = np.where(store.scene == "", name, store.scene)
            yield name, "all", chosen, None


def _has_actions(bag) -> bool:
    from ..bagio import BagReader, Topics

    with BagReader(bag) as reader:
        info = reader.topics.get(Topics().action) or reader.topics.get("/" + Topics().action)
    return bool(info and info.count)


def native_size(data) -> tuple[int, int]:
    """The frames' own resolution, from the first pair of the first data argument."""
    from pathlib import Path

    from ..bagio import iter_pairs, read_frames
    from ..dataset import DATASET_FILE, load_dataset
    from ..errors import DatasetError

    path = Path(data[0])
    if (path / DATASET_FILE).is_file():
        dataset = load_dataset(path)
        bag = dataset.bag_path(dataset.ids[0])
    else:
        bag = path
    for pair in iter_pairs(read_frames(bag, pair_all=not _has_actions(bag))):
        h, w = pair.curr.depth.shape
        return w, h
    raise DatasetError(f"{bag}: no frame pairs to evaluate")


def evaluate_checkpoint(checkpoint, data, *, split: str = "test", apartments=None, modes=MODE_METHODS,
                        batch_size: int = 64, align_options=None, progress: bool = False) -> dict:
    """``cvo eval``: every mode in ``modes`` and the baselines on the ``split`` of every apartment
    of ``data`` (data set folders, or plain bags with ground truth: all their pairs).

    The estimates come from the ``Estimator`` (the VO node's pipeline): the network at its own
    resolution, the alignment at the frames' resolution. The action prior is each action's mean
    displacement on the training splits of the evaluated apartments (the checkpoint's own when
    the data have no training split). Returns the JSON document plus the printed ``table``.
    """
    from ..align import AlignOptions
    from ..errors import DatasetError
    from .data import PairStore
    from .inference import Estimator

    from ..errors import ConfigError

    modes = tuple(modes)
    if not modes or set(modes) - set(MODE_METHODS):
        raise ConfigError(f"modes must be among {MODE_METHODS}, got {modes}")
    options = align_options or AlignOptions()
    learned = Estimator.from_checkpoint(checkpoint, align_options=options)
    estimators = {m: Estimator(learned.model, learned.meta, mode=m, align_options=options) for m in modes}
    model_size = (learned.width, learned.height)
    native = native_size(list(data)) if any(m != "learned" for m in modes) else model_size
    sizes = list(dict.fromkeys([model_size, native]))
    tests, trains = [], []
    for apt, used, stores, train in pair_sources(list(data), split=split, apartments=apartments, sizes=sizes,
                                             progress=progress):
        if train is not None and len(train):
            trains.append(train)
        tests.append((apt, used, stores))
    if not tests:
        raise DatasetError(f"no apartments to evaluate in {', '.join(map(str, data))}")
    prior = action_prior(PairStore.concat(trains)) if trains else prior_from_meta(learned.meta)
    if prior is None:
        prior = np.zeros((len(Action), 3))

    reports, targets = [], {}
    for apt, used, stores in tests:
        store, fine = stores[model_size], stores[native]
        network = learned.predict_store(store, batch_size=batch_size, progress=progress)
        predictions, verified = {}, {}
        for m, est in estimators.items():
            estimates = est.estimate_store(store, network=network, align_store=fine, progress=progress)
            predictions[m] = np.stack([e.delta for e in estimates]).reshape(-1, 3)
            if m != "learned":
                verified[m] = np.array([e.verified for e in estimates], bool)
        reports.append(evaluate_store(predictions, store, prior, apartment=apt, split=used, verified=verified))
        targets[apt] = store.target.astype(np.float64)
    overall = combine(reports, [s[model_size] for _, _, s in tests])
    targets["all"] = np.concatenate([targets[r.apartment] for r in reports])
    table = format_table(reports, overall, targets)
    doc = report_json(reports, overall=overall, targets=targets, checkpoint=str(checkpoint), split=split,
                      data=[str(d) for d in data], modes=list(modes), action_prior=prior_to_meta(prior),
                      calibration=learned.calibration.to_meta(),
                      model={k: learned.meta.get(k) for k in ("width", "height", "action", "backbone", "version")})
    doc["table"] = table
    return doc


def calibrate_checkpoint(checkpoint, data, *, split: str = "all", apartments=None, batch_size: int = 64,
                         align_options=None, progress: bool = False):
    """``cvo calibrate``: the ``Calibration`` of a checkpoint measured on the pairs of ``data``.

    Network and motion spreads come from the network's errors and the targets per action; the
    alignment's scale from the verified hybrid alignments under that calibration (whose own
    scale is 1 while it is measured). Returns ``(calibration, model, meta)``.
    """
    from ..align import AlignOptions
    from .calibration import Calibration, alignment_scale, mean_by_action, spread_by_action
    from .data import PairStore
    from .inference import Estimator

    options = align_options or AlignOptions()
    learned = Estimator.from_checkpoint(checkpoint, align_options=options)
    model_size = (learned.width, learned.height)
    native = native_size(list(data))
    sizes = list(dict.fromkeys([model_size, native]))
    parts = list(pair_sources(list(data), split=split, apartments=apartments, sizes=sizes, progress=progress))
    if not parts:
        from ..errors import DatasetError

        raise DatasetError(f"no pairs to calibrate on in {', '.join(map(str, data))}")
    store = PairStore.concat([s[model_size] for _, _, s, _ in parts])
    fine = PairStore.concat([s[native] for _, _, s, _ in parts])
    known = np.isfinite(store.target).all(1)
    store, fine = store.subset(np.flatnonzero(known)), fine.subset(np.flatnonzero(known))
    target, action = store.target.astype(np.float64), store.action.astype(np.int64)
    network = learned.predict_store(store, batch_size=batch_size, progress=progress)
    motion_mean = mean_by_action(target, action)
    draft = Calibration(spread_by_action(network - target, action), motion_mean,
                        spread_by_action(target - motion_mean[action], action), np.ones(3), len(store))
    hybrid = Estimator(learned.model, learned.meta, mode="hybrid", calibration=draft, align_options=options)
    estimates = hybrid.estimate_store(store, network=network, align_store=fine, progress=progress)
    ok = np.array([e.verified for e in estimates], bool)
    errors = np.stack([e.delta for e in estimates]) - target
    sigmas = np.stack([np.sqrt(np.diag(e.covariance)) for e in estimates])
    source = f"{len(store)} pairs ({split}) of {', '.join(map(str, data))}"
    calibration = Calibration(draft.network_sigma, draft.motion_mean, draft.motion_sigma,
                              alignment_scale(errors[ok], sigmas[ok]), len(store), source)
    return calibration, learned.model, learned.meta
