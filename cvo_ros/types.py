"""Records shared by every module: cameras, actions, frames and training pairs.

Conventions: REP-103 body frame (x forward, y left, z up, yaw CCW); stamps are integer
nanoseconds; images are numpy arrays, RGB ``uint8 (H, W, 3)`` and depth ``float32 (H, W)``
metres with NaN for invalid pixels. Depth is stored and sent compactly as REP-118 16UC1
``uint16`` millimetres with 0 for invalid pixels: ``metres_to_millimetres`` and
``millimetres_to_metres`` are the one conversion between the two.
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

    def command(self) -> tuple[float, float]:
        """The commanded step as (linear.x metres, angular.z radians) of a TwistStamped."""
        return {
            Action.STOP: (0.0, 0.0),
            Action.FORWARD: (FORWARD_STEP_M, 0.0),
            Action.LEFT: (0.0, TURN_STEP_RAD),
            Action.RIGHT: (0.0, -TURN_STEP_RAD),
        }[self]

    @classmethod
    def from_command(cls, linear_x: float, angular_z: float, *, eps: float = 1e-6,
                     tolerance: float = 0.2) -> Action:
        """The discrete step a command (linear.x metres, angular.z radians) is, or STOP.

        A command within ``tolerance`` (relative) of a step's size on its axis, and within
        ``eps`` of zero on the other, is that step: forward 0.25 m, a turn of 30 degrees
        left or right; (0, 0) is STOP. Any other command, such as the step per frame of a
        velocity command (``cvo sim --motion continuous``), is no discrete step: it maps to
        STOP, which is 'no action' for the network's action input (the plane's 0, the
        embedding's id 0) and for the per-action dead reckoning. The pair is still formed: a
        command came, so the frames are one episode.
        """
        def near(value: float, step: float) -> bool:
            return abs(abs(value) - step) <= tolerance * step

        if abs(linear_x) <= eps and near(angular_z, TURN_STEP_RAD):
            return cls.LEFT if angular_z > 0 else cls.RIGHT
        if abs(angular_z) <= eps and linear_x > 0 and near(linear_x, FORWARD_STEP_M):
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


def metres_to_millimetres(depth_m) -> np.ndarray:
    """float metres -> ``uint16`` millimetres: rounded half to even, saturating at 65535 (65.5 m);
    NaN, infinite and non-positive depths, and those under half a millimetre, become 0 (invalid)."""
    d = np.asarray(depth_m, dtype=np.float32)
    mm = np.rint(np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0) * np.float32(1000.0))
    return np.clip(mm, 0, 65535).astype(np.uint16)


def millimetres_to_metres(depth_mm) -> np.ndarray:
    """``uint16`` millimetres -> ``float32`` metres, 0 (invalid) -> NaN."""
    mm = np.asarray(depth_mm)
    metres = mm.astype(np.float32) / np.float32(1000.0)
    metres[mm == 0] = np.nan
    return metres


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
    style: str = ""  # the simulator's visual style of the apartment ("" when unknown)
