"""`backbone.vision_tower=cnn`: the CPU-scale conv tower keeps SigLIP's token interface, keys and checkpoints."""

import dataclasses

import pytest
import torch

from tau.backbone import Pi05Config, build_model
from tau.backbone.cnn import CnnVisionTower, cnn_channels
from tau.backbone.config import SiglipSpec
from tau.checkpoints import LayoutError, check_model_keys, init_tau, read_checkpoint, save_checkpoint
from tau.model import TauConfig, TauModel
from tau.models.checkpoint import load_inference_checkpoint, save_inference_checkpoint
from tau.testing import make_batch

SPEC = SiglipSpec(width=32, depth=1, mlp_dim=64, num_heads=2, patch_size=8)


def _cnn_config(**overrides) -> Pi05Config:
    values = dict(vision_tower="cnn", vision=SPEC, image_size=32, action_horizon=10)
    return Pi05Config.from_size("tiny", **(values | overrides))


def test_the_tower_gives_one_token_per_patch_in_row_major_order():
    torch.manual_seed(0)
    tower = CnnVisionTower(SPEC, image_size=32).eval()
    assert cnn_channels(SPEC) == [8, 16, 32]  # three stride-2 stages, doubling to the width at stride 8
    images = torch.rand(2, 3, 32, 32) * 2 - 1
    tokens = tower(images)
    assert tokens.shape == (2, 16, 32) and torch.isfinite(tokens).all()
    # the position table's row k is added to token k alone (the grid flattened row-major, as SigLIP's patches)
    with torch.no_grad():
        before = tower(images)
        tower.vision_model.embeddings.position_embedding.weight[5] += torch.randn(32)
        after = tower(images)
    changed = (after - before).abs().amax(dim=-1) > 1e-4  # (B, N)
    assert changed[:, 5].all() and changed.sum() == 2


def test_another_resolution_needs_the_position_table_resampled():
    tower = CnnVisionTower(SPEC, image_size=32)
    images = torch.rand(1, 3, 64, 64)
    with pytest.raises(ValueError, match="built for 32 px, got 64 px"):
        tower(images)
    assert tower(images, interpolate_pos_encoding=True).shape == (1, 64, 32)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        (dict(vision_tower="resnet"), "vision_tower='resnet'; expected one of"),
        (dict(vision=dataclasses.replace(SPEC, patch_size=12), image_size=36), "power of two"),
        (dict(vision=dataclasses.replace(SPEC, width=30, num_heads=2)), "must be divisible by 4"),
    ],
)
def test_invalid_conv_towers_are_config_errors(overrides, match):
    with pytest.raises(ValueError, match=match):
        _cnn_config(**overrides)


@pytest.mark.parametrize("size", ["tiny", "cpu"])
def test_the_key_table_is_the_modules(size):
    check_model_keys(build_model(Pi05Config.from_size(size, vision_tower="cnn")))
    check_model_keys(build_model(Pi05Config.from_size(size, vision_tower="cnn", image_size=64)))


def test_tau_copies_the_conv_tower_into_e_tou_and_the_target_encoder():
    torch.manual_seed(0)
    model = TauModel(TauConfig(backbone=_cnn_config()))
    tower = model.backbone.vision_tower.state_dict()
    for copy in (model.tactile.touch_encoder.tower, model.ssl.target_encoder):
        assert isinstance(copy, CnnVisionTower)
        assert all(torch.equal(copy.state_dict()[k], v) for k, v in tower.items())
    model.set_cbar([0.1, 0.1, 0.1])
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    for _ in range(2):  # at step 0 the adaRMS gates are zero: no gradient reaches the prefix yet
        opt.zero_grad()
        out = model.compute_loss(make_batch(r=32))
        assert torch.isfinite(out["total"])
        out["total"].backward()
        opt.step()
    for tower in (model.backbone.vision_tower, model.tactile.touch_encoder.tower):
        grad = tower.vision_model.embeddings.down[0].conv.weight.grad
        assert grad is not None and grad.abs().sum() > 0


def test_a_conv_checkpoint_round_trips_and_initializes_tau_but_is_not_exported(tmp_path):
    torch.manual_seed(0)
    trained = TauModel(TauConfig(backbone=_cnn_config()), training=False)
    directory = save_inference_checkpoint(tmp_path / "cnn", trained)
    loaded, _ = load_inference_checkpoint(directory)
    batch = make_batch(r=32)
    noise = torch.randn(2, 10, trained.backbone.config.max_action_dim)
    assert torch.equal(trained.predict_action(batch, noise=noise), loaded.predict_action(batch, noise=noise))
    info = read_checkpoint(directory)
    assert info.config.vision_tower == "cnn" and info.config.vision == SPEC and info.config.image_size == 32
    torch.manual_seed(1)
    fresh = TauModel(TauConfig(backbone=_cnn_config()))
    assert init_tau(fresh, directory).ok
    source = trained.backbone.vision_tower.state_dict()
    for tower in (fresh.backbone.vision_tower, fresh.tactile.touch_encoder.tower, fresh.ssl.target_encoder):
        assert all(torch.equal(tower.state_dict()[k], v) for k, v in source.items())
    with pytest.raises(ValueError, match="not the checkpoint's model: vision_tower"):
        TauModel(TauConfig(backbone=dataclasses.replace(_cnn_config(), vision_tower="siglip", init=str(directory))))
    with pytest.raises(LayoutError, match="no equivalent in the openpi layout"):
        save_checkpoint(trained.backbone, tmp_path / "op", "openpi")
