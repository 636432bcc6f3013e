"""The atomic writer of a LeRobot v3.0 data set, and the rule for what it may replace.

`DatasetWriter.create(root, fps, features)` writes into a fresh temporary directory beside root;
`finalize()` writes the meta files (tasks, episodes, the statistics a `meta_writer` computes, the
writer's provenance marker, the caller's extra meta files) with `meta/info.json` last, then renames
the temporary directory onto root. A killed write never leaves a root that reads as valid.

What may be replaced (`overwrite=True`) — never a directory this program did not create:
- a missing root, or an empty directory;
- a data set this program made: one of its records in `meta/` (`TAU_MARKERS`: the writer's
  `tau_dataset.json`, or a generator's / the converter's record), nothing at the top beside
  `meta/`, `data/` and `videos/`, and nothing in `meta/` beside the files the program writes.
Anything else is refused with a `DatasetExistsError` that says what is there (`check_replaceable`).
The old root is moved aside and deleted only after the new one is in place.

The writer does not compute statistics itself: `meta_writer(reader) -> {file name: json}` does
(`datamodules.stats.StatsMetaWriter` writes stats.json and tau_stats.json), run on the complete
temporary set before info.json, so the statistics are part of the atomic write.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datamodules.errors import (
    DataError,
    DatasetExistsError,
    EmptyEpisodeError,
    MissingStreamError,
    SchemaError,
    TimestampError,
)
from datamodules.format.io import check_finite, fsync_dir, write_json
from datamodules.format.reader import LeRobotDataset
from datamodules.format.schema import (
    CODEBASE_VERSION,
    DATA_PATH,
    DEFAULT_FEATURES,
    EPISODES_PATH,
    VIDEO_PATH,
    VISUAL_DTYPES,
    episode_stats,
    feature_shape,
    is_scalar,
    to_arrow,
    video_feature,
)
from datamodules.video import VideoConfig, VideoFileWriter

MARKER = "tau_dataset.json"  # meta/tau_dataset.json: "this writer made this data set"
MARKER_CONTENT = {"written_by": "datamodules.format.writer.DatasetWriter", "format": f"LeRobot {CODEBASE_VERSION}"}
# Records only this program writes into a data set's meta/: the writer's marker, TacAura-Sim's record,
# the numpy simulator's parameters, the converter's provenance (sets made before the writer's marker
# existed carry one of the others).
TAU_MARKERS = (MARKER, "tau_sim.json", "synthetic.json", "tau_provenance.json")
META_ENTRIES = ("info.json", "stats.json", "tau_stats.json", "tasks.parquet", "episodes", *TAU_MARKERS)
DATASET_ENTRIES = ("meta", "data", "videos")  # the top level of a data set this writer makes
MetaWriter = Callable[[LeRobotDataset], Mapping[str, Any]]


# ----------------------------------------------------------------------------- what may be replaced
def why_not_replaceable(path: str | Path) -> str | None:
    """None if `overwrite` may replace path (missing, an empty directory, or a data set this writer
    made), else what is there that forbids it, in words."""
    path = Path(path)
    if not path.exists():
        return None
    if not path.is_dir():
        return "it is a file, not a directory"
    entries = sorted(p.name for p in path.iterdir())
    if not entries:
        return None
    shown = entries[:8] + ([f"... {len(entries) - 8} more"] if len(entries) > 8 else [])
    if not any((path / "meta" / name).is_file() for name in TAU_MARKERS):
        return f"it is not a data set this program wrote (no meta/{MARKER}); it holds {shown}"
    foreign = [name for name in entries if name not in DATASET_ENTRIES]
    if foreign:
        return f"beside the data set it holds entries the writer did not make: {foreign[:8]}"
    foreign = sorted(p.name for p in (path / "meta").iterdir() if p.name not in META_ENTRIES)
    if foreign:
        return f"its meta/ holds files the writer did not make: {foreign[:8]}"
    return None


def check_replaceable(path: str | Path) -> None:
    """Raise DatasetExistsError unless `overwrite` may replace path (see `why_not_replaceable`)."""
    why = why_not_replaceable(path)
    if why is not None:
        raise DatasetExistsError(f"refusing to replace this directory: {why}", file=path)


class _FrameBuffer:
    """One feature's frames of the current episode.

    Numeric frames are appended to a file on disk (the writer's temp dir) and read back in bounded
    chunks, so the writer's memory does not grow with the episode length; strings stay in a list.
    """

    def __init__(self, path: Path, dtype: np.dtype, shape: tuple[int, ...]) -> None:
        self.path, self.dtype, self.shape = path, dtype, shape
        self.frame_bytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        self.spooled = not dtype.hasobject
        self._frames: list = []
        self._file = None

    def append(self, frame: np.ndarray) -> None:
        if self.spooled:
            if self._file is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._file = open(self.path, "w+b")  # noqa: SIM115 (open across add_frame calls; close() closes it)
            self._file.write(np.ascontiguousarray(frame).tobytes())
        else:
            self._frames.append(frame)

    def read(self, lo: int, hi: int) -> np.ndarray:
        """Frames [lo, hi) -> (hi - lo, *shape)."""
        if not self.spooled:
            return np.stack(self._frames[lo:hi])
        self._file.flush()
        data = os.pread(self._file.fileno(), (hi - lo) * self.frame_bytes, lo * self.frame_bytes)
        return np.frombuffer(data, dtype=self.dtype).reshape((hi - lo, *self.shape))

    def pick(self, indices: Sequence[int]) -> np.ndarray:
        """Frames at the given indices -> (len, *shape)."""
        return np.concatenate([self.read(i, i + 1) for i in indices])

    def clear(self) -> None:
        self._frames = []
        if self._file is not None:
            self._file.seek(0)
            self._file.truncate()

    def close(self) -> None:
        self.clear()
        if self._file is not None:
            self._file.close()
            self._file = None
            self.path.unlink(missing_ok=True)


@dataclass
class _FileSlot:
    """Where the next episode goes for one stream: (chunk, file) and how much is in it."""

    chunk: int = 0
    file: int = 0
    bytes: int = 0
    rows: int = 0

    def advance(self, chunks_size: int) -> None:
        self.file += 1
        if self.file >= chunks_size:
            self.chunk, self.file = self.chunk + 1, 0
        self.bytes = self.rows = 0


@dataclass
class WriterConfig:
    """Args:
    data_file_mb: start a new data parquet file after this many MB (LeRobot: 100).
    video_file_mb: start a new mp4 per camera after this many MB (LeRobot: 200-500).
    chunks_size: files per chunk directory (LeRobot: 1000).
    video: how camera streams are encoded.
    flush_mb: save_episode reads an episode's buffered frames back in chunks of at most about this
        size (one data row group per chunk; videos are encoded frame by frame) (ours).
    episode_stats_mb: the per-episode stats (LeRobot's stats/... columns) of an array feature use
        all frames if they fit in this size, else this much of evenly spaced frames (ours).
    """

    data_file_mb: float = 100.0
    video_file_mb: float = 200.0
    chunks_size: int = 1000
    video: VideoConfig = field(default_factory=VideoConfig)
    flush_mb: float = 32.0
    episode_stats_mb: float = 4.0

    def __post_init__(self) -> None:
        for name in ("data_file_mb", "video_file_mb", "flush_mb", "episode_stats_mb"):
            if getattr(self, name) <= 0:
                raise ValueError(f"WriterConfig.{name}={getattr(self, name)}; expected > 0")
        if self.chunks_size < 1:
            raise ValueError(f"WriterConfig.chunks_size={self.chunks_size}; expected >= 1")


class DatasetWriter:
    """Writes a LeRobot v3 data set into a fresh `.<root>.tmp-*` beside root, renamed onto root at finalize.

    A process killed before finalize leaves only the temp dir; root never reads as valid.
    """

    def __init__(
        self,
        root: Path,
        tmp: Path,
        fps: int,
        features: dict[str, dict],
        robot_type: str | None,
        config: WriterConfig,
        meta_writer: MetaWriter | None,
        overwrite: bool,
    ) -> None:
        self.root, self.tmp, self.fps, self.robot_type = root, tmp, fps, robot_type
        self.features, self.config, self.meta_writer, self.overwrite = features, config, meta_writer, overwrite
        self.user_keys = [k for k in features if k not in DEFAULT_FEATURES]
        self.video_keys = [k for k, f in features.items() if f["dtype"] == "video"]
        self.data_keys = [k for k in features if features[k]["dtype"] != "video"]
        self.task_to_index: dict[str, int] = {}
        self.episodes: list[dict] = []
        self.total_frames = 0
        self.finalized = False
        self._buffer = {k: self._frame_buffer(k) for k in self.user_keys}
        self._frame_tasks: list[str] = []
        self._timestamps: list[float] = []
        self._data_slot = _FileSlot()
        self._data_writer = None
        self._video_slots = {k: _FileSlot() for k in self.video_keys}
        self._video_writers: dict[str, VideoFileWriter] = {}

    def _frame_buffer(self, key: str) -> _FrameBuffer:
        feat = self.features[key]
        visual = feat["dtype"] in VISUAL_DTYPES
        dtype = np.dtype(object if feat["dtype"] == "string" else "uint8" if visual else feat["dtype"])
        shape = () if is_scalar(feat) else feature_shape(feat)
        return _FrameBuffer(self.tmp / ".spool" / f"{key}.bin", dtype, shape)

    # --------------------------------------------------------------- creation
    @classmethod
    def create(
        cls,
        root: str | Path,
        fps: int,
        features: Mapping[str, Mapping],
        robot_type: str | None = None,
        *,
        overwrite: bool = False,
        config: WriterConfig | None = None,
        meta_writer: MetaWriter | None = None,
    ) -> DatasetWriter:
        """Start a new data set. features: from `tau_features(...)` or any LeRobot-style schema.

        root must not exist or be an empty directory; with overwrite=True it may also be a data set
        this writer made (module docstring). meta_writer: computes the statistics files at finalize
        (`datamodules.stats.StatsMetaWriter()`); None writes none (a reader then computes them).
        """
        root = Path(root)
        if isinstance(fps, bool) or not isinstance(fps, (int, np.integer)) or fps <= 0:
            raise ValueError(f"fps={fps!r}; expected a positive integer (LeRobot frames are on a 1/fps grid)")
        cls._check_root(root, overwrite)
        config = config or WriterConfig()
        full = cls._complete_features(features, int(fps), config.video)
        root.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.tmp-", dir=root.parent))  # new, never an existing dir
        return cls(root, tmp, int(fps), full, robot_type, config, meta_writer, overwrite)

    @staticmethod
    def _check_root(root: Path, overwrite: bool) -> None:
        if overwrite:
            check_replaceable(root)
        elif root.exists() and (not root.is_dir() or any(root.iterdir())):
            raise DatasetExistsError(
                "data set root already exists and is not empty (overwrite=True replaces a data set this "
                "program wrote, never anything else)",
                file=root,
            )

    @staticmethod
    def _complete_features(features: Mapping[str, Mapping], fps: int, video: VideoConfig) -> dict[str, dict]:
        full: dict[str, dict] = {}
        for key, feat in features.items():
            if key in DEFAULT_FEATURES:
                continue
            if "dtype" not in feat or "shape" not in feat:
                raise SchemaError("feature needs 'dtype' and 'shape'", key=key, value=dict(feat))
            feat = json.loads(json.dumps(dict(feat)))  # deep copy, and proves it is json-serialisable
            if feat["dtype"] == "video":
                h, w, c = feature_shape(feat)
                if c != 3:
                    raise SchemaError("video features must be (H, W, 3)", key=key, value=feat["shape"])
                feat = video_feature(h, w, fps, video)
            elif feat["dtype"] not in ("string",):
                np.dtype(feat["dtype"])  # raises TypeError on nonsense
            feat.setdefault("names", None)
            full[key] = feat
        full.update(json.loads(json.dumps(DEFAULT_FEATURES)))
        return full

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        elif not self.finalized:
            self.finalize()

    # --------------------------------------------------------------- frames
    @property
    def episode_index(self) -> int:
        return len(self.episodes)

    @property
    def buffered_frames(self) -> int:
        return len(self._frame_tasks)

    def add_frame(self, frame: Mapping[str, Any], task: str) -> None:
        """Buffer one frame of the current episode. frame: every user feature key (+ optional timestamp)."""
        if self.finalized:
            raise DataError("writer already finalized", file=self.root)
        if not isinstance(task, str) or not task.strip():
            raise SchemaError(
                "task must be a non-empty string",
                episode=self.episode_index,
                frame=self.buffered_frames,
                key="task",
                value=task,
            )
        self._check_keys(frame)
        values = {key: self._coerce(key, frame[key]) for key in self.user_keys}  # all checked before any is kept
        for key, value in values.items():
            self._buffer[key].append(value)
        if "timestamp" in frame:
            self._timestamps.append(float(frame["timestamp"]))
        self._frame_tasks.append(task)

    def _check_keys(self, frame: Mapping[str, Any]) -> None:
        missing = [k for k in self.user_keys if k not in frame]
        extra = [k for k in frame if k not in self.features or (k in DEFAULT_FEATURES and k != "timestamp")]
        if missing:
            raise MissingStreamError(
                "frame lacks a declared feature",
                episode=self.episode_index,
                frame=self.buffered_frames,
                key=missing[0],
                expected=self.user_keys,
            )
        if extra:
            raise SchemaError(
                "frame has a key that is not a declared feature",
                episode=self.episode_index,
                frame=self.buffered_frames,
                key=extra[0],
                expected=self.user_keys,
            )
        if ("timestamp" in frame) != bool(self._timestamps) and self.buffered_frames:
            raise MissingStreamError(
                "timestamp given for some frames of the episode but not others",
                episode=self.episode_index,
                frame=self.buffered_frames,
                key="timestamp",
            )

    def _coerce(self, key: str, value: Any) -> np.ndarray:
        feat = self.features[key]
        if feat["dtype"] == "string":
            return np.asarray(str(value), dtype=object)
        arr = np.asarray(value)
        want = np.dtype("uint8") if feat["dtype"] in VISUAL_DTYPES else np.dtype(feat["dtype"])
        shape = () if is_scalar(feat) else feature_shape(feat)
        if is_scalar(feat) and arr.shape == (1,):
            arr = arr.reshape(())
        where = dict(episode=self.episode_index, frame=self.buffered_frames, key=key)
        if arr.shape != shape:
            raise SchemaError("shape mismatch", value=arr.shape, expected=shape, **where)
        if feat["dtype"] in VISUAL_DTYPES and arr.dtype != want:
            raise SchemaError("images must be uint8 (H, W, 3)", value=str(arr.dtype), expected="uint8", **where)
        if not np.can_cast(arr.dtype, want, casting="same_kind") or arr.dtype.kind == "b":
            raise SchemaError("dtype mismatch", value=str(arr.dtype), expected=str(want), **where)
        return arr.astype(want, copy=False)

    def clear_episode(self) -> None:
        """Drop the buffered frames of the current episode (e.g. an operator-aborted demo)."""
        for buffer in self._buffer.values():
            buffer.clear()
        self._frame_tasks, self._timestamps = [], []

    # --------------------------------------------------------------- episodes
    def save_episode(self) -> int:
        """Validate and flush the buffered episode to data/ and videos/; returns its index."""
        ep = self.episode_index
        if not self._frame_tasks:
            raise EmptyEpisodeError("save_episode() with no frames added", episode=ep, file=self.tmp)
        length = len(self._frame_tasks)
        for key, buffer in self._buffer.items():  # every check before anything is written
            if buffer.dtype.kind != "f":
                continue  # only floats can be NaN/inf
            for lo, hi in self._chunks(length, buffer.frame_bytes):
                check_finite(key, buffer.read(lo, hi), episode=ep, file=None, offset=lo)
        self._check_timestamps(ep)
        tasks = list(dict.fromkeys(self._frame_tasks))
        for task in tasks:
            self.task_to_index.setdefault(task, len(self.task_to_index))
        meta = {
            "episode_index": ep,
            "tasks": tasks,
            "length": length,
            "dataset_from_index": self.total_frames,
            "dataset_to_index": self.total_frames + length,
        }
        meta.update(self._write_data(ep, length))
        for key in self.video_keys:
            meta.update(self._write_video(key, length))
        meta.update(self._episode_stats(length))
        self.episodes.append(meta)
        self.total_frames += length
        self.clear_episode()
        return ep

    def _check_timestamps(self, ep: int) -> None:
        if not self._timestamps:
            return
        ts = np.asarray(self._timestamps)  # (T,)
        step = np.diff(ts)
        if (step <= 0).any():
            i = int(np.argmax(step <= 0)) + 1
            raise TimestampError(
                "timestamps not strictly increasing (duplicated or going back)",
                episode=ep,
                frame=i,
                key="timestamp",
                value=(float(ts[i - 1]), float(ts[i])),
            )
        off = np.abs(ts - ts[0] - np.arange(len(ts)) / self.fps)
        if (off > 0.5 / self.fps).any():
            i = int(np.argmax(off > 0.5 / self.fps))
            raise TimestampError(
                "timestamp off the 1/fps grid (resample to fps first)",
                episode=ep,
                frame=i,
                key="timestamp",
                value=float(ts[i]),
                expected=float(ts[0] + i / self.fps),
            )

    def _chunks(self, length: int, frame_bytes: int) -> list[tuple[int, int]]:
        """[lo, hi) frame ranges of at most about flush_mb (at least one frame): what save_episode reads at once."""
        step = max(1, int(self.config.flush_mb * 1e6) // max(frame_bytes, 1))
        return [(lo, min(lo + step, length)) for lo in range(0, length, step)]

    def _data_table(self, ep: int, lo: int, hi: int):
        import pyarrow as pa

        base = self.total_frames
        arrays = {k: self._buffer[k].read(lo, hi) for k in self.data_keys if k in self._buffer}
        columns = {k: to_arrow(v, self.features[k]) for k, v in arrays.items()}
        columns["timestamp"] = pa.array((np.arange(lo, hi) / self.fps).astype(np.float32))
        columns["frame_index"] = pa.array(np.arange(lo, hi, dtype=np.int64))
        columns["episode_index"] = pa.array(np.full(hi - lo, ep, dtype=np.int64))
        columns["index"] = pa.array(np.arange(base + lo, base + hi, dtype=np.int64))
        tasks = self._frame_tasks[lo:hi]
        columns["task_index"] = pa.array(np.asarray([self.task_to_index[t] for t in tasks], np.int64))
        return pa.table({k: columns[k] for k in self.data_keys})

    def _write_data(self, ep: int, length: int) -> dict:
        """One episode, one row group per chunk; an episode never spans two data files."""
        frame_bytes = sum(self._buffer[k].frame_bytes for k in self.data_keys if k in self._buffer)
        slot = self._data_slot
        if self._data_writer is not None and slot.bytes >= self.config.data_file_mb * 1e6:
            self._close_data_writer()
            slot.advance(self.config.chunks_size)
        for lo, hi in self._chunks(length, frame_bytes):
            table = self._data_table(ep, lo, hi)
            if self._data_writer is None:
                self._open_data_writer(table.schema)
            self._data_writer.write_table(table, row_group_size=hi - lo)
            slot.bytes += table.nbytes
        return {"data/chunk_index": slot.chunk, "data/file_index": slot.file}

    def _open_data_writer(self, schema) -> None:
        import pyarrow.parquet as pq

        path = self.tmp / DATA_PATH.format(chunk_index=self._data_slot.chunk, file_index=self._data_slot.file)
        path.parent.mkdir(parents=True, exist_ok=True)
        # zstd without dictionary: float maps do not repeat, dictionary pages only cost time.
        self._data_writer = pq.ParquetWriter(path, schema, compression="zstd", use_dictionary=False)

    def _close_data_writer(self) -> None:
        if self._data_writer is not None:
            self._data_writer.close()
            self._data_writer = None

    def _write_video(self, key: str, length: int) -> dict:
        slot = self._video_slots[key]
        writer = self._video_writers.get(key)
        if writer is not None and writer.bytes_written >= self.config.video_file_mb * 1e6:
            writer.close()
            slot.advance(self.config.chunks_size)
            writer = None
        if writer is None:
            h, w, _ = feature_shape(self.features[key])
            path = self.tmp / VIDEO_PATH.format(video_key=key, chunk_index=slot.chunk, file_index=slot.file)
            writer = self._video_writers[key] = VideoFileWriter(path, self.fps, h, w, self.config.video)
        spans = [writer.append(self._buffer[key].read(t, t + 1)) for t in range(length)]  # one frame in memory
        start, end = spans[0][0], spans[-1][1]
        return {
            f"videos/{key}/chunk_index": slot.chunk,
            f"videos/{key}/file_index": slot.file,
            f"videos/{key}/from_timestamp": start,
            f"videos/{key}/to_timestamp": end,
        }

    def _stats_arrays(self, length: int) -> tuple[dict[str, np.ndarray], set[str]]:
        """Frames the per-episode stats are computed on, bounded in memory; and the subsampled keys.

        Images: every (length // 8)-th frame, as episode_stats subsamples them anyway. Other spooled
        arrays: all frames if they fit in episode_stats_mb, else that many evenly spaced frames.
        """
        arrays, subsampled = {}, set()
        budget = int(self.config.episode_stats_mb * 1e6)
        for key, buffer in self._buffer.items():
            if not buffer.spooled:
                arrays[key] = buffer.read(0, length)
            elif self.features[key]["dtype"] in VISUAL_DTYPES:
                arrays[key] = buffer.pick(range(0, length, max(1, length // 8)))
            elif length * buffer.frame_bytes <= budget:
                arrays[key] = buffer.read(0, length)
            else:
                n = max(2, budget // buffer.frame_bytes)
                arrays[key] = buffer.pick(np.unique(np.linspace(0, length - 1, n).astype(np.int64)).tolist())
                subsampled.add(key)
        return arrays, subsampled

    def _episode_stats(self, length: int) -> dict:
        arrays, subsampled = self._stats_arrays(length)
        stats_by_key = episode_stats(arrays, self.features)
        for key in subsampled:
            stats_by_key[key]["count"] = np.array([length])
        flat = {}
        for key, stats in stats_by_key.items():
            for name, value in stats.items():
                flat[f"stats/{key}/{name}"] = np.asarray(value).tolist()
        return flat

    # --------------------------------------------------------------- finalize
    def abort(self) -> None:
        """Close everything and delete the temp dir; root is untouched."""
        self._close_all()
        shutil.rmtree(self.tmp, ignore_errors=True)
        self.finalized = True

    def _close_all(self) -> None:
        for buffer in self._buffer.values():
            buffer.close()
        shutil.rmtree(self.tmp / ".spool", ignore_errors=True)
        self._close_data_writer()
        for writer in self._video_writers.values():
            writer.close()
        self._video_writers = {}

    def finalize(self, extra_meta: Mapping[str, Any] | None = None) -> Path:
        """Write tasks/episodes meta, the statistics (`meta_writer`), the provenance marker and
        `extra_meta` ({file name in meta/: json object}, e.g. a generator's record), info.json last,
        then rename onto root."""
        if self.finalized:
            raise DataError("writer already finalized", file=self.root)
        if self._frame_tasks:
            raise DataError(
                "finalize() with unsaved frames (call save_episode() or clear_episode())",
                episode=self.episode_index,
                value=f"{self.buffered_frames} buffered frames",
            )
        if not self.episodes:
            raise EmptyEpisodeError("finalize() with no saved episodes", file=self.root)
        self._close_all()
        meta = self.tmp / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        self._write_tasks()
        self._write_episodes()
        info = self._info()
        files = dict(self.meta_writer(LeRobotDataset.from_meta(self.tmp, info))) if self.meta_writer else {}
        files.update(extra_meta or {})
        files[MARKER] = MARKER_CONTENT
        for name, obj in files.items():
            if name == "info.json" or Path(name).name != name:
                raise ValueError(f"extra meta file {name!r}: expected a plain file name other than info.json")
            write_json(meta / name, obj)
        write_json(meta / "info.json", info)  # the completeness marker, last
        self._swap_onto_root()
        self.finalized = True
        return self.root

    def _write_tasks(self) -> None:
        import pandas as pd

        tasks = pd.DataFrame(
            {"task_index": np.arange(len(self.task_to_index), dtype=np.int64)},
            index=pd.Index(list(self.task_to_index), name="task"),
        )
        tasks.to_parquet(self.tmp / "meta" / "tasks.parquet")

    def _write_episodes(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = [dict(r, **{"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}) for r in self.episodes]
        path = self.tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(rows), path)

    def _info(self) -> dict:
        return {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": len(self.episodes),
            "total_frames": self.total_frames,
            "total_tasks": len(self.task_to_index),
            "chunks_size": self.config.chunks_size,
            "data_files_size_in_mb": self.config.data_file_mb,
            "video_files_size_in_mb": self.config.video_file_mb,
            "fps": self.fps,
            "splits": {"train": f"0:{len(self.episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.video_keys else None,
            "features": self.features,
        }

    def _swap_onto_root(self) -> None:
        """Rename the temp dir onto root; an old root (checked replaceable) is moved aside, then deleted."""
        fsync_dir(self.tmp / "meta")
        self._check_root(self.root, self.overwrite)  # again: root may have changed since create()
        aside = None
        if self.root.exists():
            aside = Path(tempfile.mkdtemp(prefix=f".{self.root.name}.old-", dir=self.root.parent))
            os.replace(self.root, aside / self.root.name)
        os.replace(self.tmp, self.root)
        fsync_dir(self.root.parent)
        if aside is not None:
            shutil.rmtree(aside, ignore_errors=True)
