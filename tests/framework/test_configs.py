"""Every config composes and instantiates; every experiment and ablation runs one step."""

import math

import hydra
import pytest
import torch
from omegaconf import OmegaConf

from tau.experiments.studies import PI0_BACKBONE
from tau.ssl import VIEWS
from tau.train import train
from tests.framework.conftest import CONF_DIR, EXPERIMENTS, PAPER_EXPERIMENTS, compose_train

FAST = ["trainer.fast_dev_run=true", "test_after_fit=false"]
TINY = ["backbone=tiny", "data=synthetic", "trainer=cpu", "optim=quick"]
# π0 at tiny: the tiny size with π0's architecture (as the studies run it; tau.experiments.studies.PI0_BACKBONE)
TINY_ARCH = {"pi0": list(PI0_BACKBONE)}


def test_there_is_an_experiment_per_tau_row_of_tables_1_and_2():
    assert set(EXPERIMENTS) >= {
        "tau_wrist",
        "tau_front",
        "tau_dual",
        "tau_wrist_no_action_seq",
        "tau_wrist_no_ssl",
        "tau_wrist_no_tactile",
    }


@pytest.mark.parametrize("experiment", PAPER_EXPERIMENTS)
def test_experiment_composes_to_the_paper_recipe(experiment, tmp_path):
    cfg = compose_train([f"experiment={experiment}", "data.root=/unused"], tmp_path)
    size = "pi0" if experiment == "pi0" else "pi05"  # the reference size of the row's architecture
    assert cfg.backbone.size_name == size and cfg.optim.lr == 5e-5 and cfg.optim.warmup_steps == 10000
    assert cfg.trainer.max_steps == 30000 and cfg.trainer.precision == "bf16-mixed"
    assert cfg.ssl.weight == 0.3 and cfg.ssl.w_min == 0.2 and cfg.ssl.w_max == 5.0
    OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_runs_one_step_on_tiny(experiment, tmp_path, tiny_root):
    cfg = compose_train([f"experiment={experiment}", *TINY, *TINY_ARCH.get(experiment, []), *FAST], tmp_path, tiny_root)
    assert cfg.backbone.size_name == "tiny"  # the command line wins over the experiment's defaults
    metrics, objects = train(cfg)
    assert objects["trainer"].global_step == 1
    assert metrics["train/loss"] > 0


@pytest.mark.parametrize("ablation", ["full", "no_action_seq", "no_ssl", "no_tactile"])
def test_ablation_runs_one_step(ablation, tmp_path, tiny_root):
    cfg = compose_train([f"ablation={ablation}", *FAST], tmp_path, tiny_root)
    metrics, objects = train(cfg)
    model = objects["model"].model
    ssl = getattr(model, "ssl", None)
    assert (ssl is not None) == (ablation in ("full", "no_action_seq"))
    assert hasattr(model, "tactile") == (ablation != "no_tactile")  # w/o Tactile Module = π0.5 itself
    assert ("train/ssl" in metrics) == (ssl is not None)
    if ablation == "no_action_seq":
        assert ssl.action_encoder is None


@pytest.mark.parametrize("view", sorted(VIEWS))
def test_view_sets_the_supervision_cameras(view, tmp_path):
    cfg = compose_train([f"ssl.view={view}"], tmp_path)
    assert list(cfg.data.target_cameras) == list(VIEWS[view])


def test_model_pi05_is_tau_without_touch(tmp_path, tiny_root):
    cfg = compose_train(["model=pi05", *FAST], tmp_path, tiny_root)
    _, objects = train(cfg)
    model = objects["model"].model
    assert type(model).__name__ == "Pi05" and not hasattr(model, "tactile") and not hasattr(model, "ssl")


