"""c̄ of Eq. 8 is computed on the maps the model sees: the ratio ‖ΔT‖ / c̄ does not depend on Rt."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from datamodules.datamodule import TacAuraDataModule
from datamodules.errors import DataError
from datamodules.format import LeRobotDataset
from tau import sensors
from tau.sensors import normalize_tactile, tactile_change_norm
from tau.ssl import ssl_weights

OFFSETS = [1, 3]


def _dm(root, tactile_size, **kw):
    dm = TacAuraDataModule(
        str(root),
        image_size=16,
        tactile_size=tactile_size,
        action_horizon=4,
        future_offsets=OFFSETS,
        batch_size=4,
        val_fraction=0.25,
        **kw,
    )
    dm.setup()
    return dm


def _training_ratios(dm, cbar: list[float]) -> torch.Tensor:
    """‖T(t+Δ) − T(t)‖ / c̄ of every valid (sample, offset, sensor) of the training split: (N, K, S), NaN where padded."""
    ds = dm.train_dataset
    batch = torch.utils.data.default_collate([ds[i] for i in range(len(ds))])
    _, ratio = ssl_weights(batch["tactile"], batch["future_tactile"], batch["future_is_pad"], torch.tensor(cbar))
    return ratio.masked_fill(batch["future_is_pad"][..., None], float("nan"))


def test_cbar_matches_brute_force_on_the_model_maps(tiny_root):
    dm = _dm(tiny_root, tactile_size=24)
    reader, p = LeRobotDataset(tiny_root), dm.processor
    for k, d in enumerate(OFFSETS):
        changes = []
        for ep in dm.train_episodes:
            data = reader.episode_frames(ep, sensors.TACTILE_KEYS)
            for key in sensors.TACTILE_KEYS:
                maps = p.tactile(data[key].astype(np.float32))  # (T, C, 24, 24)
                changes += tactile_change_norm(maps[d:], maps[:-d]).tolist()
        assert dm.cbar()[k] == pytest.approx(np.mean(changes), rel=1e-5)
        assert dm.tau_stats["cbar_per_offset"][d - 1] == dm.cbar()[k]
    assert dm.tau_stats["cbar_per_offset"][1] is None  # offset 2 is not configured
    with pytest.raises(DataError, match=r"no c̄ for this offset.*value=2"):
        dm.cbar([2])


def test_ratio_is_one_on_average_and_weights_do_not_depend_on_the_tactile_resolution(tiny_root):
    ratios, weights = {}, {}
    for rt in (24, 64):  # the 8x10 maps upsampled 2.4x and 6.4x, then padded
        dm = _dm(tiny_root, tactile_size=rt)
        ratio = _training_ratios(dm, dm.cbar())  # per-offset c̄
        for k in range(len(OFFSETS)):
            assert float(ratio[:, k].nanmean()) == pytest.approx(1.0, abs=1e-4)  # c̄ is the mean of the numerator
        ratios[rt] = ratio
        weights[rt] = ratio.clamp(0.2, 5.0).nanmean(dim=-1)  # Eq. 8's w, (N, K)
    valid = ~torch.isnan(weights[24])
    torch.testing.assert_close(weights[64][valid], weights[24][valid], rtol=0.03, atol=0.0)


def test_cbar_on_native_maps_would_bias_the_ratio(tiny_root):
    """What c̄ on the native maps gave: a ratio well below 1 on padded maps (0.87x at the default sizes)."""
    dm = _dm(tiny_root, tactile_size=10)
    reader, scale = LeRobotDataset(tiny_root), dm.processor.tactile_scale
    native = []
    for d in OFFSETS:
        changes = []
        for ep in dm.train_episodes:
            data = reader.episode_frames(ep, sensors.TACTILE_KEYS)
            for key in sensors.TACTILE_KEYS:
                maps = normalize_tactile(data[key].astype(np.float32), scale)
                changes += tactile_change_norm(maps[d:], maps[:-d]).tolist()
        native.append(float(np.mean(changes)))
    biased = _training_ratios(dm, native)
    for k in range(len(OFFSETS)):
        assert float(biased[:, k].nanmean()) == pytest.approx(np.sqrt(80 / 100), rel=0.02)  # pad: 8x10 of 10x10


@pytest.mark.parametrize("hw, rt", [((8, 10), 24), ((24, 32), 224), ((32, 40), 16), ((40, 32), 17), ((10, 10), 10)])
def test_the_change_norm_at_native_size_equals_it_on_the_resized_maps(hw, rt):
    """c̄ never materializes the Rt x Rt maps: R(Δ) = R_y Δ R_xᵀ, exact for up- and (antialiased) downsizing."""
    from datamodules.cbar import ModelMapChange
    from tau.processor import Processor

    norm_stats = {
        "stats": {k: {"q01": [0.0] * 8, "q99": [1.0] * 8} for k in ("observation.state", "action")},
        "eps": 1e-6,
    }
    p = Processor(image_size=rt, tactile_size=rt, tactile_scale=[1.0, 1.0, 1.0], norm_stats=norm_stats)
    gen = torch.Generator().manual_seed(0)
    a, b = torch.randn((5, 2, 3, *hw), generator=gen), torch.randn((5, 2, 3, *hw), generator=gen)
    explicit = tactile_change_norm(p.resize_tactile(a), p.resize_tactile(b))  # (5, 2)
    torch.testing.assert_close(ModelMapChange(p, *hw)(a, b).float(), explicit, rtol=1e-5, atol=1e-6)
