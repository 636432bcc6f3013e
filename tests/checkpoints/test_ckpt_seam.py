"""π0 and pretrained weights through the configs: `model=pi0 backbone=pi0`, `backbone.init=DIR`, LoRA switches."""

import torch

from tau.conf import check_train_config
from tau.models import Pi0, build_model
from tau.testing import make_batch
from tests.framework.conftest import compose_train


def test_pi0_and_the_pretrained_weight_keys_compose(tmp_path):
    cfg = compose_train(
        ["model=pi0", "backbone=pi0", "backbone.init=/ckpt/pi0_base", "backbone.finetune.lora_vlm=true"], tmp_path
    )
    spec = check_train_config(cfg)["model"]
    assert spec["_target_"].endswith("Pi0")
    backbone = spec["backbone"]
    assert backbone["arch"] == "pi0" and backbone["max_token_len"] == 48 and backbone["init"] == "/ckpt/pi0_base"
    assert backbone["finetune"]["lora_vlm"] and backbone["finetune"]["vlm_rank"] == 16  # openpi's gemma_2b_lora


def test_tiny_pi0_on_the_seam_trains_and_samples(tmp_path):
    cfg = compose_train(["model=pi0", "backbone=tiny", "backbone.arch=pi0", "backbone.state_encoding=suffix"], tmp_path)
    torch.manual_seed(0)
    model = build_model(check_train_config(cfg)["model"])
    assert isinstance(model, Pi0) and type(model.backbone).__name__ == "Pi0Model"
    batch = make_batch(r=model.image_size)
    out = model.compute_loss(batch)
    out["total"].backward()
    assert model.backbone.state_proj.weight.grad.abs().sum() > 0
    assert model.predict_action(batch, num_steps=2).shape == (2, model.action_horizon, model.action_dim)


def test_forcevla_on_upstream_s_pi0_base_is_exactly_pi0_with_a_silent_fusion():
    from tau.backbone import Pi05Config
    from tau.models.forcevla import ForceVLAConfig, ForceVLAModel
    from tau.models.forcevla.vla_ops import masked_step_mean

    torch.manual_seed(0)
    backbone = Pi05Config.from_size("tiny", arch="pi0", state_encoding="suffix")
    model = ForceVLAModel(ForceVLAConfig(base="pi0", backbone=backbone)).eval()
    with torch.no_grad():
        model.limoe.out_proj.weight.zero_()
        model.limoe.out_proj.bias.zero_()
    batch = make_batch(r=model.image_size)
    bb, cfg = model.backbone, model.backbone.config
    noise = torch.randn(2, cfg.action_horizon, cfg.max_action_dim, generator=torch.Generator().manual_seed(1))
    time = torch.tensor([0.3, 0.7])
    obs = model.observation(batch)
    ref, _ = masked_step_mean(bb.compute_loss(obs, batch["actions"], noise=noise, time=time), batch["action_is_pad"])
    torch.testing.assert_close(model.compute_loss(batch, noise=noise, time=time)["il"], ref)
    torch.testing.assert_close(
        model.predict_action(batch, noise=noise, num_steps=3), bb.sample_actions(obs, noise=noise, num_steps=3)
    )
