"""Validation metrics: action MSE per action dimension and per horizon step (torchmetrics)."""

from __future__ import annotations

import torch
from torchmetrics import Metric


class MaskedActionMSE(Metric):
    """Squared error of action chunks (B, H, A), counted only where the chunk step is real."""

    full_state_update = False

    def __init__(self, horizon: int, action_dim: int) -> None:
        super().__init__()
        self.add_state("sq_err", default=torch.zeros(horizon, action_dim), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros(horizon), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> None:
        """pred, target (B, H, A); valid (B, H) bool (False = padded past the episode end)."""
        if pred.shape != target.shape:
            raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must have the same shape")
        w = valid.to(pred.dtype).unsqueeze(-1)  # (B, H, 1)
        self.sq_err += ((pred.float() - target.float()) ** 2 * w).sum(0)
        self.count += valid.float().sum(0)

    def compute(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(per step (H,), per dim (A,), overall ())."""
        per_step = self.sq_err.sum(1) / (self.count * self.sq_err.shape[1]).clamp(min=1)
        per_dim = self.sq_err.sum(0) / self.count.sum().clamp(min=1)
        total = self.sq_err.sum() / (self.count.sum() * self.sq_err.shape[1]).clamp(min=1)
        return per_step, per_dim, total
