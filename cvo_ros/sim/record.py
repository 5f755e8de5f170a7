"""Episodes -> one rosbag2 per apartment, through cvo_ros.bagio, in the agreed layout.

Per frame k at stamp t_k (header stamps equal log times): the ``action`` TwistStamped at
t_k minus half a frame period (none before an episode's first frame); then at t_k:
``rgb/camera_info``, ``ground_truth/pose``, ``sim/collision`` (False on an episode's first
frame), ``depth/image``, ``rgb/image`` (or their compressed variants: jpeg colour,
compressedDepth depth). ``cvo/scene_change`` (the apartment id) comes once, before the first
frame. Under continuous motion the ``action`` message is the velocity command of the frame
period that ends at t_k, as the step it commands (linear.x = v * period metres, angular.z =
w * period radians), and the per-action statistics count it by ``episodes.command_class``.
It is the layout of ``cvo_ros.bagio.layout``, written here directly so that the
simulator can time encoding apart and choose the jpeg quality and depth encoding. Frames follow a 10 Hz clock; episodes
are separated by a gap of ``EPISODE_GAP_NS`` and no action.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from ..types import Action, Intrinsics
from .episodes import FRAME_PERIOD_S, Episode

START_NS = 1_000_000_000_000_000_000  # an arbitrary, fixed epoch: bags are reproducible
FRAME_PERIOD_NS = round(FRAME_PERIOD_S * 1e9)
EPISODE_GAP_NS = 1_000_000_000
JPEG_QUALITY = 75


@dataclass
class Timings:
    """Seconds spent per stage, to see where generation time goes: per frame (render, noise,
    encode, write) and per apartment (``setup``: layout, map, walk plan, textures and the scene
    made ready to render)."""

    render: float = 0.0
    noise: float = 0.0
    encode: float = 0.0
    write: float = 0.0
    frames: int = 0
    setup: float = 0.0
    apartments: int = 0

    def add(self, other: Timings) -> None:
        for name in ("render", "noise", "encode", "write", "frames", "setup", "apartments"):
            setattr(self, name, getattr(self, name) + getattr(other, name))

    def setup_per_apartment_s(self) -> float:
        return self.setup / max(self.apartments, 1)

    def per_frame_ms(self) -> dict[str, float]:
        n = max(self.frames, 1)
        return {k: 1e3 * getattr(self, k) / n for k in ("render", "noise", "encode", "write")}


@dataclass
class ActionStats:
    steps: int = 0
    collisions: int = 0


@dataclass
class Recording:
    """What one apartment's bag holds: episode sizes (pairs) and per-action counts."""

    frames: int = 0
    pairs_per_episode: list[int] = field(default_factory=list)
    actions: dict[str, ActionStats] = field(default_factory=lambda: {a.name.lower(): ActionStats() for a in
                                                                      (Action.FORWARD, Action.LEFT, Action.RIGHT)})
    timings: Timings = field(default_factory=Timings)


def frame_stamps(episodes: Iterable[Episode], *, start_ns: int = START_NS) -> list[np.ndarray]:
    """The stamps ``int64 (frames,)`` of each episode's frames."""
    out, t = [], start_ns
    for ep in episodes:
        stamps = t + FRAME_PERIOD_NS * np.arange(ep.frames, dtype=np.int64)
        out.append(stamps)
        t = int(stamps[-1]) + EPISODE_GAP_NS
    return out


def record_bag(path, *, scene_id: str, episodes: list[Episode], render: Callable, intrinsics: Intrinsics,
               rgb_noise: Callable | None = None, depth_noise: Callable | None = None, compressed: bool = False,
               jpeg_quality: int = JPEG_QUALITY, on_frame: Callable[[], None] | None = None,
               actions: bool = True) -> Recording:
    """Render every pose of ``episodes`` and write the bag at ``path``.

    ``actions`` False leaves out the ``action`` messages: an action-free stream, as a hand-held
    camera gives (readers pair it with ``pair_all``).

    ``render(pose) -> (rgb uint8 (H, W, 3), depth float32 (H, W))``; ``rgb_noise`` and
    ``depth_noise`` map clean images to noisy ones (None: clean, depth only clipped).
    """
    from ..bagio import BagWriter, Topics
    from ..bagio import convert as cv
    from .noise import clip_depth

    topics = Topics()
    rec = Recording()
    tm = rec.timings
    frame_id = intrinsics.frame_id
    half = FRAME_PERIOD_NS // 2
    with BagWriter(path, storage="mcap", compression="zstd") as bag:
        for e, (ep, stamps) in enumerate(zip(episodes, frame_stamps(episodes))):
            if e == 0:
                bag.write(topics.scene, cv.string_msg(scene_id), int(stamps[0]) - FRAME_PERIOD_NS)
            rec.pairs_per_episode.append(ep.frames - 1)
            for k in range(ep.frames):
                t = int(stamps[k])
                t0 = time.perf_counter()
                rgb, depth = render(ep.poses[k])
                t1 = time.perf_counter()
                rgb = rgb_noise(rgb) if rgb_noise is not None else rgb
                depth = depth_noise(depth) if depth_noise is not None else clip_depth(depth)
                t2 = time.perf_counter()
                collided = bool(ep.collisions[k - 1]) if k > 0 else False
                msgs = []
                if k > 0 and actions:
                    action = Action(int(ep.actions[k - 1]))
                    stats = rec.actions[action.name.lower()]
                    stats.steps += 1
                    stats.collisions += collided
                    if ep.commands is not None:  # a velocity command: its step over one frame period
                        msg = cv.twist_stamped_msg(*map(float, ep.commands[k - 1]), stamp_ns=t - half)
                    else:
                        msg = cv.action_msg(action, stamp_ns=t - half)
                    msgs.append((topics.action, msg, t - half))
                msgs.append((topics.camera_info, cv.camera_info_msg(intrinsics, stamp_ns=t), t))
                msgs.append((topics.pose, cv.pose_stamped_msg(ep.poses[k], stamp_ns=t, frame_id="map"), t))
                msgs.append((topics.collision, cv.bool_msg(collided), t))
                if compressed:
                    # image_transport's float-depth scheme (inverse depth, PNG): a third smaller
                    # than 16UC1 millimetres on noisy depth; depth beyond 10 m reads invalid.
                    msgs.append((topics.depth_compressed, cv.compressed_depth_msg(
                        depth, stamp_ns=t, frame_id=frame_id, encoding="32FC1"), t))
                    msgs.append((topics.rgb_compressed, cv.compressed_image_msg(
                        rgb, format="jpeg", stamp_ns=t, frame_id=frame_id, quality=jpeg_quality), t))
                else:
                    msgs.append((topics.depth, cv.image_msg(depth, encoding="32FC1", stamp_ns=t, frame_id=frame_id), t))
                    msgs.append((topics.rgb, cv.image_msg(rgb, encoding="rgb8", stamp_ns=t, frame_id=frame_id), t))
                t3 = time.perf_counter()
                for topic, msg, stamp in msgs:
                    bag.write(topic, msg, stamp)
                t4 = time.perf_counter()
                tm.render += t1 - t0
                tm.noise += t2 - t1
                tm.encode += t3 - t2
                tm.write += t4 - t3
                tm.frames += 1
                rec.frames += 1
                if on_frame is not None:
                    on_frame()
    return rec
