"""Reader for any LeRobot v3.0 data set (τ's or anyone's): metadata, parquet rows, video frames.

Opens files lazily and is picklable without open handles, so each DataLoader worker opens its own.
Every read is checked: shapes (not only element counts), timestamps on the 1/fps grid, finite values.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datamodules.errors import (
    CorruptFileError,
    DataError,
    DatasetNotFoundError,
    EmptyEpisodeError,
    MissingStreamError,
    SchemaError,
    TimestampError,
)
from datamodules.format.io import check_finite, read_json
from datamodules.format.schema import VISUAL_DTYPES, from_arrow
from datamodules.video import VideoFrameReader


@dataclass(frozen=True)
class EpisodeInfo:
    """Per-episode metadata from meta/episodes (video: key -> (chunk, file, from_ts, to_ts))."""

    index: int
    length: int
    tasks: tuple[str, ...]
    from_index: int
    to_index: int
    data_file: tuple[int, int]
    videos: dict[str, tuple[int, int, float, float]]

    @property
    def task(self) -> str:
        return self.tasks[0] if self.tasks else ""


class LeRobotDataset:
    """Reader for any LeRobot v3 data set (τ's or anyone's). Opens files lazily; picklable.

    episode_frames(ep, keys) -> {key: (T, *shape)}; frame(global_index, keys) -> {key: (*shape)};
    video_frames(ep, key, frame_indices) -> uint8 (N, H, W, 3).
    """

    def __init__(self, root: str | Path) -> None:
        root = Path(root)
        if not root.is_dir():
            raise DatasetNotFoundError("data set root does not exist", file=root)
        info_path = root / "meta" / "info.json"
        if not info_path.is_file():
            raise DatasetNotFoundError(
                "not a complete data set: meta/info.json is missing (interrupted write, or not LeRobot v3)",
                file=info_path,
            )
        self._load(root, read_json(info_path))

    @classmethod
    def from_meta(cls, root: str | Path, info: dict) -> LeRobotDataset:
        """Open a set whose info.json is not on disk yet (the writer's temp dir, before finalize)."""
        self = cls.__new__(cls)
        self._load(Path(root), info)
        return self

    def _load(self, root: Path, info: dict) -> None:
        self.root = root
        self.info = info
        self._check_info()
        self.features: dict[str, dict] = info["features"]
        self.fps: int = int(info["fps"])
        self.tasks: list[str] = self._load_tasks()
        self.episodes: list[EpisodeInfo] = self._load_episodes()
        self.stats = self._load_optional_json("stats.json")
        self.tau_stats = self._load_optional_json("tau_stats.json")
        self._starts = np.asarray([e.from_index for e in self.episodes], dtype=np.int64)
        self._files: dict = {}
        self._videos: dict = {}

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_files"], state["_videos"] = {}, {}  # no open handles cross into workers
        return state

    def _check_info(self) -> None:
        path = self.root / "meta" / "info.json"
        version = str(self.info.get("codebase_version", ""))
        if not version.startswith("v3"):
            raise DataError(
                "unsupported LeRobot codebase_version",
                file=path,
                key="codebase_version",
                value=version,
                expected="v3.x",
            )
        for key in ("fps", "features", "data_path", "total_episodes", "total_frames"):
            if key not in self.info:
                raise SchemaError("info.json lacks a required field", file=path, key=key)

    def _load_optional_json(self, name: str) -> dict | None:
        path = self.root / "meta" / name
        return read_json(path) if path.is_file() else None

    def _load_tasks(self) -> list[str]:
        import pandas as pd

        path = self.root / "meta" / "tasks.parquet"
        if not path.is_file():
            raise MissingStreamError("meta/tasks.parquet missing", file=path)
        try:
            df = pd.read_parquet(path)
        except Exception as err:  # pyarrow raises several unrelated types on garbage
            raise CorruptFileError(f"cannot read parquet ({err})", file=path) from err
        names = df["task"] if "task" in df.columns else pd.Series(df.index, index=df.index)
        tasks = [""] * len(df)
        for name, idx in zip(names, df["task_index"]):
            tasks[int(idx)] = str(name)
        return tasks

    def _load_episodes(self) -> list[EpisodeInfo]:
        import pyarrow.parquet as pq

        files = sorted((self.root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
        if not files:
            raise MissingStreamError("no meta/episodes/chunk-*/file-*.parquet", file=self.root / "meta" / "episodes")
        rows = []
        for path in files:
            try:
                table = pq.read_table(path, columns=self._episode_columns(pq.read_schema(path).names))
            except Exception as err:
                raise CorruptFileError(f"cannot read parquet ({err})", file=path) from err
            rows.extend(table.to_pylist())
        episodes = sorted((self._episode(r) for r in rows), key=lambda e: e.index)
        self._check_episodes(episodes)
        return episodes

    def _episode_columns(self, names: list[str]) -> list[str]:
        return [n for n in names if not n.startswith("stats/")]  # per-episode stats: not needed to read

    def _episode(self, row: dict) -> EpisodeInfo:
        videos = {}
        for key in self.video_keys_of(self.info["features"]):
            if f"videos/{key}/chunk_index" not in row:
                raise MissingStreamError(
                    "episode metadata lacks a video stream",
                    episode=row.get("episode_index"),
                    key=key,
                    file=self.root / "meta" / "episodes",
                )
            videos[key] = (
                int(row[f"videos/{key}/chunk_index"]),
                int(row[f"videos/{key}/file_index"]),
                float(row[f"videos/{key}/from_timestamp"]),
                float(row[f"videos/{key}/to_timestamp"]),
            )
        tasks = row.get("tasks") or []
        return EpisodeInfo(
            index=int(row["episode_index"]),
            length=int(row["length"]),
            tasks=tuple(tasks if isinstance(tasks, list) else [tasks]),
            from_index=int(row["dataset_from_index"]),
            to_index=int(row["dataset_to_index"]),
            data_file=(int(row["data/chunk_index"]), int(row["data/file_index"])),
            videos=videos,
        )

    def _check_episodes(self, episodes: list[EpisodeInfo]) -> None:
        where = self.root / "meta" / "episodes"
        for pos, ep in enumerate(episodes):
            if ep.index != pos:
                raise SchemaError("episode indices are not 0..N-1", file=where, episode=ep.index, expected=pos)
            if ep.length <= 0:
                raise EmptyEpisodeError("episode has no frames", file=where, episode=ep.index, value=ep.length)
            if ep.to_index - ep.from_index != ep.length:
                raise SchemaError(
                    "dataset_to_index - dataset_from_index != length",
                    file=where,
                    episode=ep.index,
                    value=(ep.from_index, ep.to_index),
                    expected=ep.length,
                )

    # --------------------------------------------------------------- properties
    @staticmethod
    def video_keys_of(features: Mapping[str, Mapping]) -> list[str]:
        return [k for k, f in features.items() if f["dtype"] == "video"]

    @property
    def video_keys(self) -> list[str]:
        return self.video_keys_of(self.features)

    @property
    def camera_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if f["dtype"] in VISUAL_DTYPES]

    @property
    def num_episodes(self) -> int:
        return len(self.episodes)

    @property
    def num_frames(self) -> int:
        return int(sum(e.length for e in self.episodes))

    def __len__(self) -> int:
        return self.num_frames

    def __repr__(self) -> str:
        return f"LeRobotDataset({str(self.root)!r}, episodes={self.num_episodes}, frames={self.num_frames}, fps={self.fps})"

    def data_path(self, ep: EpisodeInfo) -> Path:
        chunk, file = ep.data_file
        return self.root / self.info["data_path"].format(chunk_index=chunk, file_index=file)

    def video_path(self, ep: EpisodeInfo, key: str) -> Path:
        chunk, file, _, _ = ep.videos[key]
        return self.root / self.info["video_path"].format(video_key=key, chunk_index=chunk, file_index=file)

    # --------------------------------------------------------------- reading
    def _episode_info(self, ep: int) -> EpisodeInfo:
        if not 0 <= ep < self.num_episodes:
            raise DataError(
                "episode index out of range", file=self.root, episode=ep, expected=f"0..{self.num_episodes - 1}"
            )
        return self.episodes[ep]

    def episode_frames(
        self, ep: int, keys: Iterable[str] | None = None, *, validate: bool = True
    ) -> dict[str, np.ndarray]:
        """All frames of episode ep for keys (default: every feature) -> {key: (T, *shape)}."""
        info = self._episode_info(ep)
        keys = list(self.features) if keys is None else list(keys)
        self._check_known(keys)
        video = [k for k in keys if self.features[k]["dtype"] == "video"]
        table_keys = [k for k in keys if k not in video]
        out = self._read_rows(info, table_keys, validate=validate)
        for key in video:
            out[key] = self.video_frames(ep, key, np.arange(info.length))
        return out

    def frame(self, global_index: int, keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """One frame by global index -> {key: (*shape)}."""
        if not 0 <= global_index < self.num_frames:
            raise DataError(
                "frame index out of range", file=self.root, value=global_index, expected=f"0..{self.num_frames - 1}"
            )
        ep = int(np.searchsorted(self._starts, global_index, side="right") - 1)
        t = global_index - self.episodes[ep].from_index
        keys = list(self.features) if keys is None else list(keys)
        data = self.episode_frames(ep, [k for k in keys if self.features[k]["dtype"] != "video"])
        out = {k: v[t] for k, v in data.items()}
        for key in keys:
            if self.features[key]["dtype"] == "video":
                out[key] = self.video_frames(ep, key, [t])[0]
        return out

    def _check_known(self, keys: list[str]) -> None:
        for key in keys:
            if key not in self.features:
                raise MissingStreamError(
                    "no such feature in the data set",
                    file=self.root / "meta" / "info.json",
                    key=key,
                    expected=sorted(self.features),
                )

    def video_frames(self, ep: int, key: str, frame_indices: Sequence[int]) -> np.ndarray:
        """Decoded frames (by frame index inside the episode) -> uint8 (N, H, W, 3)."""
        info = self._episode_info(ep)
        idx = np.asarray(frame_indices, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= info.length):
            raise DataError(
                "frame index outside the episode",
                episode=ep,
                key=key,
                value=idx.tolist(),
                expected=f"0..{info.length - 1}",
            )
        path = self.video_path(info, key)
        reader = self._videos.get(path)
        if reader is None:
            reader = self._videos[path] = VideoFrameReader(path, key=key)
        start = info.videos[key][2]
        return reader.read(start + idx / self.fps, fps=self.fps, episode=ep)

    def check_files(self) -> dict[str, int]:
        """Cheap integrity check of every file the episodes reference, without reading any data:
        each data parquet's footer (a truncated or garbage file fails here) and its row count against
        meta/episodes; each video's container header. Raises CorruptFileError / MissingStreamError /
        SchemaError naming the file; returns {"data_files": n, "video_files": m}."""
        import pyarrow.parquet as pq

        rows: dict[Path, int] = {}
        videos: set[tuple[Path, str]] = set()
        for ep in self.episodes:
            path = self.data_path(ep)
            rows[path] = rows.get(path, 0) + ep.length
            videos.update((self.video_path(ep, key), key) for key in ep.videos)
        for path, want in sorted(rows.items()):
            if not path.is_file():
                raise MissingStreamError("data file missing", file=path)
            try:
                have = pq.read_metadata(path).num_rows
            except Exception as err:  # pyarrow raises several unrelated types on a bad footer
                raise CorruptFileError(f"cannot read the parquet footer ({err})", file=path) from err
            if have < want:
                raise SchemaError(
                    "data file holds fewer rows than its episodes in meta/episodes",
                    file=path,
                    value=have,
                    expected=f">= {want}",
                )
        for path, key in sorted(videos):
            VideoFrameReader(path, key=key).probe()
        return {"data_files": len(rows), "video_files": len(videos)}

    def close(self) -> None:
        for reader in self._videos.values():
            reader.close()
        self._videos, self._files = {}, {}

    # --------------------------------------------------------------- parquet rows of one episode
    def _parquet(self, path: Path):
        """(ParquetFile, episode_index column, row-group starts), cached per process."""
        import pyarrow.parquet as pq

        if path not in self._files:
            if not path.is_file():
                raise MissingStreamError("data file missing", file=path)
            try:
                pf = pq.ParquetFile(path)
                ep_col = pf.read(columns=["episode_index"]).column(0).to_numpy()
            except Exception as err:
                raise CorruptFileError(f"cannot read parquet ({err})", file=path) from err
            sizes = [pf.metadata.row_group(i).num_rows for i in range(pf.num_row_groups)]
            self._files[path] = (pf, ep_col, np.concatenate([[0], np.cumsum(sizes)]))
        return self._files[path]

    def _episode_span(self, info: EpisodeInfo):
        """(data file, ParquetFile, first row, end row, row-group starts) of one episode's rows."""
        path = self.data_path(info)
        pf, ep_col, rg_starts = self._parquet(path)
        rows = np.flatnonzero(ep_col == info.index)
        if rows.size != info.length or (rows.size and rows[-1] - rows[0] + 1 != rows.size):
            raise SchemaError(
                "episode rows in the data file disagree with meta/episodes",
                file=path,
                episode=info.index,
                value=f"{rows.size} rows",
                expected=f"{info.length} contiguous rows",
            )
        return path, pf, int(rows[0]), int(rows[-1]) + 1, rg_starts

    def _columns(self, pf, path: Path, info: EpisodeInfo, keys: list[str], validate: bool) -> list[str]:
        cols = list(dict.fromkeys(keys + (["timestamp", "frame_index"] if validate else [])))
        missing = [k for k in cols if k not in pf.schema_arrow.names]
        if missing:
            raise MissingStreamError(
                "data file lacks a declared feature column",
                file=path,
                episode=info.index,
                key=missing[0],
                expected=sorted(pf.schema_arrow.names),
            )
        return cols

    def _read_range(self, pf, path: Path, info: EpisodeInfo, cols: list[str], lo: int, hi: int, rg_starts):
        """Rows [lo, hi) of the file -> {key: (hi - lo, *shape)}, reading only the row groups they lie in."""
        first = int(np.searchsorted(rg_starts, lo, side="right") - 1)
        groups = list(range(first, int(np.searchsorted(rg_starts, hi, side="left"))))
        try:
            table = pf.read_row_groups(groups, columns=cols).slice(lo - int(rg_starts[first]), hi - lo)
        except Exception as err:
            raise CorruptFileError(f"cannot read parquet ({err})", file=path, episode=info.index) from err
        return {k: from_arrow(table.column(k), self.features[k], file=path, key=k) for k in cols}

    def _read_rows(self, info: EpisodeInfo, keys: list[str], *, validate: bool) -> dict[str, np.ndarray]:
        path, pf, lo, hi, rg_starts = self._episode_span(info)
        cols = self._columns(pf, path, info, keys, validate)
        out = self._read_range(pf, path, info, cols, lo, hi, rg_starts)
        if validate:
            self._validate_rows(out, info, path)
        return {k: out[k] for k in keys}

    def episode_chunks(
        self, ep: int, keys: Iterable[str], *, validate: bool = True, max_rows: int | None = None
    ) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
        """An episode's table features in chunks -> (frame index of the chunk's first row, {key: (n, *shape)}).

        A chunk holds max_rows rows (None: the whole episode) and reads only the row groups it lies in
        (the writer bounds those by flush_mb), so memory stays bounded for long episodes of large maps.
        Validated like episode_frames, across chunk boundaries too.
        """
        info = self._episode_info(ep)
        keys = list(keys)
        self._check_known(keys)
        path, pf, lo, hi, rg_starts = self._episode_span(info)
        cols = self._columns(pf, path, info, keys, validate)
        # Chunks by row count only (not row groups), so what a reader computes chunk by chunk does not
        # depend on how the file was split into row groups.
        edges = [*range(lo, hi, max_rows or (hi - lo)), hi]
        previous = None  # (timestamp of frame 0, last timestamp of the previous chunk)
        for a, b in itertools.pairwise(edges):
            out = self._read_range(pf, path, info, cols, a, b, rg_starts)
            if validate:
                previous = self._validate_rows(out, info, path, offset=a - lo, previous=previous)
            yield a - lo, {k: out[k] for k in keys}

    def _validate_rows(
        self, out: dict[str, np.ndarray], info: EpisodeInfo, path: Path, offset: int = 0, previous=None
    ) -> tuple[float, float]:
        """Timestamps strictly increasing on the 1/fps grid, numbers finite. offset: the episode frame
        of out's first row; previous: (frame 0's timestamp, the last timestamp before out) for a chunk.
        Returns the same pair for the next chunk."""
        ts = out["timestamp"].astype(np.float64)  # (n,)
        start, last = previous if previous is not None else (ts[0], None)
        full = ts if last is None else np.concatenate([[last], ts])
        step = np.diff(full)
        if (step <= 0).any():
            i = int(np.argmax(step <= 0)) + 1
            raise TimestampError(
                "timestamps not strictly increasing (duplicated or going back)",
                file=path,
                episode=info.index,
                frame=offset + i - (last is not None),
                key="timestamp",
                value=(float(full[i - 1]), float(full[i])),
            )
        frames = offset + np.arange(len(ts))
        off = np.abs(ts - start - frames / self.fps)
        if (off > 0.5 / self.fps).any():
            i = int(np.argmax(off > 0.5 / self.fps))
            raise TimestampError(
                "timestamp off the 1/fps grid",
                file=path,
                episode=info.index,
                frame=int(frames[i]),
                key="timestamp",
                value=float(ts[i]),
                expected=float(start + frames[i] / self.fps),
            )
        for key, values in out.items():
            if self.features[key]["dtype"] not in ("string", "image"):
                check_finite(key, values, episode=info.index, file=path, offset=offset)
        return float(start), float(ts[-1])
