"""Tiny-model fixtures for the backbone tests."""

import pytest
import torch
from backbone_testing import randomize_modulation

from tau.backbone import Pi05Config, Pi05Model


@pytest.fixture
def tiny_config() -> Pi05Config:
    return Pi05Config.from_size("tiny")


@pytest.fixture
def tiny_model(tiny_config) -> Pi05Model:
    torch.manual_seed(0)
    return randomize_modulation(Pi05Model(tiny_config).eval())
