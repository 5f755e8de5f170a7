"""Training samples in memory: ``PairStore`` (compact frames + pair index) and ``Batch``.

Frames are kept once, at the model resolution, as ``uint8`` RGB and ``uint16`` millimetre
depth; pairs are index arrays into them (consecutive pairs share a frame). Float tensors exist
only per batch: ``PairStore.batch`` gathers with numpy fancy indexing and converts once
(``preprocess.pack``). Augmentations (off by default) act on whole batches.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DatasetError
from ..geometry import inverse
from ..types import Action, Intrinsics, Pair
from .preprocess import pack, prepare_frame

STORE_FORMAT = 1

# Mirroring or reversing a turn exchanges left and right; other actions stay.
_SWAP_LR = np.array([Action.STOP, Action.FORWARD, Action.RIGHT, Action.LEFT], dtype=np.int8)


@dataclass
class Batch:
    """One training / evaluation batch.

    x: float (B, 8, H, W); action: long (B,); target: float (B, 3); stored: float (B, 3)
    outputs recorded for DER++ (NaN where none) or None; is_memory: bool (B,) or None;
    index: long (B,) the pairs' indices in their store (or None).
    """

    x: "torch.Tensor"  # noqa: F821 (torch is imported lazily)
    action: "torch.Tensor"  # noqa: F821
    target: "torch.Tensor"  # noqa: F821
    stored: "torch.Tensor | None" = None  # noqa: F821
    is_memory: "torch.Tensor | None" = None  # noqa: F821
    index: "torch.Tensor | None" = None  # noqa: F821

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def to(self, device) -> Batch:
        move = lambda t: None if t is None else t.to(device)  # noqa: E731
        return Batch(*(move(getattr(self, n)) for n in ("x", "action", "target", "stored", "is_memory", "index")))

    @staticmethod
    def cat(a: Batch, b: Batch) -> Batch:
        """``a`` then ``b``; optional fields missing on one side are filled (NaN / False / -1)."""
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
            return torch.full((n,), -1, dtype=torch.long, device=batch.x.device)

        out = {n: torch.cat([getattr(a, n), getattr(b, n)]) for n in ("x", "action", "target")}
        for name in ("stored", "is_memory", "index"):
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
    when known.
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

    def __post_init__(self):
        n = len(self.prev)
        for name in ("curr", "action", "target", "collision", "episode", "scene"):
            if len(getattr(self, name)) != n:
                raise DatasetError(f"PairStore: {name} has {len(getattr(self, name))} entries for {n} pairs")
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
        return int(sum(getattr(self, n).nbytes for n in ("rgb", "depth", "prev", "curr", "action", "target")))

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

    def subset(self, indices) -> PairStore:
        """The pairs at ``indices`` (in that order), with only the frames they use."""
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        prev, curr = self.prev[indices], self.curr[indices]
        used, inverse_idx = np.unique(np.concatenate([prev, curr]), return_inverse=True)
        n = len(indices)
        return PairStore(
            rgb=self.rgb[used], depth=self.depth[used],
            prev=inverse_idx[:n].astype(np.int64), curr=inverse_idx[n:].astype(np.int64),
            action=self.action[indices], target=self.target[indices], collision=self.collision[indices],
            episode=self.episode[indices], scene=self.scene[indices], intrinsics=self.intrinsics,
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
        return PairStore(
            rgb=cat("rgb"), depth=cat("depth"),
            prev=np.concatenate([s.prev + o for s, o in zip(stores, offsets)]),
            curr=np.concatenate([s.curr + o for s, o in zip(stores, offsets)]),
            action=cat("action"), target=cat("target"), collision=cat("collision"),
            episode=cat("episode"), scene=np.concatenate([s.scene.astype(str) for s in stores]),
            intrinsics=stores[0].intrinsics,
        )

    # -- batches ---------------------------------------------------------------------------
    def batch(self, indices, *, device="cpu", augment: np.random.Generator | None = None,
              mirror_p: float = 0.5, swap_p: float = 0.5) -> Batch:
        """The pairs at ``indices`` as one ``Batch``; ``augment`` (an rng) turns on the
        left-right mirror (probability ``mirror_p``) and the frame swap of turns (``swap_p``)."""
        import torch

        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        prev, curr = self.prev[indices], self.curr[indices]
        action = self.action[indices].astype(np.int64)
        target = self.target[indices].astype(np.float32)
        mirror = None
        if augment is not None and len(indices):
            turn = (action == Action.LEFT) | (action == Action.RIGHT)
            swap = turn & (augment.random(len(indices)) < swap_p)
            if swap.any():
                # The reversed pair moves by the inverse displacement, and turns the other way.
                prev, curr = np.where(swap, curr, prev), np.where(swap, prev, curr)
                target[swap] = inverse(target[swap]).astype(np.float32)
                action[swap] = _SWAP_LR[action[swap]]
            mirror = augment.random(len(indices)) < mirror_p
            if mirror.any():
                target[mirror, 1:] *= -1.0
                action[mirror] = _SWAP_LR[action[mirror]]
        x = pack(self.rgb[prev], self.depth[prev], self.rgb[curr], self.depth[curr])
        if mirror is not None and mirror.any():
            m = torch.from_numpy(np.flatnonzero(mirror))
            x[m] = x[m].flip(-1)
        batch = Batch(x=x, action=torch.from_numpy(action), target=torch.from_numpy(target),
                      index=torch.from_numpy(indices))
        return batch if str(device) == "cpu" else batch.to(device)

    # -- files -----------------------------------------------------------------------------
    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        intr = self.intrinsics
        extra = {} if intr is None else {
            "intrinsics": np.array([intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy], dtype=np.float64),
            "frame_id": np.array(intr.frame_id),
        }
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, format=np.array(STORE_FORMAT), rgb=self.rgb, depth=self.depth, prev=self.prev,
                 curr=self.curr, action=self.action, target=self.target, collision=self.collision,
                 episode=self.episode, scene=self.scene.astype(str), **extra)
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> PairStore:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as f:
                if int(f["format"]) > STORE_FORMAT:
                    raise DatasetError(f"{path}: pair store format {int(f['format'])} is newer than {STORE_FORMAT}")
                intr = None
                if "intrinsics" in f:
                    w, h, fx, fy, cx, cy = f["intrinsics"].tolist()
                    intr = Intrinsics(int(w), int(h), fx, fy, cx, cy, str(f["frame_id"]))
                return cls(rgb=f["rgb"], depth=f["depth"], prev=f["prev"], curr=f["curr"], action=f["action"],
                           target=f["target"], collision=f["collision"], episode=f["episode"],
                           scene=f["scene"], intrinsics=intr)
        except (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile) as err:
            raise DatasetError(f"{path}: not a pair store: {err}") from err


class _StoreBuilder:
    """Accumulates pairs, resizing each frame once; consecutive pairs share their frame.

    ``frames``: how many frames will come, when known; they then go straight into arrays of
    that size (stacking a list at the end holds every frame twice for a moment).
    """

    def __init__(self, *, width: int, height: int, frames: int | None = None):
        self.width, self.height = width, height
        self.count = 0
        self.rgb, self.depth = ([], []) if frames is None else (
            np.empty((frames, height, width, 3), np.uint8), np.empty((frames, height, width), np.uint16))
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
                            ("scene", pair.scene or "")):
            self.rows[name].append(value)

    def build(self) -> PairStore:
        w, h = self.width, self.height
        r = self.rows
        if isinstance(self.rgb, list):
            rgb = np.stack(self.rgb) if self.rgb else np.zeros((0, h, w, 3), np.uint8)
            depth = np.stack(self.depth) if self.depth else np.zeros((0, h, w), np.uint16)
        else:
            rgb, depth = self.rgb[:self.count], self.depth[:self.count]
        return PairStore(
            rgb=rgb, depth=depth,
            prev=np.asarray(r["prev"], np.int64), curr=np.asarray(r["curr"], np.int64),
            action=np.asarray(r["action"], np.int8),
            target=np.asarray(r["target"], np.float32).reshape(-1, 3),
            collision=np.asarray(r["collision"], bool), episode=np.asarray(r["episode"], np.int32),
            scene=np.asarray(r["scene"], dtype=str), intrinsics=self.intrinsics,
        )


def build_stores(named_pairs: Iterable[tuple[str | None, Pair]], names, *, width: int, height: int,
                 frames: Mapping[str, int] | None = None) -> dict[str, PairStore]:
    """One store per name from one pass over ``(name, pair)`` in time order (a pair named None
    goes nowhere): each frame is resized once and kept in stored form, so the pairs' full-size
    frames are never all held at once. ``frames``: each store's number of frames, when known."""
    return build_stores_at(named_pairs, names, sizes=[(width, height)], frames=frames)[(width, height)]


