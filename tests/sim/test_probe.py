"""The teacher-forced probe (tau.sim.probe): its statistics on hand-made episodes, and the command on a
policy whose answer is known (policy=zero holds its joint state: feedback gain exactly 1, no lead)."""

import json

import numpy as np
import pytest


def _episode(pred_fn, steps=30, horizon=10, every=5, seed=0):
    """A completed episode: q drifts, labels lead q by a random ramp; preds from pred_fn(q_t, labels[t:t+H])."""
    rng = np.random.default_rng(seed)
    q = np.cumsum(rng.normal(0, 0.01, (steps, 7)), axis=0).astype(np.float32)  # (T, 7)
    lead = rng.normal(0, 0.05, (steps, 7)).astype(np.float32)
    labels = np.concatenate([q + lead, np.zeros((steps, 1), np.float32)], axis=1)  # (T, 8)
    preds = {}
    for t in range(0, steps - horizon + 1, every):
        chunk = pred_fn(q[t], labels[t : t + horizon])  # (H, 8)
        preds[t] = chunk.astype(np.float32)
    gains = [(np.eye(7), 0.5 * np.eye(7))] * len(preds)
    return {"success": True, "q": q, "labels": labels, "preds": preds, "gains": gains}


def test_a_perfect_chunk_has_no_error_and_unit_slope():
    from tau.sim.probe import summarize_task

    rec = summarize_task([_episode(lambda q, future: future)])
    for fit in rec["chunk_fit"].values():
        assert fit["err_rms"] == pytest.approx(0.0, abs=1e-7)
        assert fit["slope"] == pytest.approx(1.0) and fit["corr"] == pytest.approx(1.0)
        assert fit["lead_policy_rms"] == pytest.approx(fit["lead_expert_rms"])
    assert rec["gripper_err_rms"] == pytest.approx(0.0)
    assert rec["gain_sim"]["diag_mean"] == pytest.approx(1.0) and rec["gain_state"]["diag_mean"] == pytest.approx(0.5)
    assert rec["gain_sim"]["offdiag_abs_mean"] == 0.0


def test_a_copycat_chunk_has_no_lead_and_zero_slope():
    from tau.sim.probe import summarize_task

    hold = lambda q, future: np.tile(np.r_[q, 0.0], (len(future), 1))  # noqa: E731
    rec = summarize_task([_episode(hold, seed=1), _episode(hold, seed=2)])
    assert rec["completed"] == 2 and set(rec["chunk_fit"]) == {"0", "1", "2", "4", "9"}
    for fit in rec["chunk_fit"].values():
        assert fit["lead_policy_rms"] == 0.0 and fit["slope"] == 0.0
        assert fit["err_rms"] == pytest.approx(fit["lead_expert_rms"])


def test_failed_episodes_count_for_the_gain_but_not_the_chunk_fit():
    from tau.sim.probe import summarize_task

    failed = {**_episode(lambda q, future: future + 1.0, seed=3), "success": False}
    rec = summarize_task([_episode(lambda q, future: future), failed])
    assert rec["completed"] == 1 and rec["gain_frames"] == 2 * len(failed["preds"])
    assert rec["chunk_fit"]["0"]["err_rms"] == pytest.approx(0.0, abs=1e-7)  # the failed one's +1 rad is left out


@pytest.mark.parametrize("kw", [dict(episodes=0), dict(eps=0.0), dict(policy="ckpt"), dict(tasks="stamp_pres")])
def test_probe_config_refuses_bad_values(kw):
    from tau.sim.probe import ProbeConfig

    with pytest.raises(ValueError):
        ProbeConfig(**{"policy": "zero", **kw})


def test_the_probe_command_measures_a_state_copying_policy(tmp_path):
    from tau.sim.probe import main

    result = main(["policy=zero", "tasks=stamp_press", "episodes=1", "every=20", f"out={tmp_path}", "name=zero"])
    rec = result["per_task"]["stamp_press"]
    assert rec["completed"] == 1 and rec["gain_frames"] >= 3
    for kind in ("gain_sim", "gain_state"):  # the zero policy returns its joint state: d target / d q = I
        np.testing.assert_allclose(rec[kind]["diag"], 1.0, atol=1e-4)
        assert rec[kind]["offdiag_abs_mean"] < 1e-4
    fit = rec["chunk_fit"]["0"]  # H = 1: the first action only; it holds, so its error is the expert's lead
    assert fit["lead_policy_rms"] == 0.0 and fit["err_rms"] == pytest.approx(fit["lead_expert_rms"])
    assert rec["object_gain"]["frames"] >= 1 and rec["object_gain"]["norm_rms"] == 0.0  # it never looks
    saved = json.loads((tmp_path / "zero" / "probe.json").read_text())
    assert saved["config"]["policy"] == "zero" and saved["provenance"]["command"].startswith("python -m tau.sim.probe")


def test_the_table_lists_every_probe_and_its_command(tmp_path):
    from tau.sim.probe import main

    main(["policy=zero", "tasks=stamp_press", "episodes=1", "every=20", f"out={tmp_path}", "name=zero"])
    assert main(["table", f"out={tmp_path}"]) is None
    text = (tmp_path / "probe.md").read_text()
    assert "| zero | stamp_press | 1 / 1 | 0.0" in text and "| 1.00 | 1.00 | 0.00 |" in text
    assert "- zero: `python -m tau.sim.probe policy=zero" in text


class _ReadsTheObject:
    """A policy whose last joint targets are known linear functions of the object's table-plane position."""

    def bind(self, env, seed):
        self.env = env

    def predict_action(self, obs):
        x, y = self.env.task.obj_pose(self.env.data)[0][:2]
        chunk = np.tile(np.r_[obs["state"][:7], 0.0], (10, 1))
        chunk[:, 0] += 2.0 * x
        chunk[:, 1] -= 3.0 * y
        return chunk


def test_the_object_gain_is_the_reach_per_metre_of_object_motion():
    from tau.sim.probe import ProbeConfig, build_for_task, probe_episode, summarize_task

    env, _ = build_for_task("zero", "", "stamp_press")
    cfg = ProbeConfig(policy="zero", tasks="stamp_press", episodes=1, every=20)
    episode = probe_episode(env, _ReadsTheObject(), 100_000, cfg)
    env.close()
    rec = summarize_task([episode])["object_gain"]
    expected = np.zeros((7, 2))
    expected[0, 0], expected[1, 1] = 2.0, -3.0
    assert rec["frames"] >= 1
    np.testing.assert_allclose(rec["mean"], expected, atol=1e-3)
    assert rec["norm_rms"] == pytest.approx(np.sqrt(13.0), abs=1e-3)


def test_the_probe_scores_in_the_env_it_is_told():
    """randomization= (a row trained under wide placement is probed under the paper's moderate): the env it
    builds has those ranges, and the default is the policy's training env (the env default for `zero`)."""
    from tau.sim.probe import build_for_task

    env, _ = build_for_task("zero", "", "stamp_press", randomization="moderate")
    default, _ = build_for_task("zero", "", "stamp_press")
    assert env.cfg.randomization == "moderate" and default.cfg.randomization == "wide"
    env.close()
    default.close()
