"""Learning-rate schedule: linear warmup then cosine decay (openpi's CosineDecaySchedule).

The τ paper trains 30k steps with 10k warmup steps and a peak learning rate of 5e-5 (Sec. 4.1);
upstream π0.5 fine-tuning decays to peak/10.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass
class WarmupCosineConfig:
    """Args:
    warmup_steps: linear warmup from lr/(warmup_steps+1) to the optimizer's lr (paper: 10_000).
    decay_steps: step at which the cosine reaches final_lr_ratio * lr (paper run: 30_000).
    final_lr_ratio: end of the cosine as a fraction of the peak (upstream 2.5e-6 / 2.5e-5 = 0.1).
    """

    warmup_steps: int = 10_000
    decay_steps: int = 30_000
    final_lr_ratio: float = 0.1

    def __post_init__(self) -> None:
        if self.warmup_steps < 0 or self.decay_steps <= 0:
            raise ValueError(f"warmup_steps={self.warmup_steps}, decay_steps={self.decay_steps}: expected >= 0 and > 0")
        if not 0.0 <= self.final_lr_ratio <= 1.0:
            raise ValueError(f"final_lr_ratio={self.final_lr_ratio}: expected within [0, 1]")


def warmup_cosine_factor(step: int, cfg: WarmupCosineConfig) -> float:
    """Multiplier of the peak learning rate at optimizer step `step`."""
    if step < cfg.warmup_steps:
        return (step + 1) / (cfg.warmup_steps + 1)
    span = max(cfg.decay_steps - cfg.warmup_steps, 1)
    progress = min((step - cfg.warmup_steps) / span, 1.0)
    cosine = 0.5 * (1.0 + math.cos(math.pi * progress))
    return cfg.final_lr_ratio + (1.0 - cfg.final_lr_ratio) * cosine


def warmup_cosine(optimizer: torch.optim.Optimizer, warmup_steps: int, decay_steps: int, final_lr_ratio: float):
    cfg = WarmupCosineConfig(warmup_steps, decay_steps, final_lr_ratio)
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: warmup_cosine_factor(step, cfg))