def build_stores_at(named_pairs: Iterable[tuple[str | None, Pair]], names, *, sizes,
                    frames: Mapping[str, int] | None = None) -> dict[tuple[int, int], dict[str, PairStore]]:
    """``build_stores`` at several resolutions ``(width, height)`` from the same one pass."""
    builders = {size: {n: _StoreBuilder(width=size[0], height=size[1], frames=None if frames is None else frames[n])
                       for n in names} for size in sizes}
    for name, pair in named_pairs:
        if name is not None:
            for by_name in builders.values():
                by_name[name].add(pair)
    return {size: {n: b.build() for n, b in by_name.items()} for size, by_name in builders.items()}


def load_apartment(dataset, apartment_id: str, *, width: int, height: int,
                   progress: bool = False) -> dict[str, PairStore]:
    """The train / val / test stores of one apartment of a data set, reading its bag once.

    ``dataset`` is a ``cvo_ros.dataset.Dataset`` or a data set folder.
    """
    return load_apartment_at(dataset, apartment_id, sizes=[(width, height)], progress=progress)[(width, height)]


def load_apartment_at(dataset, apartment_id: str, *, sizes,
                      progress: bool = False) -> dict[tuple[int, int], dict[str, PairStore]]:
    """``load_apartment`` at several resolutions ``(width, height)``, still reading the bag once."""
    from ..bagio import iter_pairs, read_frames
    from ..dataset import Dataset, load_dataset

    if not isinstance(dataset, Dataset):
        dataset = load_dataset(dataset)
    info = dataset.apartment(apartment_id)
    bag = dataset.bag_path(apartment_id)
    pairs = iter_pairs(read_frames(bag))
    if progress:
        from tqdm import tqdm

        pairs = tqdm(pairs, desc=apartment_id, unit="pair", leave=False)
    out = build_stores_at(((info.split.of(pair.episode), pair) for pair in pairs), ("train", "val", "test"),
                          sizes=list(dict.fromkeys(sizes)))
    for stores in out.values():
        for store in stores.values():
            # A bag without a scene_change message carries no scene: the apartment id is it.
            store.scene = np.where(store.scene == "", apartment_id, store.scene)
    return out


