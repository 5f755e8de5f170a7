"""Frames on disk: the shards a ``PairStore`` streams its images from.

A shard is a folder that ``PairStore.save_shard`` / the store builder write once and
``PairStore.open`` reads back::

    rgb.u8      uint8 (F, H, W, 3), C order, no header
    depth.u16   little-endian uint16 millimetres (F, H, W), no header
    pairs.npz   format, shape, prev, curr, action, target, collision, episode, scene [, intrinsics]

The frames of an open shard are a ``Frames`` object: indexed like an (F, ...) array
(``frames[indices]`` returns an ``ndarray`` of just those frames), it reads the rows it is
asked for with ``os.preadv`` and holds nothing. It is not ``np.memmap`` on purpose: the pages
of a mapping count in the process's resident set once touched and stay there until the
kernel is short of memory, so one shuffled epoch over a mapped data set grows the RSS to the
data set's size; ``pread`` goes through the page cache, which the kernel drops as it likes,
and the process holds only the batch it asked for. ``Frames`` also joins pieces (shards and
in-memory arrays) into one index space, so that the shards of many apartments concatenate
without a copy and a batch shuffled across all of them reads only its own rows.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import DatasetError

RGB_FILE, DEPTH_FILE, PAIRS_FILE = "rgb.u8", "depth.u16", "pairs.npz"
RGB_DTYPE, DEPTH_DTYPE = np.dtype(np.uint8), np.dtype("<u2")


class RawFile:
    """A header-less C-order (F, ...) array of ``dtype`` in a file, read row by row."""

    def __init__(self, path, dtype, shape):
        self._fd, self._pid = None, None   # first: __del__ runs even when the size check below raises
        self.path = Path(path)
        self.dtype = np.dtype(dtype)
        self.shape = tuple(int(s) for s in shape)
        self.row_bytes = int(np.prod(self.shape[1:], dtype=np.int64)) * self.dtype.itemsize
        size = self.path.stat().st_size if self.path.exists() else -1
        if size != self.row_bytes * self.shape[0]:
            raise DatasetError(f"{self.path}: {size} bytes, expected {self.row_bytes * self.shape[0]} "
                               f"for {self.shape} {self.dtype}")

    def _descriptor(self) -> int:
        # A forked child (a data loader worker, a spawned rank) opens its own descriptor.
        if self._fd is None or self._pid != os.getpid():
            self._fd, self._pid = os.open(self.path, os.O_RDONLY), os.getpid()
        return self._fd

    def read_into(self, rows: np.ndarray, out: np.ndarray, positions: np.ndarray) -> None:
        """``out[positions[i]] = self[rows[i]]``; runs of consecutive rows and positions are
        read with one call."""
        fd = self._descriptor()
        n = len(rows)
        if n == 0:
            return
        # A run breaks wherever the next row or the next position is not the following one.
        breaks = np.flatnonzero((np.diff(rows) != 1) | (np.diff(positions) != 1)) + 1
        for lo, hi in zip(np.concatenate([[0], breaks]), np.concatenate([breaks, [n]])):
            p0 = int(positions[lo])
            view = memoryview(out[p0:p0 + (hi - lo)]).cast("B")
            start, done = int(rows[lo]) * self.row_bytes, 0
            while done < len(view):  # Linux reads at most 2 GiB - 4 KiB a call
                got = os.preadv(fd, [view[done:]], start + done)
                if got == 0:
                    raise DatasetError(f"{self.path}: short read ({done} of {len(view)} bytes): file changed?")
                done += got

    def close(self) -> None:
        if self._fd is not None and self._pid == os.getpid():
            os.close(self._fd)
        self._fd = None

    def __del__(self):
        try:
            self.close()
        except OSError:
            pass

    def __getstate__(self):
        return {"path": self.path, "dtype": self.dtype, "shape": self.shape, "row_bytes": self.row_bytes}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._fd, self._pid = None, None


class Frames:
    """Pieces (``RawFile``s on disk, ``ndarray``s in memory) of the same dtype and frame shape,
    indexed as one (F, ...) array: ``frames[i]``, ``frames[a:b]``, ``frames[int array]`` return
    ndarrays; ``np.asarray(frames)`` reads them all."""

    def __init__(self, parts):
        parts = [p.parts if isinstance(p, Frames) else [p] for p in parts]
        self.parts = [p for group in parts for p in group]
        if not self.parts:
            raise DatasetError("Frames: no parts")
        first = self.parts[0]
        self.dtype = np.dtype(first.dtype)
        tails = {tuple(p.shape[1:]) for p in self.parts}
        if len(tails) != 1 or any(np.dtype(p.dtype) != self.dtype for p in self.parts):
            raise DatasetError(f"Frames: parts of different shapes {sorted(tails)} or dtypes")
        counts = [int(p.shape[0]) for p in self.parts]
        self.starts = np.cumsum([0] + counts)
        self.shape = (int(self.starts[-1]), *first.shape[1:])

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) * self.dtype.itemsize

    @property
    def resident_bytes(self) -> int:
        """Bytes held in memory (the in-memory parts)."""
        return int(sum(p.nbytes for p in self.parts if isinstance(p, np.ndarray)))

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key) -> np.ndarray:
        if isinstance(key, (int, np.integer)):
            return self[np.array([int(key)])][0]
        if isinstance(key, slice):
            idx = np.arange(*key.indices(len(self)), dtype=np.int64)
        else:
            idx = np.asarray(key)
            if idx.dtype == bool:
                idx = np.flatnonzero(idx)
            idx = idx.astype(np.int64).reshape(-1)
        n = len(self)
        if len(idx) and (idx.min() < -n or idx.max() >= n):
            raise IndexError(f"index out of range for {n} frames")
        idx = np.where(idx < 0, idx + n, idx)
        out = np.empty((len(idx), *self.shape[1:]), self.dtype)
        which = np.searchsorted(self.starts, idx, side="right") - 1
        for p in np.unique(which):
            positions = np.flatnonzero(which == p)
            rows = idx[positions] - self.starts[p]
            part = self.parts[p]
            if isinstance(part, RawFile):
                part.read_into(rows, out, positions)
            else:
                out[positions] = part[rows]
        return out

    def __array__(self, dtype=None, copy=None):
        out = self[:]
        return out if dtype is None else out.astype(dtype)

    def __repr__(self) -> str:
        return f"Frames({self.shape}, {self.dtype}, {len(self.parts)} parts)"


def concat_frames(arrays):
    """``arrays`` (ndarrays and ``Frames``) as one: an ndarray when all are ndarrays (a plain
    ``np.concatenate``), else ``Frames`` over their pieces (nothing is read or copied)."""
    arrays = list(arrays)
    if all(isinstance(a, np.ndarray) and not isinstance(a, np.memmap) for a in arrays):
        return np.concatenate(arrays)
    return Frames(arrays)


class FrameWriter:
    """Appends frames of one shape to a raw file (``RawFile``'s layout); ``close`` -> count."""

    def __init__(self, path, dtype, frame_shape):
        self.path = Path(path)
        self.dtype = np.dtype(dtype)
        self.frame_shape = tuple(frame_shape)
        self.count = 0
        self._file = open(self.path, "wb")

    def write(self, frames: np.ndarray) -> None:
        """One frame (``frame_shape``) or several (n, ``frame_shape``)."""
        frames = np.ascontiguousarray(frames, dtype=self.dtype)
        if frames.shape == self.frame_shape:
            frames = frames[None]
        if frames.shape[1:] != self.frame_shape:
            raise DatasetError(f"{self.path}: frame of shape {frames.shape[1:]}, expected {self.frame_shape}")
        self._file.write(memoryview(frames).cast("B"))
        self.count += len(frames)

    def close(self) -> int:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        return self.count


def write_frames(path, frames, dtype, *, chunk: int = 256, rows=None) -> int:
    """Write ``frames`` (an ndarray or ``Frames``; only ``rows`` of it, in that order, when
    given) to ``path`` a chunk at a time; returns the count."""
    writer = FrameWriter(path, dtype, frames.shape[1:])
    n = len(frames) if rows is None else len(rows)
    try:
        for start in range(0, n, chunk):
            writer.write(frames[start:start + chunk] if rows is None else frames[np.asarray(rows[start:start + chunk])])
    finally:
        count = writer.close()
    return count


def fsync_dir(path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """``data`` into ``path`` whole or not at all, on the disk when this returns."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)
