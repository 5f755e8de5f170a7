"""Elastic weight consolidation (Kirkpatrick et al. 2017), one penalty per past experience.

After each experience the diagonal Fisher information is estimated as the squared gradients
of the training (pose) loss on mini-batches of that experience's training split, averaged
over the batches (as the paper's code does), and stored with a copy of the weights (the anchor). Training on
later experiences adds, for every stored pair, ``lambda * sum_i F_i (theta_i - anchor_i)^2``
(Avalanche's separate-penalty form, lambda 0.25 in the paper).

The Fisher pass takes gradients with ``torch.autograd.grad``: it is a measurement after
training, not a training step, so no ``backward`` and no optimiser are involved and the
parameters' ``.grad`` stay untouched.
"""

from __future__ import annotations

import numpy as np
import torch

from ...model.seeding import torch_seeded
from .base import Strategy, pose_loss


class EWC(Strategy):
    name = "ewc"

    def __init__(self, config=None, *, seed: int = 0):
        super().__init__(config, seed=seed)
        self.ewc_lambda = float(self.config.ewc_lambda)
        # At most this many mini-batches per Fisher estimate (None: the whole split).
        self.fisher_batches = self.config.options.get("fisher_batches")
        self.penalties: list[dict] = []   # [{"fisher": {name: T}, "anchor": {name: T}}]
        self._model = None

    def before_experience(self, exp, trainer) -> None:
        self._model = trainer.model

    def penalty(self, model=None) -> torch.Tensor:
        """Sum over past experiences of ``sum_i F_i (theta_i - anchor_i)^2`` (scalar, no lambda)."""
        model = model if model is not None else self._model
        params = dict(model.named_parameters())
        device = next(iter(params.values())).device
        total = torch.zeros((), device=device)
        for pen in self.penalties:
            for name, fisher in pen["fisher"].items():
                p = params[name]
                total = total + (fisher.to(p.device) * (p - pen["anchor"][name].to(p.device)) ** 2).sum()
        return total

    def loss(self, batch, out):
        base = pose_loss(out, batch.target, batch.weight)
        if not self.penalties:
            return base
        return base + self.ewc_lambda * self.penalty()

    def after_experience(self, exp, trainer) -> None:
        model = trainer.model
        self.penalties.append({"fisher": fisher_information(model, exp.train, batch_size=trainer.config.batch_size,
                                                            device=trainer.config.device,
                                                            max_batches=self.fisher_batches,
                                                            seed=trainer.config.seed + self.experiences),
                               "anchor": {n: p.detach().clone() for n, p in model.named_parameters()}})
        super().after_experience(exp, trainer)

    def state_dict(self) -> dict:
        return {**super().state_dict(), "penalties": [
            {"fisher": {n: t.cpu() for n, t in pen["fisher"].items()},
             "anchor": {n: t.cpu() for n, t in pen["anchor"].items()}} for pen in self.penalties]}

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.penalties = [{"fisher": dict(p["fisher"]), "anchor": dict(p["anchor"])}
                          for p in state.get("penalties", [])]


def fisher_information(model, store, *, batch_size: int, device: str = "cpu", max_batches: int | None = None,
                       seed: int = 0) -> dict[str, torch.Tensor]:
    """Diagonal Fisher ``{param name: tensor like the parameter}``: mean over mini-batches of
    the squared gradient of ``pose_loss`` on ``store``'s pairs (train mode, as in training)."""
    params = {n: p for n, p in model.named_parameters() if p.requires_grad}
    fisher = {n: torch.zeros_like(p) for n, p in params.items()}
    order = np.random.default_rng(seed).permutation(len(store))
    starts = list(range(0, len(order), batch_size))
    if max_batches is not None:
        starts = starts[: int(max_batches)]
    was_training = model.training
    model.train()
    # Dropout's masks come from torch's generator seeded here: repeatable, the caller's state untouched.
    try:
        with torch_seeded(seed, device):
            for start in starts:
                batch = store.batch(order[start:start + batch_size], device=device)
                loss = pose_loss(model(batch.x, batch.action), batch.target, batch.weight)
                grads = torch.autograd.grad(loss, list(params.values()), allow_unused=True)
                for (name, _), g in zip(params.items(), grads):
                    if g is not None:
                        fisher[name] += g.detach() ** 2
    finally:
        model.train(was_training)
    n = max(len(starts), 1)
    return {name: f / n for name, f in fisher.items()}
