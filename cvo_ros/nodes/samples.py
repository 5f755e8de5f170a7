"""The learner's durable sample store: every frame on disk before the next one arrives.

Layout of a state directory::

    samples/003_apt_0003/f_000042.npz   one file per frame (rgb uint8, depth uint16 mm, meta)
    samples/003_apt_0003/closed         the apartment ended (a scene change followed it)
    samples/003_apt_0003/trained.json   its experience was learned: version, checkpoint, metrics
    learner/v003/                       the continual learner's state after version 3
    checkpoints/model_v003.pt           the checkpoint announced as version 3

Each file is written to a temporary name, fsynced and renamed (then the folder is fsynced), so
a kill -9 leaves either the whole frame or nothing; a restart reads the folders back and goes
on where it stopped. Depth is kept as uint16 millimetres (0 = invalid), which is what
``PairStore`` stores anyway. No ROS and no torch here.
"""

from __future__ import annotations

import io
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..types import Action, Frame

_APT = re.compile(r"^(\d{3,})_(.*)$")


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    mm = np.nan_to_num(np.asarray(depth_m, dtype=np.float32) * 1000.0, nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(np.rint(mm), 0, 65535).astype(np.uint16)


def mm_to_depth(mm: np.ndarray) -> np.ndarray:
    depth = mm.astype(np.float32) / 1000.0
    depth[mm == 0] = np.nan
    return depth


@dataclass(frozen=True)
class Apartment:
    """One apartment's folder of samples."""

    path: Path
    seq: int
    scene: str

    @property
    def closed(self) -> bool:
        return (self.path / "closed").exists()

    @property
    def trained(self) -> dict | None:
        file = self.path / "trained.json"
        return json.loads(file.read_text()) if file.exists() else None

    def frame_files(self) -> list[Path]:
        return sorted(self.path.glob("f_*.npz"))

    def __len__(self) -> int:
        return len(self.frame_files())

    def frames(self) -> list[Frame]:
        """Every stored frame, in arrival order."""
        out = []
        for file in self.frame_files():
            try:
                with np.load(file) as z:
                    action = int(z["action"])
                    pose = z["pose"]
                    collision = int(z["collision"])
                    out.append(Frame(
                        stamp=int(z["stamp"]), rgb=z["rgb"], depth=mm_to_depth(z["depth"]),
                        action=None if action < 0 else Action(action),
                        pose=None if np.any(np.isnan(pose)) else pose.astype(np.float64),
                        collision=None if collision < 0 else bool(collision),
                        scene=self.scene, episode=int(z["episode"]), index=int(z["index"])))
            except (OSError, KeyError, ValueError) as err:
                raise DatasetError(f"{file}: unreadable sample: {err}") from err
        return out

    def mark_closed(self) -> None:
        atomic_write_bytes(self.path / "closed", b"")

    def mark_trained(self, info: dict) -> None:
        atomic_write_bytes(self.path / "trained.json", json.dumps(info, indent=1).encode())


class SampleStore:
    """Appends frames of the current apartment; lists apartments; survives kill -9."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.samples = self.root / "samples"
        self.samples.mkdir(parents=True, exist_ok=True)
        self.current: Apartment | None = None
        self._next_file = 0
        self._episode_offset = 0
        self._max_episode = -1
        open_ = [a for a in self.apartments() if not a.closed]
        if open_:
            # Resume the apartment the previous run was filling; frames after a restart start a
            # new episode (the stream was interrupted), numbered after the stored ones.
            self._resume(open_[-1])
            for stale in open_[:-1]:
                stale.mark_closed()

    def apartments(self) -> list[Apartment]:
        out = []
        for path in sorted(self.samples.iterdir()):
            m = _APT.match(path.name)
            if m and path.is_dir():
                out.append(Apartment(path, int(m.group(1)), m.group(2)))
        return out

    def _resume(self, apt: Apartment) -> None:
        self.current = apt
        files = apt.frame_files()
        self._next_file = int(files[-1].stem[2:]) + 1 if files else 0
        episodes = [f.episode for f in apt.frames()] if files else []
        self._episode_offset = max(episodes) + 1 if episodes else 0
        self._max_episode = self._episode_offset - 1

    def begin(self, scene: str) -> Apartment:
        """Close the current apartment (if any) and open a new one for ``scene``."""
        self.close()
        apts = self.apartments()
        seq = apts[-1].seq + 1 if apts else 0
        safe = re.sub(r"[^A-Za-z0-9_.-]", "_", scene) or "unnamed"
        path = self.samples / f"{seq:03d}_{safe}"
        path.mkdir()
        _fsync_dir(self.samples)
        self.current = Apartment(path, seq, scene)
        self._next_file, self._episode_offset, self._max_episode = 0, 0, -1
        return self.current

    def close(self) -> Apartment | None:
        """End the current apartment; returns it (None when there was none)."""
        apt, self.current = self.current, None
        if apt is not None:
            apt.mark_closed()
        return apt

    def append(self, frame: Frame) -> Path:
        """Write one frame durably into the current apartment."""
        if self.current is None:
            raise DatasetError("no apartment open: a scene change must come before the first frame")
        episode = self._episode_offset + frame.episode
        self._max_episode = max(self._max_episode, episode)
        pose = np.full(3, np.nan) if frame.pose is None else np.asarray(frame.pose, dtype=np.float64)
        buf = io.BytesIO()
        np.savez(buf, stamp=np.int64(frame.stamp), rgb=np.ascontiguousarray(frame.rgb, dtype=np.uint8),
                 depth=depth_to_mm(frame.depth),
                 action=np.int8(-1 if frame.action is None else int(frame.action)), pose=pose,
                 collision=np.int8(-1 if frame.collision is None else int(frame.collision)),
                 episode=np.int32(episode), index=np.int64(frame.index))
        path = self.current.path / f"f_{self._next_file:06d}.npz"
        atomic_write_bytes(path, buf.getvalue())
        self._next_file += 1
        return path
