"""Flow matching exactly as the reference: time law, interpolation, target, masked MSE, Euler."""

import dataclasses
import math

import numpy as np
import torch
from backbone_testing import make_actions, make_obs

from tau.backbone import Pi05Model
from tau.backbone.flow import euler_times, make_noisy_actions, sample_time, time_sincos


def test_sample_time_law():
    torch.manual_seed(0)
    t = sample_time(20000)
    assert t.min() >= 0.001 and t.max() <= 1.0
    # Beta(1.5, 1) has mean 0.6 and P(T < 0.5) = 0.5 ** 1.5
    torch.testing.assert_close(t.mean(), torch.tensor(0.6 * 0.999 + 0.001), atol=5e-3, rtol=0)
    torch.testing.assert_close((t < 0.5 * 0.999 + 0.001).float().mean(), torch.tensor(0.5**1.5), atol=1e-2, rtol=0)


def test_noisy_actions_convention_t1_is_noise():
    a, eps = torch.randn(2, 3, 4), torch.randn(2, 3, 4)
    x1, u = make_noisy_actions(a, eps, torch.ones(2))
    x0, _ = make_noisy_actions(a, eps, torch.zeros(2))
    assert torch.equal(x1, eps) and torch.equal(x0, a) and torch.equal(u, eps - a)


def test_time_sincos_hand_values():
    emb = time_sincos(torch.tensor([0.5]), 4)
    periods = [4e-3, 4.0]  # linspace(0, 1, 2) over the geometric range
    angles = [2 * math.pi * 0.5 / p for p in periods]
    expected = torch.tensor([[math.sin(angles[0]), math.sin(angles[1]), math.cos(angles[0]), math.cos(angles[1])]])
    torch.testing.assert_close(emb, expected)


# openpi's sampling times at 10 steps: float32 `time = 1.0; time += dt` (printed as float32).
OPENPI_TIMES_10 = [
    "1.",
    "0.9",
    "0.79999995",
    "0.6999999",
    "0.5999999",
    "0.4999999",
    "0.39999992",
    "0.29999992",
    "0.19999993",
    "0.09999993",
]


def test_euler_times_follow_openpi_float32_accumulation():
    times = euler_times(10)
    assert all(t.dtype == torch.float32 and t.ndim == 0 for t in times)
    assert [np.format_float_positional(np.float32(t.item())) for t in times] == OPENPI_TIMES_10
    assert times[2].item() != 0.8  # not the exact grid
    assert len(euler_times(3)) == 3 and len(euler_times(1)) == 1 and euler_times(1)[0].item() == 1.0


def test_sampling_evaluates_the_velocity_at_the_float32_times(tiny_model):
    seen = []
    tiny_model.time_mlp_in.register_forward_hook(lambda m, inp, out: seen.append(inp[0].clone()))
    obs, _, noise, _ = _fixed_inputs(tiny_model)
    tiny_model.sample_actions(obs, noise=noise, num_steps=10)
    expected = torch.stack([time_sincos(t.expand(2), tiny_model.config.expert.width) for t in euler_times(10)])
    assert torch.equal(torch.stack(seen), expected)


def _fixed_inputs(model, batch=2):
    obs, actions = make_obs(model, batch), make_actions(model, batch)
    noise = torch.randn(batch, model.config.action_horizon, 32, generator=torch.Generator().manual_seed(5))
    return obs, actions, noise, torch.tensor([0.25, 0.8])


def _hand_loss(model, obs, actions, noise, time, dims):
    a = torch.zeros(*actions.shape[:2], 32)
    a[..., : actions.shape[-1]] = actions  # zero-padded to 32 dims
    t = time[:, None, None]
    x_t = t * noise + (1 - t) * a
    v = model.predict_velocity(model.embed_prefix(obs), x_t, time)
    return ((noise - a - v) ** 2)[..., :dims].mean(-1)


def test_loss_equals_hand_computation_masked(tiny_model):
    obs, actions, noise, time = _fixed_inputs(tiny_model)
    loss = tiny_model.compute_loss(obs, actions, noise=noise, time=time)
    assert loss.shape == (2, tiny_model.config.action_horizon)
    torch.testing.assert_close(loss, _hand_loss(tiny_model, obs, actions, noise, time, dims=8))


def test_loss_over_padded_dims_switch(tiny_model):
    model = Pi05Model(dataclasses.replace(tiny_model.config, loss_over_padded_dims=True)).eval()
    model.load_state_dict(tiny_model.state_dict())
    obs, actions, noise, time = _fixed_inputs(model)
    loss = model.compute_loss(obs, actions, noise=noise, time=time)
    torch.testing.assert_close(loss, _hand_loss(model, obs, actions, noise, time, dims=32))


def test_one_euler_step_from_noise(tiny_model):
    obs, _, noise, _ = _fixed_inputs(tiny_model)
    out = tiny_model.sample_actions(obs, noise=noise, num_steps=1)
    v = tiny_model.predict_velocity(tiny_model.embed_prefix(obs), noise, torch.ones(2))
    torch.testing.assert_close(out, (noise - v)[..., :8], atol=1e-6, rtol=1e-6)