@pytest.mark.parametrize(
    "group,option",
    [("trainer", o) for o in ("cpu", "gpu", "ddp", "fsdp")]
    + [("logger", o) for o in ("csv", "wandb", "tensorboard", "many")]
    + [("callbacks", o) for o in ("default", "ema")]
    + [("backbone", o) for o in ("tiny", "cpu", "small", "pi05")],
)
def test_group_option_composes_and_instantiates(group, option, tmp_path):
    if option == "tensorboard":
        pytest.importorskip("tensorboard", reason="optional extra: pip install -e .[tensorboard]")
    cfg = compose_train([f"{group}={option}"], tmp_path)
    node = cfg[group]
    if group == "trainer" and option in ("ddp", "fsdp"):
        strategy = hydra.utils.instantiate(node.strategy)
        assert type(strategy).__name__ == {"ddp": "DDPStrategy", "fsdp": "FSDPStrategy"}[option]
    elif group in ("logger", "callbacks"):
        objs = [hydra.utils.instantiate(v) for v in node.values()]
        assert objs
    elif group == "backbone":
        from tau.backbone import SIZES, Pi05Config
        from tau.conf import build_config

        built = build_config(Pi05Config, node, "backbone")
        assert built.size_name == option and built.vision == SIZES[option].vision  # the size is SIZES[option]
        assert built.gradient_checkpointing == (option == "pi05")  # the one true override (conf/backbone/pi05.yaml)


def test_wandb_is_offline_unless_the_user_opts_in(tmp_path):
    cfg = compose_train(["logger=wandb"], tmp_path)
    assert cfg.logger.wandb.offline is True


def test_slurm_launcher_config_composes(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    cfg = compose_train(["hydra/launcher=slurm"], tmp_path, hydra_node=True)
    assert cfg.hydra.launcher.gpus_per_node == 1
    assert "submitit" in cfg.hydra.launcher._target_.lower()


def test_unknown_ablation_fails_at_composition(tmp_path):
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException, match="ablation/no_sssl"):
        compose_train(["ablation=no_sssl"], tmp_path)


def test_conf_tree_has_the_groups_of_the_design():
    for group in (
        "model",
        "backbone",
        "data",
        "trainer",
        "logger",
        "callbacks",
        "experiment",
        "paths",
        "hydra",
        "optim",
        "debug",
    ):
        assert (CONF_DIR / group).is_dir(), group


def test_two_sweeps_never_share_a_directory(tmp_path):
    from omegaconf import OmegaConf

    dirs = set()
    for _ in range(3):
        cfg = compose_train([], tmp_path, hydra_node=True)
        dirs.add(OmegaConf.select(cfg, "hydra.sweep.dir"))
    assert len(dirs) == 3 and all("multiruns" in d for d in dirs)


def test_bf16_mixed_precision_runs_a_step_on_cpu(tmp_path, tiny_root):
    """The GPU recipe's `bf16-mixed` through the whole τ graph (autocast on CPU here; no GPU in CI)."""
    cfg = compose_train(["trainer.precision=bf16-mixed", *FAST], tmp_path, tiny_root)
    metrics, objects = train(cfg)
    assert objects["trainer"].precision == "bf16-mixed"
    assert all(p.dtype == torch.float32 for p in objects["model"].parameters())  # master weights stay fp32
    assert math.isfinite(metrics["train/loss"]) and math.isfinite(metrics["train/ssl"])


@pytest.mark.parametrize(
    "model,label",
    [
        ({"_target_": "tau.model.TauModel", "ablation": "full", "ssl": {"view": "front"}}, "τ-Front"),
        (
            {"_target_": "tau.model.TauModel", "ablation": "no_action_seq", "ssl": {"view": "wrist"}},
            "τ-Wrist w/o Action Seq.",
        ),
        ({"_target_": "tau.model.TauModel", "ablation": "no_ssl", "ssl": {"view": "dual"}}, "τ-DualView w/o SSL"),
        ({"_target_": "tau.models.pi05.model.Pi05"}, "π0.5 (w/o Tactile Module)"),
        ({"_target_": "tests.framework.test_model_seam.ToyModel"}, "ToyModel"),
    ],
)
def test_analysis_labels_runs_from_their_model_config(model, label, tmp_path):
    import pandas as pd

    from tau.analysis import Run

    assert Run(tmp_path, {"model": model}, pd.DataFrame()).variant == label
