"""Shortest paths on free space and the oracle follower that walks them.

``OccupancyGrid`` marks a cell free when its centre is at least the agent's radius (plus a
margin) from every obstacle footprint. ``distance_field`` is the 8-connected shortest-path
distance of every free cell to a goal (a vectorised Bellman-Ford wavefront: numpy only, no
scipy here). ``Follower`` is the oracle: at each step it looks for the free cell, within a
short look-ahead and in straight line of sight, that is closest to the goal along the grid;
it turns when the heading error to it exceeds 15 degrees, else steps forward, and stops at
the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SimError
from ..types import Action
from .motion import AGENT_RADIUS, clearance

RESOLUTION = 0.1
TURN_THRESHOLD = math.radians(15.0)
GOAL_RADIUS = 0.25
LOOKAHEAD = 0.7
# Clearance beyond the radius that a straight line to the look-ahead target must keep; after
# a collision the follower keeps further off, so that it does not push into the same corner.
LOS_MARGIN = 0.0
RECOVERY_MARGIN = 0.15

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Free cells ``bool (rows, cols)``; cell (i, j) has centre (x0 + (j + .5) r, y0 + (i + .5) r)."""

    free: np.ndarray
    x0: float
    y0: float
    resolution: float
    footprints: np.ndarray

    @classmethod
    def build(cls, footprints: np.ndarray, size: tuple[float, float], *, radius: float = AGENT_RADIUS,
              margin: float = 0.05, resolution: float = RESOLUTION) -> OccupancyGrid:
        cols, rows = int(math.ceil(size[0] / resolution)), int(math.ceil(size[1] / resolution))
        centres = cls._centres(rows, cols, 0.0, 0.0, resolution)
        free = clearance(centres, footprints) >= radius + margin
        return cls(free, 0.0, 0.0, resolution, footprints)

    @staticmethod
    def _centres(rows, cols, x0, y0, r) -> np.ndarray:
        jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
        return np.stack([x0 + (jj + 0.5) * r, y0 + (ii + 0.5) * r], axis=-1)

    def centre(self, cell) -> np.ndarray:
        i, j = cell
        return np.array([self.x0 + (j + 0.5) * self.resolution, self.y0 + (i + 0.5) * self.resolution])

    def cell(self, xy) -> tuple[int, int]:
        j = int(np.clip((xy[0] - self.x0) // self.resolution, 0, self.free.shape[1] - 1))
        i = int(np.clip((xy[1] - self.y0) // self.resolution, 0, self.free.shape[0] - 1))
        return i, j

    def largest_component(self) -> np.ndarray:
        """The free cells ``bool (rows, cols)`` of the largest 8-connected region (of equal
        largest ones, the first in row-major order)."""
        import cv2

        count, labels = cv2.connectedComponents(self.free.astype(np.uint8), connectivity=8)
        sizes = np.bincount(labels.ravel(), minlength=count)
        sizes[0] = 0  # label 0: the occupied cells
        if not sizes.max():
            raise SimError("the apartment has no free space for the agent")
        flat = labels.ravel()
        largest = np.flatnonzero(sizes == sizes.max())
        best = flat[np.flatnonzero(np.isin(flat, largest))[0]]
        return labels == best


def distance_field(free: np.ndarray, goal: tuple[int, int], *, resolution: float = RESOLUTION) -> np.ndarray:
    """Shortest 8-connected path length (metres) from every cell to ``goal``; inf where unreachable."""
    if not free[goal]:
        raise SimError(f"goal cell {goal} is not free")
    rows, cols = free.shape
    big = np.inf
    dist = np.full((rows + 2, cols + 2), big)  # an unreachable border: shifts need no bounds checks
    dist[goal[0] + 1, goal[1] + 1] = 0.0
    steps = [(di, dj, resolution * math.hypot(di, dj)) for di, dj in _NEIGHBOURS]
    inner = dist[1:-1, 1:-1]
    for _ in range(rows * cols):
        best = inner.copy()
        for di, dj, w in steps:
            np.minimum(best, dist[1 + di:rows + 1 + di, 1 + dj:cols + 1 + dj] + w, out=best)
        best[~free] = big
        if np.array_equal(best, inner):
            break
        inner[:] = best
    return inner.copy()


class Follower:
    """The oracle that walks from wherever the agent is to ``goal`` (x, y)."""

    def __init__(self, grid: OccupancyGrid, goal, *, radius: float = AGENT_RADIUS, margin: float = LOS_MARGIN,
                 recovery_margin: float = RECOVERY_MARGIN):
        self.margin, self.recovery_margin = margin, recovery_margin
        self.grid = grid
        self.goal = np.asarray(goal, dtype=np.float64)
        self.radius = radius
        self.field = distance_field(grid.free, grid.cell(self.goal), resolution=grid.resolution)
        reach = int(math.ceil(LOOKAHEAD / grid.resolution))
        di, dj = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1), indexing="ij")
        keep = np.hypot(di, dj) * grid.resolution <= LOOKAHEAD
        self._offsets = np.stack([di[keep], dj[keep]], axis=-1)

    def geodesic(self, xy) -> float:
        return float(self.field[self.grid.cell(xy)])

    def target(self, xy, *, inflate: float = LOS_MARGIN) -> np.ndarray | None:
        """The point to head for: the cell nearest the goal in line of sight within LOOKAHEAD."""
        xy = np.asarray(xy, dtype=np.float64)
        if np.linalg.norm(self.goal - xy) <= LOOKAHEAD and self._visible(xy, self.goal[None], inflate)[0]:
            return self.goal
        cells = np.asarray(self.grid.cell(xy)) + self._offsets
        rows, cols = self.grid.free.shape
        ok = (cells[:, 0] >= 0) & (cells[:, 0] < rows) & (cells[:, 1] >= 0) & (cells[:, 1] < cols)
        cells = cells[ok]
        values = self.field[cells[:, 0], cells[:, 1]]
        finite = np.isfinite(values)
        cells, values = cells[finite], values[finite]
        if len(cells) == 0:
            return None
        order = np.argsort(values, kind="stable")
        centres = self.grid.x0 + (cells[order][:, ::-1] + 0.5) * self.grid.resolution
        for chunk in range(0, len(order), 16):
            pts = centres[chunk:chunk + 16]
            vis = self._visible(xy, pts, inflate)
            if vis.any():
                return pts[int(np.argmax(vis))]
        return None

    def _visible(self, xy, points, inflate) -> np.ndarray:
        """Whether the agent can go straight from ``xy`` to each of ``points (M, 2)``.

        The path keeps ``radius + inflate`` from obstacles, the margin growing over its first
        0.3 m: an agent that stopped at contact can still see its way out.
        """
        ts = np.linspace(0.0, 1.0, 7)[1:]
        offsets = points[:, None, :] - xy
        path = xy + ts[None, :, None] * offsets
        along = ts[None, :] * np.linalg.norm(offsets[:, 0, :], axis=-1)[:, None]  # (M, 6)
        need = self.radius + inflate * np.minimum(1.0, along / 0.3) - 1e-9
        return (clearance(path, self.grid.footprints) >= need).all(axis=1)

    def next_action(self, pose, *, collided: bool = False) -> Action:
        """The oracle's action at ``pose`` (x, y, yaw); after a collision it keeps further off."""
        xy = np.asarray(pose[:2], dtype=np.float64)
        if np.linalg.norm(self.goal - xy) < GOAL_RADIUS:
            return Action.STOP
        target = self.target(xy, inflate=self.recovery_margin if collided else self.margin)
        if target is None:
            target = self.target(xy, inflate=0.0)
        if target is None:
            return Action.STOP  # lost: nowhere in sight leads on
        heading = math.atan2(target[1] - xy[1], target[0] - xy[0])
        err = (heading - pose[2] + math.pi) % (2 * math.pi) - math.pi
        if abs(err) > TURN_THRESHOLD:
            return Action.LEFT if err > 0 else Action.RIGHT
        return Action.FORWARD
