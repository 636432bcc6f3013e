"""Random τ samples with the DataModule's shapes (docs/interfaces.md), for model-level tests."""

import pytest
import torch

from tau.model import TauConfig, TauModel

CAMERAS = ["front", "side", "wrist"]


def make_batch(b: int = 2, h: int = 10, a: int = 8, r: int = 64, offsets=(3, 6, 9), seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    k = len(offsets)
    img = lambda *s: torch.rand(*s, generator=g) * 2 - 1  # noqa: E731
    return {
        "images": {c: img(b, 3, r, r) for c in CAMERAS},
        "image_masks": {c: torch.ones(b, dtype=torch.bool) for c in CAMERAS},
        "tactile": torch.rand(b, 2, 3, r, r, generator=g),
        "state": torch.rand(b, 8, generator=g) * 2 - 1,
        "task": ["insert the plug into the socket"] * b,
        "actions": torch.randn(b, h, a, generator=g),
        "action_is_pad": torch.zeros(b, h, dtype=torch.bool),
        "future_images": {c: img(b, k, 3, r, r) for c in ("front", "wrist")},
        "current_target_images": {c: img(b, 3, r, r) for c in ("front", "wrist")},
        "future_tactile": torch.rand(b, k, 2, 3, r, r, generator=g),
        "future_is_pad": torch.zeros(b, k, dtype=torch.bool),
        "episode_index": torch.arange(b),
        "frame_index": torch.zeros(b, dtype=torch.long),
    }


def make_model(seed: int = 0, **overrides) -> TauModel:
    torch.manual_seed(seed)
    cfg = TauConfig(**overrides)
    model = TauModel(cfg)
    model.set_cbar([0.1] * len(cfg.ssl.offsets))
    return model


@pytest.fixture
def batch():
    return make_batch()
