"""Tiny checkpoint fixtures: a π0.5 and a π0 model and their files in openpi's and LeRobot's layouts."""

import pytest
from ckpt_testing import norm_stats, tiny_model, write_lerobot, write_openpi


@pytest.fixture(params=["pi05", "pi0"])
def arch(request) -> str:
    return request.param


@pytest.fixture
def openpi_dir(tmp_path, arch):
    model = tiny_model(arch, "openpi")
    return model, write_openpi(model, tmp_path / f"openpi_{arch}", stats=norm_stats())


@pytest.fixture
def lerobot_dir(tmp_path, arch):
    model = tiny_model(arch, "lerobot")
    return model, write_lerobot(model, tmp_path / f"lerobot_{arch}", stats=norm_stats())
