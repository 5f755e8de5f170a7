"""What the estimate pipeline knows of its own errors, measured on validation pairs.

Three figures, each per action (Habitat ids; ``None``, no action, counts as ``STOP``):

- ``network_sigma``: the network's RMSE per component. It weights the network's estimate as
  the alignment's prior and sets the verification gate. Where no pairs measured it (STOP,
  action-free streams), it is infinite: the network is uninformative there and must not
  pull the alignment.
- ``motion_mean`` / ``motion_sigma``: each action's mean displacement and its spread (dead
  reckoning and its error): the start and prior of ``geometric`` alignments, and their gate.
  No action (a hand-held camera; STOP) has zero mean and, where none was measured, a bound on
  a camera's motion between frames (``ACTION_FREE_SPREAD``) rather than an unknown spread.
- ``alignment_scale`` (3,): multiplies the alignment's standard deviations, so that the
  median of ``|error / sigma|`` on validation pairs is the Gaussian 0.674 per component.

A checkpoint carries its calibration in its meta (``calibration``); one without falls back to
its validation RMSE for every moving action and to its action prior (else the commanded step)
with an unknown spread.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..types import Action

GAUSSIAN_MEDIAN_ABS = 0.6745   # median of |N(0, 1)|
# A camera's motion between two frames of an action-free stream at 10 Hz or faster: 0.5 m/s and
# 1 rad/s, a brisk hand-held pace (sigma of dx, dy m, dyaw rad). Without it the alignment of
# such a pair has no prior at all, and in front of a wall or down a corridor it slid 0.1-0.25 m
# along the direction the frames barely see, verified: on 6 simulated hand-held apartments
# (1776 pairs) 0.196e-3 against zero motion's 0.348e-3, with this prior 0.019e-3.
ACTION_FREE_SPREAD = (0.05, 0.05, 0.1)
_NAMES = tuple(a.name.lower() for a in Action)
_MOVING = (Action.FORWARD, Action.LEFT, Action.RIGHT)


def _rows(value) -> np.ndarray:
    return np.asarray(value, np.float64).reshape(len(Action), 3)


@dataclass(frozen=True)
class Calibration:
    network_sigma: np.ndarray        # (4, 3) per action id, inf where unknown
    motion_mean: np.ndarray          # (4, 3)
    motion_sigma: np.ndarray         # (4, 3), inf where unknown
    alignment_scale: np.ndarray      # (3,)
    pairs: int = 0                   # validation pairs it was fit on
    source: str = ""                 # what they were

    @staticmethod
    def _id(action) -> int:
        return int(Action.STOP if action is None else action)

    def network(self, action) -> np.ndarray:
        return self.network_sigma[self._id(action)]

    def motion(self, action) -> tuple[np.ndarray, np.ndarray]:
        i = self._id(action)
        sigma = self.motion_sigma[i]
        if i == Action.STOP:
            sigma = np.where(np.isfinite(sigma), sigma, ACTION_FREE_SPREAD)
        return self.motion_mean[i], sigma

    def informative(self, action) -> bool:
        """Whether the network's error for ``action`` was measured (it may then pull the alignment)."""
        return bool(np.all(np.isfinite(self.network(action))))

    def to_meta(self) -> dict:
        def table(rows):
            return {n: [None if not np.isfinite(v) else float(v) for v in rows[i]] for i, n in enumerate(_NAMES)}

        return {"network_sigma": table(self.network_sigma), "motion_mean": table(self.motion_mean),
                "motion_sigma": table(self.motion_sigma),
                "alignment_scale": [float(v) for v in self.alignment_scale], "pairs": int(self.pairs),
                "source": self.source}

    @classmethod
    def from_meta(cls, meta: dict) -> Calibration:
        raw = meta.get("calibration")
        if isinstance(raw, dict):
            def table(key, missing):
                t = raw.get(key) or {}
                return _rows([[missing if v is None else v for v in t.get(n, [missing] * 3)] for n in _NAMES])

            return cls(table("network_sigma", np.inf), table("motion_mean", 0.0), table("motion_sigma", np.inf),
                       np.asarray(raw.get("alignment_scale", [1.0, 1.0, 1.0]), np.float64).reshape(3),
                       int(raw.get("pairs", 0)), str(raw.get("source", "")))
        return cls.uncalibrated(meta)

    @classmethod
    def uncalibrated(cls, meta: dict) -> Calibration:
        """From what every checkpoint records: validation RMSE and the action prior."""
        net = np.full((len(Action), 3), np.inf)
        rmse = meta.get("val_rmse")
        if isinstance(rmse, dict):
            rmse = [rmse.get(c, np.inf) for c in ("dx", "dy", "dyaw")]
        if rmse is not None:
            for a in _MOVING:
                net[int(a)] = np.asarray(rmse, np.float64)
        # Each action's mean training step where the checkpoint recorded it, else the commanded one.
        mean = np.array([[a.command()[0], 0.0, a.command()[1]] for a in Action])
        prior = meta.get("action_prior")
        if isinstance(prior, dict):
            for a in Action:
                value = np.asarray(prior.get(a.name.lower(), mean[int(a)]), np.float64).reshape(3)
                if np.all(np.isfinite(value)):
                    mean[int(a)] = value
        return cls(net, mean, np.full((len(Action), 3), np.inf), np.ones(3), 0, "uncalibrated")


def spread_by_action(errors: np.ndarray, actions: np.ndarray, *, min_pairs: int = 5) -> np.ndarray:
    """RMSE per action id and component (4, 3) of ``errors`` (N, 3); inf with fewer than ``min_pairs``."""
    out = np.full((len(Action), 3), np.inf)
    for a in _MOVING:
        e = errors[actions == int(a)]
        e = e[np.isfinite(e).all(1)]
        if len(e) >= min_pairs:
            out[int(a)] = np.sqrt(np.mean(e ** 2, axis=0))
    return out


def mean_by_action(targets: np.ndarray, actions: np.ndarray) -> np.ndarray:
    out = np.zeros((len(Action), 3))
    for a in _MOVING:
        t = targets[actions == int(a)]
        t = t[np.isfinite(t).all(1)]
        if len(t):
            out[int(a)] = t.mean(0)
    return out


def alignment_scale(errors: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """Per-component factor (3,) that makes ``median(|errors / (factor sigmas)|)`` Gaussian."""
    ok = np.isfinite(errors).all(1) & np.isfinite(sigmas).all(1) & (sigmas > 0).all(1)
    if ok.sum() < 5:
        return np.ones(3)
    return np.median(np.abs(errors[ok] / sigmas[ok]), axis=0) / GAUSSIAN_MEDIAN_ABS
