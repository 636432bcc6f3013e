"""Checked before any training: data.root, the batch size, files, shapes, statistics, every episode read."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from datamodules.datamodule import TacAuraDataModule
from datamodules.errors import CorruptFileError, DataError, NonFiniteError, SchemaError
from datamodules.format import LeRobotDataset
from datamodules.inspect import main as inspect_main

DATA = "data/chunk-000/file-000.parquet"


def _dm(root, **kw):
    args = dict(
        image_size=32, tactile_size=10, action_horizon=4, future_offsets=[1, 3], batch_size=4, val_fraction=0.25
    )
    args.update(kw)
    return TacAuraDataModule(str(root), **args)


# ----------------------------------------------------------------------------- data.root, batch size
def test_tacaura_without_root_names_data_root(tmp_path):
    """`data=tacaura` inherited `root: ???` under the synthetic defaults, and the merge kept synthetic's root."""
    import hydra

    from tau.train import train
    from tests.framework.conftest import compose_train

    cfg = compose_train(["data=tacaura"], tmp_path)
    assert cfg.data.generator is None
    with pytest.raises(Exception, match=r"data\.root"):
        hydra.utils.instantiate(cfg.data)
    for overrides in (["data=tacaura"], ["experiment=tau_wrist"]):  # the run stops before any data work
        with pytest.raises(Exception, match=r"data\.root") as err:
            train(compose_train(overrides, tmp_path))
        assert not (tmp_path / "cache").exists(), err.value


def test_tacaura_yaml_stands_alone():
    from tests.framework.conftest import CONF_DIR

    assert "defaults" not in (CONF_DIR / "data" / "tacaura.yaml").read_text()


def test_a_batch_larger_than_the_training_split_is_an_error(tiny_root):
    with pytest.raises(
        DataError, match=r"data.batch_size.*key='data.batch_size'.*value=47.*<= 25 \(the frames of the 2 training"
    ):
        _dm(tiny_root, batch_size=47).setup()
    _dm(tiny_root, batch_size=8).setup()


# ----------------------------------------------------------------------------- files and shapes
def test_plain_inspect_reads_every_footer_and_fails_on_a_truncated_file(tiny_copy, capsys):
    path = tiny_copy / DATA
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    assert inspect_main([str(tiny_copy)]) == 1  # no --check: the footer alone tells
    out = capsys.readouterr().out
    assert "error:" in out and "parquet footer" in out and "file-000.parquet" in out
    with pytest.raises(CorruptFileError, match="file-000.parquet"):
        LeRobotDataset(tiny_copy).check_files()


def test_plain_inspect_fails_on_a_truncated_video(tiny_copy, capsys):
    path = tiny_copy / "videos/observation.images.side/chunk-000/file-000.mp4"
    path.write_bytes(path.read_bytes()[:100])
    assert inspect_main([str(tiny_copy)]) == 1
    assert "observation.images.side" in capsys.readouterr().out


def _transpose_tactile(root):
    """Store the left maps as (3, W, H) while info.json still declares (3, H, W): same element count."""
    path = root / DATA
    table = pq.read_table(path)
    key = "observation.tactile.left"
    maps = np.stack([np.asarray(r, dtype=np.float16) for r in table.column(key).to_pylist()])  # (N, 3, 8, 10)
    flipped = np.ascontiguousarray(maps.transpose(0, 1, 3, 2))  # (N, 3, 10, 8)
    arr = pa.array(flipped.reshape(-1))
    for dim in (8, 10, 3):
        arr = pa.FixedSizeListArray.from_arrays(arr, dim)
    pq.write_table(table.set_column(table.schema.get_field_index(key), key, arr), path)


def test_a_transposed_tactile_shape_fails_check_and_setup(tiny_copy, capsys):
    _transpose_tactile(tiny_copy)
    with pytest.raises(SchemaError, match=r"\(3, 10, 8\) per row.*expected=\[3, 8, 10\]"):
        LeRobotDataset(tiny_copy).episode_frames(0, ["observation.tactile.left"])
    assert inspect_main([str(tiny_copy), "--check"]) == 1
    assert "(3, 10, 8) per row" in capsys.readouterr().out
    with pytest.raises(SchemaError, match="observation.tactile.left"):
        _dm(tiny_copy).setup()


