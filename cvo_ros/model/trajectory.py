"""Trajectories from displacements: episodes as chains of pairs, TUM files, APE / RPE with evo.

A pair's estimate is frame k's base_link in frame k-1's (``geometry``'s displacement); an
episode is a chain of consecutive pairs (each pair's previous frame is the pair before's
current frame). Every method's trajectory of an episode starts at the ground-truth pose of
its first frame and integrates the method's displacements (``geometry.integrate``), so
trajectories of one episode share their start and differ only by what each method estimated.

The errors are evo's (``evo.core.metrics``, used as a library, no alignment: the frames are
already shared), the same figures ``evo_ape tum GT EST`` and ``evo_rpe tum GT EST`` print:

- APE: per pose, the translation (m) and rotation angle (deg) of ``inv(gt_k) est_k``;
- RPE per step: the same of the relative motion between consecutive poses (``--delta 1``,
  pairs from the reference as below);
- RPE per metre: from every pose to the one about a metre of ground-truth path further (within
  0.1 m: ``--delta 1 --delta_unit m --all_pairs --pairs_from_reference``; evo's default would
  measure the distance along the estimate, and a method that stands still would then have no
  pairs): drift per metre travelled (m/m and deg/m).

Importing this module imports no evo: only ``evo.core`` (no settings file, nothing written
outside the files asked for) and only when errors are computed or files written.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..geometry import integrate, yaw_to_quaternion

# metric name -> (evo pose relation, RPE delta, delta unit, all pairs); APE when delta is None.
METRICS = {
    "ape_translation": ("translation_part", None, None, False),
    "ape_rotation": ("rotation_angle_deg", None, None, False),
    "rpe_step_translation": ("translation_part", 1, "frames", False),
    "rpe_step_rotation": ("rotation_angle_deg", 1, "frames", False),
    "rpe_metre_translation": ("translation_part", 1.0, "meters", True),
    "rpe_metre_rotation": ("rotation_angle_deg", 1.0, "meters", True),
}
UNITS = {"ape_translation": "m", "ape_rotation": "deg", "rpe_step_translation": "m", "rpe_step_rotation": "deg",
         "rpe_metre_translation": "m/m", "rpe_metre_rotation": "deg/m"}
GROUND_TRUTH = "ground_truth"


@dataclass(frozen=True)
class Episode:
    """One chain of consecutive pairs: ``rows`` (n,) index the pairs (store order), ``stamps``
    (n + 1,) int64 ns of its frames, ``ground_truth`` (n + 1, 3) their poses in ``map`` (None
    when unknown)."""

    apartment: str
    episode: int
    rows: np.ndarray
    stamps: np.ndarray
    ground_truth: np.ndarray | None

    @property
    def name(self) -> str:
        return f"{self.apartment}_ep{self.episode:03d}"

    def integrate(self, deltas: np.ndarray) -> np.ndarray:
        """The poses (n + 1, 3) of this episode's pairs' ``deltas`` (all pairs, (N, 3)) from its
        ground-truth start (the origin when there is none)."""
        start = (0.0, 0.0, 0.0) if self.ground_truth is None else self.ground_truth[0]
        return integrate(np.asarray(deltas, np.float64)[self.rows], start=start)


def episodes(prev_stamps, curr_stamps, episode_ids, *, apartment: str, prev_poses=None,
             curr_poses=None) -> list[Episode]:
    """The chains of consecutive pairs, in order: a chain breaks where a pair's previous frame is
    not the pair before's current frame, or the episode id changes. Poses (N, 3) are optional
    (NaN rows count as unknown; an episode with any unknown pose has no ground truth)."""
    prev_stamps = np.asarray(prev_stamps, np.int64).reshape(-1)
    curr_stamps = np.asarray(curr_stamps, np.int64).reshape(-1)
    episode_ids = np.asarray(episode_ids).reshape(-1)
    n = len(prev_stamps)
    if n == 0:
        return []
    breaks = np.flatnonzero((prev_stamps[1:] != curr_stamps[:-1]) | (episode_ids[1:] != episode_ids[:-1])) + 1
    out = []
    for rows in np.split(np.arange(n), breaks):
        stamps = np.concatenate([prev_stamps[rows[:1]], curr_stamps[rows]])
        gt = None
        if prev_poses is not None and curr_poses is not None:
            gt = np.concatenate([np.asarray(prev_poses, np.float64)[rows[:1]],
                                 np.asarray(curr_poses, np.float64)[rows]]).reshape(-1, 3)
            if not np.isfinite(gt).all():
                gt = None
        out.append(Episode(apartment, int(episode_ids[rows[0]]), rows, stamps, gt))
    return out


def evo_trajectory(stamps_ns, poses):
    """An ``evo`` ``PoseTrajectory3D`` of planar poses (N, 3) at ``stamps_ns`` (z = 0, level)."""
    from evo.core.trajectory import PoseTrajectory3D

    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    xyz = np.column_stack([poses[:, 0], poses[:, 1], np.zeros(len(poses))])
    q = yaw_to_quaternion(poses[:, 2])                       # x, y, z, w
    return PoseTrajectory3D(positions_xyz=xyz, orientations_quat_wxyz=q[:, [3, 0, 1, 2]],
                            timestamps=np.asarray(stamps_ns, np.int64) * 1e-9)


def write_tum(path, stamps_ns, poses) -> Path:
    """A TUM trajectory file (``timestamp tx ty tz qx qy qz qw``, evo's writer, full precision)."""
    from evo.tools.file_interface import write_tum_trajectory_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_tum_trajectory_file(str(path), evo_trajectory(stamps_ns, poses))
    return path


def read_tum(path):
    """The evo trajectory of a TUM file."""
    from evo.tools.file_interface import read_tum_trajectory_file

    return read_tum_trajectory_file(str(path))


def errors(reference, estimate) -> dict[str, np.ndarray]:
    """Per-element errors of evo trajectories ``estimate`` against ``reference``, for every
    metric of ``METRICS``, after evo's time association (as its command line tools do). A
    metric with nothing to measure (an RPE over a path shorter than its delta) is empty."""
    from evo import EvoException
    from evo.core import metrics, sync
    from evo.core.units import Unit

    ref, est = sync.associate_trajectories(reference, estimate)
    out = {}
    for name, (relation, delta, unit, all_pairs) in METRICS.items():
        rel = metrics.PoseRelation[relation]
        metric = (metrics.APE(rel) if delta is None
                  else metrics.RPE(rel, delta=delta, delta_unit=Unit[unit], all_pairs=all_pairs,
                                   pairs_from_reference=True))
        try:
            metric.process_data((ref, est))
            out[name] = np.asarray(metric.error, np.float64).reshape(-1)
        except EvoException:
            out[name] = np.zeros(0)
    return out


def statistics(values: np.ndarray) -> dict[str, float | None]:
    """RMSE, mean, median and maximum of errors (None when there are none), as evo states them."""
    v = np.asarray(values, np.float64).reshape(-1)
    if not len(v):
        return {"count": 0, "rmse": None, "mean": None, "median": None, "max": None}
    return {"count": int(len(v)), "rmse": float(np.sqrt(np.mean(v**2))), "mean": float(np.mean(v)),
            "median": float(np.median(v)), "max": float(np.max(v))}


def pool(per_episode: Iterable[Mapping[str, np.ndarray]]) -> dict[str, dict]:
    """The statistics of every metric over the errors of several episodes put together."""
    per_episode = list(per_episode)
    return {name: statistics(np.concatenate([e[name] for e in per_episode]) if per_episode else np.zeros(0))
            for name in METRICS}


def path_length(poses) -> np.ndarray:
    """Distance travelled (N,) along planar poses (N, 3), from 0 at the first."""
    poses = np.asarray(poses, np.float64).reshape(-1, 3)
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    return np.concatenate([[0.0], np.cumsum(steps)])


@dataclass(frozen=True)
class EpisodeTrajectories:
    """An episode's poses per method (``ground_truth`` among them when known), its files and
    its errors (method -> metric -> per-element errors)."""

    episode: Episode
    poses: dict[str, np.ndarray]
    files: dict[str, Path]
    errors: dict[str, dict[str, np.ndarray]]


def episode_trajectories(episode: Episode, predictions: Mapping[str, np.ndarray], *,
                         folder=None) -> EpisodeTrajectories:
    """Integrate each method's ``predictions`` (N, 3) over ``episode``; with ``folder``, write
    ``folder/<method>.tum`` for each (and ``ground_truth.tum``); errors where ground truth is known."""
    poses = {}
    if episode.ground_truth is not None:
        poses[GROUND_TRUTH] = episode.ground_truth
    poses.update({m: episode.integrate(p) for m, p in predictions.items()})
    files = {}
    if folder is not None:
        files = {m: write_tum(Path(folder) / f"{m}.tum", episode.stamps, p) for m, p in poses.items()}
    errs = {}
    if episode.ground_truth is not None:
        ref = evo_trajectory(episode.stamps, episode.ground_truth)
        errs = {m: errors(ref, evo_trajectory(episode.stamps, poses[m])) for m in predictions}
    return EpisodeTrajectories(episode, poses, files, errs)


def summary_by_method(items: Iterable[EpisodeTrajectories]) -> dict[str, dict[str, dict]]:
    """method -> metric -> pooled statistics over the episodes ``items`` that have ground truth."""
    items = [t for t in items if t.errors]
    methods = list(dict.fromkeys(m for t in items for m in t.errors))
    return {m: pool(t.errors[m] for t in items if m in t.errors) for m in methods}


def summary_by_apartment(items: Iterable[EpisodeTrajectories]) -> dict[str, dict]:
    """apartment (then ``all``) -> ``{episodes, poses, methods: summary_by_method}``."""
    items = list(items)
    groups: dict[str, list] = {}
    for t in items:
        groups.setdefault(t.episode.apartment, []).append(t)
    if items:
        groups["all"] = items
    return {apt: {"episodes": len(ts), "poses": int(sum(len(t.episode.stamps) for t in ts)),
                  "methods": summary_by_method(ts)} for apt, ts in groups.items()}

