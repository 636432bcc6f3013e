"""ForceVLA†: the LIMoE fusion, the tactile-token switches, π0.5 when the fusion is silent."""

import pytest
import torch

from tau.models.forcevla import ForceVLAConfig
from tau.models.forcevla.moe import SparseMoE, num_groups
from tau.models.forcevla.pseudo_wrench import WRENCH_DIM
from tau.models.forcevla.vla_ops import masked_step_mean
from tests.models.conftest import build, count, noise_time


def test_num_groups_follows_flaxformer():
    assert num_groups(817, 16, 4) == 817  # prime: one token per group (ForceVLA's deployment layout)
    assert num_groups(32 * 817, 16, 4) == 3268  # 8 tokens per group at batch 32
    assert num_groups(228, 16, 4) == 76
    assert num_groups(64, 16, 4) == 4


def test_capacity_drops_the_least_confident_tokens_onto_the_residual():
    torch.manual_seed(0)
    moe = SparseMoE(
        8,
        num_experts=4,
        mlp_dim=16,
        capacity_factor=1.0,
        min_capacity=4,
        max_group_size=16,
        jitter_noise=0.0,
        dropout=0.0,
    )
    with torch.no_grad():
        moe.router.weight.zero_()
        moe.router.weight[0, 0] = 1.0  # expert 0's logit = x[0]
        moe.router.bias.zero_()
    x = torch.ones(1, 64, 8)
    x[0, :, 0] = torch.arange(1.0, 65.0) / 16  # every token picks expert 0 (logit x[0] > 0), more surely as x[0] grows
    out, stats = moe(x, train=False)  # 4 groups of 16 contiguous tokens, capacity max(16 / 4, 4) = 4
    kept = out.abs().sum(-1)[0] > 0
    assert kept.tolist() == ([False] * 12 + [True] * 4) * 4  # per group its four most confident tokens
    assert stats["dropped_frac"].item() == pytest.approx(48 / 64)
    assert stats["load/e0"].item() == 1.0


def test_router_statistics_at_uniform_routing():
    torch.manual_seed(0)
    moe = SparseMoE(8, 4, 16, 1.0, 4, 16, 0.0, 0.0)
    with torch.no_grad():
        moe.router.weight.zero_()
    _, stats = moe(torch.randn(2, 8, 8), train=False)
    assert stats["entropy"].item() == pytest.approx(torch.log(torch.tensor(4.0)).item())
    assert stats["aux_loss"].item() == pytest.approx(1.0)


def test_loss_decreases_on_a_fixed_batch_and_actions_have_the_right_shape(batch):
    model = build("forcevla")
    noise, time = noise_time(model)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(20):
        out = model.compute_loss(batch, noise=noise, time=time)
        opt.zero_grad()
        out["total"].backward()
        opt.step()
        losses.append(out["total"].item())
    assert losses[-1] < 0.5 * losses[0], losses
    assert torch.equal(out["total"], out["il"])  # the flow loss only; router terms are diagnostics
    assert {"aux_loss", "z_loss", "dropped_frac", "entropy", "load/e3"} <= set(out["router"])
    assert not any(v.requires_grad for v in out["router"].values())
    model.eval()
    acts = model.predict_action(batch, noise=noise)
    assert acts.shape == (2, 10, 8) and torch.isfinite(acts).all()
    torch.testing.assert_close(model.predict_action(batch, noise=noise), acts)


def test_silent_fusion_is_exactly_pi05(batch):
    """With the LIMoE output projection at zero the tactile pathway adds nothing: π0.5's loss and actions."""
    model = build("forcevla").eval()
    with torch.no_grad():
        model.limoe.out_proj.weight.zero_()
        model.limoe.out_proj.bias.zero_()
    noise, time = noise_time(model)
    bb = model.backbone
    obs = model.observation(batch)
    ref, _ = masked_step_mean(bb.compute_loss(obs, batch["actions"], noise=noise, time=time), batch["action_is_pad"])
    torch.testing.assert_close(model.compute_loss(batch, noise=noise, time=time)["il"], ref)
    torch.testing.assert_close(model.predict_action(batch, noise=noise), bb.sample_actions(obs, noise=noise))


