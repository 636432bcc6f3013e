"""Writer -> reader round trip, LeRobot v3 layout conformance, atomic writes, foreign v3 data sets."""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from datamodules.errors import DatasetExistsError, DatasetNotFoundError
from datamodules.format import DatasetWriter, LeRobotDataset, WriterConfig, tau_features
from datamodules.testing import (
    TINY_TASKS,
    one_episode_writer,
    tiny_action,
    tiny_image,
    tiny_state,
    tiny_tactile,
    write_tiny_dataset,
)

LENGTHS = (12, 9, 15, 10)
SHAPE = (3, 8, 10)


def test_round_trip_exact_for_tactile_state_action(tiny_root):
    ds = LeRobotDataset(tiny_root)
    assert ds.num_episodes == 4 and ds.num_frames == sum(LENGTHS) and ds.fps == 10
    for ep, length in enumerate(LENGTHS):
        data = ds.episode_frames(ep)
        for t in range(length):
            assert data["observation.tactile.left"][t].tobytes() == tiny_tactile(ep, t, 0, SHAPE).tobytes()
            assert data["observation.tactile.right"][t].tobytes() == tiny_tactile(ep, t, 1, SHAPE).tobytes()
            np.testing.assert_array_equal(data["observation.state"][t], tiny_state(ep, t))
            np.testing.assert_array_equal(data["action"][t], tiny_action(ep, t))
        assert data["observation.tactile.left"].dtype == np.float16
        np.testing.assert_array_equal(data["frame_index"], np.arange(length))
        np.testing.assert_allclose(data["timestamp"], np.arange(length) / 10, atol=1e-6)
        assert ds.episodes[ep].task == TINY_TASKS[ep % 2]
        assert [ds.tasks[i] for i in set(data["task_index"].tolist())] == [TINY_TASKS[ep % 2]]


def test_video_frames_by_timestamp(tiny_root):
    ds = LeRobotDataset(tiny_root)
    for ep in (0, 2, 3):  # later episodes sit at from_timestamp > 0 inside the shared mp4
        frames = ds.video_frames(ep, "observation.images.side", [0, 5, 3, 8])
        for got, t in zip(frames, [0, 5, 3, 8]):
            want = tiny_image(ep, t, 1, (32, 32)).astype(np.int16)
            assert np.abs(got.astype(np.int16) - want).mean() < 4.0  # h264 crf 18 is near-lossless


def test_frame_by_global_index_matches_episode(tiny_root):
    ds = LeRobotDataset(tiny_root)
    one = ds.frame(12 + 4, ["observation.state", "observation.images.front"])  # episode 1, t = 4
    np.testing.assert_array_equal(one["observation.state"], tiny_state(1, 4))
    assert one["observation.images.front"].shape == (32, 32, 3)


def test_layout_conforms_to_lerobot_v3(tiny_root):
    info = json.loads((tiny_root / "meta" / "info.json").read_text())
    for key in (
        "codebase_version",
        "fps",
        "features",
        "total_episodes",
        "total_frames",
        "total_tasks",
        "chunks_size",
        "data_files_size_in_mb",
        "video_files_size_in_mb",
        "data_path",
        "video_path",
        "robot_type",
        "splits",
    ):
        assert key in info, key
    assert info["codebase_version"] == "v3.0" and info["splits"] == {"train": "0:4"}
    assert info["total_frames"] == sum(LENGTHS) and info["total_tasks"] == 2
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert info["features"][key]["shape"] == [1]
    front = info["features"]["observation.images.front"]
    assert front["dtype"] == "video" and front["shape"] == [32, 32, 3]
    assert {"video.height", "video.width", "video.codec", "video.pix_fmt", "video.fps", "video.channels"} <= set(
        front["info"]
    )
    assert (tiny_root / "data/chunk-000/file-000.parquet").is_file()
    assert (tiny_root / "videos/observation.images.wrist/chunk-000/file-000.mp4").is_file()
    tasks = pd.read_parquet(tiny_root / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks["task_index"]) == [0, 1]
    eps = pq.read_table(tiny_root / "meta/episodes/chunk-000/file-000.parquet").to_pandas()
    for col in (
        "episode_index",
        "tasks",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        "videos/observation.images.front/from_timestamp",
        "videos/observation.images.front/to_timestamp",
        "stats/observation.state/mean",
    ):
        assert col in eps.columns, col
    assert list(eps["dataset_to_index"] - eps["dataset_from_index"]) == list(LENGTHS)
    stats = json.loads((tiny_root / "meta/stats.json").read_text())
    for name in ("min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"):
        assert name in stats["observation.state"]
    assert np.shape(stats["observation.tactile.left"]["mean"]) == (3, 1, 1)  # per channel, not per pixel
    assert np.shape(stats["observation.images.front"]["mean"]) == (3, 1, 1)
    assert (tiny_root / "meta/tau_stats.json").is_file()


def test_file_rotation_across_chunks(tmp_path):
    cfg = WriterConfig(data_file_mb=1e-6, video_file_mb=1e-6, chunks_size=2)  # a new file per episode
    root = write_tiny_dataset(tmp_path / "ds", lengths=(4, 5, 6), cameras=("front",), config=cfg)
    ds = LeRobotDataset(root)
    assert [e.data_file for e in ds.episodes] == [(0, 0), (0, 1), (1, 0)]
    assert (root / "data/chunk-001/file-000.parquet").is_file()
    assert (root / "videos/observation.images.front/chunk-001/file-000.mp4").is_file()
    np.testing.assert_array_equal(ds.episode_frames(2, ["observation.state"])["observation.state"][5], tiny_state(2, 5))
    assert ds.video_frames(2, "observation.images.front", [5]).shape == (1, 32, 32, 3)


