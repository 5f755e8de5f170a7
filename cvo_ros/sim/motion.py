"""The agent's motion: LoCoBot actuation noise, velocity commands, collisions without sliding.

Noise model (Habitat's PyRobot noisy actions for the LoCoBot with its proportional controller):
truncated Gaussians at +-3 sigma, sigma = sqrt(variance), scaled by a multiplier (0.5).
A step is translated in the start frame first, then rotated, as Habitat does:

- forward: ``dx = 0.25 + m * n_fwd``, ``dy = -m * n_perp`` (Habitat's perpendicular axis
  points right), ``dyaw = m * n_rot`` (Habitat's rotation sign of a zero rotation is +1);
- turn: ``dx = m * n_fwd``, ``dy = -m * n_perp``, ``dyaw = +-(30 deg + m * n_rot)``: the
  rotation noise is signed by the commanded direction, so both turns overshoot on average.

Continuous motion (``velocity_step``): the base is driven by velocity commands ``(v, w)``
held for one frame period, realised with ``VelocityNoise`` (a proportional and an additive
error per speed, a sideways slip) along an arc; the speeds of a small indoor robot.

Collisions: the agent is a disc of ``AGENT_RADIUS`` against obstacle footprints (axis-aligned
rectangles). A step whose straight path would bring the disc into an obstacle stops at the
contact (bisection on the step length); the rotation still happens; the step is flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import geometry
from ..types import FORWARD_STEP_M, TURN_STEP_RAD, Action

AGENT_RADIUS = 0.18
NOISE_MULTIPLIER = 0.5


@dataclass(frozen=True)
class Gaussian:
    mean: float
    variance: float

    @property
    def sigma(self) -> float:
        return math.sqrt(self.variance)


@dataclass(frozen=True)
class ActuationNoise:
    """Per-step noise of one kind of action: translation (forward, perpendicular) and rotation."""

    forward: Gaussian
    perpendicular: Gaussian
    rotation: Gaussian


@dataclass(frozen=True)
class VelocityNoise:
    """Actuation noise of velocity commands (standard deviations, truncated at 3 sigma): a
    proportional error on each speed, an additive one, and a sideways slip (m/s)."""

    linear_scale: float = 0.05
    linear: float = 0.005
    angular_scale: float = 0.05
    angular: float = 0.02
    lateral: float = 0.005


VELOCITY_NOISE = VelocityNoise()
# A small indoor robot (a LoCoBot / TurtleBot class base) under velocity control.
MAX_LINEAR_SPEED = 0.35   # m/s
MAX_ANGULAR_SPEED = 1.0   # rad/s
LINEAR_ACCEL = 0.7        # m/s^2
ANGULAR_ACCEL = 3.0       # rad/s^2

LINEAR_NOISE = ActuationNoise(Gaussian(0.017, 0.007), Gaussian(0.042, 0.023), Gaussian(0.031, 0.026))
ROTATIONAL_NOISE = ActuationNoise(Gaussian(0.001, 0.001), Gaussian(0.005, 0.004), Gaussian(0.043, 0.017))


def truncated_normal(rng: np.random.Generator, mean: float, sigma: float, size=None, *, bound: float = 3.0):
    """Samples of N(mean, sigma) truncated at mean +- bound * sigma (by rejection)."""
    out = rng.normal(mean, sigma, size=size)
    bad = np.abs(out - mean) > bound * sigma
    while np.any(bad):
        out = np.where(bad, rng.normal(mean, sigma, size=np.shape(out)), out)
        bad = np.abs(out - mean) > bound * sigma
    return out


def noise_model(action: Action) -> ActuationNoise:
    return LINEAR_NOISE if action == Action.FORWARD else ROTATIONAL_NOISE


def commanded_displacement(action: Action) -> np.ndarray:
    """The noiseless displacement ``(3,)`` of an action in the start frame."""
    lin, ang = action.command()
    return np.array([lin, 0.0, ang])


def noisy_displacement(action: Action, rng: np.random.Generator, *, multiplier: float = NOISE_MULTIPLIER) -> np.ndarray:
    """The displacement ``(3,)`` (dx, dy, dyaw) the agent actually makes for ``action``."""
    if action == Action.STOP:
        return np.zeros(3)
    model = noise_model(action)
    n_fwd, n_perp, n_rot = (float(truncated_normal(rng, g.mean, g.sigma)) * multiplier
                            for g in (model.forward, model.perpendicular, model.rotation))
    if action == Action.FORWARD:
        return np.array([FORWARD_STEP_M + n_fwd, -n_perp, n_rot])
    sign = 1.0 if action == Action.LEFT else -1.0
    return np.array([n_fwd, -n_perp, sign * (TURN_STEP_RAD + n_rot)])


def clearance(points, footprints: np.ndarray) -> np.ndarray:
    """Distance from each point ``(..., 2)`` to the nearest obstacle footprint, ``(...)``.

    ``footprints (N, 4)``: rows (cx, cy, hx, hy). Negative inside no obstacle is reported: the
    distance is 0 inside a footprint.
    """
    p = np.asarray(points, dtype=np.float64)[..., None, :]
    if len(footprints) == 0:
        return np.full(p.shape[:-2], np.inf)
    dx = np.maximum(np.abs(p[..., 0] - footprints[:, 0]) - footprints[:, 2], 0.0)
    dy = np.maximum(np.abs(p[..., 1] - footprints[:, 1]) - footprints[:, 3], 0.0)
    return np.sqrt(dx * dx + dy * dy).min(axis=-1)


@dataclass(frozen=True)
class StepResult:
    pose: np.ndarray       # the new base_link pose (x, y, yaw)
    intended: np.ndarray   # the noisy displacement the actuators aimed for
    collision: bool


def step(pose, action: Action, footprints: np.ndarray, rng: np.random.Generator | None, *,
         radius: float = AGENT_RADIUS, multiplier: float = NOISE_MULTIPLIER, samples: int = 8,
         iterations: int = 12) -> StepResult:
    """Move from ``pose`` by ``action`` with actuation noise (none when ``rng`` is None)."""
    d = noisy_displacement(action, rng, multiplier=multiplier) if rng is not None else commanded_displacement(action)
    return move(pose, d, footprints, radius=radius, samples=samples, iterations=iterations)


def arc_displacement(linear: float, angular: float, seconds: float) -> np.ndarray:
    """The displacement ``(3,)`` of a unicycle driven at ``linear`` m/s and ``angular`` rad/s for
    ``seconds``, in its start frame (an arc; a straight line at zero angular speed)."""
    yaw = angular * seconds
    if abs(yaw) < 1e-9:
        return np.array([linear * seconds, 0.0, yaw])
    r = linear / angular
    return np.array([r * math.sin(yaw), r * (1.0 - math.cos(yaw)), yaw])


def velocity_step(pose, command, seconds: float, footprints: np.ndarray, rng: np.random.Generator | None, *,
                  noise: VelocityNoise | None = None, radius: float = AGENT_RADIUS) -> StepResult:
    """Drive from ``pose`` for ``seconds`` at the commanded ``(linear m/s, angular rad/s)``.

    Actuation noise (none when ``rng`` is None): each speed is realised with a proportional
    error and an additive one, and the base slips sideways a little (``VelocityNoise``); the
    realised motion is an arc. Collisions as for ``step``: the translation stops at the contact.
    """
    v, w = float(command[0]), float(command[1])
    slip = 0.0
    if rng is not None:
        n = noise or VELOCITY_NOISE
        v = v * (1.0 + float(truncated_normal(rng, 0.0, n.linear_scale))) + float(truncated_normal(rng, 0.0, n.linear))
        w = w * (1.0 + float(truncated_normal(rng, 0.0, n.angular_scale))) + float(truncated_normal(rng, 0.0, n.angular))
        slip = float(truncated_normal(rng, 0.0, n.lateral)) * seconds
    d = arc_displacement(v, w, seconds)
    d[1] += slip
    return move(pose, d, footprints, radius=radius)


def move(pose, d, footprints: np.ndarray, *, radius: float = AGENT_RADIUS, samples: int = 8,
         iterations: int = 12) -> StepResult:
    """Move from ``pose`` by the displacement ``d`` (dx, dy, dyaw) in the start frame: the
    translation first (stopped at the first contact of the disc with an obstacle), then the
    rotation."""
    pose = np.asarray(pose, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    start = pose[:2]
    # Translation in the start frame, then rotation (Habitat's order).
    c, s = math.cos(pose[2]), math.sin(pose[2])
    delta = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
    ts = np.linspace(0.0, 1.0, samples + 1)[1:]
    free = clearance(start + ts[:, None] * delta, footprints) >= radius
    collision = not bool(free.all())
    t_ok = 1.0
    if collision:
        first = int(np.argmin(free))
        lo, hi = (ts[first - 1] if first > 0 else 0.0), ts[first]
        for _ in range(iterations):
            mid = (lo + hi) / 2.0
            if clearance(start + mid * delta, footprints) >= radius:
                lo = mid
            else:
                hi = mid
        t_ok = lo
    new = np.array([start[0] + t_ok * delta[0], start[1] + t_ok * delta[1], float(geometry.wrap_angle(pose[2] + d[2]))])
    return StepResult(new, d, collision)
