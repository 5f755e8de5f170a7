"""The continual-learning engine: learn experience after experience with one strategy.

Used unchanged by the offline experiment (``cvo continual``) and the live learner node::

    learner = ContinualLearner(model, meta, train=TrainConfig(...), strategy=StrategyConfig(name="replay", memory=1024))
    result = learner.learn(Experience("apt_003", learner.experiences, train_store, val_store))
    losses = learner.evaluate({"apt_003": test_store})          # {id: metrics.EvalResult}
    learner.save_state("state/")                                 # atomic; resume with
    learner = ContinualLearner.load_state("state/")              # ... everything restored
    learner.export_checkpoint("model.pt", {"scene": "apt_003"})  # what the VO node loads

``learn`` blocks while it trains (seconds to hours): a node runs it in a worker thread and
must not touch the model meanwhile (``export_checkpoint`` after ``learn`` returns is the hand
over). Each experience gets a fresh Adam (Avalanche's default: moment estimates do not carry
over between experiences), so the optimiser is not part of the saved state; the strategy's
memory, anchors or teacher are.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..config import StrategyConfig, TrainConfig, from_dict, to_dict
from ..errors import CheckpointError
from ..model.checkpoint import plain
from ..model.shards import atomic_write_bytes, fsync_dir
from .strategies import make_strategy

STATE_POINTER = "CURRENT"
STATE_FORMAT = 1


@dataclass(frozen=True)
class Experience:
    """One apartment to learn: ``id`` (its name), ``index`` (0-based position in the
    sequence), ``train`` and ``val`` ``PairStore``s (early stopping uses ``val``), and
    optionally ``test``."""

    id: str
    index: int
    train: object
    val: object
    test: object = None


@dataclass(frozen=True)
class LearnResult:
    """What learning one experience did."""

    experience: str
    index: int
    epochs: int
    best_epoch: int
    best_val: float
    seconds: float                # wall time of trainer.fit (the strategy's end-of-experience work excluded)
    samples_seen: int             # samples through forward + backward, replayed ones included
    strategy_seconds: float = 0.0  # the strategy's before/after-experience work (Fisher, memory update)
    history: list = field(default_factory=list)   # [{"epoch", "train_loss", "val_loss", "seconds", "samples"}]
    val_mae: list | None = None   # (3,) on the experience's val split after learning
    val_rmse: list | None = None
    training: dict = field(default_factory=dict)  # world_size, backend, global_batch, steps
    initial_val: float | None = None  # with keep_initial: the validation loss the update had to beat

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class ContinualLearner:
    """A model, a strategy and the experiences learned so far.

    ``meta`` is the checkpoint metadata of ``model`` (width, height, action, backbone, ...:
    see ``cvo_ros.model.save_checkpoint``); it is kept and extended in every export.
    """

    def __init__(self, model, meta: dict, *, train: TrainConfig, strategy: StrategyConfig, progress: bool = False):
        self.model = model
        self.meta = dict(meta)
        self.train_config = train
        self.strategy_config = strategy
        self.strategy = make_strategy(strategy, seed=train.seed)
        self.progress = progress
        self.seen: list[str] = []
        self.results: list[LearnResult] = []

    def keep_memory_in(self, directory) -> None:
        """Keep the strategy's replay memory (replay, DER++) as a shard in ``directory``
        instead of in memory; nothing for a strategy without one."""
        memory = getattr(self.strategy, "memory", None)
        if memory is not None and hasattr(memory, "keep_in"):
            memory.keep_in(directory)

    @property
    def experiences(self) -> int:
        """Experiences learned so far: the ``index`` of the next one."""
        return len(self.seen)

    @property
    def version(self) -> int:
        return len(self.seen)

    def _trainer(self, index: int, cancel=None):
        from .trainer import Trainer

        # A distinct seed per experience: batches are not shuffled identically every time.
        config = dataclasses.replace(self.train_config, seed=self.train_config.seed + index)
        return Trainer(self.model, config=config, strategy=self.strategy, progress=self.progress, cancel=cancel)

    def learn(self, exp: Experience, *, state=None, cancel=None) -> LearnResult:
        """Train on ``exp.train`` with early stopping on ``exp.val``, through the strategy.

        ``state``: the fit's state file (``Trainer.fit``): a learn killed half way resumes
        from its last epoch when called again on the learner state saved before it.
        ``cancel``: a ``threading.Event``; once set, the fit raises ``Cancelled`` at its next
        batch, and this learner is then half way through the experience: its owner discards it
        (a node shutting down; the state saved before stays the one on disk)."""
        from ..model.metrics import evaluate

        trainer = self._trainer(exp.index, cancel)
        t0 = time.perf_counter()
        self.strategy.before_experience(exp, trainer)
        t1 = time.perf_counter()
        fit = trainer.fit(exp.train, exp.val, state=state, key=f"{exp.index}:{exp.id}")
        t2 = time.perf_counter()
        self.strategy.after_experience(exp, trainer)
        t3 = time.perf_counter()
        val_mae = val_rmse = None
        if exp.val is not None and len(exp.val):
            ev = evaluate(self.model, exp.val, batch_size=self.train_config.eval_batch_size,
                          device=self.train_config.device, predictions=False)
            val_mae, val_rmse = [float(v) for v in ev.mae], [float(v) for v in ev.rmse]
        result = LearnResult(
            experience=exp.id, index=exp.index, epochs=fit.epochs, best_epoch=fit.best_epoch,
            best_val=float(fit.best_val), seconds=float(fit.seconds), samples_seen=int(fit.samples_seen),
            strategy_seconds=float((t1 - t0) + (t3 - t2)), training=fit.describe(),
            history=[dataclasses.asdict(h) for h in fit.history], val_mae=val_mae, val_rmse=val_rmse,
            initial_val=None if math.isnan(fit.initial_val) else float(fit.initial_val))
        self.seen.append(exp.id)
        self.results.append(result)
        return result

    def evaluate(self, stores: dict, *, predictions: bool = False) -> dict:
        """``{name: metrics.EvalResult}`` of the current model on each ``PairStore``."""
        from ..model.metrics import evaluate

        return {name: evaluate(self.model, store, batch_size=self.train_config.eval_batch_size,
                               device=self.train_config.device, predictions=predictions)
                for name, store in stores.items()}

    # -- checkpoints for the VO node -----------------------------------------------------
    def checkpoint_meta(self, extra_meta: dict | None = None) -> dict:
        meta = dict(self.meta)
        meta.update({"trained_on": list(self.seen), "version": self.version, "strategy": self.strategy_config.name})
        if self.results and self.results[-1].val_mae is not None:
            meta["val_mae"] = self.results[-1].val_mae
            meta["val_rmse"] = self.results[-1].val_rmse
        meta.update(extra_meta or {})
        return meta

    def export_checkpoint(self, path, extra_meta: dict | None = None) -> Path:
        """Write the current model as a checkpoint the VO node / ``cvo eval`` load (atomic)."""
        from ..model import save_checkpoint

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(path, self.model, meta=self.checkpoint_meta(extra_meta))
        return path

    # -- whole state ---------------------------------------------------------------------
    def save_state(self, directory) -> Path:
        """Save model, strategy state (memory included), configs and history to ``directory``.

        Atomic: the state goes to a new ``state-NNNN`` folder, then the ``CURRENT`` file is
        replaced (``os.replace``) to name it; a crash leaves the previous state intact.
        Returns the folder written.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        serial = 1 + max([int(p.name.split("-")[1]) for p in directory.glob("state-[0-9]*") if p.is_dir()
                          and p.name.split("-")[1].isdigit()] or [0])
        final = directory / f"state-{serial:04d}"
        tmp = directory / f".tmp-state-{serial:04d}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        try:
            self.export_checkpoint(tmp / "model.pt")
            _save_tree(self.strategy.state_dict(), tmp, "strategy")
            doc = {"format": STATE_FORMAT, "meta": self.meta, "train": to_dict(self.train_config),
                   "strategy": to_dict(self.strategy_config), "seen": self.seen,
                   "results": [r.to_dict() for r in self.results]}
            (tmp / "learner.json").write_text(json.dumps(plain(doc), indent=1))
            _fsync_tree(tmp)  # on the disk before CURRENT names it: a power cut then keeps a whole state
            os.replace(tmp, final)
            fsync_dir(directory)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        atomic_write_bytes(directory / STATE_POINTER, (final.name + "\n").encode())
        # Only now that CURRENT names the new state may the older ones go, with what runs killed
        # while saving left (each a model and a replay memory).
        for old in [*directory.glob("state-*"), *directory.glob(".tmp-state-*")]:
            if old != final:
                shutil.rmtree(old, ignore_errors=True)
        return final

    @classmethod
    def load_state(cls, directory, *, progress: bool = False, memory_dir=None) -> ContinualLearner:
        """The learner ``save_state(directory)`` saved, ready to ``learn`` the next experience.

        ``memory_dir``: keep the replay memory there as a shard (``keep_memory_in``); it is then
        copied from the state a chunk at a time, never whole in memory."""
        from ..model import load_checkpoint

        directory = Path(directory)
        state_dir = _current(directory)
        if state_dir is None:
            raise CheckpointError(f"{directory}: no saved learner state (no {STATE_POINTER} file)")
        try:
            doc = json.loads((state_dir / "learner.json").read_text())
        except (OSError, ValueError) as err:
            raise CheckpointError(f"{state_dir}: unreadable learner state: {err}") from err
        if int(doc.get("format", 0)) > STATE_FORMAT:
            raise CheckpointError(f"{state_dir}: learner state format {doc['format']} is newer than {STATE_FORMAT}")
        model, _ = load_checkpoint(state_dir / "model.pt")
        learner = cls(model, doc["meta"], train=from_dict(TrainConfig, doc["train"]),
                      strategy=from_dict(StrategyConfig, doc["strategy"]), progress=progress)
        if memory_dir is not None:
            learner.keep_memory_in(memory_dir)
        learner.strategy.load_state_dict(_load_tree(state_dir, "strategy"))
        learner.seen = list(doc["seen"])
        learner.results = [LearnResult(**r) for r in doc["results"]]
        return learner


