"""Ladder rung 3b (tau.sim.bc): the privileged MLP regressor, its data, checkpoint and evaluation."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def test_chunk_targets_pad_with_each_episodes_last_action():
    from tau.sim.bc import chunk_targets

    action = np.arange(5, dtype=np.float32)[:, None]  # (5, 1): episode 0 = frames 0-2, episode 1 = frames 3-4
    chunks = chunk_targets(action, np.array([0, 0, 0, 1, 1]), horizon=3)  # (5, 3, 1)
    assert chunks[..., 0].tolist() == [[0, 1, 2], [1, 2, 2], [2, 2, 2], [3, 4, 4], [4, 4, 4]]


def test_features_squash_the_privileged_vector_and_append_the_task():
    from tau.sim.bc import features

    x = features(np.zeros((2, 8)), np.array([[np.e - 1, -(np.e - 1)], [0, 0]]), np.array([1, 0]), n_tasks=3)
    assert x.shape == (2, 8 + 2 + 3) and x.dtype == np.float32
    np.testing.assert_allclose(x[0, 8:10], [1.0, -1.0], rtol=1e-6)
    assert x[0, 10:].tolist() == [0, 1, 0] and x[1, 10:].tolist() == [1, 0, 0]


@pytest.mark.parametrize("kw", [dict(steps=0), dict(dart_std=-1.0), dict(lr=0.0), dict(tasks="stamp_pres")])
def test_bc_config_refuses_bad_values(kw):
    from tau.sim.bc import BCConfig

    with pytest.raises(ValueError):
        BCConfig(**kw)


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    """rung 3b end to end at toy scale (1 demo per task, 40 steps, 1 trial of 12 steps), as the command
    runs it: in its own process (an optimizer built in a process that has rendered through EGL/llvmpipe
    imports triton, whose LLVM clashes with Mesa's and crashes; the command renders nothing)."""
    from tau.sim.bc import BCConfig

    root = tmp_path_factory.mktemp("bc")
    args = dict(
        tasks="stamp_press,usb_insertion",
        episodes=1,
        steps=40,
        batch=16,
        hidden=32,
        depth=2,
        dart_std=0.01,
        trials=1,
        max_steps=12,
        workers=0,
        name="bc_toy",
        ckpt_dir=str(root / "ckpt"),
        out=str(root / "results"),
    )
    cmd = [sys.executable, "-m", "tau.sim.bc", "run", *(f"{k}={v}" for k, v in args.items())]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    cfg = BCConfig(**args)
    return cfg, json.loads((cfg.results_dir / "results.json").read_text())


def test_run_writes_weights_and_results_beside_the_ladder(toy_run):
    cfg, result = toy_run
    assert result["name"] == "bc_toy"
    assert sorted(p.name for p in cfg.weights_dir.iterdir()) == ["bc.json", "model.safetensors"]
    saved = json.loads((cfg.results_dir / "results.json").read_text())
    assert saved["name"] == "bc_toy" and list(saved["per_task"]) == ["stamp_press", "usb_insertion"]
    assert saved["bc"]["config"]["dart_std"] == 0.01 and saved["bc"]["frames"] > 0
    assert saved["provenance"]["command"].startswith("python -m tau.sim.bc")
    assert all(len(t["stages"]) == 3 for t in saved["trials"])


def test_policy_reloads_weights_only_and_predicts_the_trained_chunk(toy_run):
    import torch

    from tau.sim.bc import BCPolicy, features
    from tau.sim.collect import privileged_vector
    from tau.sim.env import EnvConfig, TacAuraEnv

    cfg, _ = toy_run
    policy = BCPolicy(cfg.weights_dir)
    env = TacAuraEnv(EnvConfig(task="usb_insertion", cameras=()))
    obs = env.reset(100_000)
    policy.bind(env, 100_000)
    chunk = policy.predict_action(obs)
    assert chunk.shape == (cfg.horizon, 8) and np.all(np.isfinite(chunk))
    x = features(obs["state"][None], privileged_vector(env)[None], np.array([1]), 2)
    with torch.no_grad():
        y = policy.net(torch.from_numpy((x - policy.norm["x_mean"]) / policy.norm["x_std"]))[0].numpy()
    np.testing.assert_allclose(chunk.reshape(-1), y * policy.norm["y_std"] + policy.norm["y_mean"], rtol=1e-6)
    with pytest.raises(ValueError, match="trained on tasks"):
        policy.bind(TacAuraEnv(EnvConfig(task="plug_insertion", cameras=())), 0)


def test_eval_of_the_mlp_defaults_to_the_env_its_demonstrations_came_from(toy_run):
    """policy=bc without randomization= / camera_preset= evaluates where the MLP was trained (the recipe's
    moderate, close), not the env defaults (wide, standard), as a τ checkpoint does."""
    from tau.sim.bc import BCPolicy
    from tau.sim.evaluate import EvalConfig, env_options

    cfg, _ = toy_run
    policy = BCPolicy(cfg.weights_dir)
    assert policy.sim_env == {"randomization": cfg.randomization, "camera_preset": cfg.camera_preset}
    assert env_options(EvalConfig(policy="bc", ckpt=str(cfg.weights_dir)), policy) == {
        "randomization": "moderate",
        "camera_preset": "close",
    }


def test_policy_refuses_a_directory_that_is_not_a_bc_checkpoint(tmp_path, toy_run):
    from safetensors.torch import load_file, save_file

    from tau.sim.bc import BCPolicy

    with pytest.raises(ValueError, match="not a tau.sim.bc checkpoint"):
        BCPolicy(tmp_path)
    cfg, _ = toy_run
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bc.json").write_text((cfg.weights_dir / "bc.json").read_text())
    state = load_file(str(cfg.weights_dir / "model.safetensors"))
    state["0.weight"] = state["0.weight"][:, :-1].contiguous()  # one input column short
    save_file(state, str(bad / "model.safetensors"))
    with pytest.raises(RuntimeError, match="0.weight"):
        BCPolicy(bad)


def test_eval_takes_policy_bc_and_needs_its_ckpt():
    from tau.sim.evaluate import EvalConfig

    with pytest.raises(ValueError, match="policy=bc needs ckpt"):
        EvalConfig(policy="bc")


def test_collection_stops_after_collects_failure_budget(monkeypatch):
    """An expert that always fails stops the collection after `failure_budget` failed seeds (collect's rule),
    naming the task and the seeds, instead of rolling out 100 x episodes seeds."""
    import tau.sim.collect as collect
    from tau.sim.bc import BCConfig, _collect_task

    calls = []

    def failing(env, seed, expert_cfg):
        calls.append(seed)
        return [], {"success": False}

    monkeypatch.setattr(collect, "rollout", failing)
    cfg = BCConfig(tasks="stamp_press", episodes=4, workers=1)
    with pytest.raises(RuntimeError, match=r"stamp_press: the expert failed on seeds \[0, 1, 2, 3, 4, 5\]"):
        _collect_task(("stamp_press", cfg))
    assert calls == list(range(collect.failure_budget(4, 0.0) + 1))


def test_displace_object_moves_the_object_and_its_offset_to_the_tcp_together():
    from tau.sim.collect import PRIVILEGED_DIM, PRIVILEGED_SLICES, displace_object

    vec, s = np.arange(PRIVILEGED_DIM, dtype=np.float32), PRIVILEGED_SLICES
    out = displace_object(vec, np.array([0.01, -0.02, 0.0]))  # 10 mm in x, -20 mm in y
    np.testing.assert_allclose(out[s["obj_pos_dm"]] - vec[s["obj_pos_dm"]], [0.1, -0.2, 0.0], atol=1e-6)
    np.testing.assert_allclose(out[s["obj_minus_tcp_cm"]] - vec[s["obj_minus_tcp_cm"]], [1.0, -2.0, 0.0], atol=1e-6)
    moved = np.zeros(PRIVILEGED_DIM, bool)
    moved[s["obj_pos_dm"]] = moved[s["obj_minus_tcp_cm"]] = True
    assert np.array_equal(out[~moved], vec[~moved]) and vec[0] == 0  # the rest, and the input, untouched


def test_object_error_is_the_asked_distance_in_the_table_plane_fixed_by_the_seed():
    from tau.sim.bc_policy import object_error

    offsets = np.stack([object_error(seed, 10.0) for seed in range(100_000, 100_050)])  # (50, 3) m
    np.testing.assert_allclose(np.linalg.norm(offsets, axis=1), 0.010, rtol=1e-9)
    assert np.all(offsets[:, 2] == 0) and np.array_equal(offsets[0], object_error(100_000, 10.0))
    angles = np.arctan2(offsets[:, 1], offsets[:, 0])
    assert np.ptp(angles) > np.pi  # directions spread over the plane, not one fixed bias
    assert np.array_equal(object_error(7, 0.0), np.zeros(3))


def test_policy_reads_the_displaced_object_and_eval_refuses_it_elsewhere(toy_run, monkeypatch):
    import tau.sim.collect as collect
    from tau.sim.bc import BCPolicy
    from tau.sim.bc_policy import object_error
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.evaluate import EvalConfig, build_policy

    cfg, _ = toy_run
    env = TacAuraEnv(EnvConfig(task="usb_insertion", cameras=()))
    obs = env.reset(100_001)
    off = build_policy(EvalConfig(policy="bc", ckpt=str(cfg.weights_dir), object_error_mm=20))
    true = BCPolicy(cfg.weights_dir)
    off.bind(env, 100_001)
    true.bind(env, 100_001)
    chunk_off, chunk_true = off.predict_action(obs), true.predict_action(obs)  # (H, 8) each
    assert not np.allclose(chunk_off, chunk_true)
    # the displaced policy predicts what the true one predicts from an env whose object sits 20 mm away
    displaced = collect.displace_object(collect.privileged_vector(env), object_error(100_001, 20.0))
    monkeypatch.setattr(collect, "privileged_vector", lambda _env: displaced)
    np.testing.assert_allclose(true.predict_action(obs), chunk_off, rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="only with policy=bc"):
        EvalConfig(policy="expert", object_error_mm=5)
    with pytest.raises(ValueError, match="expected a finite value >= 0"):
        EvalConfig(policy="bc", ckpt=str(cfg.weights_dir), object_error_mm=-1)


def test_object_noise_has_the_asked_rms_in_the_table_plane_and_repeats_under_a_seed():
    from tau.sim.bc_policy import object_noise

    draws = np.stack([object_noise(np.random.default_rng(0), 10.0) for _ in range(2)])
    assert np.array_equal(draws[0], draws[1])  # the same generator state, the same draw
    rng = np.random.default_rng(1)
    xy = np.stack([object_noise(rng, 10.0) for _ in range(4000)])  # (4000, 3) m
    assert np.all(xy[:, 2] == 0)
    assert abs(np.sqrt(np.mean(np.sum(xy**2, axis=1))) - 0.010) < 0.0005  # RMS 10 mm
    assert np.array_equal(object_noise(rng, 0.0), np.zeros(3))


def test_policy_with_object_noise_reads_a_fresh_error_per_query_fixed_by_the_trial(toy_run):
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.evaluate import EvalConfig, build_policy

    cfg, _ = toy_run
    env = TacAuraEnv(EnvConfig(task="usb_insertion", cameras=()))
    obs = env.reset(100_002)
    policy = build_policy(EvalConfig(policy="bc", ckpt=str(cfg.weights_dir), object_noise_mm=20))
    policy.bind(env, 100_002)
    first = [policy.predict_action(obs) for _ in range(2)]  # (H, 8) each, the same observation
    assert not np.allclose(first[0], first[1])
    policy.bind(env, 100_002)
    np.testing.assert_array_equal(policy.predict_action(obs), first[0])  # rebinding the trial repeats it
    with pytest.raises(ValueError, match="object_noise_mm=5: only with policy=bc"):
        EvalConfig(policy="zero", object_noise_mm=5)
