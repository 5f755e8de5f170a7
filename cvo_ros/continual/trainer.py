"""The one trainer: every model in cvo_ros (joint, per experience, live learner) trains here.

Per batch, exactly::

    batch = strategy.extra_batch(batch)
    out = model(batch.x, batch.action)
    loss = strategy.loss(batch, out)
    optimizer.zero_grad(); loss.backward(); optimizer.step()
    strategy.after_step(batch, out)

``strategy=None`` is plain ``pose_loss``. The trainer owns the optimiser (Adam); a strategy
adds batches and loss terms and never calls ``backward``. ``fit`` runs epochs with early
stopping on the validation loss (``cvo_ros.model.metrics.evaluate``) and restores the best
weights.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from ..config import TrainConfig
from ..model.metrics import evaluate
from ..model.seeding import torch_seeded

log = logging.getLogger(__name__)


def pose_loss(out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Paper eq. 1: per sample the squared error summed over (dx, dy, dyaw); mean over samples.

    out, target: (B, 3) -> scalar.
    """
    return ((out - target) ** 2).sum(dim=1).mean()


@dataclass(frozen=True)
class EpochLog:
    epoch: int
    train_loss: float
    val_loss: float
    seconds: float
    samples: int


@dataclass(frozen=True)
class FitResult:
    epochs: int                  # epochs run
    best_epoch: int              # 1-based epoch whose weights were restored (0: none ran)
    best_val: float
    history: tuple[EpochLog, ...]
    seconds: float
    samples_seen: int            # training samples through forward + backward (after extra_batch)


class Trainer:
    """Adam on ``model`` with the settings of ``config`` (a ``TrainConfig``)."""

    def __init__(self, model: torch.nn.Module, *, config: TrainConfig | None = None, strategy=None,
                 progress: bool = True, on_epoch: Callable[[EpochLog], None] | None = None):
        self.model = model
        self.config = config or TrainConfig()
        self.strategy = strategy
        self.progress = progress
        self.on_epoch = on_epoch
        self.device = torch.device(self.config.device)
        if self.config.threads:
            torch.set_num_threads(int(self.config.threads))
        self.model.to(self.device)
        if self.config.lr_schedule not in ("constant", "cosine"):
            from ..errors import ConfigError

            raise ConfigError(f"train.lr_schedule must be constant or cosine, got {self.config.lr_schedule!r}")
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.config.lr)
        self._fits = 0
        self._step, self._total_steps = 0, 0

    def reset_optimizer(self) -> None:
        """A fresh Adam (its moment estimates forgotten)."""
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.config.lr)

    def _loss(self, batch, out) -> torch.Tensor:
        if self.strategy is None:
            return pose_loss(out, batch.target)
        return self.strategy.loss(batch, out)

    def _set_lr(self, lr: float) -> None:
        for group in self.optimizer.param_groups:
            group["lr"] = lr

    def train_epoch(self, store, rng: np.random.Generator, *, epoch: int = 0) -> tuple[float, int]:
        """One pass over ``store`` in a random order -> (mean loss, samples seen)."""
        cfg = self.config
        self.model.train()
        order = rng.permutation(len(store))
        starts = range(0, len(order), cfg.batch_size)
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(order), desc=f"epoch {epoch}", unit="pair", leave=False)
        total, seen, weight = 0.0, 0, 0
        augment = rng if cfg.augment else None
        for start in starts:
            idx = order[start:start + cfg.batch_size]
            batch = store.batch(idx, device=self.device, augment=augment)
            if self.strategy is not None:
                batch = self.strategy.extra_batch(batch)
            out = self.model(batch.x, batch.action)
            loss = self._loss(batch, out)
            if self._total_steps:
                self._set_lr(self.config.lr * 0.5 * (1.0 + math.cos(math.pi * min(self._step / self._total_steps, 1.0))))
                self._step += 1
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            if self.strategy is not None:
                self.strategy.after_step(batch, out)
            n = len(idx)
            total += float(loss.detach()) * n
            weight += n
            seen += len(batch)
            if bar is not None:
                bar.update(n)
                bar.set_postfix(loss=f"{total / weight:.3e}", refresh=False)
        if bar is not None:
            bar.close()
        return (total / weight if weight else float("nan")), seen

    def fit(self, train, val=None) -> FitResult:
        """Train on ``train`` until ``config.epochs`` or early stopping on ``val``'s loss.

        The best weights (lowest validation loss; the last epoch when ``val`` is empty) are
        restored at the end. With ``config.keep_initial`` the starting weights compete as
        epoch 0, so a fit that never beats them on validation changes nothing (``best_epoch`` 0):
        what a live learner wants before it replaces a working model.
        """
        # Fit n of this trainer draws from seed + n: its own numpy Generator for batch order and
        # augmentation, torch's generator seeded in a forked state for dropout (which takes no
        # generator); the caller's random state is left as it was.
        seed = self.config.seed + self._fits
        self._fits += 1
        with torch_seeded(seed, self.device):
            return self._fit(train, val, np.random.default_rng(seed))

    def _fit(self, train, val, rng: np.random.Generator) -> FitResult:
        cfg = self.config
        started = time.perf_counter()
        history, best_val, best_epoch, best_state, stale, seen = [], float("inf"), 0, None, 0, 0
        if len(train) == 0:
            return FitResult(0, 0, float("nan"), (), 0.0, 0)
        self._step = 0
        self._total_steps = cfg.epochs * math.ceil(len(train) / cfg.batch_size) if cfg.lr_schedule == "cosine" else 0
        if cfg.keep_initial and val is not None and len(val):
            best_val = evaluate(self.model, val, batch_size=cfg.eval_batch_size, device=self.device,
                                predictions=False).loss
            best_state = copy.deepcopy(self.model.state_dict())
        for epoch in range(1, cfg.epochs + 1):
            t0 = time.perf_counter()
            train_loss, n = self.train_epoch(train, rng, epoch=epoch)
            seen += n
            if val is not None and len(val):
                val_loss = evaluate(self.model, val, batch_size=cfg.eval_batch_size, device=self.device,
                                    predictions=False).loss
            else:
                val_loss = float("nan")
            record = EpochLog(epoch, train_loss, val_loss, time.perf_counter() - t0, n)
            history.append(record)
            log.info("epoch %d/%d: train loss %.4e, val loss %.4e, %.1f s, %d samples",
                     epoch, cfg.epochs, train_loss, val_loss, record.seconds, n)
            if self.on_epoch is not None:
                self.on_epoch(record)
            score = val_loss if not np.isnan(val_loss) else None
            if score is None:
                best_epoch, best_val, best_state = epoch, val_loss, None
                continue
            if score < best_val:
                best_val, best_epoch, stale = score, epoch, 0
                best_state = copy.deepcopy(self.model.state_dict())
            else:
                stale += 1
                if stale >= cfg.patience:
                    log.info("early stop after epoch %d (best %d)", epoch, best_epoch)
                    break
        if best_state is not None:
            self.model.load_state_dict(best_state)
        self._total_steps = 0
        self._set_lr(cfg.lr)
        return FitResult(len(history), best_epoch, best_val, tuple(history), time.perf_counter() - started, seen)
