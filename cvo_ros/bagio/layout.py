"""The bag layout the simulator writes, in one place, so that writers and readers agree.

Per frame k at stamp t_k (header stamps equal log times): an ``action`` TwistStamped at
t_k minus half a frame period (none before an episode's first frame); then at t_k:
rgb/camera_info, ground_truth/pose, sim/collision, depth/image, rgb/image. The scene id goes
once on ``cvo/scene_change`` before the first frame. Raw or compressed images.
"""

from __future__ import annotations

import numpy as np

from ..types import Action, Intrinsics
from . import convert
from .topics import Topics


def write_scene(writer, scene_id: str, *, stamp_ns: int, topics: Topics = Topics()) -> None:
    """Announce ``scene_id`` (an apartment id) at ``stamp_ns``, before its first frame."""
    writer.write(topics.scene, convert.string_msg(scene_id), stamp_ns)


def write_frame(writer, *, stamp_ns: int, rgb: np.ndarray, depth_m: np.ndarray, period_ns: int,
                action: Action | None = None, intrinsics: Intrinsics | None = None, pose=None,
                collision: bool | None = None, topics: Topics = Topics(), compressed: bool = False,
                depth_encoding: str = "32FC1", frame_id: str | None = None) -> None:
    """Write one frame (and the action that led to it) in the simulator's layout.

    ``rgb`` is RGB ``uint8 (H, W, 3)``, ``depth_m`` ``float32 (H, W)`` metres; ``action`` None
    marks the first frame of an episode. ``compressed`` writes jpeg colour and compressedDepth
    (16UC1 PNG) instead of raw images; raw depth uses ``depth_encoding`` (32FC1 m or 16UC1 mm).
    """
    frame_id = frame_id or (intrinsics.frame_id if intrinsics is not None else "camera_optical")
    if action is not None:
        t_action = stamp_ns - period_ns // 2
        writer.write(topics.action, convert.action_msg(action, stamp_ns=t_action), t_action)
    if intrinsics is not None:
        writer.write(topics.camera_info, convert.camera_info_msg(intrinsics, stamp_ns=stamp_ns), stamp_ns)
    if pose is not None:
        writer.write(topics.pose, convert.pose_stamped_msg(pose, stamp_ns=stamp_ns), stamp_ns)
    if collision is not None:
        writer.write(topics.collision, convert.bool_msg(collision), stamp_ns)
    if compressed:
        writer.write(topics.depth_compressed,
                     convert.compressed_depth_msg(depth_m, stamp_ns=stamp_ns, frame_id=frame_id), stamp_ns)
        writer.write(topics.rgb_compressed,
                     convert.compressed_image_msg(rgb, format="jpeg", stamp_ns=stamp_ns, frame_id=frame_id), stamp_ns)
    else:
        depth = convert.metres_to_millimetres(depth_m) if depth_encoding == "16UC1" else depth_m
        writer.write(topics.depth, convert.image_msg(depth, encoding=depth_encoding, stamp_ns=stamp_ns,
                                                     frame_id=frame_id), stamp_ns)
        writer.write(topics.rgb, convert.image_msg(rgb, encoding="rgb8", stamp_ns=stamp_ns, frame_id=frame_id),
                     stamp_ns)
