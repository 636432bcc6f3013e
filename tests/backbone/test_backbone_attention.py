"""Prefix-LM + block-causal masks, position ids, SDPA vs eager, and what each stream may see."""

import dataclasses

import pytest
import torch
from backbone_testing import TASKS, make_actions, make_obs, randomize_modulation

from tau.backbone import Pi05Model
from tau.backbone.attention import attention, make_attention_mask, position_ids_from_pad, suffix_attention_mask


def _pi05_layout(n_prefix=5, n_pad=2, horizon=3):
    pad = torch.tensor([[True] * (n_prefix - n_pad) + [False] * n_pad + [True] * horizon])
    ar = torch.tensor([[False] * n_prefix + [True] + [False] * (horizon - 1)])
    return pad, ar


def test_mask_prefix_never_attends_suffix_and_suffix_sees_prefix():
    pad, ar = _pi05_layout()
    mask = make_attention_mask(pad, ar)[0]  # (8, 8)
    real_prefix, suffix = slice(0, 3), slice(5, 8)
    assert not mask[:5, suffix].any()  # prefix -> suffix blocked
    assert mask[real_prefix, real_prefix].all()  # prefix bidirectional
    assert mask[suffix, real_prefix].all() and mask[suffix, suffix].all()  # actions see prefix and each other
    assert not mask[:, 3:5].any() and not mask[3:5, :].any()  # padding excluded both ways


def test_mask_block_causal_between_blocks():
    pad = torch.ones(1, 4, dtype=torch.bool)
    ar = torch.tensor([[False, True, True, False]])  # blocks 0 | 1 | 2 2
    mask = make_attention_mask(pad, ar)[0].int()
    expected = torch.tensor([[1, 0, 0, 0], [1, 1, 0, 0], [1, 1, 1, 1], [1, 1, 1, 1]])
    assert torch.equal(mask, expected)


def test_position_ids_skip_padding():
    pad = torch.tensor([[True, True, False, True], [False, True, True, True]])
    assert position_ids_from_pad(pad).tolist() == [[0, 1, 1, 2], [-1, 0, 1, 2]]
    assert position_ids_from_pad(pad[:, :2], offset=torch.tensor([5, 7])).tolist() == [[5, 6], [6, 7]]


def test_suffix_rows_equal_joint_mask_rows():
    pad, ar = _pi05_layout()
    joint = make_attention_mask(pad, ar)
    rows = suffix_attention_mask(pad[:, :5], pad[:, 5:], ar[:, 5:])
    assert torch.equal(rows, joint[:, 5:])


def test_sdpa_equals_eager_math():
    gen = torch.Generator().manual_seed(0)
    q = torch.randn(2, 4, 7, 16, generator=gen)
    k, v = torch.randn(2, 1, 9, 16, generator=gen), torch.randn(2, 1, 9, 16, generator=gen)
    mask = torch.rand(2, 7, 9, generator=gen) > 0.3
    mask[..., 0] = True
    mask[1, 3] = False  # a fully blocked (padding) query row must stay finite
    out_sdpa = attention(q, k, v, mask, "sdpa")
    out_eager = attention(q, k, v, mask, "eager")
    assert torch.isfinite(out_sdpa).all()
    torch.testing.assert_close(out_sdpa, out_eager, atol=1e-5, rtol=1e-5)


def test_model_sdpa_equals_eager(tiny_model):
    import dataclasses

    eager = Pi05Model(dataclasses.replace(tiny_model.config, attn_implementation="eager")).eval()
    eager.load_state_dict(tiny_model.state_dict())
    obs, actions = make_obs(tiny_model, 2), make_actions(tiny_model, 2)
    noise = torch.randn(2, tiny_model.config.action_horizon, 32)
    time = torch.tensor([0.3, 0.9])
    loss_sdpa = tiny_model.compute_loss(obs, actions, noise=noise, time=time)
    loss_eager = eager.compute_loss(obs, actions, noise=noise, time=time)
    torch.testing.assert_close(loss_sdpa, loss_eager, atol=1e-5, rtol=1e-5)


