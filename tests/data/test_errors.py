"""Every bad input of the data set / DataModule gets a DataError naming file, episode, key and value."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from datamodules.datamodule import TacAuraDataModule
from datamodules.errors import (
    CameraNotFoundError,
    CorruptFileError,
    DataError,
    EmptyEpisodeError,
    MissingStreamError,
    NonFiniteError,
    SchemaError,
    StatsMismatchError,
    TimestampError,
)
from datamodules.format import DatasetWriter, LeRobotDataset, tau_features
from datamodules.inspect import main as inspect_main

DATA = "data/chunk-000/file-000.parquet"


def _frame(t=0, tactile=(3, 4, 4)):
    return {
        "observation.images.front": np.zeros((16, 16, 3), np.uint8),
        "observation.tactile.left": np.zeros(tactile, np.float16),
        "observation.tactile.right": np.zeros(tactile, np.float16),
        "observation.state": np.zeros(8, np.float32),
        "action": np.zeros(8, np.float32),
        "stage": 0,
    }


@pytest.fixture
def writer(tmp_path):
    w = DatasetWriter.create(
        tmp_path / "ds", fps=10, features=tau_features({"front": (16, 16)}, tactile_shape=(3, 4, 4))
    )
    yield w
    w.abort()


def _rewrite_column(root, key, fn):
    path = root / DATA
    table = pq.read_table(path)
    idx = table.schema.get_field_index(key)
    table = table.set_column(idx, key, fn(table.column(key)))
    pq.write_table(table, path)


# ----------------------------------------------------------------------------- writer side
def test_missing_stream_in_frame(writer):
    frame = _frame()
    del frame["observation.tactile.right"]
    with pytest.raises(MissingStreamError, match=r"episode=0.*frame=0.*key='observation.tactile.right'"):
        writer.add_frame(frame, task="t")


def test_shape_and_dtype_mismatch_between_episodes(writer):
    writer.add_frame(_frame(), task="t")
    writer.save_episode()
    with pytest.raises(
        SchemaError, match=r"episode=1.*key='observation.tactile.left'.*value=\(3, 5, 5\).*expected=\(3, 4, 4\)"
    ):
        writer.add_frame(_frame(tactile=(3, 5, 5)), task="t")
    bad = _frame()
    bad["stage"] = 0.5
    with pytest.raises(SchemaError, match=r"dtype.*key='stage'.*float64.*int64"):
        writer.add_frame(bad, task="t")
    bad = _frame()
    bad["observation.images.front"] = np.zeros((16, 16, 3), np.float32)
    with pytest.raises(SchemaError, match="uint8"):
        writer.add_frame(bad, task="t")


@pytest.mark.parametrize("key", ["observation.tactile.left", "observation.state"])
def test_nan_inf_rejected_by_writer(writer, key):
    for t in range(3):
        frame = _frame()
        if t == 2:
            frame[key] = frame[key].copy()
            frame[key].reshape(-1)[1] = np.inf if key == "observation.state" else np.nan
        writer.add_frame(frame, task="t")
    with pytest.raises(NonFiniteError, match=rf"episode=0.*frame=2.*key='{key}'"):
        writer.save_episode()


@pytest.mark.parametrize(
    "stamps, match",
    [([0.0, 0.1, 0.1], "duplicated"), ([0.0, 0.2, 0.1], "not strictly"), ([0.0, 0.1, 0.35], "off the 1/fps grid")],
)
def test_bad_timestamps_rejected_by_writer(writer, stamps, match):
    for ts in stamps:
        writer.add_frame(dict(_frame(), timestamp=ts), task="t")
    with pytest.raises(TimestampError, match=rf"{match}.*episode=0.*frame=2.*key='timestamp'"):
        writer.save_episode()


def test_empty_episode_rejected(writer):
    with pytest.raises(EmptyEpisodeError, match="episode=0"):
        writer.save_episode()
    with pytest.raises(EmptyEpisodeError, match="no saved episodes"):
        writer.finalize()


# ----------------------------------------------------------------------------- reader side
def test_reader_rejects_duplicated_timestamps(tiny_copy):
    _rewrite_column(
        tiny_copy,
        "timestamp",
        lambda c: pa.array(np.where(np.arange(len(c)) == 3, 0.2, c.to_numpy()).astype(np.float32)),
    )
    with pytest.raises(TimestampError, match=r"file-000.parquet.*episode=0.*frame=3.*key='timestamp'"):
        LeRobotDataset(tiny_copy).episode_frames(0)


def test_reader_rejects_nan_in_state(tiny_copy):
    def poison(col):
        arr = np.stack(col.to_pylist()).astype(np.float32)
        arr[14, 2] = np.nan  # global frame 14 = episode 1, t = 2
        return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), 8)

    _rewrite_column(tiny_copy, "observation.state", poison)
    with pytest.raises(NonFiniteError, match=r"episode=1.*frame=2.*key='observation.state'"):
        LeRobotDataset(tiny_copy).episode_frames(1)


def test_reader_rejects_missing_column(tiny_copy):
    path = tiny_copy / DATA
    pq.write_table(pq.read_table(path).drop(["observation.tactile.right"]), path)
    with pytest.raises(MissingStreamError, match=r"file-000.parquet.*episode=0.*key='observation.tactile.right'"):
        LeRobotDataset(tiny_copy).episode_frames(0)


def test_reader_rejects_shape_mismatch(tiny_copy):
    info_path = tiny_copy / "meta/info.json"
    info = json.loads(info_path.read_text())
    info["features"]["observation.state"]["shape"] = [7]
    info_path.write_text(json.dumps(info))
    with pytest.raises(SchemaError, match=r"key='observation.state'.*\(8,\) per row.*expected=\[7\]"):
        LeRobotDataset(tiny_copy).episode_frames(0, ["observation.state"])


def test_corrupt_parquet(tiny_copy):
    (tiny_copy / DATA).write_bytes(b"PAR1 this is not parquet")
    with pytest.raises(CorruptFileError, match="file-000.parquet"):
        LeRobotDataset(tiny_copy).episode_frames(0)


def test_corrupt_video(tiny_copy):
    path = tiny_copy / "videos/observation.images.front/chunk-000/file-000.mp4"
    path.write_bytes(b"\x00" * 64 + path.read_bytes()[:200])
    with pytest.raises(CorruptFileError, match=r"file-000.mp4.*key='observation.images.front'"):
        LeRobotDataset(tiny_copy).video_frames(0, "observation.images.front", [0])


def test_empty_episode_in_metadata(tiny_copy):
    path = tiny_copy / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    lengths = table.column("length").to_numpy().copy()
    lengths[2] = 0
    pq.write_table(table.set_column(table.schema.get_field_index("length"), "length", pa.array(lengths)), path)
    with pytest.raises(EmptyEpisodeError, match="episode=2"):
        LeRobotDataset(tiny_copy)


# ----------------------------------------------------------------------------- data module side
def test_camera_missing_from_dataset(tiny_root):
    dm = TacAuraDataModule(str(tiny_root), cameras=["front", "top"], image_size=32)
    with pytest.raises(CameraNotFoundError, match=r"`cameras`.*key='observation.images.top'.*front.*side.*wrist"):
        dm.setup()
    with pytest.raises(CameraNotFoundError, match="target_cameras"):
        TacAuraDataModule(str(tiny_root), target_cameras=["gripper"]).setup()


def test_stats_do_not_match_data_dims(tiny_copy):
    path = tiny_copy / "meta/stats.json"
    stats = json.loads(path.read_text())
    for name in stats["observation.state"]:
        stats["observation.state"][name] = stats["observation.state"][name][:7]
    path.write_text(json.dumps(stats))
    with pytest.raises(StatsMismatchError, match=r"stats.json.*observation.state.*\(7,\).*\(8,\)"):
        TacAuraDataModule(str(tiny_copy)).setup()


@pytest.mark.parametrize("key", ["tactile_scale", "tactile_scale_shared_shear"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_tactile_scales_are_validated_on_load(tiny_copy, key, bad):
    """`tactile_scale: 0` in tau_stats.json used to train on NaN (issue 15.5)."""
    path = tiny_copy / "meta/tau_stats.json"
    tau = json.loads(path.read_text())
    tau[key][1] = bad
    path.write_text(json.dumps(tau))
    with pytest.raises(StatsMismatchError, match=rf"finite and > 0.*tau_stats.json.*key='{key}'"):
        TacAuraDataModule(str(tiny_copy), shear_norm="shared" if "shared" in key else "per_channel").setup()


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda s: s["observation.state"]["q01"].__setitem__(2, float("nan")), r"non-finite.*observation.state/q01"),
        (lambda s: s["action"]["q99"].__setitem__(0, -1e9), r"q99 below q01.*key='action/q99'"),
        (lambda s: s["action"]["std"].__setitem__(0, float("inf")), r"non-finite.*key='action/std'"),
    ],
)
def test_stats_are_validated_on_load(tiny_copy, edit, match):
    path = tiny_copy / "meta/stats.json"
    stats = json.loads(path.read_text())
    edit(stats)
    path.write_text(json.dumps(stats))
    with pytest.raises(StatsMismatchError, match=match) as err:
        TacAuraDataModule(str(tiny_copy)).setup()
    assert "meta/stats.json" in str(err.value)


def test_errors_pickle_across_workers():
    import pickle

    err = pickle.loads(pickle.dumps(NonFiniteError("bad", file="f.parquet", episode=3, key="k", value=[1.0])))
    assert isinstance(err, DataError) and err.episode == 3 and "f.parquet" in str(err)


# ----------------------------------------------------------------------------- inspect CLI
def test_inspect_prints_summary(tiny_root, capsys):
    assert inspect_main([str(tiny_root), "--check"]) == 0
    out = capsys.readouterr().out
    for text in (
        "episodes   4",
        "frames     46",
        "fps        10",
        "observation.tactile.left",
        "press the stamp",
        "tactile scale per channel",
        "tactile scale, shared shear",
        "1 data file footers and 3 video headers OK",
        "4/4 episodes OK",
    ):
        assert text in out, text


def test_inspect_skip_bad_lists_skipped_episodes(tiny_copy, capsys):
    _rewrite_column(
        tiny_copy,
        "timestamp",
        lambda c: pa.array(np.where(np.arange(len(c)) == 14, 0.0, c.to_numpy()).astype(np.float32)),
    )
    assert inspect_main([str(tiny_copy), "--check"]) == 1
    assert "error:" in capsys.readouterr().out
    assert inspect_main([str(tiny_copy), "--check", "--skip-bad"]) == 0
    out = capsys.readouterr().out
    assert "3/4 episodes OK" in out and "skipped episode 1:" in out
