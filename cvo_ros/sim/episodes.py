"""Episodes: the oracle walks from random starts to random goals, every step kept.

An episode is a pose per frame, ``poses (n + 1, 3)``, and what happened between frames:
``actions (n,)`` and ``collisions (n,)`` (and, under continuous motion, the velocity commands
``commands (n, 2)``). The follower's STOP ends an episode without a
frame. An episode also ends when the agent is stuck (several collisions in a few steps) or
after ``max_steps``. Episodes are drawn until the apartment has ``frames`` frames; the last
one is cut to fit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import geometry
from ..errors import SimError
from ..types import FORWARD_STEP_M, TURN_STEP_RAD, Action
from .motion import (AGENT_RADIUS, ANGULAR_ACCEL, LINEAR_ACCEL, MAX_ANGULAR_SPEED, MAX_LINEAR_SPEED,
                     NOISE_MULTIPLIER, step, velocity_step)
from .planner import GOAL_RADIUS, RECOVERY_MARGIN, Follower, OccupancyGrid
from .scenes import Apartment

MIN_GOAL_M = 2.5
MAX_GOAL_M = 10.0
MAX_STEPS = 90
STUCK_COLLISIONS = 4      # this many collisions within STUCK_WINDOW steps end an episode
STUCK_WINDOW = 8
MOTIONS = ("discrete", "continuous", "handheld")
FRAME_PERIOD_S = 0.1          # continuous motion: one command per frame of the 10 Hz recording
MAX_CONTINUOUS_FRAMES = 300   # 30 s
HEADING_GAIN = 2.0            # rad/s of angular speed per radian of heading error


@dataclass(frozen=True, eq=False)
class Episode:
    poses: np.ndarray       # float64 (n + 1, 3): base_link in map per frame
    actions: np.ndarray     # int8 (n,): the action between frame k-1 and k
    collisions: np.ndarray  # bool (n,)
    goal: np.ndarray        # (2,)
    intended: np.ndarray    # float64 (n, 3): the noisy displacement each step aimed for
    # Continuous motion: float64 (n, 2), the commanded (linear.x m, angular.z rad) of each frame
    # period (velocity x period), as the `action` TwistStamped carries it; `actions` then only
    # classify the commands for the statistics (``command_class``). None: discrete steps.
    commands: np.ndarray | None = None

    @property
    def frames(self) -> int:
        return len(self.poses)

    def truncated(self, frames: int) -> Episode:
        return Episode(self.poses[:frames], self.actions[:frames - 1], self.collisions[:frames - 1], self.goal,
                       self.intended[:frames - 1], None if self.commands is None else self.commands[:frames - 1])


def walk(grid: OccupancyGrid, follower: Follower, start, rng: np.random.Generator | None, *,
         max_steps: int = MAX_STEPS, multiplier: float = NOISE_MULTIPLIER, radius: float = AGENT_RADIUS) -> Episode:
    """One episode from ``start`` (x, y, yaw) to the follower's goal; ``rng`` None: no actuation noise."""
    pose = np.asarray(start, dtype=np.float64)
    poses, actions, collisions, intended = [pose], [], [], []
    # After a collision the follower keeps further off obstacles until a forward step succeeds
    # (else it would turn away, turn back and push into the same corner forever).
    recovering = False
    for _ in range(max_steps):
        action = follower.next_action(pose, collided=recovering)
        if action == Action.STOP:
            break
        result = step(pose, action, grid.footprints, rng, radius=radius, multiplier=multiplier)
        pose = result.pose
        poses.append(pose)
        actions.append(int(action))
        collisions.append(result.collision)
        intended.append(result.intended)
        if result.collision:
            recovering = True
        elif action == Action.FORWARD:
            recovering = False
        if sum(collisions[-STUCK_WINDOW:]) >= STUCK_COLLISIONS:
            break
    return Episode(np.array(poses), np.array(actions, dtype=np.int8), np.array(collisions, dtype=bool), follower.goal,
                   np.array(intended, dtype=np.float64).reshape(-1, 3))


def command_class(linear_m: float, angular_rad: float) -> Action:
    """How a continuous command counts in the per-action statistics: a turn (LEFT / RIGHT) when
    its rotation is the larger part of it measured in discrete steps (30 degrees against
    0.25 m), FORWARD otherwise. For the statistics table only: readers see the twist itself."""
    if abs(angular_rad) / TURN_STEP_RAD > abs(linear_m) / FORWARD_STEP_M:
        return Action.LEFT if angular_rad > 0 else Action.RIGHT
    return Action.FORWARD


def _approach(value: float, target: float, step: float) -> float:
    return value + float(np.clip(target - value, -step, step))


