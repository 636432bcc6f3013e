"""π0: state token in the suffix, action-time MLP, plain RMSNorm expert, on π0.5's machinery."""

import pytest
import torch
from backbone_testing import make_actions, make_obs

from tau.backbone import Pi0Model, Pi05Config, Pi05Model, build_model
from tau.backbone.attention import make_attention_mask
from tau.backbone.flow import time_sincos
from tau.backbone.gemma import AdaRMSNorm, RMSNorm


@pytest.fixture
def pi0() -> Pi0Model:
    torch.manual_seed(0)
    model = build_model(Pi05Config.from_size("tiny", arch="pi0", state_encoding="suffix")).eval()
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():  # non-trivial norms so the test would see a wrong one
        for m in model.modules():
            if isinstance(m, RMSNorm):
                m.weight.copy_(torch.randn(m.weight.shape, generator=gen) * 0.1)
    return model


def test_pi0_heads_and_expert_norms_have_pi0_names(pi0):
    keys = set(pi0.state_dict())
    for name in ("state_proj", "action_time_mlp_in", "action_time_mlp_out", "action_in_proj", "action_out_proj"):
        assert f"{name}.weight" in keys and f"{name}.bias" in keys
    assert not any(k.startswith("time_mlp_") for k in keys)
    assert "paligemma_with_expert.gemma_expert.model.layers.0.input_layernorm.weight" in keys
    assert not any(isinstance(m, AdaRMSNorm) for m in pi0.modules())
    w = pi0.config.expert.width
    assert pi0.state_proj.weight.shape == (w, 32) and pi0.action_time_mlp_in.weight.shape == (w, 2 * w)


def test_arch_and_state_encoding_must_agree():
    with pytest.raises(ValueError, match="π0 puts the state in the suffix"):
        Pi05Config.from_size("tiny", arch="pi0")
    with pytest.raises(ValueError, match="π0 puts the state in the suffix"):
        Pi05Config.from_size("tiny", state_encoding="suffix")
    with pytest.raises(ValueError, match="use tau.backbone.build_model"):
        Pi05Model(Pi05Config.from_size("tiny", arch="pi0", state_encoding="suffix"))


def test_reference_pi0_size_uses_48_prompt_tokens():
    cfg = Pi05Config.from_size("pi0")
    assert cfg.arch == "pi0" and cfg.max_token_len == 48 and Pi05Config.from_size("pi05").max_token_len == 200


def test_suffix_is_state_token_then_action_time_tokens(pi0):
    obs = make_obs(pi0, 2)
    prefix = pi0.embed_prefix(obs)
    x_t, time = torch.randn(2, pi0.config.action_horizon, 32), torch.tensor([0.3, 0.9])
    suffix = pi0.embed_suffix(x_t, time, prefix.state)
    h = pi0.config.action_horizon
    assert suffix.embs.shape == (2, 1 + h, pi0.config.expert.width) and suffix.cond is None
    assert suffix.ar_masks[0].tolist() == [True, True] + [False] * (h - 1)
    state = torch.nn.functional.pad(obs["state"], (0, 32 - obs["state"].shape[1]))
    torch.testing.assert_close(suffix.embs[:, 0], pi0.state_proj(state))
    t_emb = time_sincos(time, pi0.config.expert.width)[:, None].expand(-1, h, -1)
    mixed = torch.cat([pi0.action_in_proj(x_t), t_emb], dim=-1)
    expected = pi0.action_time_mlp_out(torch.nn.functional.silu(pi0.action_time_mlp_in(mixed)))
    torch.testing.assert_close(suffix.embs[:, 1:], expected)


def test_attention_blocks_prefix_state_actions(pi0):
    """Prefix never sees the suffix; the state token never sees the actions; actions see all."""
    obs = make_obs(pi0, 1, num_images=1)
    prefix = pi0.embed_prefix(obs)
    suffix = pi0.embed_suffix(torch.zeros(1, pi0.config.action_horizon, 32), torch.ones(1), prefix.state)
    mask = make_attention_mask(
        torch.cat([prefix.pad_masks, suffix.pad_masks], 1), torch.cat([prefix.ar_masks, suffix.ar_masks], 1)
    )[0]
    n = prefix.pad_masks.shape[1]
    assert not mask[:n, n:].any()  # prefix -> suffix blocked
    assert mask[n, :n][prefix.pad_masks[0]].all() and mask[n, n] and not mask[n, n + 1 :].any()  # state
    assert mask[n + 1 :, n:].all()  # actions see the state and each other


def test_cached_sampling_equals_uncached(pi0):
    obs = make_obs(pi0, 2)
    noise = torch.randn(2, pi0.config.action_horizon, 32, generator=torch.Generator().manual_seed(3))
    cached = pi0.sample_actions(obs, noise=noise, num_steps=4)
    uncached = pi0.sample_actions(obs, noise=noise, num_steps=4, use_kv_cache=False)
    torch.testing.assert_close(cached, uncached, atol=1e-5, rtol=1e-5)
    moved = dict(obs, state=obs["state"] * -1)
    assert not torch.allclose(pi0.sample_actions(moved, noise=noise, num_steps=4), cached)  # the state matters


def test_loss_matches_hand_computation_and_reaches_pi0_heads(pi0):
    pi0.train()
    obs, actions = make_obs(pi0, 2), make_actions(pi0, 2)
    noise, time = torch.randn(2, pi0.config.action_horizon, 32), torch.tensor([0.25, 0.75])
    loss = pi0.compute_loss(obs, actions, noise=noise, time=time)
    a = torch.nn.functional.pad(actions, (0, 32 - actions.shape[-1]))
    x_t = time[:, None, None] * noise + (1 - time[:, None, None]) * a
    v = pi0.predict_velocity(pi0.embed_prefix(obs), x_t, time)
    torch.testing.assert_close(loss, ((noise - a - v) ** 2)[..., :8].mean(-1))
    loss.mean().backward()
    for name in ("state_proj", "action_time_mlp_in", "action_time_mlp_out", "action_in_proj"):
        assert getattr(pi0, name).weight.grad.abs().sum() > 0, name
    assert pi0.paligemma_with_expert.gemma_expert.model.layers[0].input_layernorm.weight.grad.abs().sum() > 0


def test_pi0_prompt_is_the_task_then_a_newline(pi0):
    tokenizer = pi0.tokenizer
    tokens, masks = tokenizer.encode_prompts(["open_the drawer"], torch.zeros(1, 8))
    ids = tokens[0, : int(masks[0].sum())].tolist()
    text = tokenizer.text_tokenizer
    assert ids == text.encode("open the drawer", add_bos=True) + text.encode("\n", add_bos=False)
