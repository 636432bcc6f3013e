"""Random τ samples with the DataModule's shapes (docs/interfaces.md), for tests and benchmarks."""

from __future__ import annotations

import torch

from tau import sensors

CAMERAS = ("front", "side", "wrist")
TARGET_VIEWS = ("front", "wrist")


def make_batch(b: int = 2, h: int = 10, a: int = 8, r: int = 64, offsets=(3, 6, 9), seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    k = len(offsets)
    s, c = sensors.NUM_SENSORS, sensors.NUM_CHANNELS

    def img(*shape):
        return torch.rand(*shape, generator=g) * 2 - 1

    return {
        "images": {c: img(b, 3, r, r) for c in CAMERAS},
        "image_masks": {c: torch.ones(b, dtype=torch.bool) for c in CAMERAS},
        "tactile": torch.rand(b, s, c, r, r, generator=g),
        "state": torch.rand(b, 8, generator=g) * 2 - 1,
        "task": ["insert the plug into the socket"] * b,
        "actions": torch.randn(b, h, a, generator=g),
        "action_is_pad": torch.zeros(b, h, dtype=torch.bool),
        "future_images": {c: img(b, k, 3, r, r) for c in TARGET_VIEWS},
        "current_target_images": {c: img(b, 3, r, r) for c in TARGET_VIEWS},
        "future_tactile": torch.rand(b, k, s, c, r, r, generator=g),
        "future_is_pad": torch.zeros(b, k, dtype=torch.bool),
        "episode_index": torch.arange(b),
        "frame_index": torch.zeros(b, dtype=torch.long),
    }
