"""The perception read-out (tau.sim.perception): its ridge and scoring on hand-made frames whose answer is
known (features that encode the object linearly, features that are noise), and the command on a tiny
trained checkpoint."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

from tau.sim.perception import QUANTITIES, choose_alphas, gram, ridge_fit_predict, score


def _frames(n_episodes: int, per_episode: int, seed: int, dims: int = 64) -> dict:
    """Targets drawn per frame; `linear` features are a fixed random map of them plus 1 % noise, `noise` are not."""
    rng = np.random.default_rng(seed)
    n = n_episodes * per_episode
    targets = {q: rng.normal(0, 0.3, (n, 3)) for q, _, _ in QUANTITIES}
    y = np.concatenate([targets[q] for q, _, _ in QUANTITIES], axis=1)  # (N, 9)
    mix = np.random.default_rng(123).normal(size=(9, dims))  # the same map for the fit and the test frames
    features = {
        "linear": y @ mix + 0.01 * rng.normal(size=(n, dims)),
        "noise": rng.normal(size=(n, dims)),
    }
    held = np.tile(np.arange(per_episode) >= per_episode // 2, n_episodes)  # the second half of each episode
    return {
        "features": features,
        "targets": targets,
        "episode": np.repeat(np.arange(n_episodes) + seed, per_episode),
        "held": held,
    }


def test_ridge_recovers_a_linear_map_in_dual_form():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 200))  # fewer frames than features: the dual form's case
    w = rng.normal(size=(200, 3))
    y = x @ w + 5.0
    pred = ridge_fit_predict(x, y, x, alpha=1e-8)
    np.testing.assert_allclose(pred, y, atol=1e-5)  # interpolates the fit set, the offset included


def test_the_penalty_is_chosen_larger_for_noise_than_for_signal():
    data = _frames(10, 12, seed=0)
    y, groups = data["targets"]["obj"], data["episode"]
    alphas = {f: choose_alphas(gram(x), {"obj": y}, groups, folds=5)["obj"] for f, x in data["features"].items()}
    assert alphas["linear"] < alphas["noise"]


def test_kernel_ridge_equals_the_primal_solution():
    rng = np.random.default_rng(5)
    x, y = rng.normal(size=(30, 6)), rng.normal(size=(30, 2))
    alpha = 0.3
    xc = x[:20] - x[:20].mean(0)
    scale = (xc**2).sum(1).mean()
    w = np.linalg.solve(xc.T @ xc + alpha * scale * np.eye(6), xc.T @ (y[:20] - y[:20].mean(0)))
    primal = (x[20:] - x[:20].mean(0)) @ w + y[:20].mean(0)
    np.testing.assert_allclose(ridge_fit_predict(x[:20], y[:20], x[20:], alpha), primal, rtol=1e-5, atol=1e-6)


def test_score_separates_features_that_see_the_object_from_noise():
    fit, test = _frames(12, 15, seed=1), _frames(6, 15, seed=2)
    rec = score(fit, test, folds=4)
    assert rec["frames_fit"] == 180 and rec["frames_test"] == 90 and rec["frames_test_pre"] == 6 * 7
    for q, _, _ in QUANTITIES:
        row = rec["rmse_mm"][q]
        mean = row["mean"]["all"]
        assert row["linear"]["all"] < 0.1 * mean  # the map is recovered on held-out frames
        assert 0.8 * mean < row["noise"]["all"] < 1.5 * mean  # noise predicts no better than the mean
        assert row["linear"]["pre"] < 0.1 * row["mean"]["pre"]


def test_the_pre_grasp_error_counts_only_frames_before_the_hold():
    fit, test = _frames(8, 10, seed=3), _frames(4, 10, seed=4)
    test["held"][:] = True
    rec = score(fit, test, folds=4)
    assert rec["frames_test_pre"] == 0 and rec["rmse_mm"]["obj_tcp"]["linear"]["pre"] is None


@pytest.mark.parametrize(
    "kw",
    [dict(ckpt=""), dict(episodes=0), dict(folds=1), dict(folds=30), dict(fit_seed=100_005), dict(tasks="stamp_pres")],
)
def test_perception_config_refuses_bad_values(kw):
    from tau.sim.perception import PerceptionConfig

    with pytest.raises(ValueError):
        PerceptionConfig(**{"ckpt": "x", **kw})


def test_a_policy_without_cameras_is_refused():
    from tau.sim.perception import Encoders

    wrapper = SimpleNamespace(policy=SimpleNamespace(cameras=[], model=object()))
    with pytest.raises(ValueError, match="needs a vision policy"):
        Encoders(wrapper, init_seed=0)


def test_the_command_reads_out_a_tiny_checkpoint_and_tables_it(tmp_path):
    from datamodules.testing import write_tiny_dataset
    from tau.sim.perception import main
    from tests.serve.conftest import train_tiny

    ckpt = train_tiny(tmp_path / "run", write_tiny_dataset(tmp_path / "data"))
    out = tmp_path / "perception"
    args = [f"ckpt={ckpt}", "tasks=stamp_press", "fit_episodes=2", "folds=2", "episodes=1", "every=25"]
    result = main([*args, f"out={out}", "name=tiny"])
    rec = result["per_task"]["stamp_press"]
    assert rec["frames_fit"] >= 4 and rec["frames_test"] >= 2
    row = rec["rmse_mm"]["obj"]
    assert {"mean", "state", "init_all", "trained_all"} <= set(row)
    assert all(np.isfinite(v["all"]) for v in row.values())
    saved = json.loads((out / "tiny" / "perception.json").read_text())
    assert saved["provenance"]["command"].startswith("python -m tau.sim.perception")
    main(["table", f"out={out}"])
    text = (out / "perception.md").read_text()
    assert "| tiny | stamp_press |" in text and "python -m tau.sim.perception" in text


def test_a_policys_own_read_out_is_scored_as_it_stands():
    """model.object_tokens: the head's prediction per quantity is scored without a fit, in each quantity's
    units (positions in dm, the offset in cm); a quantity the head does not predict gets no score."""
    from tau.models.pi05.model import OBJECT_AUX_TARGETS, target_columns

    fit, test = _frames(8, 10, seed=5), _frames(4, 10, seed=6)
    t = test["targets"]
    offset = np.array([0.02, 0.0, 0.0])  # 2 mm in dm, 0.2 mm in cm
    test["head"] = {"obj": t["obj"] + offset, "obj_tcp": t["obj_tcp"] + offset}  # no target prediction
    assert [target_columns(OBJECT_AUX_TARGETS, k) for k in (*OBJECT_AUX_TARGETS, "obj_rot6")] == [
        slice(0, 3),
        slice(3, 6),
        slice(6, 9),
        None,
    ]
    assert target_columns(("obj_rot6", "obj_pos_dm"), "obj_pos_dm") == slice(6, 9)
    rec = score(fit, test, folds=4)
    np.testing.assert_allclose([rec["rmse_mm"][q]["head"]["all"] for q in ("obj", "obj_tcp")], [2.0, 0.2], atol=1e-9)
    assert "head" not in rec["rmse_mm"]["target"]
    assert "head" not in score(fit, _frames(4, 10, seed=6), folds=4)["rmse_mm"]["obj"]
