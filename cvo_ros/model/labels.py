"""Labels from the frames themselves: the verified alignments of stored pairs.

A robot in a new apartment has no ground-truth pose. What it has is the hybrid estimate of
each pair it drove: the planar alignment of the frames from the action's expected motion,
accepted only when it converged, enough of the image agrees and it lies within its start's
error, and published when the network in force agrees with it; where the network disagrees,
a second alignment starts from (and is held near) the network's estimate, and the frames
choose between the two (``Estimator.refine``). Those verified alignments are the
geometric labels; a pair whose alignment failed verification keeps no label (NaN), so it is
never learned from. Each label keeps the alignment's calibrated covariance, from which the
loss weights come: a label as uncertain as the network's own error counts half, a label far
better than the network (nearly all of them) counts fully.

Labels depend on the network in force (which pairs get a second alignment, and where it
starts), so they are recomputed with it each time an apartment is learned, and get better as
the network does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

COMPONENTS = ("dx", "dy", "dyaw")


@dataclass(frozen=True)
class Labels:
    """Per pair: ``delta`` float64 (N, 3), NaN where the pair has no label; ``covariance``
    float64 (N, 3, 3), NaN where it has none."""

    delta: np.ndarray
    covariance: np.ndarray

    def __post_init__(self):
        n = len(self.delta)
        if self.delta.shape != (n, 3) or self.covariance.shape != (n, 3, 3):
            raise ValueError(f"labels: delta {self.delta.shape} and covariance {self.covariance.shape} disagree")

    def __len__(self) -> int:
        return len(self.delta)

    @property
    def labelled(self) -> np.ndarray:
        """bool (N,): the pairs that carry a label."""
        return np.all(np.isfinite(self.delta), axis=1)

    @property
    def share(self) -> float:
        return float(self.labelled.mean()) if len(self) else 0.0

    def weights(self, reference: np.ndarray | None = None) -> np.ndarray:
        """float32 (N, 3) loss weights, 0 without a label.

        ``reference`` (N, 3): the variance of the errors the network makes on each pair (what a
        label is there to correct; ``network_variance``). A label of variance v then weighs
        ``reference / (reference + v)``: the loss's weight when the target's noise adds to the
        network's, in (0, 1]. Weighting by the labels' precision alone would be wrong here: the
        alignment's errors are millimetres against the network's centimetres, and an
        inverse-variance weight would only tell forward steps (rich in geometry, tight
        covariances) to count several times more than turns. Where the reference is unknown
        (None, NaN) a label weighs 1.
        """
        out = np.zeros((len(self), 3), np.float32)
        ok = self.labelled
        if reference is None:
            out[ok] = 1.0
            return out
        var = np.diagonal(self.covariance[ok], axis1=1, axis2=2)
        ref = np.asarray(reference, np.float64)[ok]
        with np.errstate(invalid="ignore", divide="ignore"):
            w = ref / (ref + var)
        out[ok] = np.where(np.isfinite(w), w, 1.0)
        return out

    def errors(self, truth: np.ndarray) -> dict:
        """Against ground truth (N, 3) where it is known: the labelled share and, per component,
        the median and p95 of |label - truth| over the labelled pairs that have ground truth."""
        truth = np.asarray(truth, np.float64)
        if truth.shape != self.delta.shape:
            raise ValueError(f"truth {truth.shape} for labels {self.delta.shape}")
        both = self.labelled & np.all(np.isfinite(truth), axis=1)
        err = np.abs(self.delta[both] - truth[both])
        doc = {"pairs": len(self), "labelled": int(self.labelled.sum()), "share": self.share,
               "compared": int(both.sum())}
        for i, name in enumerate(COMPONENTS):
            column = err[:, i]
            doc[name] = ({"median": float(np.median(column)), "p95": float(np.percentile(column, 95))}
                         if column.size else {"median": float("nan"), "p95": float("nan")})
        return doc


SUPERVISIONS = ("ground_truth", "geometric", "auto")


def network_variance(calibration, actions) -> np.ndarray:
    """(N, 3) the network's calibrated error variance for each pair's action id (inf where it
    was never measured): the reference of ``Labels.weights``."""
    return np.square(calibration.network_sigma[np.asarray(actions, dtype=np.int64)])


def supervise(store, labels: Labels, supervision: str, calibration=None):
    """``store``'s pairs with the targets ``supervision`` gives them, and only those that have
    one: ``geometric`` the labels, ``auto`` the ground truth where the pair has it and the
    label elsewhere. Labels weigh the loss by their variance against the network's error for
    the pair's action in ``calibration`` (``Labels.weights``; None: 1), ground truth by 1. Returns ``(store, statistics of the
    labels against the ground truth, the kept pairs' ground truth (n, 3))``."""
    if supervision not in ("geometric", "auto"):
        raise ValueError(f"supervision must be geometric or auto here, got {supervision!r}")
    truth = np.asarray(store.target, np.float64)
    reference = None if calibration is None else network_variance(calibration, store.action)
    target, weight = labels.delta, labels.weights(reference)
    if supervision == "auto":
        known = np.all(np.isfinite(truth), axis=1)
        target = np.where(known[:, None], truth, target)
        weight = np.where(known[:, None], np.float32(1.0), weight)
    keep = np.flatnonzero(np.all(np.isfinite(target), axis=1))
    labelled = dataclasses.replace(store, target=target.astype(np.float32), weight=weight.astype(np.float32))
    return labelled.subset(keep), labels.errors(truth), truth[keep]