def test_interrupted_write_never_reads_as_valid(tmp_path):
    root = tmp_path / "ds"
    w = one_episode_writer(root)  # "killed" here: finalize never runs
    assert not root.exists()
    with pytest.raises(DatasetNotFoundError, match="info.json"):
        LeRobotDataset(w.tmp)
    w.abort()
    assert not w.tmp.exists()


def test_root_without_info_json_is_invalid(tiny_copy):
    os.remove(tiny_copy / "meta" / "info.json")
    with pytest.raises(DatasetNotFoundError, match="info.json"):
        LeRobotDataset(tiny_copy)


def test_refuses_to_overwrite_unless_asked(tiny_copy):
    with pytest.raises(DatasetExistsError, match=str(tiny_copy.name)):
        DatasetWriter.create(tiny_copy, fps=10, features=tau_features({"front": (16, 16)}))
    w = one_episode_writer(tiny_copy.parent / "other")
    w.root = tiny_copy
    w.overwrite = True
    w.finalize()
    assert LeRobotDataset(tiny_copy).num_frames == 3


def test_exception_inside_with_block_aborts(tmp_path):
    root = tmp_path / "ds"
    with pytest.raises(RuntimeError), one_episode_writer(root) as w:
        raise RuntimeError("operator pressed stop")
    assert not root.exists() and not w.tmp.exists()


def _foreign_dataset(root):
    """A LeRobot v3 set written in another style: names lists, extra keys, variable-size lists,
    other cameras, no tactile, tasks stored as a column, several episode meta files."""
    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    from datamodules.video import VideoConfig, VideoFileWriter

    writer = VideoFileWriter(
        root / "videos/observation.images.top/chunk-000/file-000.mp4", 30, 24, 32, VideoConfig(codec="av1", crf=30)
    )
    lengths, rows, spans = [5, 7], [], []
    for ep, n in enumerate(lengths):
        spans.append(writer.append(np.full((n, 24, 32, 3), 50 * ep, np.uint8)))
        for t in range(n):
            rows.append(
                {
                    "observation.state": [float(ep), float(t), 0.5],
                    "action": [float(t), 1.0],
                    "timestamp": t / 30,
                    "frame_index": t,
                    "episode_index": ep,
                    "index": len(rows),
                    "task_index": ep,
                    "next.done": t == n - 1,
                }
            )
    writer.close()
    pq.write_table(
        pa.Table.from_pylist(rows),
        (root / "data/chunk-000").mkdir(parents=True) or root / "data/chunk-000/file-000.parquet",
    )
    pq.write_table(pa.table({"task": ["pick", "place"], "task_index": [0, 1]}), root / "meta/tasks.parquet")
    start = 0
    for ep, n in enumerate(lengths):
        meta = {
            "episode_index": [ep],
            "tasks": [[["pick", "place"][ep]]],
            "length": [n],
            "dataset_from_index": [start],
            "dataset_to_index": [start + n],
            "data/chunk_index": [0],
            "data/file_index": [0],
            "videos/observation.images.top/chunk_index": [0],
            "videos/observation.images.top/file_index": [0],
            "videos/observation.images.top/from_timestamp": [spans[ep][0]],
            "videos/observation.images.top/to_timestamp": [spans[ep][1]],
            "stats/action/mean": [[0.0, 0.0]],
        }
        pq.write_table(pa.table(meta), root / f"meta/episodes/chunk-000/file-{ep:03d}.parquet")
        start += n
    features = {
        "observation.images.top": {
            "dtype": "video",
            "shape": [24, 32, 3],
            "names": ["height", "width", "channel"],
            "info": {"video.fps": 30, "video.codec": "av1"},
        },
        "observation.state": {"dtype": "float32", "shape": [3], "names": ["x", "y", "gripper"]},
        "action": {"dtype": "float32", "shape": [2], "names": {"motors": ["a", "b"]}},
        "next.done": {"dtype": "bool", "shape": [1], "names": None},
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    }
    info = {
        "codebase_version": "v3.0",
        "robot_type": "so100",
        "fps": 30,
        "total_episodes": 2,
        "total_frames": 12,
        "total_tasks": 2,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 500,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "splits": {"train": "0:2"},
        "features": features,
        "some_future_field": {"x": 1},
    }
    (root / "meta/info.json").write_text(json.dumps(info))
    return root


def test_reads_a_foreign_lerobot_v3_dataset(tmp_path):
    ds = LeRobotDataset(_foreign_dataset(tmp_path / "foreign"))
    assert ds.num_episodes == 2 and ds.num_frames == 12 and ds.fps == 30 and ds.tasks == ["pick", "place"]
    assert ds.episodes[1].task == "place" and ds.stats is None
    data = ds.episode_frames(1)
    np.testing.assert_array_equal(data["observation.state"][:, 1], np.arange(7, dtype=np.float32))
    assert data["observation.state"].shape == (7, 3) and data["action"].shape == (7, 2)
    assert data["next.done"].tolist() == [False] * 6 + [True]
    frames = data["observation.images.top"]
    assert frames.shape == (7, 24, 32, 3) and abs(float(frames.mean()) - 50) < 3