def test_touch_reaches_the_actions(batch):
    model = build("forcevla").eval()
    noise, time = noise_time(model)
    other = dict(batch, tactile=batch["tactile"].flip(-1) * 2)
    assert not torch.allclose(model.predict_action(batch, noise=noise), model.predict_action(other, noise=noise))
    model.compute_loss(batch, noise=noise, time=time)["total"].backward()
    assert model.force_tokens.force_in_proj.weight.grad.abs().sum() > 0
    assert model.limoe.moe.wi.grad.abs().sum() > 0


def test_tactile_encoder_switches_change_the_parameters_and_tokens(batch):
    joint, per_sensor, cnn = (
        build("forcevla"),
        build("forcevla", wrench_tokens="per_sensor"),
        build("forcevla", tactile_encoder="cnn"),
    )
    w = joint.backbone.config.vlm.width
    assert count(joint.force_tokens) == (2 * WRENCH_DIM + 1) * w
    assert count(per_sensor.force_tokens) == 2 * (WRENCH_DIM + 1) * w
    assert count(cnn) - count(cnn.force_tokens) == count(joint) - count(joint.force_tokens)
    assert count(cnn.force_tokens) == 2 * count(cnn.force_tokens.tactile_cnn[0])
    assert joint.force_tokens(batch["tactile"]).shape == (2, 1, w)
    assert per_sensor.force_tokens(batch["tactile"]).shape == (2, 2, w)
    assert cnn.force_tokens(batch["tactile"]).shape == (2, 2, w)


def test_fused_selection_switch(batch):
    model = build("forcevla").eval()
    upstream = build("forcevla", fused_select="upstream_last_h").eval()
    upstream.load_state_dict(model.state_dict())
    h, n_p = 10, 113
    prefix_out = torch.randn(2, n_p, model.backbone.config.vlm.width)
    fused, _ = model.limoe(torch.cat([prefix_out, model.force_tokens(batch["tactile"])], dim=1))
    real = torch.ones(2, n_p, dtype=torch.bool)
    sel, _ = model.fuse(prefix_out, batch["tactile"], real)
    assert torch.equal(sel, fused[:, -1:].expand(-1, h, -1))  # the tactile token's fused output, broadcast
    sel_up, _ = upstream.fuse(prefix_out, batch["tactile"], real)
    assert torch.equal(sel_up, fused[:, -h:])  # upstream: the last H fused tokens


def test_padded_prompt_positions_enter_the_fusion_without_their_gradient(batch):
    """padded_prefix_grad=False (default): the same fused tokens as upstream's end-to-end gradient, but the padded
    positions' outputs pass no gradient back to the VLM; the real positions' do, in both."""
    model = build("forcevla").eval()
    upstream = build("forcevla", padded_prefix_grad=True).eval()
    upstream.load_state_dict(model.state_dict())
    prefix_out = torch.randn(2, 40, model.backbone.config.vlm.width)
    pad = torch.ones(2, 40, dtype=torch.bool)
    pad[:, 30:] = False  # the prompt's padding
    grads = []
    for m in (model, upstream):
        x = prefix_out.clone().requires_grad_(True)
        sel, _ = m.fuse(x, batch["tactile"], pad)
        sel.square().sum().backward()
        grads.append((sel.detach(), x.grad))
    (sel, g), (sel_up, g_up) = grads
    assert torch.equal(sel, sel_up)
    assert torch.all(g[:, 30:] == 0) and g_up[:, 30:].abs().sum() > 0
    torch.testing.assert_close(g[:, :30], g_up[:, :30])
    assert g[:, :30].abs().sum() > 0


def test_deterministic_fusion_switch_turns_off_dropout_and_jitter_in_training():
    x = torch.randn(2, 20, 128)
    default, upstream = build("forcevla").limoe.train(), build("forcevla", deterministic_fusion=True).limoe.train()
    torch.manual_seed(1)
    a, _ = default(x)
    b, _ = default(x)
    assert not torch.equal(a, b)  # dropout + router jitter in training
    c, _ = upstream(x)
    d, _ = upstream(x)
    assert torch.equal(c, d)
    assert torch.equal(c, upstream.eval()(x)[0])


def test_config_validation():
    with pytest.raises(ValueError, match="needs a pi0 backbone"):
        ForceVLAConfig(base="pi0")  # the default backbone is π0.5's
    with pytest.raises(ValueError, match="did you mean 'pseudo_wrench'"):
        ForceVLAConfig(tactile_encoder="pseudowrench")
    with pytest.raises(ValueError, match="fused_select"):
        ForceVLAConfig(fused_select="last")
