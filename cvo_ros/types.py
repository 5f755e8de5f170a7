"""Records shared by every module: cameras, actions, frames and training pairs.

Conventions (design.md): REP-103 body frame (x forward, y left, z up, yaw CCW); stamps are
integer nanoseconds; images are numpy arrays, RGB ``uint8 (H, W, 3)`` and depth
``float32 (H, W)`` metres with NaN for invalid pixels.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

FORWARD_STEP_M = 0.25
TURN_STEP_RAD = math.radians(30.0)


class Action(enum.IntEnum):
    """Discrete actions, with Habitat's ids."""

    STOP = 0
    FORWARD = 1
    LEFT = 2
    RIGHT = 3

    @property
    def plane_value(self) -> float:
        """The constant input plane of the action-channel model (forward 0, left -1, right +1)."""
        return {Action.STOP: 0.0, Action.FORWARD: 0.0, Action.LEFT: -1.0, Action.RIGHT: 1.0}[self]

    def command(self) -> tuple[float, float]:
        """The commanded step as (linear.x metres, angular.z radians) of a TwistStamped."""
        return {
            Action.STOP: (0.0, 0.0),
            Action.FORWARD: (FORWARD_STEP_M, 0.0),
            Action.LEFT: (0.0, TURN_STEP_RAD),
            Action.RIGHT: (0.0, -TURN_STEP_RAD),
        }[self]

    @classmethod
    def from_command(cls, linear_x: float, angular_z: float, *, eps: float = 1e-6) -> Action:
        """Classify a commanded step; a turn wins over a translation when both are given."""
        if angular_z > eps:
            return cls.LEFT
        if angular_z < -eps:
            return cls.RIGHT
        if linear_x > eps:
            return cls.FORWARD
        return cls.STOP


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of ``width`` x ``height`` pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    frame_id: str = "camera_optical"

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float, frame_id: str = "camera_optical") -> Intrinsics:
        fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(width, height, fx, fx, width / 2.0, height / 2.0, frame_id)

    def resized(self, width: int, height: int) -> Intrinsics:
        """The intrinsics of the same camera resampled to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.frame_id)

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class Frame:
    """One synchronised RGB-D frame and what happened since the previous one.

    ``action`` is the action commanded in (t(k-1), t(k)], or None when there was none (the
    frame then starts a new episode). ``pose`` is base_link in ``map`` as (x, y, yaw), when
    ground truth is known. ``scene`` is the apartment id in force; ``episode`` counts episodes
    from 0 within one stream (one bag).
    """

    stamp: int
    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: Intrinsics | None = None
    action: Action | None = None
    pose: np.ndarray | None = None
    collision: bool | None = None
    scene: str | None = None
    episode: int = 0
    index: int = 0


@dataclass(frozen=True, eq=False)
class Pair:
    """Two consecutive frames of one episode: the unit the network learns from.

    ``target`` is frame k's base_link in frame k-1's base_link, (dx, dy, dyaw), when both
    poses are known.
    """

    prev: Frame
    curr: Frame
    action: Action
    target: np.ndarray | None = None
    collision: bool = False

    @property
    def stamp(self) -> int:
        return self.curr.stamp

    @property
    def scene(self) -> str | None:
        return self.curr.scene

    @property
    def episode(self) -> int:
        return self.curr.episode


@dataclass(frozen=True)
class Split:
    """The episodes of one apartment given to training, validation and testing."""

    train: tuple[int, ...] = ()
    val: tuple[int, ...] = ()
    test: tuple[int, ...] = ()

    def of(self, episode: int) -> str | None:
        for name in ("train", "val", "test"):
            if episode in getattr(self, name):
                return name
        return None


@dataclass(frozen=True)
class ApartmentInfo:
    """One apartment of a data set, as dataset.yaml lists it."""

    id: str
    bag: str
    split: Split = field(default_factory=Split)
    episodes: int = 0
    frames: int = 0
    stats: dict = field(default_factory=dict)
