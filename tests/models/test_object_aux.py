"""`object_aux`: a training-only linear head on π0.5's image tokens regresses the recorded object state."""

import pytest
import torch

from tau.conf import build_config
from tau.model import TauConfig, TauModel
from tau.models.pi05 import Pi05, Pi05ModelConfig
from tau.models.pi05.model import OBJECT_AUX_TARGETS, object_aux_slice
from tau.sim.privileged import PRIVILEGED_DIM, PRIVILEGED_SLICES
from tau.testing import make_batch
from tests.models.conftest import STATS, open_gates

MEAN, STD = torch.linspace(-0.5, 0.5, PRIVILEGED_DIM), torch.linspace(0.2, 3.0, PRIVILEGED_DIM)
PRIV_STATS = {"privileged": {"mean": MEAN.tolist(), "std": STD.tolist()}}


def _pi05(weight: float, seed: int = 0, training: bool = True) -> Pi05:
    torch.manual_seed(seed)
    model = Pi05(build_config(Pi05ModelConfig, {"object_aux": weight}, "model"), training=training)
    return open_gates(model, seed)


def _batch(b: int = 3) -> dict:
    batch = make_batch(b=b)
    batch["privileged"] = torch.randn(b, PRIVILEGED_DIM, generator=torch.Generator().manual_seed(1))
    return batch


def test_the_weight_is_checked_and_models_without_the_term_refuse_it():
    from tau.models.forcevla import ForceVLAConfig
    from tau.models.privileged import PrivilegedConfig
    from tau.models.trex import TRexConfig

    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="object_aux="):
            Pi05ModelConfig(object_aux=bad)
    for cfg in (ForceVLAConfig, TRexConfig):
        with pytest.raises(ValueError, match="no object-state auxiliary loss"):
            cfg(object_aux=1.0)
    with pytest.raises(ValueError, match="no image tokens"):
        PrivilegedConfig(object_aux=1.0)


def test_off_by_default_the_loss_is_unchanged():
    """λ = 0 builds no head and adds no term; the prefix the model now embeds itself gives the backbone's loss."""
    model = _pi05(0.0)
    assert model.object_aux_head is None and "privileged" not in model.batch_keys
    batch = _batch()
    noise, time = torch.randn(3, 10, 32, generator=torch.Generator().manual_seed(2)), torch.rand(3)
    out = model.compute_loss(batch, noise, time)
    assert "object_aux" not in out and torch.equal(out["total"], out["il"])
    obs = model.observation(batch)
    direct = model.backbone.compute_loss(obs, batch["actions"], noise=noise, time=time)  # embeds the prefix itself
    torch.testing.assert_close(out["il"], direct.mean())
    with pytest.raises(ValueError, match="not both"):
        model.backbone.compute_loss(obs, batch["actions"], prefix=model.backbone.embed_prefix(obs), extra_prefix=(1, 2))


def test_the_term_is_the_standardized_mse_of_a_linear_read_out_of_the_image_tokens():
    model = _pi05(0.7)
    model.set_data_stats(PRIV_STATS)
    batch = _batch()
    noise, time = torch.randn(3, 10, 32, generator=torch.Generator().manual_seed(2)), torch.rand(3)
    out = model.compute_loss(batch, noise, time)
    torch.testing.assert_close(out["total"], out["il"] + 0.7 * out["object_aux"])
    tokens = torch.cat([model.backbone.embed_image(batch["images"][c]) for c in model.cameras], dim=1)  # (B, C*N, W)
    target = torch.cat([batch["privileged"][:, PRIVILEGED_SLICES[k]] for k in OBJECT_AUX_TARGETS], dim=1)  # (B, 9)
    target = (target - object_aux_slice(MEAN)) / object_aux_slice(STD)
    expected = (model.object_aux_head.linear(tokens.flatten(1)) - target).pow(2).mean()
    torch.testing.assert_close(out["object_aux"], expected)
    assert target.shape == (3, 9) and object_aux_slice(MEAN).shape == (9,)


