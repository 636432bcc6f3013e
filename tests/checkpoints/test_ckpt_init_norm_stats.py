"""`train(backbone.init=DIR)`: the checkpoint's norm stats are checked against the data's dims before training."""

import logging

import pytest
import torch
from ckpt_testing import ACTION_DIM as CKPT_ACTION_DIM
from ckpt_testing import norm_stats, tiny_model

import tau.train
from datamodules.raw import ACTION_DIM, STATE_DIM
from datamodules.testing import write_tiny_dataset
from tau.checkpoints import NormStatsDimError, check_init_norm_stats, save_checkpoint
from tau.conf import check_train_config
from tau.models import build_model
from tests.framework.conftest import compose_train

OPENPI = ["backbone.state_encoding=text", "backbone.max_token_len=96"]  # π0.5 reads the state from the prompt
RUN = [
    *OPENPI,
    "trainer.max_steps=1",
    "trainer.val_check_interval=100",
    "trainer.log_every_n_steps=1",
    "test_after_fit=false",
    "backbone.init_conventions=config",  # keep the tiny prompt (the conventions are tested elsewhere)
]


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("data") / "tiny")


def _openpi_checkpoint(out, tmp_path, data_root, state: int, action: int):
    """An openpi-layout checkpoint of the composed config's backbone, its norm stats of the given widths."""
    spec = check_train_config(compose_train(OPENPI, tmp_path / "compose", data_root))["model"]
    torch.manual_seed(0)
    backbone = build_model(spec).backbone
    stats = {"observation.state": norm_stats(state)["observation.state"], "action": norm_stats(action)["action"]}
    return save_checkpoint(backbone, out, "openpi", norm_stats=stats, asset_id="other_robot")


@pytest.mark.parametrize(
    ("state", "action", "key", "width", "dim"),
    [
        (STATE_DIM, ACTION_DIM + 2, "action", ACTION_DIM + 2, ACTION_DIM),
        (STATE_DIM - 1, ACTION_DIM, "observation.state", STATE_DIM - 1, STATE_DIM),
    ],
)
def test_stats_of_other_dims_stop_training_before_the_model_is_built(
    tmp_path, data_root, monkeypatch, state, action, key, width, dim
):
    ckpt = _openpi_checkpoint(tmp_path / "ckpt", tmp_path, data_root, state, action)

    def no_model(*args, **kwargs):
        raise AssertionError("the model was built: the stats check came too late")

    monkeypatch.setattr(tau.train, "build_module", no_model)
    cfg = compose_train([f"backbone.init={ckpt}", *RUN], tmp_path / "run", data_root)
    with pytest.raises(NormStatsDimError) as err:
        tau.train.train(cfg)
    message = str(err.value)
    assert f"statistics for {key!r} have {width} dims but the data has {dim}" in message
    assert "openpi layout" in message and "other_robot" in message and str(ckpt) in message
    assert "backbone.init_norm_stats=ignore" in message
    assert not (tmp_path / "run" / "checkpoints").exists()


def test_ignore_fine_tunes_deliberately_on_data_of_other_dims(tmp_path, data_root, caplog):
    ckpt = _openpi_checkpoint(tmp_path / "ckpt", tmp_path, data_root, STATE_DIM, ACTION_DIM + 2)
    cfg = compose_train([f"backbone.init={ckpt}", "backbone.init_norm_stats=ignore", *RUN], tmp_path / "run", data_root)
    with caplog.at_level(logging.INFO, logger="tau.train"):
        _, objects = tau.train.train(cfg)
    assert objects["trainer"].global_step == 1
    assert any("not checked (backbone.init_norm_stats=ignore)" in r.getMessage() for r in caplog.records)


def test_init_norm_stats_takes_check_or_ignore(tmp_path, data_root):
    with pytest.raises(Exception, match="init_norm_stats"):
        check_train_config(compose_train(["backbone.init_norm_stats=skip"], tmp_path / "c", data_root))


def test_stats_of_the_data_s_dims_are_reported_and_training_runs(tmp_path, data_root, caplog):
    ckpt = _openpi_checkpoint(tmp_path / "ckpt", tmp_path, data_root, STATE_DIM, ACTION_DIM)
    cfg = compose_train([f"backbone.init={ckpt}", *RUN], tmp_path / "run", data_root)
    with caplog.at_level(logging.INFO, logger="tau.train"):
        _, objects = tau.train.train(cfg)
    assert objects["trainer"].global_step == 1
    started = [r.getMessage() for r in caplog.records if "norm stats fit the data" in r.getMessage()]
    assert started and "not applied: training normalizes with the data set's own statistics" in started[0]
    # the run's own normalizer is the data set's, not the checkpoint's
    carried = objects["model"].hparams["stats"]["norm_stats"]["stats"]["action"]["q01"]
    assert carried == pytest.approx(objects["datamodule"].normalizer.to_dict()["stats"]["action"]["q01"])
    assert carried != pytest.approx(norm_stats(ACTION_DIM)["action"]["q01"])


@pytest.mark.parametrize("layout", ["lerobot", "tau"])
def test_the_lerobot_normalizer_and_the_tau_layout_s_quantiles_are_checked_too(tmp_path, layout):
    """The same check on the other layouts' stats (LeRobot's normalizer tensors, the τ layout's q01 / q99)."""
    model = tiny_model("pi05", layout if layout == "lerobot" else "openpi")
    ckpt = save_checkpoint(model, tmp_path / layout, layout, norm_stats=norm_stats(CKPT_ACTION_DIM))
    heads = model.config.vision.num_heads
    fits = {"observation.state": CKPT_ACTION_DIM, "action": CKPT_ACTION_DIM}
    assert "not applied" in check_init_norm_stats(ckpt, fits, vision_num_heads=heads)
    with pytest.raises(NormStatsDimError, match=rf"'action' have {CKPT_ACTION_DIM} dims but the data has 7"):
        check_init_norm_stats(ckpt, {**fits, "action": 7}, vision_num_heads=heads)