def geometric_labels(estimator, store, *, align_store=None, network: np.ndarray | None = None,
                     progress: bool = False) -> Labels:
    """The verified alignments of ``store``'s pairs, as ``estimator``'s ``hybrid`` mode makes them.

    ``estimator``: an ``Estimator`` in ``hybrid`` (or ``geometric``) mode, holding the model
    in force; ``align_store``: the same pairs at the alignment's resolution (default ``store``);
    ``network``: the network's predictions on ``store`` when already made.
    """
    if estimator.mode == "learned":
        raise ValueError("geometric labels need an estimator that aligns (hybrid or geometric), not 'learned'")
    estimates = estimator.estimate_store(store, network=network, align_store=align_store, progress=progress)
    delta = np.full((len(store), 3), np.nan)
    covariance = np.full((len(store), 3, 3), np.nan)
    for i, e in enumerate(estimates):
        if e.verified:
            delta[i], covariance[i] = e.delta, e.covariance
    return Labels(delta, covariance)


def label_pair(estimator, pair, net: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One pair's label and its covariance (NaN both when its alignment is not verified).

    ``pair``: a ``types.Pair`` whose frames carry intrinsics (the estimator caches the last
    frames' pyramids, so consecutive pairs build each once); ``net``: the network's estimate,
    used where the network is informative for the pair's action."""
    action = int(pair.action)
    if estimator.mode == "geometric" or not estimator.calibration.informative(action):
        net = None
    e = estimator.refine(net, action, estimator.pyramid(pair.prev), estimator.pyramid(pair.curr),
                         photos=estimator.photos(pair.prev, pair.curr))
    if not e.verified:
        return np.full(3, np.nan), np.full((3, 3), np.nan)
    return np.asarray(e.delta, np.float64), np.asarray(e.covariance, np.float64)


def stream_labels(estimator, pairs: Iterable, network: np.ndarray | None = None) -> Labels:
    """The labels of ``pairs`` (``types.Pair`` in time order, frames at their own resolution
    with intrinsics), one frame in memory at a time. ``network``: the network's estimate per
    pair (``estimator.predict_store`` on the same pairs at the model resolution); None aligns
    from the action's expected motion only."""
    if estimator.mode == "learned":
        raise ValueError("geometric labels need an estimator that aligns (hybrid or geometric), not 'learned'")
    rows = [label_pair(estimator, pair, None if network is None else network[i]) for i, pair in enumerate(pairs)]
    if not rows:
        return Labels(np.zeros((0, 3)), np.zeros((0, 3, 3)))
    return Labels(np.stack([d for d, _ in rows]), np.stack([c for _, c in rows]))


def label_splits(estimator, stores, align, supervision: str, *, splits=("train", "val"),
                 progress: bool = False) -> tuple[dict, dict]:
    """An apartment's ``stores`` (``{split: PairStore}``) with the ``splits`` trained on
    supervised by geometric labels (``supervise``); the other splits (the test one, measured
    against ground truth) as they are. ``align``: the same splits at the alignment's resolution.
    Returns ``(stores, {split: label statistics})``."""
    out, stats = dict(stores), {}
    for name in splits:
        labels = geometric_labels(estimator, stores[name], align_store=align[name], progress=progress)
        out[name], stats[name], _ = supervise(stores[name], labels, supervision, estimator.calibration)
    return out, stats
