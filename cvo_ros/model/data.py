"""Training samples: ``PairStore`` (compact frames + pair index) and ``Batch``.

Frames are kept once, at the model resolution, as ``uint8`` RGB and ``uint16`` millimetre
depth; pairs are index arrays into them (consecutive pairs share a frame). The frames are
either in memory (``ndarray``) or in shards on disk (``shards.Frames``, read a batch at a
time): the same store, the same code, whatever holds the frames. Float tensors exist only per
batch: ``PairStore.batch`` gathers the batch's frames and converts once (``preprocess.pack``).
Augmentations (off by default) act on whole batches.

``load_apartments(..., cache_dir=...)`` builds each apartment's shards once from its bag
(frame by frame, straight to disk) and opens them: memory then holds the pair index and one
batch, whatever the size of the data set.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..geometry import inverse
from ..types import Action, Intrinsics, Pair
from .preprocess import pack, prepare_frame
from .shards import (DEPTH_DTYPE, DEPTH_FILE, PAIRS_FILE, RGB_DTYPE, RGB_FILE, Frames, FrameWriter, RawFile,
                     atomic_write_bytes, concat_frames, fsync_dir, write_frames)

STORE_FORMAT = 1
SHARD_FORMAT = 1

# Mirroring or reversing a turn exchanges left and right; other actions stay.
_SWAP_LR = np.array([Action.STOP, Action.FORWARD, Action.RIGHT, Action.LEFT], dtype=np.int8)


@dataclass
class Batch:
    """One training / evaluation batch.

    x: float (B, 8, H, W); action: long (B,); target: float (B, 3); stored: float (B, 3)
    outputs recorded for DER++ (NaN where none) or None; is_memory: bool (B,) or None;
    index: long (B,) the pairs' indices in their store (or None); weight: float (B, 3) the
    loss weight of each target component, or None (all 1).
    """

    x: "torch.Tensor"  # noqa: F821 (torch is imported lazily)
    action: "torch.Tensor"  # noqa: F821
    target: "torch.Tensor"  # noqa: F821
    stored: "torch.Tensor | None" = None  # noqa: F821
    is_memory: "torch.Tensor | None" = None  # noqa: F821
    index: "torch.Tensor | None" = None  # noqa: F821
    weight: "torch.Tensor | None" = None  # noqa: F821

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def to(self, device) -> Batch:
        move = lambda t: None if t is None else t.to(device)  # noqa: E731
        return Batch(*(move(getattr(self, n)) for n in ("x", "action", "target", "stored", "is_memory", "index",
                                                        "weight")))

    @staticmethod
    def cat(a: Batch, b: Batch) -> Batch:
        """``a`` then ``b``; optional fields missing on one side are filled (NaN / False / -1 / 1)."""
        import torch

        def fill(batch, name):
            value = getattr(batch, name)
            if value is not None:
                return value
            n = len(batch)
            if name == "stored":
                return torch.full((n, 3), float("nan"), dtype=batch.target.dtype, device=batch.x.device)
            if name == "is_memory":
                return torch.zeros(n, dtype=torch.bool, device=batch.x.device)
            if name == "weight":
                return torch.ones((n, 3), dtype=batch.target.dtype, device=batch.x.device)
            return torch.full((n,), -1, dtype=torch.long, device=batch.x.device)

        out = {n: torch.cat([getattr(a, n), getattr(b, n)]) for n in ("x", "action", "target")}
        for name in ("stored", "is_memory", "index", "weight"):
            if getattr(a, name) is None and getattr(b, name) is None:
                out[name] = None
            else:
                out[name] = torch.cat([fill(a, name), fill(b, name)])
        return Batch(**out)


@dataclass
class PairStore:
    """Pairs over shared frames.

    rgb: uint8 (F, H, W, 3); depth: uint16 mm (F, H, W); prev, curr: int64 (N,) frame
    indices; action: int8 (N,); target: float32 (N, 3) (NaN where unknown); collision: bool
    (N,); episode: int32 (N,); scene: str (N,) per pair; intrinsics at the store resolution
    when known; weight: float32 (N, 3) the loss weight of each target component, or None (all
    1: ground truth; geometric labels weigh by their covariance). ``rgb`` and ``depth`` are
    ndarrays or ``shards.Frames`` (frames on disk, read a batch at a time: ``PairStore.open``);
    the pair arrays are always in memory.
    """

    rgb: np.ndarray
    depth: np.ndarray
    prev: np.ndarray
    curr: np.ndarray
    action: np.ndarray
    target: np.ndarray
    collision: np.ndarray
    episode: np.ndarray
    scene: np.ndarray
    intrinsics: Intrinsics | None = None
    weight: np.ndarray | None = None

    def __post_init__(self):
        n = len(self.prev)
        for name in ("curr", "action", "target", "collision", "episode", "scene"):
            if len(getattr(self, name)) != n:
                raise DatasetError(f"PairStore: {name} has {len(getattr(self, name))} entries for {n} pairs")
        if self.weight is not None and np.shape(self.weight) != (n, 3):
            raise DatasetError(f"PairStore: weight {np.shape(self.weight)} for {n} pairs")
        if self.rgb.shape[:3] != self.depth.shape:
            raise DatasetError(f"PairStore: rgb {self.rgb.shape} and depth {self.depth.shape} disagree")

    # -- shape ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.prev)

    @property
    def width(self) -> int:
        return int(self.rgb.shape[2])

    @property
    def height(self) -> int:
        return int(self.rgb.shape[1])

    @property
    def frames(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def scenes(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(str(s) for s in self.scene))

    @property
    def nbytes(self) -> int:
        """Bytes of frames and pair index (on disk or in memory)."""
        return int(sum(getattr(self, n).nbytes for n in ("rgb", "depth", "prev", "curr", "action", "target")))

    @property
    def resident_bytes(self) -> int:
        """Bytes this store holds in memory (frames on disk not counted)."""
        frames = sum(a.resident_bytes if isinstance(a, Frames) else a.nbytes for a in (self.rgb, self.depth))
        return int(frames + sum(getattr(self, n).nbytes for n in ("prev", "curr", "action", "target")))

    @property
    def streamed(self) -> bool:
        """Whether the frames are read from disk per batch."""
        return isinstance(self.rgb, Frames)

    # -- construction ----------------------------------------------------------------------
    @classmethod
    def empty(cls, *, width: int, height: int) -> PairStore:
        return _StoreBuilder(width=width, height=height).build()

    @classmethod
    def from_pairs(cls, pairs, *, width: int, height: int, progress: bool = False) -> PairStore:
        """Pairs (``types.Pair``, frames at any resolution) -> a store at ``width`` x ``height``."""
        builder = _StoreBuilder(width=width, height=height)
        if progress:
            from tqdm import tqdm

            pairs = tqdm(pairs, desc="pairs", unit="pair", leave=False)
        for pair in pairs:
            builder.add(pair)
        return builder.build()

    def take(self, indices) -> PairStore:
        """The pairs at ``indices`` (in that order) over the same frames: nothing is copied
        or read (a rank's share of a split, say)."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        return PairStore(
            rgb=self.rgb, depth=self.depth, prev=self.prev[indices], curr=self.curr[indices],
            action=self.action[indices], target=self.target[indices], collision=self.collision[indices],
            episode=self.episode[indices], scene=self.scene[indices], intrinsics=self.intrinsics,
            weight=None if self.weight is None else self.weight[indices],
        )

    def in_memory(self) -> PairStore:
        """This store with its frames read into memory (itself when they are already)."""
        if not self.streamed:
            return self
        return PairStore(rgb=np.asarray(self.rgb), depth=np.asarray(self.depth), prev=self.prev, curr=self.curr,
                         action=self.action, target=self.target, collision=self.collision, episode=self.episode,
                         scene=self.scene, intrinsics=self.intrinsics, weight=self.weight)

    def subset(self, indices, *, directory=None) -> PairStore:
        """The pairs at ``indices`` (in that order), with only the frames they use: read into
        memory, or with ``directory`` written there as a shard (a chunk of frames at a time,
        however many) and returned opened."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        prev, curr = self.prev[indices], self.curr[indices]
        used, inverse_idx = np.unique(np.concatenate([prev, curr]), return_inverse=True)
        n = len(indices)
        if directory is not None:
            view = self.take(indices)
            view = PairStore(rgb=self.rgb, depth=self.depth, prev=inverse_idx[:n].astype(np.int64),
                             curr=inverse_idx[n:].astype(np.int64), action=view.action, target=view.target,
                             collision=view.collision, episode=view.episode, scene=view.scene,
                             intrinsics=self.intrinsics, weight=view.weight)
            return PairStore.open(view.save_shard(directory, frames=used))
        return PairStore(
            rgb=self.rgb[used], depth=self.depth[used],
            prev=inverse_idx[:n].astype(np.int64), curr=inverse_idx[n:].astype(np.int64),
            action=self.action[indices], target=self.target[indices], collision=self.collision[indices],
            episode=self.episode[indices], scene=self.scene[indices], intrinsics=self.intrinsics,
            weight=None if self.weight is None else self.weight[indices],
        )

    @staticmethod
    def concat(stores) -> PairStore:
        stores = list(stores)
        if not stores:
            raise DatasetError("PairStore.concat: no stores")
        sizes = {(s.width, s.height) for s in stores}
        if len(sizes) != 1:
            raise DatasetError(f"PairStore.concat: stores of different resolutions {sorted(sizes)}")
        offsets = np.cumsum([0] + [s.frames for s in stores[:-1]])
        cat = lambda name: np.concatenate([getattr(s, name) for s in stores])  # noqa: E731
        # Frames on disk are joined, not read: a concatenation of shards streams as they do.
        return PairStore(
            rgb=concat_frames([s.rgb for s in stores]), depth=concat_frames([s.depth for s in stores]),
            prev=np.concatenate([s.prev + o for s, o in zip(stores, offsets)]),
            curr=np.concatenate([s.curr + o for s, o in zip(stores, offsets)]),
            action=cat("action"), target=cat("target"), collision=cat("collision"),
            episode=cat("episode"), scene=np.concatenate([s.scene.astype(str) for s in stores]),
            # An empty store (a split with no episode) knows no camera: the first that does says it.
            intrinsics=next((s.intrinsics for s in stores if s.intrinsics is not None), None),
            weight=None if all(s.weight is None for s in stores) else np.concatenate(
                [np.ones((len(s), 3), np.float32) if s.weight is None else s.weight for s in stores]),
        )

    # -- batches ---------------------------------------------------------------------------
    def batch(self, indices, *, device="cpu", augment: np.random.Generator | None = None,
              mirror_p: float = 0.5, swap_p: float = 0.5, draws: tuple | None = None) -> Batch:
        """The pairs at ``indices`` as one ``Batch``; ``augment`` (an rng) turns on the
        left-right mirror (probability ``mirror_p``) and the frame swap of turns (``swap_p``).

        ``draws``: the two uniform draws per pair (swap, mirror) that ``augment`` would make,
        made by the caller instead (``augment_draws``): a rank of a distributed run draws them
        for the whole global batch and takes its own rows, as one process would.
        """
        import torch

        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        prev, curr = self.prev[indices], self.curr[indices]
        action = self.action[indices].astype(np.int64)
        target = self.target[indices].astype(np.float32)
        # Augmentation leaves the weights alone: mirroring flips signs only, and the swap of a
        # turn (the inverse motion) mixes dx and dy by the turn's ~30 degrees at most.
        weight = None if self.weight is None else torch.from_numpy(self.weight[indices].astype(np.float32))
        mirror = None
        if draws is None and augment is not None and len(indices):
            draws = augment_draws(augment, len(indices))
        if draws is not None and len(indices):
            turn = (action == Action.LEFT) | (action == Action.RIGHT)
            swap = turn & (draws[0] < swap_p)
            if swap.any():
                # The reversed pair moves by the inverse displacement, and turns the other way.
                prev, curr = np.where(swap, curr, prev), np.where(swap, prev, curr)
                target[swap] = inverse(target[swap]).astype(np.float32)
                action[swap] = _SWAP_LR[action[swap]]
            mirror = draws[1] < mirror_p
            if mirror.any():
                target[mirror, 1:] *= -1.0
                action[mirror] = _SWAP_LR[action[mirror]]
        x = pack(self.rgb[prev], self.depth[prev], self.rgb[curr], self.depth[curr])
        if mirror is not None and mirror.any():
            m = torch.from_numpy(np.flatnonzero(mirror))
            x[m] = x[m].flip(-1)
        batch = Batch(x=x, action=torch.from_numpy(action), target=torch.from_numpy(target),
                      index=torch.from_numpy(indices), weight=weight)
        return batch if str(device) == "cpu" else batch.to(device)

    # -- files -----------------------------------------------------------------------------
    def _index(self) -> dict:
        return _index_arrays(**{n: getattr(self, n) for n in _INDEX_FIELDS})

    @classmethod
    def _from_index(cls, f, rgb, depth) -> PairStore:
        intr = None
        if "intrinsics" in f:
            w, h, fx, fy, cx, cy = f["intrinsics"].tolist()
            intr = Intrinsics(int(w), int(h), fx, fy, cx, cy, str(f["frame_id"]))
        return cls(rgb=rgb, depth=depth, prev=f["prev"], curr=f["curr"], action=f["action"], target=f["target"],
                   collision=f["collision"], episode=f["episode"], scene=f["scene"], intrinsics=intr,
                   weight=f["weight"] if "weight" in f else None)

    def save(self, path) -> Path:
        """One .npz file holding everything (frames read into it when they are on disk)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, format=np.array(STORE_FORMAT), rgb=np.asarray(self.rgb), depth=np.asarray(self.depth),
                 **self._index())
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> PairStore:
        """The store ``save`` wrote, whole in memory."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                if int(f["format"]) > STORE_FORMAT:
                    raise DatasetError(f"{path}: pair store format {int(f['format'])} is newer than {STORE_FORMAT}")
                return cls._from_index(f, f["rgb"], f["depth"])
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as err:
            raise DatasetError(f"{path}: not a pair store: {err}") from err

    def save_shard(self, directory, *, frames=None) -> Path:
        """Write the store as a shard folder (``shards``' layout) that ``open`` streams from.

        Atomic: written beside ``directory`` under a temporary name, then renamed over it.
        ``frames``: write only these frames, in this order (the pair index then refers to
        positions in it: ``subset``'s use)."""
        directory = Path(directory)
        tmp = _writing_folder(directory)
        try:
            count = write_frames(tmp / RGB_FILE, self.rgb, RGB_DTYPE, rows=frames)
            write_frames(tmp / DEPTH_FILE, self.depth, DEPTH_DTYPE, rows=frames)
            _write_shard_index(tmp, self._index(), frames=count, width=self.width, height=self.height)
            _replace_dir(tmp, directory)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return directory

    @classmethod
    def open(cls, directory) -> PairStore:
        """The shard at ``directory``: pair index in memory, frames read from disk per batch."""
        directory = Path(directory)
        try:
            with np.load(directory / PAIRS_FILE, allow_pickle=False) as f:
                if int(f["format"]) > SHARD_FORMAT:
                    raise DatasetError(f"{directory}: shard format {int(f['format'])} is newer than {SHARD_FORMAT}")
                frames, height, width = (int(v) for v in f["shape"])
                rgb = Frames([RawFile(directory / RGB_FILE, RGB_DTYPE, (frames, height, width, 3))])
                depth = Frames([RawFile(directory / DEPTH_FILE, DEPTH_DTYPE, (frames, height, width))])
                return cls._from_index(f, rgb, depth)
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as err:
            raise DatasetError(f"{directory}: not a pair store shard: {err}") from err


_INDEX_FIELDS = ("prev", "curr", "action", "target", "collision", "episode", "scene", "intrinsics", "weight")


def _index_arrays(*, prev, curr, action, target, collision, episode, scene, intrinsics, weight=None) -> dict:
    """The pair index (and intrinsics, weights) as named arrays, as both file layouts store them."""
    extra = {} if intrinsics is None else {
        "intrinsics": np.array([intrinsics.width, intrinsics.height, intrinsics.fx, intrinsics.fy, intrinsics.cx,
                                intrinsics.cy], dtype=np.float64),
        "frame_id": np.array(intrinsics.frame_id),
    }
    if weight is not None:
        extra["weight"] = np.asarray(weight, np.float32)
    return dict(prev=prev, curr=curr, action=action, target=target, collision=collision, episode=episode,
                scene=np.asarray(scene).astype(str), **extra)


def augment_draws(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The uniform draws ``PairStore.batch`` makes to augment ``n`` pairs: (swap, mirror)."""
    return rng.random(n), rng.random(n)


def _write_shard_index(directory: Path, index: dict, *, frames: int, width: int, height: int) -> None:
    tmp = directory / (PAIRS_FILE + ".tmp.npz")
    np.savez(tmp, format=np.array(SHARD_FORMAT), shape=np.array([frames, height, width], np.int64), **index)
    os.replace(tmp, directory / PAIRS_FILE)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        pass
    return True


def remove_dead_writers(folder: Path, pattern: str = ".*-*") -> None:
    """Remove the temporary folders in ``folder`` matching ``pattern`` whose writer (the
    process id their name ends in) is dead: a kill while a shard was written leaves one, as
    large as the shard, and another run's writer may be at work beside it (two runs share a cache)."""
    for path in Path(folder).glob(pattern):
        pid = path.name.rsplit("-", 1)[-1]
        if path.name.startswith((".tmp-", ".old-")) and pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(path, ignore_errors=True)


def _writing_folder(directory: Path) -> Path:
    """A fresh, empty folder of this process's beside ``directory`` to write its shard into
    (``_replace_dir`` then puts it in place), with what killed writers of it left removed."""
    directory.parent.mkdir(parents=True, exist_ok=True)
    remove_dead_writers(directory.parent, f".*-{directory.name}-*")
    tmp = directory.with_name(f".tmp-{directory.name}-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    return tmp


def _replace_dir(tmp: Path, final: Path) -> None:
    """Rename the finished folder ``tmp`` to ``final`` (an older ``final`` goes first)."""
    if final.exists():
        old = final.with_name(f".old-{final.name}-{os.getpid()}")
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, final)
    fsync_dir(final.parent)


class _StoreBuilder:
    """Accumulates pairs, resizing each frame once; consecutive pairs share their frame.

    ``frames``: how many frames will come, when known; they then go straight into arrays of
    that size (stacking a list at the end holds every frame twice for a moment).
    ``directory``: write the frames straight to a shard there instead (``build`` then returns
    the opened shard); memory holds one frame. ``scene``: the scene of pairs that name none.
    """

    def __init__(self, *, width: int, height: int, frames: int | None = None, directory=None, scene: str = ""):
        self.width, self.height = width, height
        self.count = 0
        self.scene = scene
        self.directory = None if directory is None else Path(directory)
        if self.directory is not None:
            self._tmp = _writing_folder(self.directory)
            self.rgb = FrameWriter(self._tmp / RGB_FILE, RGB_DTYPE, (height, width, 3))
            self.depth = FrameWriter(self._tmp / DEPTH_FILE, DEPTH_DTYPE, (height, width))
        elif frames is None:
            self.rgb, self.depth = [], []
        else:
            self.rgb, self.depth = np.empty((frames, height, width, 3), np.uint8), np.empty((frames, height, width), np.uint16)
        self.rows = {n: [] for n in ("prev", "curr", "action", "target", "collision", "episode", "scene")}
        self._last = None  # (Frame object, its index): only the previous pair's frame is kept
        self.intrinsics = None

    def _frame(self, frame) -> int:
        if self._last is not None and self._last[0] is frame:
            return self._last[1]
        rgb, depth = prepare_frame(frame.rgb, frame.depth, width=self.width, height=self.height)
        index = self.count
        if isinstance(self.rgb, list):
            self.rgb.append(rgb)
            self.depth.append(depth)
        elif isinstance(self.rgb, FrameWriter):
            self.rgb.write(rgb)
            self.depth.write(depth)
        elif index < len(self.rgb):
            self.rgb[index], self.depth[index] = rgb, depth
        else:
            raise DatasetError(f"PairStore: more than the {len(self.rgb)} frames announced")
        self.count += 1
        if self.intrinsics is None and frame.intrinsics is not None:
            self.intrinsics = frame.intrinsics.resized(self.width, self.height)
        self._last = (frame, index)
        return index

    def add(self, pair: Pair) -> None:
        prev = self._frame(pair.prev)
        curr = self._frame(pair.curr)
        target = np.full(3, np.nan, np.float32) if pair.target is None else np.asarray(pair.target, np.float32)
        for name, value in (("prev", prev), ("curr", curr), ("action", int(pair.action)), ("target", target),
                            ("collision", bool(pair.collision)), ("episode", int(pair.episode)),
                            ("scene", pair.scene or self.scene)):
            self.rows[name].append(value)

    def build(self) -> PairStore:
        w, h = self.width, self.height
        if isinstance(self.rgb, FrameWriter):
            self.rgb.close()
            self.depth.close()
            _write_shard_index(self._tmp, _index_arrays(**self._rows()), frames=self.count, width=w, height=h)
            _replace_dir(self._tmp, self.directory)
            return PairStore.open(self.directory)
        if isinstance(self.rgb, list):
            rgb = np.stack(self.rgb) if self.rgb else np.zeros((0, h, w, 3), np.uint8)
            depth = np.stack(self.depth) if self.depth else np.zeros((0, h, w), np.uint16)
        else:
            rgb, depth = self.rgb[:self.count], self.depth[:self.count]
        return PairStore(rgb=rgb, depth=depth, **self._rows())

    def _rows(self) -> dict:
        r = self.rows
        return dict(prev=np.asarray(r["prev"], np.int64), curr=np.asarray(r["curr"], np.int64),
                    action=np.asarray(r["action"], np.int8),
                    target=np.asarray(r["target"], np.float32).reshape(-1, 3),
                    collision=np.asarray(r["collision"], bool), episode=np.asarray(r["episode"], np.int32),
                    scene=np.asarray(r["scene"], dtype=str), intrinsics=self.intrinsics)

    def abandon(self) -> None:
        """Drop a shard being written (after an error)."""
        if self.directory is not None:
            self.rgb.close()
            self.depth.close()
            shutil.rmtree(self._tmp, ignore_errors=True)


def build_stores(named_pairs: Iterable[tuple[str | None, Pair]], names, *, width: int, height: int,
                 frames: Mapping[str, int] | None = None) -> dict[str, PairStore]:
    """One store per name from one pass over ``(name, pair)`` in time order (a pair named None
    goes nowhere): each frame is resized once and kept in stored form, so the pairs' full-size
    frames are never all held at once. ``frames``: each store's number of frames, when known."""
    return build_stores_at(named_pairs, names, sizes=[(width, height)], frames=frames)[(width, height)]


def build_stores_at(named_pairs: Iterable[tuple[str | None, Pair]], names, *, sizes,
                    frames: Mapping[str, int] | None = None, directories: Mapping | None = None,
                    scene: str = "") -> dict[tuple[int, int], dict[str, PairStore]]:
    """``build_stores`` at several resolutions ``(width, height)`` from the same one pass.

    ``directories``: ``{size: folder}``; the stores of that size are then written as shards
    ``folder/<name>`` while the pairs come (one frame in memory) and returned opened.
    ``scene``: the scene of pairs that name none."""
    directories = directories or {}
    builders = {}
    try:
        for size in sizes:
            folder = directories.get(size)
            builders[size] = {n: _StoreBuilder(width=size[0], height=size[1], scene=scene,
                                               frames=None if frames is None else frames[n],
                                               directory=None if folder is None else Path(folder) / n)
                              for n in names}
        for name, pair in named_pairs:
            if name is not None:
                for by_name in builders.values():
                    by_name[name].add(pair)
    except BaseException:
        for by_name in builders.values():
            for b in by_name.values():
                b.abandon()
        raise
    return {size: {n: b.build() for n, b in by_name.items()} for size, by_name in builders.items()}


def load_apartment(dataset, apartment_id: str, *, width: int, height: int,
                   progress: bool = False) -> dict[str, PairStore]:
    """The train / val / test stores of one apartment of a data set, reading its bag once.

    ``dataset`` is a ``cvo_ros.dataset.Dataset`` or a data set folder.
    """
    return load_apartment_at(dataset, apartment_id, sizes=[(width, height)], progress=progress)[(width, height)]


def load_apartment_at(dataset, apartment_id: str, *, sizes, progress: bool = False,
                      directories: Mapping | None = None) -> dict[tuple[int, int], dict[str, PairStore]]:
    """``load_apartment`` at several resolutions ``(width, height)``, still reading the bag once.

    ``directories``: ``{size: folder}`` to write that size's stores as shards ``folder/<split>``
    (streamed from then on) instead of holding them in memory."""
    from ..bagio import bag_pairs
    from ..dataset import Dataset, load_dataset

    if not isinstance(dataset, Dataset):
        dataset = load_dataset(dataset)
    info = dataset.apartment(apartment_id)
    bag = dataset.bag_path(apartment_id)
    pairs = bag_pairs(bag)
    if progress:
        from tqdm import tqdm

        pairs = tqdm(pairs, desc=apartment_id, unit="pair", leave=False)
    # A bag without a scene_change message carries no scene: the apartment id is it.
    return build_stores_at(((info.split.of(pair.episode), pair) for pair in pairs), SPLITS,
                           sizes=list(dict.fromkeys(sizes)), directories=directories, scene=apartment_id)


SPLITS = ("train", "val", "test")
SOURCES_FILE = "sources.json"  # beside an apartment's shards: the files they were built from


def shard_folder(cache_dir, apartment_id: str, *, width: int, height: int) -> Path:
    """Where ``load_apartments`` keeps an apartment's shards (one folder per split inside)."""
    return Path(cache_dir) / f"{apartment_id}_{width}x{height}"


def load_apartments(dataset, apartment_ids, *, width: int, height: int, cache_dir=None,
                    progress: bool = False, in_memory: bool = False) -> dict[str, dict[str, PairStore]]:
    """``load_apartment`` for several apartments; with ``cache_dir``, streamed from shards.

    With ``cache_dir`` each apartment's splits are written once as shards under
    ``shard_folder(cache_dir, apt, ...)`` (straight from the bag, a frame at a time) and
    opened: the stores returned hold their pair index, not their frames. A shard is reused
    only when the apartment's bag and dataset.yaml are what it was built from (each file's
    path, size and modification time, as recorded beside it: a copy that keeps older times,
    ``cp -p`` or ``rsync -a``, is no longer taken for the old bag). ``in_memory`` reads the
    shards' frames into memory (small runs that want the fastest random access).
    """
    from ..dataset import DATASET_FILE, Dataset, load_dataset

    if not isinstance(dataset, Dataset):
        dataset = load_dataset(dataset)
    out = {}
    for apt in apartment_ids:
        if cache_dir is None:
            out[apt] = load_apartment(dataset, apt, width=width, height=height, progress=progress)
            continue
        folder = shard_folder(cache_dir, apt, width=width, height=height)
        bag = dataset.bag_path(apt)
        sources = [dataset.root / DATASET_FILE, *(bag.rglob("*") if bag.is_dir() else [bag])]
        built_from = [[str(p.resolve()), s.st_size, s.st_mtime_ns] for p in sorted(sources) if p.is_file()
                      for s in [p.stat()]]
        record = folder / SOURCES_FILE
        stores = None
        if record.is_file() and json.loads(record.read_text()) == built_from:
            try:
                stores = {n: PairStore.open(folder / n) for n in SPLITS}
            except DatasetError:
                stores = None  # unreadable shard: rebuild it
        if stores is None:
            record.unlink(missing_ok=True)
            stores = load_apartment_at(dataset, apt, sizes=[(width, height)], progress=progress,
                                       directories={(width, height): folder})[(width, height)]
            atomic_write_bytes(record, json.dumps(built_from).encode())
        out[apt] = {n: s.in_memory() for n, s in stores.items()} if in_memory else stores
    return out
