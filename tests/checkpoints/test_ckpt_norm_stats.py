"""openpi's norm_stats.json and quantile / mean-std normalization, LeRobot's stats tensors, the dim check."""

import json

import numpy as np
import pytest
import torch
from ckpt_testing import norm_stats, tiny_model, write_openpi

from tau.checkpoints import (
    LayoutError,
    NormStatsDimError,
    NormStatsError,
    check_norm_stats_dims,
    normalize,
    read_checkpoint,
    read_lerobot_norm_stats,
    read_openpi_norm_stats,
    unnormalize,
    write_openpi_norm_stats,
)
from tau.checkpoints.norm_stats import write_lerobot_norm_stats

OPENPI_FILE = {  # openpi's pydantic dump: NormStats(mean, std, q01, q99), q01/q99 may be null
    "norm_stats": {
        "state": {"mean": [0.5, -1.0], "std": [0.25, 2.0], "q01": [0.0, -3.0], "q99": [1.0, 1.0]},
        "actions": {"mean": [0.0, 0.0, 1.0], "std": [1.0, 1.0, 1.0], "q01": None, "q99": None},
    }
}


def test_reads_openpi_file_into_feature_keys(tmp_path):
    (tmp_path / "norm_stats.json").write_text(json.dumps(OPENPI_FILE))
    stats = read_openpi_norm_stats(tmp_path)
    assert sorted(stats) == ["action", "observation.state"]
    assert stats["observation.state"] == OPENPI_FILE["norm_stats"]["state"]
    assert stats["action"] == {"mean": [0.0, 0.0, 1.0], "std": [1.0, 1.0, 1.0]}  # no quantiles


def test_openpi_round_trip_keeps_format_and_values(tmp_path):
    stats = norm_stats(width=5)
    file = write_openpi_norm_stats(tmp_path / "assets" / "robot", stats)
    data = json.loads(file.read_text())
    assert set(data) == {"norm_stats"} and set(data["norm_stats"]) == {"state", "actions"}
    assert set(data["norm_stats"]["actions"]) == {"mean", "std", "q01", "q99"}
    assert read_openpi_norm_stats(file) == stats


def test_quantile_normalization_is_openpi_s():
    entry = {"mean": [0.0, 0.0], "std": [1.0, 1.0], "q01": [-2.0, 0.0], "q99": [2.0, 10.0]}
    x = np.array([[0.0, 5.0], [-2.0, 10.0]], dtype=np.float32)
    expected = (x - np.array([-2.0, 0.0])) / (np.array([4.0, 10.0]) + 1e-6) * 2.0 - 1.0
    np.testing.assert_array_equal(normalize(x, entry), expected)  # numpy: float64 stats, as openpi
    np.testing.assert_allclose(unnormalize(normalize(x, entry), entry), x, rtol=1e-5, atol=1e-6)
    t = torch.tensor(x)
    torch.testing.assert_close(normalize(t, entry), torch.tensor(expected, dtype=torch.float32), atol=1e-6, rtol=1e-6)


def test_unnormalize_passes_dims_beyond_the_stats_through():
    entry = {"mean": [0.0], "std": [1.0], "q01": [0.0], "q99": [2.0]}
    x = torch.tensor([[0.0, 7.0, -3.0]])  # a model output padded past the robot's 1 dim
    out = unnormalize(x, entry)
    torch.testing.assert_close(out, torch.tensor([[1.0 + 1e-6 / 2, 7.0, -3.0]]))


def test_mean_std_normalization_pads_like_openpi():
    entry = {"mean": [1.0, 2.0], "std": [2.0, 4.0]}
    x = np.array([3.0, 6.0, 5.0])
    np.testing.assert_allclose(normalize(x[:2], entry, "mean_std"), [(3 - 1) / (2 + 1e-6), (6 - 2) / (4 + 1e-6)])
    back = unnormalize(np.array([1.0, 1.0, 5.0]), entry, "mean_std")
    np.testing.assert_allclose(
        back, [1 * (2 + 1e-6) + 1, 1 * (4 + 1e-6) + 2, 5 * (1 + 1e-6)]
    )  # mean 0, std 1 past the stats


def test_dim_check_names_the_mismatch():
    stats = norm_stats(width=7)
    check_norm_stats_dims(stats, {"observation.state": 7, "action": 7})
    with pytest.raises(NormStatsDimError, match=r"'action' have 7 dims but the data has 8"):
        check_norm_stats_dims(stats, {"observation.state": 7, "action": 8}, source="ckpt")
    with pytest.raises(NormStatsDimError, match="no statistics for 'observation.velocity'"):
        check_norm_stats_dims(stats, {"observation.velocity": 3})


@pytest.mark.parametrize(
    "entry, needle",
    [
        ({"std": [1.0]}, "lacks \\['mean'\\]"),
        ({"mean": [1.0, 2.0], "std": [1.0]}, "different widths"),
        ({"mean": [float("nan")], "std": [1.0]}, "non-finite"),
        ({"mean": [], "std": []}, "non-empty"),
    ],
)
def test_malformed_stats_are_named(tmp_path, entry, needle):
    (tmp_path / "norm_stats.json").write_text(json.dumps({"norm_stats": {"state": entry}}))
    with pytest.raises(NormStatsError, match=needle):
        read_openpi_norm_stats(tmp_path)


def test_not_openpi_format_is_named(tmp_path):
    (tmp_path / "norm_stats.json").write_text(json.dumps({"state": {}}))
    with pytest.raises(NormStatsError, match="openpi's format"):
        read_openpi_norm_stats(tmp_path)


def test_lerobot_stats_round_trip(tmp_path):
    stats = norm_stats(width=3)
    written = write_lerobot_norm_stats(tmp_path, stats, "pi05")
    assert written[0].name == "policy_preprocessor_step_3_normalizer_processor.safetensors"
    read = read_lerobot_norm_stats(tmp_path)
    for key in stats:
        for name, values in stats[key].items():
            np.testing.assert_allclose(read[key][name], values, rtol=1e-6)  # float32 tensors


def test_checkpoint_carries_its_stats_and_they_set_the_action_dim(tmp_path):
    model = tiny_model()
    directory = write_openpi(model, tmp_path / "ckpt", stats=norm_stats(width=6), asset_id="my_robot")
    info = read_checkpoint(directory, vision_num_heads=2)
    assert info.asset_id == "my_robot" and info.norm_stats == norm_stats(width=6)
    assert info.conventions.action_dim == 6 and info.config.action_dim == 6
    write_openpi_norm_stats(directory / "assets" / "other_robot", norm_stats(width=6, seed=1))
    with pytest.raises(LayoutError, match="choose one with asset_id"):
        read_checkpoint(directory, vision_num_heads=2)
    assert read_checkpoint(directory, vision_num_heads=2, asset_id="other_robot").norm_stats == norm_stats(
        width=6, seed=1
    )
