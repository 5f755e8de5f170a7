"""Replay memory: past samples kept compactly, an equal share per past apartment.

The memory is a ``PairStore`` (uint8 RGB, uint16 depth frames shared by pairs, compacted on
every subset), with, per stored pair, the apartment it came from and optionally the model's
outputs when it was stored (DER++'s "logits", here the three regressed components).

After experience k the capacity is split equally among the k apartments seen (the remainder
to the earliest ones), each apartment's share being a uniformly random subset of its
training pairs; shrinking a share keeps a random subset of what it held (Avalanche's
experience-balanced buffer).

With a ``directory`` the memory lives there as a shard (``PairStore.open``: read a batch at a
time) instead of in memory: each ``add`` writes the new memory's frames, a chunk at a time,
from the old memory and the new apartment's store (shards or memory alike), then drops the old
shard. The paper's largest memory (13,888 pairs at 341 x 192, ~9 GB of frames) then costs the
learner a batch of memory, not the memory.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import torch


def resolve_capacity(size: float, apartment_pairs: int) -> int:
    """A memory size given as a count (>= 1) or a fraction of an apartment (< 1) -> pairs."""
    size = float(size)
    if size < 0:
        raise ValueError(f"memory size must be >= 0, got {size}")
    if size >= 1:
        return int(round(size))
    return int(round(size * apartment_pairs))


def quotas(owners: list[str], capacity: int) -> dict[str, int]:
    """Equal shares of ``capacity`` among ``owners`` (in order), the remainder to the first."""
    if not owners:
        return {}
    base, extra = divmod(int(capacity), len(owners))
    return {o: base + (1 if i < extra else 0) for i, o in enumerate(owners)}


class ReplayMemory:
    """An experience-balanced memory of at most ``capacity`` pairs.

    ``store`` is the ``PairStore`` of the kept pairs (None while empty), ``owner`` a
    ``str (M,)`` array naming each pair's apartment, ``outputs`` a ``float32 (M, 3)`` array of
    stored model outputs (NaN where none were stored).
    """

    def __init__(self, capacity: int = 0, *, seed: int = 0, directory=None):
        self.capacity = int(capacity)
        self.directory = None if directory is None else Path(directory)
        self._serial = 0
        self.store = None
        self.owner = np.zeros(0, dtype=object)
        self.outputs = np.zeros((0, 3), dtype=np.float32)
        self.apartments: list[str] = []     # in the order they were added
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return 0 if self.store is None else len(self.store)

    def counts(self) -> dict[str, int]:
        """Pairs held per apartment, in the order the apartments were added."""
        return {a: int(np.sum(self.owner == a)) for a in self.apartments}

    def add(self, apartment: str, store, *, outputs_fn=None) -> np.ndarray:
        """Give ``apartment`` its share, drawn at random from ``store``, shrinking older shares.

        ``outputs_fn(subset_store) -> float32 (n, 3)`` computes outputs to keep with the new
        pairs (DER++). Returns the indices into ``store`` that were taken.
        """
        from ..model import PairStore

        if apartment not in self.apartments:
            self.apartments.append(apartment)
        share = quotas(self.apartments, self.capacity)
        keep = []
        for a in self.apartments:
            if a == apartment:
                continue
            idx = np.flatnonzero(self.owner == a)
            if len(idx) > share[a]:
                idx = np.sort(self.rng.choice(idx, size=share[a], replace=False))
            keep.append(idx)
        keep = np.concatenate(keep) if keep else np.zeros(0, dtype=np.int64)
        n_new = min(share[apartment], len(store))
        taken = np.sort(self.rng.choice(len(store), size=n_new, replace=False)) if n_new else np.zeros(0, np.int64)
        # In memory the parts are compacted copies; on disk they are views, written out below.
        on_disk = self.directory is not None
        pick = (lambda s, idx: s.take(idx)) if on_disk else (lambda s, idx: s.subset(idx))  # noqa: E731
        parts, owners, outs = [], [], []
        if len(keep):
            parts.append(pick(self.store, keep))
            owners.append(self.owner[keep])
            outs.append(self.outputs[keep])
        if n_new:
            new = pick(store, taken)
            parts.append(new)
            owners.append(np.array([apartment] * n_new, dtype=object))
            new_out = np.full((n_new, 3), np.nan, dtype=np.float32)
            if outputs_fn is not None:
                new_out = np.asarray(outputs_fn(new), dtype=np.float32).reshape(n_new, 3)
            outs.append(new_out)
        joined = (parts[0] if len(parts) == 1 else PairStore.concat(parts)) if parts else None
        if on_disk:
            old = self._shard
            if joined is not None:
                # The same pairs in the same order, their frames copied a chunk at a time.
                self._serial += 1
                joined = joined.subset(np.arange(len(joined)), directory=self.directory / f"memory-{self._serial:04d}")
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        self.store = joined
        self.owner = np.concatenate(owners) if owners else np.zeros(0, dtype=object)
        self.outputs = np.concatenate(outs) if outs else np.zeros((0, 3), dtype=np.float32)
        return taken

    @property
    def _shard(self) -> Path | None:
        """The folder the memory's shard is in (None while in memory or empty)."""
        if self.store is None or not self.store.streamed or self.directory is None:
            return None
        folder = self.store.rgb.parts[0].path.parent
        return folder if folder.parent == self.directory else None

    def keep_in(self, directory) -> None:
        """Move the memory to a shard in ``directory`` (from now on, every ``add`` writes there)."""
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        # A restart finds the shards the previous process left: only the memory in force counts.
        self._serial = max([int(p.name.split("-")[1]) for p in self.directory.glob("memory-[0-9]*")
                            if p.name.split("-")[1].isdigit()] or [0])
        if self.store is not None and self._shard is None:
            self._serial += 1
            self.store = self.store.subset(np.arange(len(self.store)),
                                           directory=self.directory / f"memory-{self._serial:04d}")
        current = self._shard
        for p in self.directory.glob("memory-*"):
            if p != current:
                shutil.rmtree(p, ignore_errors=True)
        from ..model.data import remove_dead_writers

        remove_dead_writers(self.directory)  # a memory shard a killed run was writing

    def batch(self, indices, *, device="cpu", with_outputs: bool = False):
        """A ``Batch`` of the memory's pairs ``indices``, marked ``is_memory``; with
        ``with_outputs`` its ``stored (B, 3)`` holds the kept outputs (NaN where none)."""
        indices = np.asarray(indices, dtype=np.int64)
        b = self.store.batch(indices, device=device)
        n = len(indices)
        stored = (torch.from_numpy(self.outputs[indices]).to(device) if with_outputs
                  else torch.full((n, 3), float("nan"), device=device))
        return dataclasses.replace(b, stored=stored, is_memory=torch.ones(n, dtype=torch.bool, device=device))

    def state_dict(self) -> dict:
        return {"capacity": self.capacity, "store": self.store, "owner": [str(o) for o in self.owner],
                "outputs": torch.from_numpy(self.outputs.copy()), "apartments": list(self.apartments),
                "rng": json.dumps(self.rng.bit_generator.state)}

    def load_state_dict(self, state: dict) -> None:
        self.capacity = int(state["capacity"])
        self.store = state.get("store")
        if self.store is not None and self.store.streamed:
            # A saved state's shard belongs to that state (an older one is deleted when a newer
            # one is saved): the memory is copied into its own folder, or into memory.
            if self.directory is not None:
                self._serial += 1
                self.store = self.store.subset(np.arange(len(self.store)),
                                               directory=self.directory / f"memory-{self._serial:04d}")
            else:
                self.store = self.store.in_memory()
        self.owner = np.array(state.get("owner", []), dtype=object)
        out = state.get("outputs")
        self.outputs = np.zeros((0, 3), np.float32) if out is None else np.asarray(out, dtype=np.float32).reshape(-1, 3)
        self.apartments = list(state.get("apartments", []))
        if state.get("rng"):
            self.rng.bit_generator.state = json.loads(state["rng"])


class MemorySampler:
    """Draws memory rows for each training batch so that, over one pass of the current data,
    every memory pair is seen about once: the memory is shuffled into the current data as
    if the two were concatenated (the replay of the paper's code), at ``len(memory) / len(current)``
    memory rows per current row. ``per_batch`` fixes a count instead."""

    def __init__(self, memory_size: int, current_size: int, *, rng: np.random.Generator, per_batch: int | None = None):
        self.memory_size = int(memory_size)
        self.ratio = self.memory_size / max(int(current_size), 1)
        self.per_batch = per_batch
        self.rng = rng
        self._queue = np.zeros(0, dtype=np.int64)

    def draw(self, batch_size: int) -> np.ndarray:
        if self.memory_size == 0:
            return np.zeros(0, dtype=np.int64)
        if self.per_batch is not None:
            n = int(self.per_batch)
        else:
            expected = batch_size * self.ratio
            n = int(np.floor(expected)) + int(self.rng.random() < expected - np.floor(expected))
        out = []
        while n > 0:
            if len(self._queue) == 0:
                self._queue = self.rng.permutation(self.memory_size)
            take = self._queue[:n]
            self._queue = self._queue[n:]
            out.append(take)
            n -= len(take)
        return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)
