"""The `tau` layout (the project's inference checkpoint) as a conversion source and target."""

import dataclasses
import json

import pytest
import torch
from ckpt_testing import LOAD_ARGS, norm_stats, outputs, tiny_config, tiny_model, write_openpi
from safetensors import safe_open

from tau.checkpoints import convert, load_model, read_checkpoint
from tau.checkpoints.__main__ import main
from tau.checkpoints.keys import EXPERT_LM_HEAD
from tau.model import TauConfig, TauModel
from tau.models.checkpoint import load_inference_checkpoint, save_inference_checkpoint


def _tensors(directory) -> dict:
    with safe_open(str(directory / "model.safetensors"), framework="pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118


def test_openpi_to_tau_runs_on_the_seam_and_back_is_bit_identical(tmp_path, arch):
    source = tiny_model(arch)
    directory = write_openpi(source, tmp_path / "op", stats=norm_stats())
    if arch == "pi0":  # mean / std statistics have no place in the quantile-only inference checkpoint
        with pytest.warns(UserWarning, match="mean_std"):
            tau_dir = convert(directory, tmp_path / "tau", "openpi", "tau", vision_num_heads=2)
    else:
        tau_dir = convert(directory, tmp_path / "tau", "openpi", "tau", vision_num_heads=2)
    assert set((tau_dir).iterdir()) == {tau_dir / "model.safetensors", tau_dir / "config.json"}
    model, config = load_inference_checkpoint(tau_dir)  # the seam's own strict loader
    assert type(model).__name__ == ("Pi0" if arch == "pi0" else "Pi05")
    assert model.cameras == ("base_0_rgb", "left_wrist_0_rgb", "right_wrist_0_rgb")  # openpi's image slots
    if arch == "pi05":
        assert config["stats"]["norm_stats"]["stats"]["action"]["q01"] == norm_stats()["action"]["q01"]
    else:
        assert config["stats"] is None and config["provenance"]["norm_stats"] == norm_stats()
    backbone = model.backbone
    backbone.config = dataclasses.replace(backbone.config, tokenizer="byte")
    backbone._tokenizer = None
    assert all(torch.equal(a, b) for a, b in zip(outputs(backbone), outputs(source)))
    back = convert(tau_dir, tmp_path / "op2", "tau", "openpi")
    original, again = _tensors(directory), _tensors(back)
    assert original.keys() == again.keys()
    assert all(torch.equal(original[k], again[k]) for k in original if k != EXPERT_LM_HEAD)  # the unused head is zeros
    assert torch.equal(again[EXPERT_LM_HEAD], torch.zeros_like(original[EXPERT_LM_HEAD]))


def test_tau_model_checkpoint_converts_its_backbone_and_lists_the_rest(tmp_path, capsys):
    torch.manual_seed(0)
    backbone = dataclasses.replace(tiny_config(), tokenizer="byte", action_horizon=10)
    tau = TauModel(TauConfig(backbone=backbone), training=False)
    stats = {
        "norm_stats": {"stats": {k: {"q01": v["q01"], "q99": v["q99"]} for k, v in norm_stats().items()}, "eps": 1e-6}
    }
    tau_dir = save_inference_checkpoint(tmp_path / "tau", tau, stats=stats)
    info = read_checkpoint(tau_dir)
    assert (
        info.layout == "tau" and info.config.vision == backbone.vision and info.conventions.normalization == "quantile"
    )
    _, report, _ = load_model(tau_dir, **LOAD_ARGS)
    assert report.ok and any("tactile." in item and "not part of the backbone" in item for item in report.ignored)
    with pytest.warns(UserWarning, match="no mean / std"):
        openpi = convert(tau_dir, tmp_path / "op", "tau", "openpi")
    assert not (openpi / "assets").exists()  # q01 / q99 only: openpi's file needs mean and std
    lerobot = convert(tau_dir, tmp_path / "lr", "tau", "lerobot")
    assert read_checkpoint(lerobot).norm_stats["action"]["q99"] == pytest.approx(norm_stats()["action"]["q99"])
    model, report, _ = load_model(openpi, **LOAD_ARGS)
    assert report.ok
    assert all(torch.equal(model.state_dict()[k], v) for k, v in tau.backbone.state_dict().items())
    assert main(["inspect", str(tau_dir)]) == 0
    assert "layout tau" in capsys.readouterr().out


def test_a_lora_backbone_must_be_merged_first(tmp_path):
    from tau.backbone.config import FinetuneConfig
    from tau.checkpoints import LayoutError
    from tau.models import Pi05
    from tau.models.pi05 import Pi05ModelConfig

    backbone = dataclasses.replace(tiny_config(), tokenizer="byte", finetune=FinetuneConfig(lora_vlm=True))
    model = Pi05(Pi05ModelConfig(backbone=backbone), training=False)
    directory = save_inference_checkpoint(tmp_path / "lora", model)
    with pytest.raises(LayoutError, match="merge_lora"):
        read_checkpoint(directory)
    json.loads((directory / "config.json").read_text())