def _current(directory: Path) -> Path | None:
    pointer = directory / STATE_POINTER
    if not pointer.exists():
        return None
    path = directory / pointer.read_text().strip()
    return path if path.is_dir() else None


def _save_tree(tree: dict, directory: Path, name: str) -> None:
    """``torch.save`` a state tree, each ``PairStore`` in it moved to its own .npz file (a
    streamed one to its own shard folder, copied a chunk at a time)."""
    import torch

    from ..model import PairStore

    stores = []

    def strip(obj):
        if isinstance(obj, PairStore):
            if obj.streamed:
                folder = f"{name}-shard-{len(stores)}"
                obj.save_shard(directory / folder)
                stores.append(folder)
                return {"__pairshard__": folder}
            file = f"{name}-store-{len(stores)}.npz"
            obj.save(directory / file)
            stores.append(file)
            return {"__pairstore__": file}
        if isinstance(obj, dict):
            return {k: strip(v) for k, v in obj.items()}
        if isinstance(obj, (list, tuple)):
            return [strip(v) for v in obj]
        return obj

    torch.save(strip(tree), directory / f"{name}.pt")


def _load_tree(directory: Path, name: str) -> dict:
    import torch

    from ..model import PairStore

    try:
        tree = torch.load(directory / f"{name}.pt", weights_only=True)
    except (OSError, RuntimeError) as err:
        raise CheckpointError(f"{directory}: unreadable {name} state: {err}") from err

    def restore(obj):
        if isinstance(obj, dict):
            if set(obj) == {"__pairstore__"}:
                return PairStore.load(directory / obj["__pairstore__"])
            if set(obj) == {"__pairshard__"}:
                return PairStore.open(directory / obj["__pairshard__"])
            return {k: restore(v) for k, v in obj.items()}
        if isinstance(obj, list):
            return [restore(v) for v in obj]
        return obj

    return restore(tree)


def _fsync_tree(root: Path) -> None:
    """Every file below ``root`` and every folder, ``root`` included, flushed to the disk."""
    for path in sorted(root.rglob("*"), key=lambda p: -len(p.parts)):  # files and folders below first
        if path.is_dir():
            fsync_dir(path)
        else:
            with open(path, "rb") as f:
                os.fsync(f.fileno())
    fsync_dir(root)