def test_prefix_outputs_independent_of_suffix(tiny_model):
    """The prefix stream is bit-identical whatever the noisy actions are (no leak from the suffix)."""
    obs = make_obs(tiny_model, 2)
    prefix = tiny_model.embed_prefix(obs)
    outs = []
    for seed in (0, 1):
        x_t = torch.randn(2, tiny_model.config.action_horizon, 32, generator=torch.Generator().manual_seed(seed))
        suffix = tiny_model.embed_suffix(x_t, torch.tensor([0.5, 0.5]))
        pad = torch.cat([prefix.pad_masks, suffix.pad_masks], 1)
        ar = torch.cat([prefix.ar_masks, suffix.ar_masks], 1)
        out, _, _ = tiny_model.paligemma_with_expert(
            prefix.embs, suffix.embs, make_attention_mask(pad, ar), position_ids_from_pad(pad), suffix.cond
        )
        outs.append(out[prefix.pad_masks])
    assert torch.equal(outs[0], outs[1])


def test_padded_tokens_and_missing_images_do_not_matter(tiny_model):
    obs, actions = make_obs(tiny_model, 2), make_actions(tiny_model, 2)
    noise, time = torch.randn(2, tiny_model.config.action_horizon, 32), torch.tensor([0.4, 0.7])
    base = tiny_model.compute_loss(obs, actions, noise=noise, time=time)
    changed = dict(obs)
    changed["tokens"] = torch.where(obs["token_masks"], obs["tokens"], torch.randint_like(obs["tokens"], 3, 200))
    missing = ~obs["image_masks"][-1]
    changed["images"] = [obs["images"][0], torch.where(missing[:, None, None, None], 0.123, obs["images"][1])]
    torch.testing.assert_close(
        tiny_model.compute_loss(changed, actions, noise=noise, time=time), base, atol=1e-6, rtol=1e-6
    )
    # ...while a real token does matter
    changed["tokens"] = obs["tokens"].clone()
    changed["tokens"][:, 3] += 1
    assert not torch.allclose(tiny_model.compute_loss(changed, actions, noise=noise, time=time), base)


def test_state_reaches_the_prefix_in_both_encodings(tiny_config):
    """text: through the prompt tokens; continuous (tiny default): through one state_proj token."""
    noise, time = torch.randn(2, tiny_config.action_horizon, 32), torch.tensor([0.4, 0.7])
    for encoding, max_len in (("text", 128), ("continuous", 64)):  # the 8 state numbers need ~30 more ids
        torch.manual_seed(0)
        config = dataclasses.replace(tiny_config, state_encoding=encoding, max_token_len=max_len)
        model = randomize_modulation(Pi05Model(config).eval())
        obs, actions = make_obs(model, 2), make_actions(model, 2)
        base = model.compute_loss(obs, actions, noise=noise, time=time)
        moved = model.observation(obs["images"], obs["image_masks"], TASKS[:2], obs["state"] * -0.5)
        assert not torch.allclose(model.compute_loss(moved, actions, noise=noise, time=time), base), encoding
        n_prefix = model.embed_prefix(obs).embs.shape[1]
        extra = 1 if encoding == "continuous" else 0
        assert n_prefix == 2 * model.config.num_image_tokens + model.config.max_token_len + extra


def test_no_state_encoding_never_reads_the_state(tiny_config):
    """none (an ablation): the loss is the same whatever the state, with no state key at all, and the prefix
    is the images and the task-only prompt (no state token, no state_proj)."""
    noise, time = torch.randn(2, tiny_config.action_horizon, 32), torch.tensor([0.4, 0.7])
    torch.manual_seed(0)
    model = randomize_modulation(Pi05Model(dataclasses.replace(tiny_config, state_encoding="none")).eval())
    assert not hasattr(model, "state_proj") and "state_proj" not in model.head_modules()
    obs, actions = make_obs(model, 2), make_actions(model, 2)
    base = model.compute_loss(obs, actions, noise=noise, time=time)
    moved = model.observation(obs["images"], obs["image_masks"], TASKS[:2], obs["state"] * -0.5 + 0.3)
    torch.testing.assert_close(model.compute_loss(moved, actions, noise=noise, time=time), base, atol=0, rtol=0)
    del moved["state"]
    torch.testing.assert_close(model.compute_loss(moved, actions, noise=noise, time=time), base, atol=0, rtol=0)
    assert model.embed_prefix(obs).embs.shape[1] == 2 * model.config.num_image_tokens + model.config.max_token_len
    moved["images"] = [-obs["images"][0], obs["images"][1]]  # the images still matter
    assert not torch.allclose(model.compute_loss(moved, actions, noise=noise, time=time), base)


def test_continuous_state_needs_the_state_key(tiny_model):
    obs = make_obs(tiny_model, 2)
    del obs["state"]
    with pytest.raises(ValueError, match="missing keys \\['state'\\].*Pi05Model.observation"):
        tiny_model.compute_loss(obs, make_actions(tiny_model, 2))
