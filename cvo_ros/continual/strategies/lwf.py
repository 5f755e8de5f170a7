"""Learning without forgetting for regression (Li and Hoiem 2016, adapted).

The paper's code distilled a softmax over a one-unit output, which is identically zero, so its
LwF was naive finetuning. Here the previous model's outputs are distilled
directly: the loss adds ``alpha * pose_loss(out, teacher(x))`` on the current batch, where
the teacher is a frozen copy (eval mode) of the model as it was after the previous
experience; alpha 0.5 in the paper.
"""

from __future__ import annotations

import copy

import torch

from .base import Strategy, memory_mask, pose_loss


class LwF(Strategy):
    name = "lwf"

    def __init__(self, config=None, *, seed: int = 0):
        super().__init__(config, seed=seed)
        self.alpha = float(self.config.lwf_alpha)
        self.teacher = None
        self._teacher_state = None    # weights loaded before a model is at hand

    def before_experience(self, exp, trainer) -> None:
        if self._teacher_state is not None:
            self.teacher = _frozen_copy(trainer.model)
            self.teacher.load_state_dict(self._teacher_state)
            self._teacher_state = None

    def distillation(self, batch, out: torch.Tensor) -> torch.Tensor:
        """``pose_loss`` between ``out (B, 3)`` and the teacher's outputs on the batch's
        current (non-replayed) rows; 0 before the first experience is learned."""
        if self.teacher is None:
            return out.sum() * 0.0
        current = ~memory_mask(batch)
        self.teacher.to(batch.x.device)
        with torch.no_grad():
            soft = self.teacher(batch.x[current], batch.action[current])
        return pose_loss(out[current], soft)

    def loss(self, batch, out):
        base = pose_loss(out, batch.target, batch.weight)
        if self.teacher is None:
            return base
        return base + self.alpha * self.distillation(batch, out)

    def after_experience(self, exp, trainer) -> None:
        self.teacher = _frozen_copy(trainer.model)
        super().after_experience(exp, trainer)

    def state_dict(self) -> dict:
        state = super().state_dict()
        if self.teacher is not None:
            state["teacher"] = {k: v.detach().cpu() for k, v in self.teacher.state_dict().items()}
        elif self._teacher_state is not None:
            state["teacher"] = self._teacher_state
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.teacher = None
        self._teacher_state = state.get("teacher")


def _frozen_copy(model):
    teacher = copy.deepcopy(model)
    teacher.eval()
    for p in teacher.parameters():
        p.requires_grad_(False)
    return teacher
