"""LoRA through peft on both experts, freezing switches, gradient checkpointing."""

import copy

import pytest
import torch
from backbone_testing import make_actions, make_obs, randomize_modulation

from tau.backbone import Pi05Config, Pi05Model
from tau.backbone.finetune import FinetuneConfig, apply_finetune, merge_lora, set_gradient_checkpointing
from tau.checkpoints import check_model_keys

LM = "paligemma_with_expert.paligemma.model.language_model."
EXPERT = "paligemma_with_expert.gemma_expert.model."
VISION = "paligemma_with_expert.paligemma.model.vision_tower."


def _model(seed=0) -> Pi05Model:
    torch.manual_seed(seed)
    return randomize_modulation(Pi05Model(Pi05Config.from_size("tiny"))).train()


def _lora_count(spec, rank: int) -> int:
    """Adapters on q, k, v, o, gate, up, down: rank * (in + out) each, per layer."""
    w, q, kv, m = spec.width, spec.num_heads * spec.head_dim, spec.num_kv_heads * spec.head_dim, spec.mlp_dim
    per_layer = (w + q) + 2 * (w + kv) + (q + w) + 2 * (w + m) + (m + w)
    return spec.depth * rank * per_layer


def _count(model, prefix="", trainable=None):
    return sum(
        p.numel()
        for n, p in model.named_parameters()
        if n.startswith(prefix) and (trainable is None or p.requires_grad == trainable)
    )


def test_lora_on_both_experts_changes_the_trainable_count_as_openpi_does():
    model = _model()
    cfg = model.config
    total_before = _count(model)
    counts = apply_finetune(model, FinetuneConfig(lora_vlm=True, lora_expert=True, vlm_rank=4, expert_rank=2))
    lora = _lora_count(cfg.vlm, 4) + _lora_count(cfg.expert, 2)
    assert counts["lora"] == lora and counts["total"] == total_before + lora
    base = _count(model, LM) + _count(model, EXPERT) - lora  # both streams frozen but their adapters
    assert counts["trainable"] == counts["total"] - base
    assert _count(model, VISION, trainable=False) == 0  # openpi keeps training the vision tower
    frozen = [n for n, p in model.named_parameters() if n.startswith((LM, EXPERT)) and p.requires_grad]
    assert frozen and all(".lora_" in n for n in frozen)
    q = model.paligemma_with_expert.gemma_expert.model.layers[0].self_attn.q_proj
    assert q.lora_A["default"].weight.shape[0] == 2 and q.scaling["default"] == 32.0 / 2  # per-stream rank, alpha


def test_lora_trains_only_adapters_in_the_streams_and_merges_back():
    model = _model()
    apply_finetune(model, FinetuneConfig(lora_vlm=True, lora_expert=True, vlm_rank=4, expert_rank=4))
    frozen_before = {n: p.detach().clone() for n, p in model.named_parameters() if not p.requires_grad}
    vision_before = next(model.vision_tower.parameters()).detach().clone()
    obs, actions = make_obs(model, 4, num_images=1), make_actions(model, 4)
    noise, time = torch.randn(4, 10, 32), torch.rand(4) * 0.9 + 0.05
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3)
    losses = []
    for _ in range(8):
        loss = model.compute_loss(obs, actions, noise=noise, time=time).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0]
    assert all(torch.equal(p, frozen_before[n]) for n, p in model.named_parameters() if n in frozen_before)
    assert not torch.equal(next(model.vision_tower.parameters()), vision_before)
    b = model.paligemma_with_expert.paligemma.model.language_model.layers[1].mlp.down_proj.lora_B["default"].weight
    assert b.abs().sum() > 0  # peft starts lora_B at zero: it moved
    model.eval()
    adapted = model.sample_actions(obs, noise=noise, num_steps=3)
    assert merge_lora(model) == 2 * 3 * 7
    check_model_keys(model)  # the plain key table again: exportable to openpi / LeRobot
    torch.testing.assert_close(model.sample_actions(obs, noise=noise, num_steps=3), adapted, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize(
    "switch, prefixes",
    [
        ("freeze_vision", (VISION,)),
        ("freeze_vlm", (LM, "paligemma_with_expert.paligemma.model.multi_modal_projector.")),
        ("freeze_expert", (EXPERT,)),
    ],
)
def test_freezing_switches(switch, prefixes):
    model = _model()
    apply_finetune(model, FinetuneConfig(**{switch: True}))
    model.compute_loss(make_obs(model, 2, num_images=1), make_actions(model, 2)).mean().backward()
    for name, p in model.named_parameters():
        frozen = name.startswith(prefixes)
        assert p.requires_grad != frozen, name
        if frozen:
            assert p.grad is None, name
    assert model.action_in_proj.weight.grad is not None


def test_a_frozen_stream_freezes_its_adapters_too():
    model = _model()
    apply_finetune(model, FinetuneConfig(lora_expert=True, freeze_expert=True))
    assert _count(model, EXPERT, trainable=True) == 0 and _count(model, LM, trainable=False) == 0


def test_unknown_target_module_is_named():
    with pytest.raises(ValueError, match="qkv_proj"):
        FinetuneConfig(lora_vlm=True, target_modules=["qkv_proj"])


def test_gradient_checkpointing_switch_gives_the_same_gradients():
    plain, ckpt = _model(), _model()
    set_gradient_checkpointing(ckpt, True)
    assert ckpt.config.gradient_checkpointing and ckpt.vision_tower.gradient_checkpointing
    obs, actions = make_obs(plain, 2, num_images=1), make_actions(plain, 2)
    noise, time = torch.randn(2, 10, 32), torch.tensor([0.3, 0.7])
    for m in (plain, ckpt):
        m.compute_loss(obs, actions, noise=noise, time=time).mean().backward()
    for (name, a), b in zip(plain.named_parameters(), ckpt.parameters()):
        torch.testing.assert_close(b.grad, a.grad, atol=1e-6, rtol=1e-5, msg=name)


def test_finetune_leaves_unswitched_parameters_as_they_were():
    model = _model()
    model.action_out_proj.requires_grad_(False)  # a choice made before, outside the switches
    reference = copy.deepcopy(model)
    apply_finetune(model, FinetuneConfig(lora_vlm=True))
    assert not model.action_out_proj.weight.requires_grad
    assert _count(model, EXPERT, trainable=True) == _count(reference, EXPERT)