def test_the_term_trains_the_vision_tower_and_its_read_out_learns():
    """Gradients of the term alone reach the tower; a few steps on one batch shrink it."""
    model = _pi05(1.0)
    model.set_data_stats(PRIV_STATS)
    batch = _batch(b=4)
    model.compute_loss(batch)["object_aux"].backward()
    tower = model.backbone.vision_tower
    assert sum(float(p.grad.abs().sum()) for p in tower.parameters() if p.grad is not None) > 0
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    first = None
    for _ in range(30):
        opt.zero_grad()
        loss = model.compute_loss(batch)["object_aux"]
        first = float(loss.detach()) if first is None else first
        loss.backward()
        opt.step()
    assert float(model.compute_loss(batch)["object_aux"].detach()) < 0.2 * first


def test_missing_state_or_statistics_are_refused_by_name():
    model = _pi05(1.0)
    batch = _batch()
    with pytest.raises(RuntimeError, match="statistics are not set"):
        model.compute_loss(batch)
    with pytest.raises(ValueError, match="observation.privileged"):
        model.set_data_stats({"privileged": {"mean": [0.0] * 5, "std": [1.0] * 5}})
    with pytest.raises(ValueError, match="observation.privileged"):
        model.set_data_stats({})  # a data set without the recorded state
    model.set_data_stats(PRIV_STATS)
    del batch["privileged"]
    with pytest.raises(ValueError, match=r"batch\['privileged'\] \(B, 26\)"):
        model.compute_loss(batch)