# ----------------------------------------------------------------------------- statistics
def test_missing_stats_are_recomputed_with_a_message_into_the_run_dir_only(tiny_copy, tmp_path, capsys):
    (tiny_copy / "meta" / "stats.json").unlink()
    before = sorted(p.name for p in (tiny_copy / "meta").iterdir())
    run_dir = tmp_path / "run"
    dm = _dm(tiny_copy, stats_dir=str(run_dir))
    dm.setup()
    err = capsys.readouterr().err
    assert "stats.json missing" in err and str(run_dir) in err and "left untouched" in err
    assert sorted(p.name for p in (tiny_copy / "meta").iterdir()) == before  # nothing written into the data set
    written = json.loads((run_dir / "data_stats" / "stats.json").read_text())
    assert written["action"]["q99"] == dm.stats["action"]["q99"]
    _dm(tiny_copy).setup()  # no stats_dir: in memory only
    assert "in memory only" in capsys.readouterr().err
    assert sorted(p.name for p in (tiny_copy / "meta").iterdir()) == before


def test_outdated_tau_stats_are_recomputed_for_the_shared_shear_scale(tiny_copy, capsys):
    path = tiny_copy / "meta" / "tau_stats.json"
    tau = json.loads(path.read_text())
    del tau["tactile_scale_shared_shear"]
    path.write_text(json.dumps(tau))
    dm = _dm(tiny_copy)
    dm.setup()
    assert "predates the shared shear scale" in capsys.readouterr().err
    _dm(tiny_copy, shear_norm="per_channel").setup()  # the per-channel scales are there: used as they are
    assert capsys.readouterr().err == ""


# ----------------------------------------------------------------------------- episodes, up front
def _poison(root, key, row):
    path = root / DATA
    table = pq.read_table(path)
    values = np.stack(table.column(key).to_pylist()).astype(np.float32)
    values.reshape(len(values), -1)[row, 0] = np.nan
    arr = pa.array(values.reshape(-1))
    for dim in reversed(values.shape[1:]):
        arr = pa.FixedSizeListArray.from_arrays(arr, dim)
    pq.write_table(table.set_column(table.schema.get_field_index(key), key, arr), path)


@pytest.mark.parametrize("key", ["observation.state", "action"])
def test_nan_in_a_validation_episode_is_found_at_setup(tiny_copy, key):
    """It used to surface only at the first validation, and again at the same step after every resume."""
    dm = _dm(tiny_copy)
    dm.setup()
    val_ep = dm.val_episodes[0]
    row = LeRobotDataset(tiny_copy).episodes[val_ep].from_index + 2
    _poison(tiny_copy, key, row)
    with pytest.raises(NonFiniteError, match=rf"episode={val_ep} \| frame=2 \| key='{key}'"):
        _dm(tiny_copy).setup()


def test_episodes_outside_the_run_are_not_read(tiny_copy):
    """Only the episodes of the run's tasks are checked: a bad episode of another task does not stop it."""
    reader = LeRobotDataset(tiny_copy)
    other = next(e for e in reader.episodes if e.task == "press the stamp")
    _poison(tiny_copy, "observation.state", other.from_index)
    dm = _dm(tiny_copy, tasks=["insert the plug into the socket"], val_fraction=0.0)
    dm.setup()
    assert other.index not in dm.train_episodes


@pytest.mark.timeout(300)
def test_training_with_workers_after_a_main_process_stats_pass(tiny_copy, tmp_path):
    """data=tacaura trains with workers; a missing stats.json makes setup decode video here first
    (the stats pass), then Lightning forks the workers: the order that deadlocked."""
    from tau.train import train
    from tests.framework.conftest import compose_train

    (tiny_copy / "meta" / "stats.json").unlink()
    cfg = compose_train(
        ["data.num_workers=2", "trainer.max_steps=2", "trainer.val_check_interval=2", "trainer.limit_val_batches=1"],
        tmp_path / "run",
        tiny_copy,
    )
    metrics, _ = train(cfg)
    assert np.isfinite(metrics["train/loss"]) and np.isfinite(metrics["val/loss"])
