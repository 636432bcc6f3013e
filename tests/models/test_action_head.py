"""`action_head=regression`: the same π0.5 network trained at x_t = 0, t = 1 (the chunk's MSE), one pass at inference."""

import pytest
import torch

from tau.conf import build_config
from tau.model import TauConfig, TauModel
from tau.models.pi05 import Pi05, Pi05ModelConfig
from tau.testing import make_batch
from tests.models.conftest import STATS, open_gates


def _pi05(head: str, seed: int = 0) -> Pi05:
    torch.manual_seed(seed)
    return open_gates(Pi05(build_config(Pi05ModelConfig, {"action_head": head}, "model")), seed)


def test_unknown_action_head_is_refused():
    with pytest.raises(ValueError, match="action_head='diffusion'"):
        Pi05ModelConfig(action_head="diffusion")


def test_regression_loss_is_the_mse_of_the_chunk_it_predicts():
    """L = MSE(v(0, t=1), -a) and predict_action = 0 + (-1) v(0, t=1): the loss is the prediction's
    squared error over the real dims and the unpadded steps, whatever noise and time the caller draws."""
    model = _pi05("regression")
    batch = make_batch(b=3)
    batch["action_is_pad"][1, 7:] = True
    drawn = torch.randn(3, 10, 32), torch.rand(3)
    loss = model.compute_loss(batch, *drawn)["total"]
    pred = model.predict_action(batch)  # (B, H, A)
    valid = (~batch["action_is_pad"]).float()
    per_step = ((pred - batch["actions"]) ** 2).mean(-1)  # (B, H)
    expected = ((per_step * valid).sum(1) / valid.sum(1)).mean()
    torch.testing.assert_close(loss, expected, rtol=1e-5, atol=1e-6)


def test_regression_predicts_deterministically_and_refuses_noise():
    model = _pi05("regression")
    batch = make_batch(b=2)
    out = model.predict_action(batch)
    torch.testing.assert_close(model.predict_action(batch, noise=torch.zeros(2, 10, 32), num_steps=10), out)
    with pytest.raises(ValueError, match="deterministic"):
        model.predict_action(batch, noise=torch.randn(2, 10, 32))
    noise, time = model.sample_noise_and_time(2, torch.Generator().manual_seed(0))
    assert torch.equal(noise, torch.zeros(2, 10, 32)) and torch.equal(time, torch.ones(2))


def test_flow_head_is_unchanged_by_the_switch():
    """The default head still samples: different noise, different chunks; the loss uses the caller's draw."""
    model = _pi05("flow")
    batch = make_batch(b=2)
    g = torch.Generator().manual_seed(0)
    a = model.predict_action(batch, noise=torch.randn(2, 10, 32, generator=g))
    b = model.predict_action(batch, noise=torch.randn(2, 10, 32, generator=g))
    assert not torch.allclose(a, b)
    noise, time = model.sample_noise_and_time(2, torch.Generator().manual_seed(0))
    assert noise.std() > 0.5 and float(time.min()) > 0 and float(time.max()) <= 1


def test_tau_takes_the_switch_and_the_baselines_with_their_own_flow_refuse_it():
    from tau.models.forcevla import ForceVLAConfig
    from tau.models.trex import TRexConfig

    torch.manual_seed(0)
    model = TauModel(build_config(TauConfig, {"action_head": "regression"}, "model"))
    model.set_data_stats(STATS)
    batch = make_batch(b=2)
    assert torch.isfinite(model.compute_loss(batch)["total"])
    assert model.predict_action(batch).shape == (2, 10, 8)
    with pytest.raises(ValueError, match="ForceVLA"):
        ForceVLAConfig(action_head="regression")
    with pytest.raises(ValueError, match="TRexConfig takes one of \\('flow',\\)"):
        TRexConfig(action_head="regression")  # its verbs sample their own cascade: regression would train t = 1 only


def test_eval_draws_no_noise_for_a_regression_checkpoint():
    from tau.sim.evaluate import _CkptPolicy

    policy = _CkptPolicy.__new__(_CkptPolicy)
    policy.policy = type("P", (), {"model": _pi05("regression"), "device": "cpu"})()
    policy.generator, policy.noise_scale = torch.Generator().manual_seed(0), 1.0
    assert policy.noise() is None
    policy.noise_scale = 0.0
    with pytest.raises(ValueError, match="deterministic"):
        policy.noise()
