"""TacAura-Sim records the privileged object state per frame (`observation.privileged`), the DataModule passes it
through and the evaluator hands it to a policy that reads it."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from tau.sim.collect import (
    PRIVILEGED_DIM,
    PRIVILEGED_KEY,
    PRIVILEGED_LAYOUT,
    WORKSPACE_ORIGIN,
    CollectConfig,
    collect,
    privileged_vector,
)
from tau.sim.env import EnvConfig, TacAuraEnv


def _slices():
    out, i = {}, 0
    for name, n in PRIVILEGED_LAYOUT:
        out[name] = slice(i, i + n)
        i += n
    return out


@pytest.mark.parametrize("task", ["usb_insertion", "whiteboard_erasing"])
def test_the_vector_is_the_privileged_state_in_its_documented_units(task):
    env = TacAuraEnv(EnvConfig(task=task, cameras=()))
    env.reset(7)
    p, vec, s = env.privileged(), privileged_vector(env), _slices()
    env.close()
    assert vec.shape == (PRIVILEGED_DIM,) and vec.dtype == np.float32
    np.testing.assert_allclose(vec[s["obj_pos_dm"]], (p["obj_pos"] - WORKSPACE_ORIGIN) * 10, atol=1e-5)
    np.testing.assert_allclose(vec[s["obj_minus_tcp_cm"]], (p["obj_pos"] - p["tcp_pos"]) * 100, atol=1e-4)
    np.testing.assert_allclose(vec[s["obj_rot6"]], p["obj_mat"][:, :2].T.reshape(6), atol=1e-6)
    target = p["hole_pos"] if "hole_pos" in p else p["region_center"]
    np.testing.assert_allclose(vec[s["target_pos_dm"]], (target - WORKSPACE_ORIGIN) * 10, atol=1e-5)


def test_a_collected_set_carries_it_and_the_datamodule_passes_it(tmp_path):
    from datamodules import TacAuraDataModule
    from datamodules.format import LeRobotDataset

    root = collect(CollectConfig(task="stamp_press", episodes=2, out=str(tmp_path / "d"), image_size=32))
    reader = LeRobotDataset(root)
    assert reader.features[PRIVILEGED_KEY]["shape"] == [PRIVILEGED_DIM]
    frames = reader.episode_frames(0, [PRIVILEGED_KEY, "observation.state"])
    assert frames[PRIVILEGED_KEY].shape[1] == PRIVILEGED_DIM and np.isfinite(frames[PRIVILEGED_KEY]).all()
    force = frames[PRIVILEGED_KEY][:, _slices()["face_force_10n"]]
    assert force.max() > 1.0  # the stamp was pressed with > 10 N in a successful episode
    dm = TacAuraDataModule(str(root), image_size=32, val_fraction=0.5)
    dm.setup("fit")
    sample = dm.train_dataset[3]
    ep, t = dm.train_dataset.locate(3)
    np.testing.assert_array_equal(
        sample["privileged"].numpy(), reader.episode_frames(ep, [PRIVILEGED_KEY])[PRIVILEGED_KEY][t]
    )
    # the statistics a model carries include the vector's mean and std (model=privileged input_norm=zscore)
    from tau.module import data_stats

    stats = data_stats(dm)["privileged"]
    assert len(stats["mean"]) == len(stats["std"]) == PRIVILEGED_DIM
    np.testing.assert_allclose(stats["mean"], dm.stats[PRIVILEGED_KEY]["mean"])
    # object_aux: a vision model standardizes its targets with these statistics and trains on the batches
    import dataclasses

    import torch

    from tau.backbone import SIZES
    from tau.models.pi05 import Pi05, Pi05ModelConfig

    torch.manual_seed(0)
    backbone = dataclasses.replace(SIZES["tiny"], image_size=32)
    model = Pi05(Pi05ModelConfig(backbone=backbone, cameras=list(dm.config.cameras), object_aux=1.0))
    model.set_data_stats(data_stats(dm))
    batch = next(iter(dm.train_dataloader()))
    out = model.compute_loss(batch)
    aux = out["object_aux"].detach()
    assert torch.isfinite(aux) and float(aux) > 0 and torch.isfinite(out["total"])
