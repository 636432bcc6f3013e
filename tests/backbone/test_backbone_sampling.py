"""KV-cached sampling equals uncached sampling; extra prefix tokens; the vision hooks; the update rules."""

import copy

import torch
from backbone_testing import make_obs, randomize_modulation

from tau.backbone import run_vision_tower


def test_kv_cached_sampling_equals_uncached(tiny_model):
    obs = make_obs(tiny_model, 3)
    noise = torch.randn(3, tiny_model.config.action_horizon, 32, generator=torch.Generator().manual_seed(2))
    cached = tiny_model.sample_actions(obs, noise=noise, num_steps=10, use_kv_cache=True)
    uncached = tiny_model.sample_actions(obs, noise=noise, num_steps=10, use_kv_cache=False)
    assert cached.shape == (3, tiny_model.config.action_horizon, tiny_model.config.action_dim)
    torch.testing.assert_close(cached, uncached, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(cached, noise[..., :8])  # the flow moved the sample


def test_sampling_depends_on_the_prefix(tiny_model):
    obs = make_obs(tiny_model, 2)
    other = dict(obs, images=[img.flip(-1) for img in obs["images"]])
    noise = torch.randn(2, tiny_model.config.action_horizon, 32)
    actions, flipped = tiny_model.sample_actions(obs, noise=noise), tiny_model.sample_actions(other, noise=noise)
    assert not torch.allclose(actions, flipped)


def test_extra_prefix_tokens(tiny_model):
    obs = make_obs(tiny_model, 2)
    noise = torch.randn(2, tiny_model.config.action_horizon, 32)
    embs = torch.randn(2, 4, tiny_model.vlm_width)
    pad = torch.tensor([[True, True, False, False], [True, True, True, True]])
    with_extra = tiny_model.sample_actions(obs, noise=noise, extra_prefix=(embs, pad))
    uncached = tiny_model.sample_actions(obs, noise=noise, extra_prefix=(embs, pad), use_kv_cache=False)
    torch.testing.assert_close(with_extra, uncached, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(with_extra, tiny_model.sample_actions(obs, noise=noise))
    # padded extra tokens are invisible
    embs2 = embs.clone()
    embs2[0, 2:] = 7.0
    torch.testing.assert_close(tiny_model.sample_actions(obs, noise=noise, extra_prefix=(embs2, pad)), with_extra)
    prefix = tiny_model.embed_prefix(obs, (embs, pad))
    assert torch.equal(prefix.embs[:, -4:], embs)  # appended last and not rescaled


def test_vision_hooks_and_deepcopied_tower(tiny_model):
    cfg = tiny_model.config
    img = torch.rand(2, 3, cfg.image_size, cfg.image_size) * 2 - 1
    feats = tiny_model.vision_features(img)
    assert feats.shape == (2, cfg.num_image_tokens, tiny_model.vision_width)
    assert tiny_model.embed_image(img).shape == (2, cfg.num_image_tokens, tiny_model.vlm_width)
    tower = copy.deepcopy(tiny_model.vision_tower)
    torch.testing.assert_close(run_vision_tower(tower, img), feats)
    big = torch.rand(1, 3, 2 * cfg.image_size, 2 * cfg.image_size)
    assert run_vision_tower(tower, big, interpolate_pos_encoding=True).shape == (
        1,
        4 * cfg.num_image_tokens,
        tiny_model.vision_width,
    )


def test_masked_loss_keeps_padded_dims_on_the_training_path():
    """With the loss masked to the real dims, the padded dims' velocity is untrained; sampling must
    feed the expert padded inputs x_pad = t * noise_pad, exactly what training showed it."""
    import torch

    from tau.backbone import Pi05Config, Pi05Model
    from tau.backbone.flow import euler_times

    torch.manual_seed(0)
    cfg = Pi05Config.from_size("tiny")
    model = Pi05Model(cfg).eval()
    with torch.no_grad():
        model.action_out_proj.weight[cfg.action_dim :] += 5.0  # a wild untrained padded velocity
    seen = []
    model.action_in_proj.register_forward_hook(lambda m, inp, out: seen.append(inp[0][..., cfg.action_dim :].clone()))
    b = 2
    obs = model.observation(
        [torch.zeros(b, 3, cfg.image_size, cfg.image_size)],
        [torch.ones(b, dtype=torch.bool)],
        ["task"] * b,
        torch.zeros(b, 8),
    )
    noise = torch.randn(b, cfg.action_horizon, cfg.max_action_dim)
    model.sample_actions(obs, noise=noise, num_steps=5)
    assert len(seen) == 5
    for x_pad, t in zip(seen, euler_times(5)):
        torch.testing.assert_close(x_pad, t * noise[..., cfg.action_dim :], rtol=1e-5, atol=1e-6)


def test_openpi_conventions_integrate_all_32_dims_by_the_reference_update():
    """loss_over_padded_dims=True (openpi's weights): x_{k+1} = x_k + dt * v(x_k, t_k) on every dim,
    dt the float32 -1/n, from x_0 = noise; nothing is held."""
    import torch

    from tau.backbone import Pi05Config, Pi05Model
    from tau.backbone.flow import euler_step_size

    torch.manual_seed(0)
    model = randomize_modulation(Pi05Model(Pi05Config.from_size("tiny", loss_over_padded_dims=True))).eval()
    xs, vs = [], []
    model.action_in_proj.register_forward_hook(lambda m, inp, out: xs.append(inp[0].clone()))
    model.action_out_proj.register_forward_hook(lambda m, inp, out: vs.append(out.clone()))
    obs = make_obs(model, 2)
    noise = torch.randn(2, model.config.action_horizon, 32, generator=torch.Generator().manual_seed(4))
    out = model.sample_actions(obs, noise=noise, num_steps=10)
    assert len(xs) == len(vs) == 10
    dt, x = euler_step_size(10), noise
    for x_seen, v in zip(xs, vs):
        assert torch.equal(x_seen, x)  # all 32 dims follow the update, the padded ones too
        x = x + dt * v
    assert torch.equal(out, x[..., : model.config.action_dim])
    assert not torch.allclose(xs[-1][..., 8:], 0.1 * noise[..., 8:], atol=1e-3)  # padded dims were not held