def test_the_head_is_training_only_and_the_policy_never_reads_the_state():
    """The inference model has no head, the inference weights none of it, and they load strictly."""
    trained = _pi05(1.0)
    trained.set_data_stats(PRIV_STATS)
    weights = trained.inference_state_dict()
    assert not any(k.startswith("object_aux_head") for k in weights)
    assert any(k.startswith("object_aux_head") for k in trained.state_dict())
    inference = _pi05(1.0, seed=1, training=False)
    assert inference.object_aux_head is None and "privileged" not in inference.batch_keys
    inference.load_state_dict(weights, strict=True)
    batch = _batch()
    del batch["privileged"]
    noise = torch.randn(3, 10, 32, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(inference.predict_action(batch, noise=noise), trained.predict_action(batch, noise=noise))


def test_tau_adds_the_term_beside_its_ssl_term():
    torch.manual_seed(0)
    model = TauModel(build_config(TauConfig, {"object_aux": 0.5}, "model"))
    model.set_data_stats({**STATS, **PRIV_STATS})
    out = model.compute_loss(_batch(b=2))
    assert "ssl" in out and "object_aux" in out
    torch.testing.assert_close(out["total"], out["il"] + model.config.ssl.weight * out["ssl"] + 0.5 * out["object_aux"])
    assert "object_aux_head" in model.training_only and "ssl" in model.training_only


def _tokens_model(k: int, seed: int = 0, training: bool = True) -> Pi05:
    torch.manual_seed(seed)
    cfg = build_config(Pi05ModelConfig, {"object_aux": 1.0, "object_tokens": k}, "model")
    return open_gates(Pi05(cfg, training=training), seed)


def test_object_tokens_need_the_loss_that_trains_their_head():
    with pytest.raises(ValueError, match="only with object_aux > 0"):
        Pi05ModelConfig(object_tokens=2)
    with pytest.raises(ValueError, match="object_tokens=-1"):
        Pi05ModelConfig(object_aux=1.0, object_tokens=-1)


def test_object_tokens_put_the_heads_prediction_in_the_prefix():
    """K tokens from the head's prediction follow the other prefix tokens; the chunk depends on them."""
    model = _tokens_model(3)
    model.set_data_stats(PRIV_STATS)
    batch = _batch()
    obs, prefix, pred = model.embed_context(batch, None)
    plain = model.backbone.embed_prefix(obs)
    assert prefix.embs.shape[1] == plain.embs.shape[1] + 3 and pred.shape == (3, 9)
    torch.testing.assert_close(prefix.embs[:, : plain.embs.shape[1]], plain.embs)
    assert prefix.pad_masks[:, -3:].all() and not prefix.ar_masks.any()
    noise = torch.randn(3, 10, 32, generator=torch.Generator().manual_seed(3))
    before = model.predict_action(batch, noise=noise)
    with torch.no_grad():
        model.object_aux_head.linear.bias.add_(1.0)  # the tower "sees" the object elsewhere
    assert not torch.allclose(model.predict_action(batch, noise=noise), before)
    out = model.compute_loss(batch)
    torch.testing.assert_close(out["total"], out["il"] + out["object_aux"])


def test_with_object_tokens_the_head_is_part_of_the_inference_model():
    trained = _tokens_model(2)
    trained.set_data_stats(PRIV_STATS)
    weights = trained.inference_state_dict()
    assert any(k.startswith("object_aux_head.") for k in weights) and "object_aux_head.target_std" in weights
    inference = _tokens_model(2, seed=1, training=False)
    assert inference.object_aux_head is not None and "privileged" not in inference.batch_keys
    inference.load_state_dict(weights, strict=True)
    batch = _batch()
    del batch["privileged"]  # the policy reads images; the state was a training target only
    noise = torch.randn(3, 10, 32, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(inference.predict_action(batch, noise=noise), trained.predict_action(batch, noise=noise))
    assert "object_aux" not in inference.eval().compute_loss(batch)  # validation without the state: no term


def test_the_targets_are_a_switch_and_unknown_names_are_refused():
    """object_aux_targets: the head regresses the named PRIVILEGED_LAYOUT entries, in that order."""
    with pytest.raises(ValueError, match="object_aux_targets"):
        Pi05ModelConfig(object_aux=1.0, object_aux_targets=["obj_pos_dm", "obj_yaw"])
    with pytest.raises(ValueError, match="object_aux_targets"):
        Pi05ModelConfig(object_aux=1.0, object_aux_targets=[])
    keys = ["obj_pos_dm", "obj_rot6", "target_rot6"]
    torch.manual_seed(0)
    model = Pi05(build_config(Pi05ModelConfig, {"object_aux": 1.0, "object_aux_targets": keys}, "model"))
    model.set_data_stats(PRIV_STATS)
    assert model.object_aux_head.keys == tuple(keys) and model.object_aux_head.linear.out_features == 15
    batch = _batch()
    _, _, pred = model.embed_context(batch, None)
    target = torch.cat([batch["privileged"][:, PRIVILEGED_SLICES[k]] for k in keys], dim=1)  # (B, 15)
    target = (target - object_aux_slice(MEAN, keys)) / object_aux_slice(STD, keys)
    torch.testing.assert_close(model.compute_loss(batch)["object_aux"], (pred - target).pow(2).mean())


def test_barely_varying_targets_are_standardized_with_the_floor():
    """An entry with a tiny std (an orientation's tilt) is scaled by OBJECT_AUX_STD_FLOOR, not blown up."""
    from tau.models.pi05.model import OBJECT_AUX_STD_FLOOR

    torch.manual_seed(0)
    model = Pi05(build_config(Pi05ModelConfig, {"object_aux": 1.0, "object_aux_targets": ["obj_rot6"]}, "model"))
    std = torch.full((PRIVILEGED_DIM,), 0.3)
    std[PRIVILEGED_SLICES["obj_rot6"].start + 5] = 0.004
    model.set_data_stats({"privileged": {"mean": [0.0] * PRIVILEGED_DIM, "std": std.tolist()}})
    expected = torch.tensor([0.3] * 5 + [OBJECT_AUX_STD_FLOOR])
    torch.testing.assert_close(model.object_aux_head.target_std, expected)
