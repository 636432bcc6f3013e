"""README "Extending τ", a sensor: a third tactile sensor (a palm pad) is a change of `tau.sensors.SENSORS`
and nothing else. A tiny data set with three tactile features is written, loaded by the DataModule and
trained on by τ with three sensors' tokens; outside the spec the same data set and model are refused."""

import numpy as np
import pytest
import torch

from datamodules.datamodule import TacAuraDataModule
from datamodules.errors import SchemaError
from datamodules.testing import tiny_tactile, write_tiny_dataset
from tau import sensors
from tau.conf import build_config
from tau.model import TauConfig, TauModel
from tau.processor import Processor, ProcessorError

PALM = ("left", "right", "palm")
SHAPE = (3, 8, 10)  # (C, h, w) of the stored maps
H, OFFSETS = 10, [3, 6, 9]  # tiny τ's horizon, the default Δk


def _datamodule(root) -> TacAuraDataModule:
    dm = TacAuraDataModule(
        str(root), image_size=64, action_horizon=H, future_offsets=OFFSETS, batch_size=2, val_fraction=0.0
    )
    dm.setup()
    return dm


def test_a_third_sensor_flows_from_the_data_set_through_tau(tmp_path):
    with sensors.sensor_spec(sensors=PALM):
        root = write_tiny_dataset(tmp_path / "ds", lengths=(12, 10), tactile_shape=SHAPE)
        dm = _datamodule(root)
        assert "observation.tactile.palm" in dm.train_dataset.reader.features
        batch = next(iter(dm.train_dataloader()))
        B, S, R = 2, len(PALM), 64
        assert batch["tactile"].shape == (B, S, 3, R, R)
        assert batch["future_tactile"].shape == (B, len(OFFSETS), S, 3, R, R)
        ep, t = int(batch["episode_index"][0]), int(batch["frame_index"][0])
        raw = np.stack([tiny_tactile(ep, t, i, SHAPE).astype(np.float32) for i in range(S)])  # in SENSORS order
        torch.testing.assert_close(batch["tactile"][0], dm.processor.tactile(raw))
        assert dm.processor.to_dict()["tactile_sensors"] == list(PALM)

        torch.manual_seed(0)
        model = TauModel(build_config(TauConfig, {}, "model"))
        model.set_data_stats(dm.tau_stats)  # c̄ of the three sensors
        n, width = model.backbone.config.num_image_tokens, model.backbone.vlm_width
        z = model.tactile(batch["tactile"])
        assert z.shape == (B, S * n, width)  # Eq. 1-2: every sensor's patch tokens, palm last
        palm = model.tactile.tactile_adapter(model.tactile.touch_encoder(batch["tactile"][:, 2]))
        torch.testing.assert_close(z[:, 2 * n :], palm, rtol=1e-5, atol=1e-5)
        act_in = model.ssl.action_encoder.fc2.out_features
        assert model.config.ssl.fusion == "pool_concat"  # P reads one mean token per sensor (README)
        assert model.ssl.predictor.fc1.in_features == S * width + act_in  # P sees all three

        opt = torch.optim.SGD(model.parameters(), lr=1e-2)
        before = model.ssl.predictor.fc1.weight.detach().clone()
        out = model.compute_loss(batch)
        assert torch.isfinite(out["total"]) and torch.isfinite(out["ssl"])
        out["total"].backward()
        opt.step()
        assert not torch.equal(model.ssl.predictor.fc1.weight, before)
        actions = model.predict_action(batch, num_steps=2)
        assert actions.shape == (B, H, 8) and torch.isfinite(actions).all()
        processor = dm.processor.to_dict()

    # back on the two-sensor spec: the palm set, the palm model and its processor are refused, not cut down
    assert sensors.SENSORS == ("left", "right") and sensors.NUM_SENSORS == 2
    with pytest.raises(SchemaError, match="observation.tactile.palm"):
        _datamodule(root)
    with pytest.raises(ValueError, match=r"tactile must be \(B, 2, 3, R, R\)"):
        model.tactile(batch["tactile"])
    with pytest.raises(ProcessorError, match="tactile_sensors"):
        Processor.from_dict(processor)


def test_a_spec_no_user_can_read_is_refused_and_the_old_one_kept():
    with pytest.raises(ValueError, match="distinct"), sensors.sensor_spec(sensors=("left", "left")):
        pass
    with pytest.raises(ValueError, match="'normal'"), sensors.sensor_spec(channels=("pressure",)):
        pass
    with sensors.sensor_spec(channels=("normal", "shear_x", "shear_y", "temperature")):
        assert sensors.SHEAR_CHANNELS == (1, 2) and sensors.NUM_CHANNELS == 4
        with pytest.raises(ValueError, match="3 input channels"):  # E_tou is a copy of the RGB tower
            TauModel(build_config(TauConfig, {}, "model"))
    assert sensors.TACTILE_KEYS == ("observation.tactile.left", "observation.tactile.right")
    assert sensors.CHANNELS == ("normal", "shear_x", "shear_y")
