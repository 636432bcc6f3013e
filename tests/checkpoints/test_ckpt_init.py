"""`backbone.init=DIR`: τ built from a checkpoint, E_tou and the SSL target encoder re-filled, conventions."""

import dataclasses
import shutil

import pytest
import torch
from ckpt_testing import norm_stats, tiny_config, tiny_model

from tau.backbone.config import FinetuneConfig
from tau.checkpoints import backbone_config_for_init, build_backbone, init_tau, save_checkpoint
from tau.model import TauConfig, TauModel
from tau.models import Pi0, Pi05
from tau.models.pi0 import Pi0ModelConfig
from tau.models.pi05 import Pi05ModelConfig
from tau.testing import make_batch


@pytest.fixture
def checkpoint(tmp_path):
    source = tiny_model("pi05")
    return source, save_checkpoint(source, tmp_path / "pi05_tiny", "openpi", norm_stats=norm_stats())


def _tau_backbone(directory, **overrides):
    """What conf/backbone/<size>.yaml + backbone.init=DIR give: our own conventions, the checkpoint's sizes."""
    values = dict(
        init=str(directory), tokenizer="byte", action_horizon=10, loss_over_padded_dims=False, max_token_len=96
    )
    values.update(overrides)
    return dataclasses.replace(tiny_config(), **values)


def _equal_to(module, reference: dict) -> bool:
    state = module.state_dict()
    return state.keys() == reference.keys() and all(torch.equal(state[k], reference[k]) for k in reference)


def test_tau_built_from_a_checkpoint_starts_e_tou_and_the_target_encoder_from_the_loaded_tower(checkpoint):
    source, directory = checkpoint
    torch.manual_seed(0)
    with pytest.warns(UserWarning, match="following the checkpoint's conventions"):
        model = TauModel(TauConfig(backbone=_tau_backbone(directory)))
    tower = source.vision_tower.state_dict()
    assert _equal_to(model.backbone.vision_tower, tower)
    assert _equal_to(model.tactile.touch_encoder.tower, tower)
    assert _equal_to(model.ssl.target_encoder, tower)
    touch = next(model.tactile.touch_encoder.tower.parameters())
    assert touch.data_ptr() != next(model.backbone.vision_tower.parameters()).data_ptr()  # copies, not shared
    assert all(not p.requires_grad for p in model.ssl.target_encoder.parameters())
    cfg = model.config.backbone  # what the model's checkpoints save: the checkpoint's conventions
    assert cfg is model.backbone.config and cfg.loss_over_padded_dims and cfg.max_token_len == 200
    model.set_cbar([0.1, 0.1, 0.1])
    out = model.compute_loss(make_batch(r=cfg.image_size))
    assert torch.isfinite(out["total"])


def test_inference_rebuild_reads_no_checkpoint(checkpoint, tmp_path):
    _, directory = checkpoint
    with pytest.warns(UserWarning):
        trained = Pi05(Pi05ModelConfig(backbone=_tau_backbone(directory)))
    moved = tmp_path / "moved"
    shutil.move(directory, moved)  # the pretrained directory is gone at deployment
    rebuilt = Pi05(Pi05ModelConfig(backbone=trained.config.backbone), training=False)
    assert rebuilt.backbone.config == trained.backbone.config


def test_init_tau_refills_copies_made_before_loading(checkpoint):
    source, directory = checkpoint
    torch.manual_seed(1)
    model = TauModel(TauConfig(backbone=_tau_backbone(directory, init=None)))
    tower = source.vision_tower.state_dict()
    assert not _equal_to(model.tactile.touch_encoder.tower, tower)
    report = init_tau(model, directory)
    assert report.ok
    assert _equal_to(model.backbone.vision_tower, tower)
    assert _equal_to(model.tactile.touch_encoder.tower, tower) and _equal_to(model.ssl.target_encoder, tower)


def test_checkpoint_conventions_win_and_are_announced(checkpoint):
    _, directory = checkpoint
    config = _tau_backbone(directory, max_token_len=64)
    with pytest.warns(UserWarning, match=r"loss_over_padded_dims: False -> True.*max_token_len: 64 -> 200"):
        resolved = backbone_config_for_init(directory, config)
    assert resolved.loss_over_padded_dims and resolved.max_token_len == 200
    assert resolved.action_horizon == 10 and resolved.action_dim == 8  # the data's fields stay the config's
    kept = backbone_config_for_init(directory, config, conventions="config")
    assert not kept.loss_over_padded_dims and kept.max_token_len == 64


def test_a_backbone_size_that_names_another_model_is_an_error(checkpoint):
    _, directory = checkpoint
    from tau.backbone import Pi05Config

    with pytest.raises(ValueError, match=r"not the checkpoint's model: vision"):
        backbone_config_for_init(directory, Pi05Config.from_size("tiny", state_encoding="text"))


def test_lora_on_loaded_weights_and_the_model_seam_for_pi0(tmp_path):
    source = tiny_model("pi0")
    directory = save_checkpoint(source, tmp_path / "pi0_tiny", "lerobot", norm_stats=norm_stats())
    lora = FinetuneConfig(lora_vlm=True, lora_expert=True, vlm_rank=2, expert_rank=2)
    config = dataclasses.replace(tiny_config("pi0"), init=str(directory), tokenizer="byte", finetune=lora)
    model = Pi0(Pi0ModelConfig(backbone=config))
    base = model.backbone.paligemma_with_expert.gemma_expert.model.layers[0].self_attn.q_proj.base_layer.weight
    assert torch.equal(
        base, source.state_dict()["paligemma_with_expert.gemma_expert.model.layers.0.self_attn.q_proj.weight"]
    )
    assert not base.requires_grad
    with pytest.raises(ValueError, match="model=pi05 runs a 'pi05' backbone"):
        Pi05(Pi05ModelConfig(backbone=config))
    assert build_backbone(dataclasses.replace(config, init=None, finetune=FinetuneConfig())).config.arch == "pi0"