def drive(grid: OccupancyGrid, follower: Follower, start, rng: np.random.Generator | None, *,
          period_s: float = FRAME_PERIOD_S, max_frames: int = MAX_CONTINUOUS_FRAMES,
          radius: float = AGENT_RADIUS) -> Episode:
    """One episode under velocity control, a command per frame period, from ``start`` to the
    follower's goal; ``rng`` None: no actuation noise.

    The controller steers at the follower's look-ahead point: angular speed proportional to the
    heading error, linear speed falling with it (none beyond 60 degrees) and near the goal,
    both within the robot's speed and acceleration limits. A collision stops the base (its
    speed drops to zero) and the follower keeps further off until it moves freely again.
    """
    pose = np.asarray(start, dtype=np.float64)
    poses, actions, collisions, intended, commands = [pose], [], [], [], []
    v = w = 0.0
    recovering = False
    for _ in range(max_frames - 1):
        xy = pose[:2]
        to_goal = float(np.linalg.norm(follower.goal - xy))
        if to_goal < GOAL_RADIUS:
            break
        target = follower.target(xy, inflate=RECOVERY_MARGIN if recovering else 0.0)
        if target is None:
            target = follower.target(xy, inflate=0.0)
        if target is None:
            break
        err = float(geometry.wrap_angle(math.atan2(target[1] - xy[1], target[0] - xy[0]) - pose[2]))
        w_goal = float(np.clip(HEADING_GAIN * err, -MAX_ANGULAR_SPEED, MAX_ANGULAR_SPEED))
        v_goal = MAX_LINEAR_SPEED * max(0.0, math.cos(err)) ** 2 if abs(err) < math.radians(60.0) else 0.0
        v_goal = min(v_goal, 0.8 * to_goal + 0.05)
        v = _approach(v, v_goal, LINEAR_ACCEL * period_s)
        w = _approach(w, w_goal, ANGULAR_ACCEL * period_s)
        result = velocity_step(pose, (v, w), period_s, grid.footprints, rng, radius=radius)
        pose = result.pose
        poses.append(pose)
        commands.append((v * period_s, w * period_s))
        actions.append(int(command_class(v * period_s, w * period_s)))
        collisions.append(result.collision)
        intended.append(result.intended)
        if result.collision:
            v, recovering = 0.0, True
        elif v > 0.5 * MAX_LINEAR_SPEED:
            recovering = False
        if sum(collisions[-STUCK_WINDOW * 3:]) >= STUCK_COLLISIONS * 3:
            break
    return Episode(np.array(poses), np.array(actions, dtype=np.int8), np.array(collisions, dtype=bool), follower.goal,
                   np.array(intended, dtype=np.float64).reshape(-1, 3), np.array(commands, np.float64).reshape(-1, 2))


def plan_episodes(apartment: Apartment, rng: np.random.Generator, *, frames: int, noise: bool = True,
                  min_frames: int = 8, motion: str = "discrete") -> list[Episode]:
    """Episodes in ``apartment`` adding up to exactly ``frames`` frames.

    ``noise`` False walks with exact actions (the geometry tests use it). Episodes shorter
    than ``min_frames`` (start next to the goal) are drawn again. ``motion`` "discrete": the
    oracle's 0.25 m / 30 degree steps (``walk``); "continuous": velocity commands at the frame
    rate (``drive``); "handheld": the walk in a hand-held camera's sub-steps (``subdivided``).
    """
    if motion not in MOTIONS:
        raise SimError(f"unknown motion {motion!r} (known: {', '.join(MOTIONS)})")
    grid = OccupancyGrid.build(apartment.footprints, apartment.size)
    reachable = np.argwhere(grid.largest_component())
    if len(reachable) < 20:
        raise SimError(f"{apartment.id}: too little free space ({len(reachable)} cells)")
    episodes: list[Episode] = []
    total, attempts = 0, 0
    while total < frames:
        attempts += 1
        if attempts > 50 + 10 * frames:
            raise SimError(f"{apartment.id}: cannot draw episodes ({total} of {frames} frames)")
        goal_cell = tuple(reachable[rng.integers(len(reachable))])
        follower = Follower(grid, grid.centre(goal_cell))
        # A start at a reasonable path length from the goal.
        geo = follower.field[reachable[:, 0], reachable[:, 1]]
        ok = np.flatnonzero((geo >= MIN_GOAL_M) & (geo <= MAX_GOAL_M))
        if len(ok) == 0:
            continue
        start_cell = reachable[ok[rng.integers(len(ok))]]
        xy = grid.centre(start_cell) + rng.uniform(-0.3, 0.3, 2) * grid.resolution
        start = np.array([xy[0], xy[1], rng.uniform(-np.pi, np.pi)])
        if motion == "continuous":
            episode = drive(grid, follower, start, rng if noise else None)
        else:
            episode = walk(grid, follower, start, rng if noise else None)
            if motion == "handheld":  # a clip as long as a walk's steps: data sets split by episode
                episode = subdivided(episode)
                episode = episode.truncated(min(episode.frames, MAX_STEPS))
        if episode.frames < min(min_frames, frames - total):
            continue
        if total + episode.frames > frames:
            episode = episode.truncated(frames - total)
        if frames - total - episode.frames == 1:
            # A one-frame remainder would make an episode without a pair: give it to this one.
            episode = episode.truncated(episode.frames - 1) if episode.frames > 2 else episode
        episodes.append(episode)
        total += episode.frames
    return episodes


def subdivided(episode: Episode, *, step_m: float = 0.025, step_rad: float = 0.0175) -> Episode:
    """The same walk seen at a higher frame rate: each step split into equal sub-steps of at
    most ``step_m`` and ``step_rad`` (about 2.5 cm and 1 degree, a hand-held camera's motion
    between frames), interpolated in the previous pose's frame. The sub-steps carry the step's
    action and collision flag; a stream without actions is what they are made for."""
    from ..geometry import compose, relative

    poses, actions, collisions, intended = [episode.poses[0]], [], [], []
    for k in range(episode.frames - 1):
        a, b = episode.poses[k], episode.poses[k + 1]
        d = relative(a, b)
        n = max(int(np.ceil(max(np.hypot(d[0], d[1]) / step_m, abs(d[2]) / step_rad))), 1)
        for j in range(1, n + 1):
            poses.append(compose(a, d * (j / n)))
            actions.append(episode.actions[k])
            collisions.append(episode.collisions[k])
            intended.append(d / n)
    return Episode(np.array(poses), np.array(actions, np.int8), np.array(collisions, bool), episode.goal,
                   np.array(intended, np.float64).reshape(-1, 3))
