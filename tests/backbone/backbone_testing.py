"""Helpers for the backbone tests: tiny random-init models and batches (CPU, no files)."""

import torch

from tau.backbone import Pi05Model
from tau.backbone.gemma import AdaRMSNorm

TASKS = ["insert the plug into the socket", "wipe_the table\n", "open drawer", "stack the cubes"]


def randomize_modulation(model: Pi05Model, seed: int = 0) -> Pi05Model:
    """Open the adaRMS gates: at the reference zero init the expert ignores the prefix entirely."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, AdaRMSNorm):
                module.dense.weight.copy_(torch.randn(module.dense.weight.shape, generator=gen) * 0.1)
                module.dense.bias.copy_(torch.randn(module.dense.bias.shape, generator=gen) * 0.5)
    return model


def make_obs(model: Pi05Model, batch: int, seed: int = 0, num_images: int = 2) -> dict:
    gen = torch.Generator().manual_seed(seed)
    r = model.config.image_size
    images = [torch.rand(batch, 3, r, r, generator=gen) * 2 - 1 for _ in range(num_images)]
    masks = [torch.ones(batch, dtype=torch.bool) for _ in range(num_images)]
    if num_images > 1:
        masks[-1][0] = False  # one missing camera exercises the image pad mask
    state = torch.rand(batch, model.config.action_dim, generator=gen) * 2 - 1
    tasks = [TASKS[i % len(TASKS)] for i in range(batch)]
    return model.observation(images, masks, tasks, state)


def make_actions(model: Pi05Model, batch: int, seed: int = 1) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    cfg = model.config
    return torch.rand(batch, cfg.action_horizon, cfg.action_dim, generator=gen) * 2 - 1
