"""A run writes safe inference checkpoints (safetensors + config.json); they load as a policy on raw observations."""

import json
import pickle

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from tau.models.base import NonFiniteError
from tau.models.checkpoint import CheckpointError, read_lightning_checkpoint
from tau.policy import check_checkpoint, load_policy
from tau.train import train
from tests.framework.conftest import compose_train


@pytest.fixture(scope="module")
def trained(tmp_path_factory, tiny_root):
    out = tmp_path_factory.mktemp("policy_run")
    cfg = compose_train(
        [
            "trainer.max_steps=2",
            "trainer.val_check_interval=2",
            "trainer.limit_val_batches=1",
            "callbacks.model_checkpoint.every_n_train_steps=2",
            "test_after_fit=false",
        ],
        out,
        tiny_root,
    )
    _, objects = train(cfg)
    return out, objects


def _raw_obs(policy):
    rng = np.random.default_rng(0)
    return {
        "images": {c: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for c in policy.cameras},
        "tactile": {s: rng.random((3, 8, 10)).astype(np.float32) for s in ("left", "right")},
        "state": rng.random(8).astype(np.float32),
        "task": "insert the plug into the socket",
    }


def test_each_checkpoint_has_a_safe_inference_directory(trained, tiny_root):
    out, objects = trained
    ckpts = out / "checkpoints"
    for name in ("last", "step_000002"):
        assert sorted(p.name for p in (ckpts / name).iterdir()) == ["config.json", "model.safetensors"], name
    config = json.loads((ckpts / "last" / "config.json").read_text())
    assert config["format"] == "tau-inference-checkpoint" and config["format_version"] == 1
    assert config["model"]["_target_"] == "tau.model.TauModel" and config["model"]["backbone"]["size_name"] == "tiny"
    assert config["training_only"] == ["ssl", "cbar"]
    assert config["processor"] == objects["datamodule"].processor.to_dict()  # the one processor, as plain data
    assert config["dataset"] == {"root": str(tiny_root), "sim_env": None}  # not a TacAura-Sim data set
    assert config["stats"]["tactile_scale"] == objects["datamodule"].tau_stats["tactile_scale"]
    assert config["stats"]["norm_stats"] == objects["datamodule"].normalizer.to_dict()
    prov = config["provenance"]
    assert prov["step"] == 2 and prov["training_checkpoint"] == "last.ckpt"
    assert prov["saved_at"] >= prov["time"]  # fit start to this save: the run's wall time
    assert {"commit", "dirty", "command", "overrides", "time"} <= set(prov)
    weights = load_file(ckpts / "last" / "model.safetensors")
    model = objects["model"].model
    assert not any(k.startswith(("ssl.", "cbar")) for k in weights)  # the predictive branch stays behind
    expected = model.inference_state_dict()
    assert sorted(weights) == sorted(expected)
    assert all(torch.equal(weights[k], expected[k]) for k in expected)
    assert config["parameters"]["inference"] == sum(v.numel() for v in expected.values())


def test_training_checkpoint_is_plain_data_and_loads_weights_only(trained):
    out, objects = trained
    ckpt = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ckpt["hyper_parameters"]["model"]["_target_"] == "tau.model.TauModel"
    assert ckpt["hyper_parameters"]["optim"]["betas"] == [0.9, 0.95]
    assert ckpt["tau_run"]["config"]["ssl"]["view"] == "wrist"
    trained_sd = objects["model"].state_dict()
    assert all(torch.equal(v, trained_sd[k]) for k, v in ckpt["state_dict"].items())


def test_policy_loads_without_training_parts_and_predicts_like_the_module(trained):
    out, objects = trained
    policy = load_policy(out / "checkpoints" / "last")
    assert policy.model.ssl is None and not hasattr(policy.model, "cbar")  # never built, never loaded
    module = objects["model"].eval()
    counts = module.parameter_counts()
    assert sum(p.numel() for p in policy.model.parameters()) == counts["inference"] < counts["training"]
    obs = _raw_obs(policy)
    noise = torch.randn(1, policy.action_horizon, 32, generator=torch.Generator().manual_seed(0))
    chunk = policy.predict_action(obs, noise=noise)
    assert chunk.shape == (policy.action_horizon, 8) and chunk.dtype == np.float32
    normalized = module.model.predict_action(policy.batch(obs), noise=noise)
    expected = policy.normalizer.unnormalize("action", normalized[0])
    np.testing.assert_allclose(chunk, expected.numpy(), rtol=1e-5, atol=1e-5)
    # the run directory and the .ckpt (weights-only) give the same policy
    for other in (load_policy(out), load_policy(out / "checkpoints" / "last.ckpt")):
        np.testing.assert_array_equal(other.predict_action(obs, noise=noise), chunk)


def test_policy_errors_name_what_is_missing_or_not_finite(trained):
    out, _ = trained
    policy = load_policy(out / "checkpoints" / "last")
    obs = _raw_obs(policy)
    del obs["images"]["wrist"]
    with pytest.raises(KeyError, match="wrist"):
        policy.predict_action(obs)
    obs = _raw_obs(policy)
    obs["state"] = np.zeros(7, np.float32)
    with pytest.raises(ValueError, match="observation.state"):
        policy.predict_action(obs)
    obs = _raw_obs(policy)
    obs["state"][3] = np.nan
    with pytest.raises(NonFiniteError, match=r"obs\['state'\].*index \(3,\)"):
        policy.predict_action(obs)
    obs = _raw_obs(policy)
    obs["tactile"]["right"][1, 2, 3] = np.inf
    with pytest.raises(NonFiniteError, match=r"obs\['tactile'\]\['right'\].*\(1, 2, 3\)"):
        policy.predict_action(obs)
    with pytest.raises(FileNotFoundError):
        load_policy(out / "nope.ckpt")


class _Payload:
    """A pickle that would run code when unpickled (writes a marker file)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_a_crafted_pickle_is_refused_unless_trusted(tmp_path):
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"x": _Payload(marker)}}, evil)
    with pytest.raises(CheckpointError, match=r"evil\.ckpt.*trust_pickle=true"):
        load_policy(evil)
    with pytest.raises(CheckpointError, match="evil.ckpt"):
        read_lightning_checkpoint(evil)
    assert not marker.exists()
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(CheckpointError, match="plain.pkl"):
        read_lightning_checkpoint(plain)
    assert not marker.exists()


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage"])
def test_damaged_checkpoints_are_errors_naming_the_file(trained, tmp_path, damage):
    import shutil

    out, _ = trained
    copy = tmp_path / "last"
    shutil.copytree(out / "checkpoints" / "last", copy)
    ckpt = tmp_path / "last.ckpt"
    shutil.copy(out / "checkpoints" / "last.ckpt", ckpt)
    for f in (copy / "model.safetensors", ckpt):
        data = f.read_bytes()
        f.write_bytes({"empty": b"", "truncated": data[: len(data) // 2], "garbage": b"\x00garbage" * 64}[damage])
    with pytest.raises(CheckpointError, match="model.safetensors"):
        load_policy(copy)
    with pytest.raises(CheckpointError, match="model.safetensors"):
        check_checkpoint(copy)
    with pytest.raises(CheckpointError, match="last.ckpt"):
        load_policy(ckpt)
    (copy / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match=r"config\.json: not valid JSON"):
        load_policy(copy)