def load_apartments(dataset, apartment_ids, *, width: int, height: int, cache_dir=None,
                    progress: bool = False) -> dict[str, dict[str, PairStore]]:
    """``load_apartment`` for several apartments, optionally cached as .npz in ``cache_dir``.

    A cached store is reused only when it is newer than the apartment's bag and dataset.yaml.
    """
    from ..dataset import DATASET_FILE, Dataset, load_dataset

    if not isinstance(dataset, Dataset):
        dataset = load_dataset(dataset)
    out = {}
    for apt in apartment_ids:
        files = {}
        if cache_dir is not None:
            cache = Path(cache_dir)
            files = {n: cache / f"{apt}_{width}x{height}_{n}.npz" for n in ("train", "val", "test")}
            bag = dataset.bag_path(apt)
            sources = [dataset.root / DATASET_FILE, *(bag.rglob("*") if bag.is_dir() else [bag])]
            newest = max((p.stat().st_mtime for p in sources if p.exists()), default=0.0)
            if all(f.is_file() and f.stat().st_mtime > newest for f in files.values()):
                try:
                    out[apt] = {n: PairStore.load(f) for n, f in files.items()}
                    continue
                except DatasetError:
                    pass  # unreadable cache: rebuild it
        out[apt] = load_apartment(dataset, apt, width=width, height=height, progress=progress)
        for name, f in files.items():
            out[apt][name].save(f)
    return out
