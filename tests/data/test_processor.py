"""The processor: one code path for training and inference, plain data, and its switches
(action_mode, shear_norm) doing what they say."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from datamodules.datamodule import TacAuraDataModule
from datamodules.format import LeRobotDataset
from datamodules.testing import tiny_action, tiny_image, tiny_state, tiny_tactile
from tau import sensors
from tau.processor import Processor, ProcessorError

SHAPE = (3, 8, 10)


def _dm(root, **kw):
    args = dict(image_size=24, tactile_size=16, action_horizon=4, future_offsets=[1, 3], batch_size=4, val_fraction=0.0)
    args.update(kw)
    dm = TacAuraDataModule(str(root), **args)
    dm.setup()
    return dm


def _index(ds, ep, t):
    return int(ds._starts[ds.episodes.index(ep)]) + t


def test_the_policy_side_gives_the_training_sample(tiny_root):
    """A raw observation through the processor rebuilt from its JSON (what a checkpoint carries) gives
    exactly the DataModule's sample: one code path for training and inference."""
    dm = _dm(tiny_root, action_mode="delta")
    p = Processor.from_dict(json.loads(json.dumps(dm.processor.to_dict())))
    ep, t = 2, 5
    sample = dm.train_dataset[_index(dm.train_dataset, ep, t)]
    frames = LeRobotDataset(tiny_root).video_frames(ep, "observation.images.side", [t])[0]
    torch.testing.assert_close(p.image(frames), sample["images"]["side"])
    maps = np.stack([tiny_tactile(ep, t, s, SHAPE) for s in (0, 1)]).astype(np.float32)
    torch.testing.assert_close(p.tactile(maps), sample["tactile"])
    torch.testing.assert_close(p.state(tiny_state(ep, t)), sample["state"])
    chunk = np.stack([tiny_action(ep, min(t + h, 14)) for h in range(4)])
    torch.testing.assert_close(p.actions(chunk, tiny_state(ep, t)), sample["actions"])
    assert p.task(sample["task"]) == sample["task"]
    assert abs(float(p.image(tiny_image(ep, t, 1, (32, 32))).mean() - sample["images"]["side"].mean())) < 0.03


def test_to_dict_is_json_and_from_dict_validates(tiny_root):
    d = _dm(tiny_root).processor.to_dict()
    assert json.loads(json.dumps(d)) == d
    bad = [
        ({**d, "tactile_scale": [1.0, 0.0, 1.0]}, "tactile_scale"),
        ({**d, "tactile_scale": [1.0, float("nan"), 1.0]}, "tactile_scale"),
        ({**d, "image_size": 0}, "image_size"),
        ({**d, "action_mode": "relative"}, "action_mode"),
        ({**d, "action_mode": "delta"}, "delta_dims"),
        ({**d, "action_mode": "delta", "delta_dims": [True] * 3}, "delta_dims"),
        ({**d, "colour": 1}, "unknown keys"),
        ({k: v for k, v in d.items() if k != "norm_stats"}, "missing keys"),
        ({**d, "version": 99}, "version"),
    ]
    q = json.loads(json.dumps(d))
    q["norm_stats"]["stats"]["action"]["q99"][0] = -1e9
    bad.append((q, "q99 below q01"))
    for data, match in bad:
        with pytest.raises(ProcessorError, match=match):
            Processor.from_dict(data)


def test_non_finite_inputs_are_named_errors(tiny_root):
    p = _dm(tiny_root).processor
    state = tiny_state(0, 0)
    state[3] = np.nan
    with pytest.raises(ProcessorError, match="state has 1 non-finite"):
        p.state(state)
    maps = np.zeros((2, *SHAPE), np.float32)
    maps[1, 2, 3, 4] = np.inf
    with pytest.raises(ProcessorError, match="tactile has 1 non-finite"):
        p.tactile(maps)


# ----------------------------------------------------------------------------- action_mode
def test_delta_actions_round_trip_and_keep_the_gripper_absolute(tiny_root):
    absolute, delta = _dm(tiny_root), _dm(tiny_root, action_mode="delta")
    ep, t = 0, 3
    a, d = (m.train_dataset[_index(m.train_dataset, ep, t)] for m in (absolute, delta))
    state = tiny_state(ep, t)
    chunk = np.stack([tiny_action(ep, t + h) for h in range(4)])  # (H, 8) raw
    assert delta.processor.delta_dims == [True] * 7 + [False]
    raw = delta.processor.unnormalize_actions(d["actions"], state)
    torch.testing.assert_close(raw, torch.tensor(chunk), rtol=1e-5, atol=1e-5)  # the state added back
    torch.testing.assert_close(absolute.processor.unnormalize_actions(a["actions"], state), torch.tensor(chunk))
    stats = delta.stats["action"]  # what the delta actions are normalized with: their own statistics
    rel = np.concatenate(  # every in-episode chunk entry a[t+h] - s[t] (joints), a[t+h] (gripper)
        [
            np.stack([tiny_action(e, s + h) - np.r_[tiny_state(e, s)[:7], 0] for s in range(n - h)])
            for e, n in enumerate((12, 9, 15, 10))
            for h in range(4)
        ]
    )
    width = (rel.max(0) - rel.min(0)) / 4096
    np.testing.assert_allclose(stats["q01"], np.quantile(rel, 0.01, axis=0), atol=2 * width.max() + 1e-6)
    np.testing.assert_allclose(stats["q99"], np.quantile(rel, 0.99, axis=0), atol=2 * width.max() + 1e-6)
    lo, hi = np.asarray(stats["q01"]), np.asarray(stats["q99"])
    want = (chunk - np.r_[state[:7], 0]) - lo
    torch.testing.assert_close(d["actions"], torch.tensor(want / (hi - lo + 1e-6) * 2 - 1, dtype=torch.float32))
    assert not torch.allclose(a["actions"][:, :7], d["actions"][:, :7])


