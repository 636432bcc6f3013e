"""Compose the real Hydra config (conf/) the way `python train.py` does, on a tiny data set."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import open_dict

from datamodules.testing import write_tiny_dataset
from tau.conf import register_resolvers, register_schemas

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))
# The paper's recipe (Tables 1-2 rows); the sim_* experiments are the CPU-scale studies (tests/experiments).
PAPER_EXPERIMENTS = [e for e in EXPERIMENTS if not e.startswith("sim_")]


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    return write_tiny_dataset(tmp_path_factory.mktemp("data") / "tiny")


def compose_train(overrides: list[str], output_dir: Path, data_root: Path | None = None, hydra_node: bool = False):
    """The composed train config with paths pointed into the test's temp dir."""
    register_resolvers()
    register_schemas()
    GlobalHydra.instance().clear()
    extra = [] if data_root is None else [f"data.root={data_root}", "data.generator=null", "data.batch_size=2"]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=[*overrides, *extra], return_hydra_config=True)
    HydraConfig.instance().set_config(cfg)
    with open_dict(cfg):
        cfg.paths.output_dir = str(output_dir)
        cfg.paths.cache_dir = str(output_dir / "cache")
        if not hydra_node:
            del cfg["hydra"]  # a real run's cfg has no hydra node either (it lives in HydraConfig)
    return cfg
