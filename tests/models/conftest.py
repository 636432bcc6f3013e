"""Tiny baselines and random τ samples (docs/interfaces.md shapes) for the baseline model tests."""

from __future__ import annotations

import pytest
import torch

from datamodules.testing import write_tiny_dataset
from tau.backbone import Pi05Config
from tau.backbone.gemma import AdaRMSNorm
from tau.models.forceflow import ForceFlowConfig, ForceFlowModel
from tau.models.forcevla import ForceVLAConfig, ForceVLAModel
from tau.models.pi0 import Pi0, Pi0ModelConfig
from tau.models.trex import TRexConfig, TRexModel
from tau.testing import make_batch

MODELS = {
    "forcevla": (ForceVLAConfig, ForceVLAModel),
    "forceflow": (ForceFlowConfig, ForceFlowModel),
    "trex": (TRexConfig, TRexModel),
    "pi0": (Pi0ModelConfig, Pi0),
}
# Fields a model needs at tiny scale beyond its config's defaults (π0's default backbone is the reference size).
TINY = {"pi0": lambda: {"backbone": Pi05Config.from_size("tiny", arch="pi0", state_encoding="suffix")}}
# `tau.module.data_stats`-shaped statistics: the processor's q01/q99 and the per-dim min/max (ForceFlow†'s min-max)
KEYS = ("observation.state", "action")
QUANTILES = {"q01": [-1.5] * 8, "q99": [1.8] * 8}
MINMAX = {"min": [-2.0 - 0.1 * i for i in range(8)], "max": [2.5 + 0.1 * i for i in range(8)]}
STATS = {
    "norm_stats": {"stats": dict.fromkeys(KEYS, QUANTILES), "eps": 1e-6},
    "minmax": dict.fromkeys(KEYS, MINMAX),
    "action_mean": [0.0] * 8,
    "tactile_scale": [1.0, 1.0, 1.0],
    "cbar_per_offset": [0.1] * 16,
}


def build(kind: str, seed: int = 0, training: bool = True, **overrides):
    cfg_cls, model_cls = MODELS[kind]
    torch.manual_seed(seed)
    model = model_cls(cfg_cls(**{**TINY.get(kind, dict)(), **overrides}), training=training)
    model.set_data_stats(STATS)
    return model


def open_gates(model, seed: int = 0):
    """Random adaRMS modulation: at the reference zero init every expert's residual gates are closed,
    so an untrained expert ignores the prefix (and the prefix gets no gradient through it)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, AdaRMSNorm):
                module.dense.weight.copy_(torch.randn(module.dense.weight.shape, generator=gen) * 0.1)
                module.dense.bias.copy_(torch.randn(module.dense.bias.shape, generator=gen) * 0.5)
    return model


def count(module) -> int:
    return 0 if module is None else sum(p.numel() for p in module.parameters())


def noise_time(model, b: int = 2, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(model.noise_shape(b), generator=gen), torch.rand(b, generator=gen) * 0.9 + 0.05


@pytest.fixture(autouse=True)
def one_thread():
    """One intra-op thread: on the shared 2-core machine two threads per test run 5-20x slower under load."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def batch():
    return make_batch()


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory):
    """A 4-episode τ data set on disk (datamodules.testing); read-only."""
    return write_tiny_dataset(tmp_path_factory.mktemp("models_data") / "tiny")
