"""DART execution noise in collection: labels stay the expert's targets, the env executes them perturbed."""

import dataclasses

import numpy as np
import pytest


def _env(task: str = "stamp_press"):
    from tau.sim.env import EnvConfig, TacAuraEnv

    return TacAuraEnv(EnvConfig(task=task, cameras=()))


def _executed_actions(env) -> list:
    """Wrap env.step so the actions it executes are recorded."""
    executed, step = [], env.step

    def spy(action):
        executed.append(np.asarray(action, np.float32).copy())
        return step(action)

    env.step = spy
    return executed


@pytest.mark.parametrize(
    "kw", [dict(dart_std=-0.01), dict(dart_rho=1.0), dict(dart_rho=-0.1), dict(dart_near_contact=1.5)]
)
def test_expert_config_refuses_bad_dart_values(kw):
    from tau.sim.experts import ExpertConfig

    with pytest.raises(ValueError, match="dart"):
        ExpertConfig(**kw)


def test_without_dart_the_env_executes_the_recorded_labels():
    from tau.sim.collect import rollout
    from tau.sim.experts import ExpertConfig

    env = _env()
    executed = _executed_actions(env)
    frames, _ = rollout(env, 3, ExpertConfig())
    labels = np.stack([f["action"] for f in frames])
    np.testing.assert_array_equal(np.stack(executed), labels)


def test_with_dart_the_labels_are_the_experts_and_the_execution_is_perturbed():
    """Same seed, dart on: the recorded labels are what the expert commanded from its own path, and the
    env executed label + e_t on the joints (the gripper untouched); the expert's plan is the same."""
    from tau.sim.collect import rollout
    from tau.sim.experts import ExpertConfig

    env = _env()
    executed = _executed_actions(env)
    frames, _ = rollout(env, 3, ExpertConfig(dart_std=0.01), tail_steps=0)
    labels = np.stack([f["action"] for f in frames])  # (T, 8)
    diff = np.stack(executed)[: len(labels)] - labels
    assert np.all(diff[:, 7] == 0)
    assert np.abs(diff[:, :7]).max() > 1e-3  # perturbed
    assert np.abs(diff[:, :7]).max() < 0.1  # by about dart_std, not more
    states = np.stack([f["obs"]["state"] for f in frames])
    # the recorded states are the perturbed robot's: the next state follows the executed target (label + e_t),
    # not the label (measured at seed 3: |gap to executed| 0.0078 < |gap to label| 0.0085 rad, correlation
    # of the gap to the label with e_t 0.25; without DART the two gaps are equal by construction)
    gap_label = states[1:, :7] - labels[:-1, :7]  # (T-1, 7)
    gap_executed = states[1:, :7] - np.stack(executed)[: len(labels) - 1, :7]
    assert np.abs(gap_executed).mean() < np.abs(gap_label).mean()
    assert np.corrcoef(gap_label.ravel(), diff[:-1, :7].ravel())[0, 1] > 0.1


def test_dart_noise_is_ar1_with_the_stationary_std_and_scaled_near_contact():
    from tau.sim.experts import ExpertConfig
    from tau.sim.registry import make_expert

    env = _env()
    env.reset(0)
    expert = make_expert(env, ExpertConfig(dart_std=0.02, dart_rho=0.9), 0)
    e = np.stack([expert.execution_noise() for _ in range(4000)])  # (4000, 7)
    assert e.std() == pytest.approx(0.02, rel=0.15)
    lag1 = np.mean([np.corrcoef(e[:-1, j], e[1:, j])[0, 1] for j in range(7)])
    assert lag1 == pytest.approx(0.9, abs=0.05)
    expert.near_contact = True
    state = expert.dart_state.copy()
    scaled = expert.execution_noise()
    np.testing.assert_allclose(scaled, 0.25 * expert.dart_state)
    assert not np.allclose(expert.dart_state, state)  # the process keeps running near contact


def test_dart_off_draws_nothing_from_the_experts_rng():
    """dart_std = 0 leaves the expert's random stream alone: data sets collected before the switch
    are reproduced bit for bit."""
    from tau.sim.experts import ExpertConfig
    from tau.sim.registry import make_expert

    env = _env()
    env.reset(0)
    expert = make_expert(env, ExpertConfig(), 0)
    before = expert.rng.bit_generator.state
    assert not expert.execution_noise().any()
    assert expert.rng.bit_generator.state == before


def test_collect_config_carries_dart_into_the_cache_key():
    from tau.sim.collect import CollectConfig, _same_collection

    cfg = CollectConfig(out="x", dart_std=0.01)
    assert cfg.expert_config.dart_std == 0.01
    record = {"config": dataclasses.asdict(dataclasses.replace(cfg, dart_std=0.0))}
    from tau.sim.collect import SIM_VERSION

    record["sim_version"] = SIM_VERSION
    assert not _same_collection(record, cfg)  # a set collected without DART is not reused for one with it
    old = {"config": {k: v for k, v in record["config"].items() if k != "dart_std"}, "sim_version": SIM_VERSION}
    assert _same_collection(old, dataclasses.replace(cfg, dart_std=0.0))  # records older than the field: 0
    with pytest.raises(ValueError, match="dart_std"):
        CollectConfig(out="x", dart_std=-1.0)


def test_dart_suffix_names_the_cache_directory():
    from tau.conf import dart_suffix

    assert dart_suffix(0.0) == "" and dart_suffix(0) == ""
    assert dart_suffix(0.01) == "-dart0.01"
    with pytest.raises(ValueError, match="dart_std"):
        dart_suffix(-0.5)