def test_delta_stats_travel_into_the_run_dir(tiny_root, tmp_path):
    _dm(tiny_root, action_mode="delta", stats_dir=str(tmp_path))
    assert json.loads((tmp_path / "data_stats" / "delta_action_stats.json").read_text())["q99"]


# ----------------------------------------------------------------------------- state_noise_std
def test_state_noise_moves_the_joint_state_the_policy_reads_and_nothing_else(tiny_root):
    clean, noisy = _dm(tiny_root, action_mode="delta"), _dm(tiny_root, action_mode="delta", state_noise_std=0.05)
    ep, t = 1, 4
    item = (_index(clean.train_dataset, ep, t), 1234)  # (index, draw seed), as the training sampler gives
    a, b = clean.train_dataset[item], noisy.train_dataset[item]
    assert torch.equal(a["actions"], b["actions"])  # the labels and their delta reference keep the measured state
    lo, hi = (torch.tensor(clean.stats["observation.state"][k], dtype=torch.float32) for k in ("q01", "q99"))
    shift = (b["state"] - a["state"]) * (hi - lo + 1e-6) / 2  # back to raw units (rad)
    assert torch.all(shift[7:] == 0) and 0.005 < shift[:7].abs().max() < 0.3  # joints only, about 0.05 rad
    assert torch.equal(noisy.train_dataset[item]["state"], b["state"])  # the draw seed fixes the noise
    assert not torch.equal(noisy.train_dataset[(item[0], 99)]["state"], b["state"])


def test_state_noise_is_training_only(tiny_root):
    kw = dict(val_fraction=0.25, split_seed=0)
    clean, noisy = _dm(tiny_root, **kw), _dm(tiny_root, state_noise_std=0.05, **kw)
    torch.testing.assert_close(noisy.val_dataset[0]["state"], clean.val_dataset[0]["state"], rtol=0, atol=0)


@pytest.mark.parametrize(
    "kw", [dict(state_noise_std=-0.1), dict(state_noise_std=float("nan")), dict(state_noise_dims=-1)]
)
def test_state_noise_refuses_bad_values(tiny_root, kw):
    with pytest.raises(ValueError, match="state_noise"):
        _dm(tiny_root, **kw)


def test_state_noise_dims_beyond_the_state_are_named(tiny_root):
    dm = _dm(tiny_root, state_noise_std=0.05, state_noise_dims=9)
    with pytest.raises(ValueError, match="state_noise_dims=9: the data set's state has 8 dims"):
        dm.train_dataset[(0, 1)]


# ----------------------------------------------------------------------------- shear_norm
def test_shared_shear_scale_keeps_the_shear_direction(tiny_root):
    shared, per = _dm(tiny_root, tactile_size=10), _dm(tiny_root, tactile_size=10, shear_norm="per_channel")
    tau = LeRobotDataset(tiny_root).tau_stats  # the file
    assert shared.processor.tactile_scale == pytest.approx(tau["tactile_scale_shared_shear"])
    assert per.processor.tactile_scale == pytest.approx(tau["tactile_scale"])
    for dm in (shared, per):  # what a run reports (and a checkpoint carries) is what it applies
        assert dm.tau_stats["tactile_scale"] == dm.processor.tactile_scale
    sx, sy = sensors.SHEAR_CHANNELS
    assert shared.processor.tactile_scale[sx] == shared.processor.tactile_scale[sy]
    maps = np.stack([tiny_tactile(1, 6, s, SHAPE) for s in (0, 1)]).astype(np.float32)
    raw_angle = np.arctan2(maps[:, sy], maps[:, sx])
    for dm, keeps in ((shared, True), (per, False)):
        out = dm.processor.tactile(maps)[:, :, 1:9].numpy()  # (S, C, 8, 10): the content rows of the pad
        angle = np.arctan2(out[:, sy], out[:, sx])
        moving = np.hypot(maps[:, sx], maps[:, sy]) > 1e-3
        assert np.allclose(angle[moving], raw_angle[moving], atol=1e-4) == keeps


def test_a_delta_checkpoint_runs_its_processor_at_inference(tiny_root, tmp_path):
    """The processor travels in the checkpoint's config.json: the loaded policy adds the state back."""
    from tau.policy import load_policy
    from tau.train import train
    from tests.framework.conftest import compose_train

    cfg = compose_train(
        ["data.action_mode=delta", "trainer.max_steps=2", "data.val_fraction=0", "test_after_fit=false"],
        tmp_path,
        tiny_root,
    )
    _, objects = train(cfg)
    policy = load_policy(tmp_path, num_steps=2)  # the run directory -> checkpoints/last/
    assert policy.processor.to_dict() == objects["datamodule"].processor.to_dict()
    rng = np.random.default_rng(0)
    obs = {
        "images": {c: rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for c in policy.cameras},
        "tactile": {s: rng.random(SHAPE).astype(np.float32) for s in ("left", "right")},
        "state": tiny_state(1, 4),
        "task": "press the stamp",
    }
    noise = torch.randn(1, policy.action_horizon, 32, generator=torch.Generator().manual_seed(0))
    raw = policy.predict_action(obs, noise=noise)  # (H, 8)
    normalized = policy.model.predict_action(policy.batch(obs), noise=noise, num_steps=2)[0]
    relative = policy.normalizer.unnormalize("action", normalized).numpy()
    np.testing.assert_allclose(raw[:, :7], relative[:, :7] + obs["state"][:7], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(raw[:, 7], relative[:, 7], rtol=1e-6)  # the gripper stays absolute
