"""Tiny synthetic RGB-D episodes whose motion is visible in the images, for tests and benches.

Each frame is a window onto one random texture (colour) and a ramp (depth): a turn slides the
window sideways by a few pixels (dyaw proportional to the shift), a forward step brings the
depth closer by dx. A network can learn this in a few hundred steps; a constant cannot.
"""

from __future__ import annotations

import numpy as np

from ..types import Action, Frame, Intrinsics, Pair

PIXEL_YAW = 0.02            # radians per pixel of sideways shift
ACTIONS_P = (0.0, 0.6, 0.2, 0.2)


def synthetic_pairs(n: int, *, width: int = 32, height: int = 16, seed: int = 0, episode_length: int = 10,
                    scene: str = "synthetic") -> list[Pair]:
    """``n`` pairs in episodes of ``episode_length`` pairs; frames are ``width`` x ``height``."""
    rng = np.random.default_rng(seed)
    pad = 8
    texture = rng.integers(0, 256, size=(height, width * 4 + 2 * pad, 3), dtype=np.uint8)
    ramp = np.linspace(1.0, 4.0, height, dtype=np.float32)[:, None]
    intr = Intrinsics.from_hfov(width, height, 70.0)
    pairs, index, episode, stamp = [], 0, 0, 0
    prev = None
    offset, dist = 0, 0.0
    while len(pairs) < n:
        if prev is None or len(pairs) % episode_length == 0:
            if prev is not None:
                episode += 1
            offset, dist = int(rng.integers(pad, width * 2)), float(rng.uniform(0.0, 1.0))
            prev = _frame(texture, ramp, offset, dist, width, intr, stamp, None, scene, episode, index)
            index += 1
            stamp += 10**8
        action = Action(int(rng.choice(4, p=ACTIONS_P)))
        shift = 0
        dx = 0.0
        if action == Action.FORWARD:
            dx = float(rng.uniform(0.15, 0.3))
        elif action in (Action.LEFT, Action.RIGHT):
            shift = int(rng.integers(2, 6)) * (1 if action == Action.LEFT else -1)
        offset = int(np.clip(offset - shift, pad, width * 3))
        dist = dist + dx
        curr = _frame(texture, ramp, offset, dist, width, intr, stamp, action, scene, episode, index)
        index += 1
        stamp += 10**8
        target = np.array([dx, 0.0, shift * PIXEL_YAW], np.float64)
        pairs.append(Pair(prev=prev, curr=curr, action=action, target=target, collision=bool(rng.random() < 0.1)))
        prev = curr
    return pairs


def _frame(texture, ramp, offset, dist, width, intr, stamp, action, scene, episode, index) -> Frame:
    rgb = np.ascontiguousarray(texture[:, offset:offset + width])
    depth = np.broadcast_to(np.maximum(ramp - (dist % 1.0), 0.2), (rgb.shape[0], width)).astype(np.float32)
    return Frame(stamp=stamp, rgb=rgb, depth=depth, intrinsics=intr, action=action, scene=scene,
                 episode=episode, index=index)


def synthetic_store(n: int, *, width: int = 32, height: int = 16, seed: int = 0, **kwargs):
    """``synthetic_pairs`` as a ``PairStore`` at their own resolution."""
    from .data import PairStore

    return PairStore.from_pairs(synthetic_pairs(n, width=width, height=height, seed=seed, **kwargs),
                                width=width, height=height)


def write_synthetic_dataset(root, *, apartments: int = 2, pairs: int = 40, width: int = 32, height: int = 16,
                            seed: int = 0, episode_length: int = 10, compressed: bool = False):
    """A data set folder of ``synthetic_pairs`` bags (one per apartment), in the simulator's
    bag layout, with poses integrated from the targets and splits by episode. -> Dataset."""
    from pathlib import Path

    from ..bagio import BagWriter, write_frame, write_scene
    from ..dataset import Dataset, save_dataset, split_episodes
    from ..geometry import compose
    from ..types import ApartmentInfo

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    period = 10**8
    infos = []
    for a in range(apartments):
        apt = f"apt_{a:03d}"
        ps = synthetic_pairs(pairs, width=width, height=height, seed=seed * 1000 + a,
                             episode_length=episode_length, scene=apt)
        stamp = 10**9
        with BagWriter(root / apt) as writer:
            write_scene(writer, apt, stamp_ns=stamp - period)
            episodes, pose, last = {}, None, None
            for p in ps:
                if p.prev is not last:  # a new episode: its first frame, with no action
                    stamp += 10 * period
                    pose = np.zeros(3)
                    write_frame(writer, stamp_ns=stamp, rgb=p.prev.rgb, depth_m=p.prev.depth, period_ns=period,
                                intrinsics=p.prev.intrinsics, pose=pose, collision=False, compressed=compressed)
                stamp += period
                pose = compose(pose, p.target)
                write_frame(writer, stamp_ns=stamp, rgb=p.curr.rgb, depth_m=p.curr.depth, period_ns=period,
                            action=p.action, intrinsics=p.curr.intrinsics, pose=pose, collision=p.collision,
                            compressed=compressed)
                episodes[p.episode] = episodes.get(p.episode, 0) + 1
                last = p.curr
        sizes = [episodes[e] for e in sorted(episodes)]
        infos.append(ApartmentInfo(id=apt, bag=apt, split=split_episodes(sizes, rng), episodes=len(sizes),
                                   frames=pairs + len(sizes)))
    dataset = Dataset(root=root, apartments=tuple(infos), seed=seed, generator="cvo_ros.model.synthetic",
                      width=width, height=height)
    save_dataset(dataset)
    return dataset
