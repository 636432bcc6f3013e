"""Raw TacAura recordings: one file set per device stream, host-monotonic timestamps (reader + writer).

This is what the recorders write during teleoperation, before ``python -m datamodules.convert``
aligns it onto the 10 Hz LeRobot data set (paper Sec. "TacAura Dataset": streams are recorded with
their own clocks, devices start at different times, then aligned by timestamp and downsampled).
The complete format (dtypes, units, every meta key, the tie rule, what the converter reports) is
documented in ``docs/raw_format.md``; this module is its reader and a reference writer.

Layout (format version 1)::

    RAW_DIR/
      tasks.json                          optional {episode_name: task}
      <episode_name>/
        meta.json                         required, see RawEpisodeMeta
        tau_raw_episode.json              optional, write_raw_episode's marker (not read by the converter)
        episode.json                      optional {"task": "..."} (post-hoc annotation)
        recording.json                    optional, the recorders' own counts (tau.teleop writes it)
        cameras/<camera>.mp4              RGB video, any codec PyAV decodes (h264 from our writer)
        cameras/<camera>.timestamps.npy   float64 (N,) host-monotonic seconds, one per video frame
        tactile/<sensor>.npy              float16 or float32 (N, 3, H, W) = [normal, shear_x, shear_y]
        tactile/<sensor>.timestamps.npy   float64 (N,)
        robot/joint_state.npy             float32/float64 (N, 8) measured joints (7 + gripper), >= 100 Hz
        robot/joint_state.timestamps.npy  float64 (N,)
        robot/leader_joints.npy           float32/float64 (N, 8) commanded joints (teleop leader) = the action
        robot/leader_joints.timestamps.npy

Reading is in two steps, so that every episode is checked against the documented schema before any
frame is converted: ``RawEpisode.header()`` reads only file headers and timestamps (cheap) and
validates meta.json, stream files, shapes, dtypes and timestamps; ``check_values()`` then reads the
values in bounded chunks (finite, tactile values representable in the data set's dtype). Frames are
read one at a time (``FrameSource``, ``NpyFrames``): memory does not grow with the episode length.

Every reading problem raises a ``DataError`` subclass naming the file, the stream and the value.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datamodules.errors import (
    CorruptFileError,
    DatasetExistsError,
    EmptyEpisodeError,
    MissingStreamError,
    NonFiniteError,
    SchemaError,
    TimestampError,
)
from datamodules.sync import timestamp_problem
from tau import sensors  # the tactile sensors' names and channels (tau/sensors.py)

FORMAT_VERSION = 1
JOINT_STREAMS = ("robot/joint_state", "robot/leader_joints")
TACTILE_DTYPES = (np.dtype(np.float16), np.dtype(np.float32))
JOINT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
TIMESTAMP_DTYPE = np.dtype(np.float64)  # float32 seconds lose 0.06 s at a host clock of 10^6 s
STATE_DIM = 8  # FR3: 7 joint positions + gripper (paper: "joint positions (7) + gripper")
ACTION_DIM = 8
CHECK_CHUNK_BYTES = 8 << 20  # values read per finiteness pass: bounded memory on long recordings
META_KEYS = ("format_version", "robot_type", "cameras", "tactile", "latency_s", "nominal_hz", "task")


# ----------------------------------------------------------------------------- meta.json
def _names(data: dict, key: str, file: Path | None) -> tuple[str, ...]:
    value = data[key]
    if not isinstance(value, list) or not all(isinstance(n, str) and n and "/" not in n for n in value):
        raise SchemaError(
            f'meta.json {key!r} must be a list of names (a single camera is written ["front"])',
            file=file,
            key=key,
            value=value,
            expected='a JSON list of non-empty strings without "/", e.g. ["front"]',
        )
    if len(set(value)) != len(value):
        raise SchemaError(f"meta.json {key!r} lists a name twice", file=file, key=key, value=value)
    return tuple(value)


def _number_by_stream(data: dict, key: str, streams: list[str], file: Path | None, positive: bool) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise SchemaError(f"meta.json {key!r} must be an object {{stream: number}}", file=file, key=key, value=value)
    unknown = sorted(set(value) - set(streams))
    if unknown:
        raise SchemaError(
            f"meta.json {key!r} names unknown streams", file=file, key=key, value=unknown, expected=streams
        )
    for stream, number in value.items():
        ok = isinstance(number, (int, float)) and not isinstance(number, bool) and np.isfinite(number)
        if not ok or (positive and number <= 0):
            raise SchemaError(
                f"meta.json {key}[{stream!r}] must be a finite {'positive ' if positive else ''}number",
                file=file,
                key=f"{key}.{stream}",
                value=number,
            )
    return {stream: float(number) for stream, number in value.items()}


@dataclass(frozen=True)
class RawEpisodeMeta:
    """Contents of ``meta.json``.

    Args:
        cameras: camera names (``cameras/<name>.mp4``); a JSON list, also for a single camera.
        tactile: tactile sensor names (``tactile/<name>.npy``); τ needs ``["left", "right"]``.
        robot_type: robot identifier copied into the converted data set.
        latency_s: per-stream device latency in seconds, keyed by stream name (default 0).
        task: optional task text recorded with the episode.
        format_version: the raw format's version (1).
        nominal_hz: per-stream nominal device rate in Hz, for the dropped-frame report (default:
            1 / the median timestamp step).
    """

    cameras: tuple[str, ...]
    tactile: tuple[str, ...]
    robot_type: str = "franka_fr3"
    latency_s: dict[str, float] = field(default_factory=dict)
    task: str | None = None
    format_version: int = FORMAT_VERSION
    nominal_hz: dict[str, float] = field(default_factory=dict)  # last: the fields before it keep their positions

    def __post_init__(self) -> None:
        self.from_json(self.to_json())  # one set of rules for both directions

    @property
    def stream_names(self) -> list[str]:
        return [f"cameras/{c}" for c in self.cameras] + [f"tactile/{t}" for t in self.tactile] + list(JOINT_STREAMS)

    def to_json(self) -> dict:
        out = {
            "format_version": self.format_version,
            "robot_type": self.robot_type,
            "cameras": list(self.cameras),
            "tactile": list(self.tactile),
            "latency_s": dict(self.latency_s),
        }
        if self.nominal_hz:
            out["nominal_hz"] = dict(self.nominal_hz)
        if self.task is not None:
            out["task"] = self.task
        return out

    @classmethod
    def from_json(cls, data: object, file: Path | None = None) -> RawEpisodeMeta:
        """Validate every key's type and value; a SchemaError names the file and the key."""
        if not isinstance(data, dict):
            raise SchemaError("meta.json must be a JSON object", file=file, value=type(data).__name__)
        unknown = sorted(set(data) - set(META_KEYS))
        missing = [k for k in ("cameras", "tactile") if k not in data]
        if unknown or missing:
            raise SchemaError(
                "meta.json has unknown or missing keys",
                file=file,
                key=(unknown or missing)[0],
                value=sorted(data),
                expected=f"cameras, tactile and optionally {[k for k in META_KEYS if k not in ('cameras', 'tactile')]}",
            )
        version = data.get("format_version", FORMAT_VERSION)
        if version != FORMAT_VERSION or isinstance(version, bool):
            raise SchemaError(
                "unsupported raw format_version", file=file, key="format_version", value=version, expected=1
            )
        for key in ("robot_type", "task"):
            if key in data and not (isinstance(data[key], str) and data[key].strip()):
                raise SchemaError(f"meta.json {key!r} must be a non-empty string", file=file, key=key, value=data[key])
        cameras, tactile = _names(data, "cameras", file), _names(data, "tactile", file)
        streams = [f"cameras/{c}" for c in cameras] + [f"tactile/{t}" for t in tactile] + list(JOINT_STREAMS)
        meta = object.__new__(cls)  # fields already validated: skip __post_init__'s round trip
        for name, value in (
            ("cameras", cameras),
            ("tactile", tactile),
            ("robot_type", data.get("robot_type", "franka_fr3")),
            ("latency_s", _number_by_stream(data, "latency_s", streams, file, positive=False)),
            ("nominal_hz", _number_by_stream(data, "nominal_hz", streams, file, positive=True)),
            ("task", data.get("task")),
            ("format_version", version),
        ):
            object.__setattr__(meta, name, value)
        return meta


def read_json(path: Path) -> object:
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CorruptFileError(f"cannot read JSON ({err})", file=path) from err


# ----------------------------------------------------------------------------- .npy files, frame by frame
class NpyFrames:
    """A ``.npy`` array read by rows with ``os.pread``: header parsed once, no memory map (whose
    touched pages would count as resident memory), at most the requested rows in memory."""

    def __init__(self, path: Path, stream: str) -> None:
        self.path, self.stream = path, stream
        if not path.is_file():
            raise MissingStreamError(f"stream {stream!r} has no file", file=path, key=stream)
        try:
            with open(path, "rb") as fh:
                version = np.lib.format.read_magic(fh)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                shape, fortran, dtype = read(fh)  # 2.0 and 3.0 headers differ only in the text encoding
                self.offset = fh.tell()
            size = path.stat().st_size
        except (OSError, ValueError, EOFError) as err:
            raise CorruptFileError(f"cannot read .npy header ({err})", file=path, key=stream) from err
        if fortran or dtype.hasobject or len(shape) == 0:
            raise SchemaError(
                "unsupported .npy layout", file=path, key=stream, value=f"{dtype} {shape}", expected="C-order array"
            )
        self.shape, self.dtype = tuple(int(s) for s in shape), dtype
        self.row_shape = self.shape[1:]
        self.row_bytes = int(np.prod(self.row_shape, dtype=np.int64)) * dtype.itemsize
        if size < self.offset + self.row_bytes * len(self):
            raise CorruptFileError(
                "truncated .npy file",
                file=path,
                key=stream,
                value=size,
                expected=self.offset + self.row_bytes * len(self),
            )

    def __len__(self) -> int:
        return self.shape[0]

    def rows(self, lo: int, hi: int) -> np.ndarray:
        """Rows [lo, hi) -> (hi - lo, *row_shape) in the file's dtype."""
        with open(self.path, "rb") as fh:
            data = os.pread(fh.fileno(), (hi - lo) * self.row_bytes, self.offset + lo * self.row_bytes)
        return np.frombuffer(data, dtype=self.dtype).reshape((hi - lo, *self.row_shape))

    def all(self) -> np.ndarray:
        return self.rows(0, len(self)).copy()

    def chunks(self, chunk_bytes: int = CHECK_CHUNK_BYTES):
        """(start, rows) in chunks of about chunk_bytes."""
        step = max(1, chunk_bytes // max(self.row_bytes, 1))
        for lo in range(0, len(self), step):
            yield lo, self.rows(lo, min(lo + step, len(self)))


# ----------------------------------------------------------------------------- the episode
@dataclass(frozen=True)
class EpisodeHeader:
    """What one raw episode holds, from file headers and timestamps only (no frame data).

    cameras: name -> (H, W) of the recorded video; tactile: sensor -> ((3, H, W), dtype);
    joints: stream -> width.
    """

    name: str
    robot_type: str
    cameras: dict[str, tuple[int, int]]
    tactile: dict[str, tuple[tuple[int, ...], str]]
    joints: dict[str, int]

    @property
    def tactile_shape(self) -> tuple[int, ...]:
        return self.tactile[sensors.SENSORS[0]][0]


class RawEpisode:
    """Read access to one raw episode directory; every accessor validates what it returns."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.name = self.path.name
        meta_path = self.path / "meta.json"
        if not meta_path.is_file():
            raise MissingStreamError(f"episode {self.name!r}: raw episode has no meta.json", file=meta_path)
        self.meta = RawEpisodeMeta.from_json(read_json(meta_path), file=meta_path)
        self._times: dict[str, np.ndarray] = {}

    def file(self, stream: str, suffix: str) -> Path:
        return self.path / f"{stream}{suffix}"

    def where(self, stream: str) -> str:
        return f"episode {self.name!r}, stream {stream!r}"

    # --------------------------------------------------------------- schema (headers only)
    def header(self, state_dim: int = STATE_DIM, action_dim: int = ACTION_DIM) -> EpisodeHeader:
        """Check the episode against the documented schema without reading frame data."""
        self.check_no_unlisted_streams()
        for stream in self.meta.stream_names:
            self.timestamps(stream)
        cameras = {c: self.camera_size(c) for c in self.meta.cameras}
        tactile = {s: self.tactile_header(s) for s in self.meta.tactile}
        widths = {"robot/joint_state": state_dim, "robot/leader_joints": action_dim}
        joints = {s: self.joint_header(s, widths[s]) for s in JOINT_STREAMS}
        self.check_sensors(tactile)
        return EpisodeHeader(self.name, self.meta.robot_type, cameras, tactile, joints)

    def check_no_unlisted_streams(self) -> None:
        """A camera or tactile file that meta.json does not list would be dropped silently: refuse it."""
        listed = {"cameras": set(self.meta.cameras), "tactile": set(self.meta.tactile)}
        for folder, names in listed.items():
            for path in sorted((self.path / folder).glob("[!.]*")):  # hidden files are not streams
                stem = path.name.split(".")[0]
                if stem not in names:
                    raise SchemaError(
                        f"episode {self.name!r}: {folder}/{path.name} is not listed in meta.json {folder!r}",
                        file=path,
                        key=folder,
                        value=stem,
                        expected=sorted(names),
                    )

    def check_sensors(self, tactile: dict) -> None:
        if sorted(tactile) != sorted(sensors.SENSORS):
            raise SchemaError(
                f"episode {self.name!r}: τ data sets need the tactile sensors {list(sensors.SENSORS)}",
                file=self.path / "meta.json",
                key="tactile",
                value=sorted(tactile),
                expected=list(sensors.SENSORS),
            )
        shapes = {s: shape for s, (shape, _) in tactile.items()}
        if len(set(shapes.values())) > 1:
            raise SchemaError(
                f"episode {self.name!r}: the tactile sensors' map shapes differ",
                file=self.path / "tactile",
                key="tactile",
                value=shapes,
                expected=f"one ({sensors.NUM_CHANNELS}, H, W) for every sensor",
            )

    def timestamps(self, stream: str) -> np.ndarray:
        """Host timestamps of a stream, float64 (N,), checked finite and strictly increasing."""
        if stream in self._times:
            return self._times[stream]
        path = self.file(stream, ".timestamps.npy")
        ts = NpyFrames(path, stream)
        if len(ts.shape) == 1 and len(ts) == 0:
            raise EmptyEpisodeError(f"{self.where(stream)} has no samples", file=path, key=stream)
        if ts.dtype != TIMESTAMP_DTYPE or len(ts.shape) != 1:
            raise SchemaError(
                f"{self.where(stream)}: timestamps must be float64 seconds (N,)",
                file=path,
                key=stream,
                value=f"{ts.dtype} {ts.shape}",
                expected="float64 (N,)",
            )
        values = ts.all()
        problem = timestamp_problem(values)
        if problem is not None:
            raise TimestampError(f"{self.where(stream)}: {problem}", file=path, key=stream)
        self._times[stream] = values
        return values

    def event_times(self, stream: str) -> np.ndarray:
        """Latency-corrected timestamps (event = host - latency)."""
        return self.timestamps(stream) - float(self.meta.latency_s.get(stream, 0.0))  # (N,)

    def check_length(self, stream: str, path: Path, n_values: int) -> None:
        n_ts = len(self.timestamps(stream))
        if n_values != n_ts:
            raise SchemaError(
                f"{self.where(stream)}: sample count differs from timestamp count",
                file=path,
                key=stream,
                value=n_values,
                expected=n_ts,
            )

    def joint_header(self, stream: str, width: int) -> int:
        path = self.file(stream, ".npy")
        values = NpyFrames(path, stream)
        if len(values.shape) != 2 or values.dtype not in JOINT_DTYPES or values.shape[1] != width:
            raise SchemaError(
                f"{self.where(stream)}: joint stream must be float32/float64 (N, {width})",
                file=path,
                key=stream,
                value=f"{values.dtype} {values.shape}",
                expected=f"float32/float64 (N, {width})",
            )
        self.check_length(stream, path, len(values))
        return values.shape[1]

    def tactile_header(self, sensor: str) -> tuple[tuple[int, ...], str]:
        stream = f"tactile/{sensor}"
        path = self.file(stream, ".npy")
        maps = NpyFrames(path, stream)
        if len(maps.shape) != 4 or maps.shape[1] != sensors.NUM_CHANNELS or maps.dtype not in TACTILE_DTYPES:
            raise SchemaError(
                f"{self.where(stream)}: tactile maps must be float16/float32 (N, {sensors.NUM_CHANNELS}, H, W)",
                file=path,
                key=stream,
                value=f"{maps.dtype} {maps.shape}",
                expected=f"float16/float32 (N, {sensors.NUM_CHANNELS}, H, W)",
            )
        self.check_length(stream, path, len(maps))
        return maps.row_shape, str(maps.dtype)

    def camera_shape(self, camera: str) -> tuple[int, int, int]:
        """(frames, H, W) from the container header, without decoding (the frame count is the
        container's claim; the converter counts decoded frames)."""
        stream = f"cameras/{camera}"
        container = open_video(self.file(stream, ".mp4"), stream)
        try:
            video = container.streams.video[0]
            return int(video.frames), int(video.height), int(video.width)
        finally:
            container.close()

    def camera_size(self, camera: str) -> tuple[int, int]:
        """(H, W) from the container header."""
        return self.camera_shape(camera)[1:]

    # --------------------------------------------------------------- values (bounded chunks)
    def joints(self, stream: str) -> np.ndarray:
        """Joint samples float32 (N, D), checked finite (small: read at once)."""
        path = self.file(stream, ".npy")
        values = NpyFrames(path, stream).all()
        check_finite(values, path, stream, self.name)
        return values.astype(np.float32)

    def check_values(self, tactile_dtype: np.dtype) -> None:
        """Joint streams finite; tactile maps finite and within ``tactile_dtype``'s range, chunk by chunk."""
        for stream in JOINT_STREAMS:
            self.joints(stream)
        limit = float(np.finfo(tactile_dtype).max)
        for sensor in self.meta.tactile:
            maps = self.tactile_frames(sensor)
            for start, chunk in maps.chunks():
                check_finite(chunk, maps.path, maps.stream, self.name, offset=start)
                check_range(chunk, limit, tactile_dtype, maps.path, maps.stream, self.name, offset=start)

    def tactile(self, sensor: str) -> np.ndarray:
        """Tactile maps (N, 3, H, W), memory-mapped and shape-checked, for inspection (the converter
        reads them frame by frame through tactile_frames instead)."""
        self.tactile_header(sensor)
        return np.load(self.file(f"tactile/{sensor}", ".npy"), mmap_mode="r", allow_pickle=False)

    def tactile_frames(self, sensor: str) -> NpyFrames:
        return NpyFrames(self.file(f"tactile/{sensor}", ".npy"), f"tactile/{sensor}")

    def recorder_counts(self) -> dict[str, dict]:
        """What the recorders wrote to the optional ``recording.json`` (tau.teleop), per stream:
        {"frames", "drops", "rejected"} counts and, if given, "nominal_hz"; {} without the file.

        Its frame counts must equal the timestamp counts (else the files were changed afterwards).
        """
        path = self.path / "recording.json"
        if not path.is_file():
            return {}
        data = read_json(path)
        streams = data.get("streams") if isinstance(data, dict) else None
        if not isinstance(streams, dict):
            raise SchemaError("recording.json must be an object with a 'streams' object", file=path, key="streams")
        return {s: self._recorder_entry(path, s, streams[s]) for s in self.meta.stream_names if s in streams}

    def _recorder_entry(self, path: Path, stream: str, entry: object) -> dict:
        where = f"streams.{stream}"
        if not isinstance(entry, dict):
            raise SchemaError("recording.json stream entry must be an object", file=path, key=where, value=entry)
        out = {}
        for key in ("frames", "drops", "rejected"):
            value = entry.get(key, 0)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise SchemaError(
                    "recording.json count must be an integer >= 0", file=path, key=f"{where}.{key}", value=value
                )
            out[key] = value
        if "frames" in entry and out["frames"] != len(self.timestamps(stream)):
            raise SchemaError(
                f"{self.where(stream)}: recording.json's frame count differs from the timestamps",
                file=path,
                key=f"{where}.frames",
                value=out["frames"],
                expected=len(self.timestamps(stream)),
            )
        hz = entry.get("nominal_hz")
        if hz is not None:
            if isinstance(hz, bool) or not isinstance(hz, (int, float)) or not (np.isfinite(hz) and hz > 0):
                raise SchemaError(
                    "recording.json nominal_hz must be > 0", file=path, key=f"{where}.nominal_hz", value=hz
                )
            out["nominal_hz"] = float(hz)
        return out

    def task_annotation(self) -> str | None:
        """Task from ``episode.json`` if present."""
        path = self.path / "episode.json"
        if not path.is_file():
            return None
        data = read_json(path)
        if not isinstance(data, dict) or not isinstance(data.get("task"), str) or not data["task"].strip():
            raise SchemaError(
                "episode.json must be an object with a non-empty string 'task'", file=path, key="task", value=data
            )
        return data["task"]


def check_finite(values: np.ndarray, path: Path, stream: str, episode: str, offset: int = 0) -> None:
    finite = np.isfinite(values)
    if not finite.all():
        bad = np.argwhere(~finite)[0]
        raise NonFiniteError(
            f"episode {episode!r}: non-finite value in {stream!r}",
            file=path,
            key=stream,
            value=values[tuple(bad)],
            frame=int(bad[0]) + offset,
        )


def check_range(values: np.ndarray, limit: float, dtype, path: Path, stream: str, episode: str, offset: int) -> None:
    """A value beyond the target dtype's largest finite number would become inf when cast."""
    over = np.abs(values) > limit
    if over.any():
        bad = np.argwhere(over)[0]
        raise NonFiniteError(
            f"episode {episode!r}: {stream!r} holds a value that overflows {np.dtype(dtype)} (it would become inf)",
            file=path,
            key=stream,
            value=values[tuple(bad)],
            expected=f"|value| <= {limit:g}",
            frame=int(bad[0]) + offset,
        )


# ----------------------------------------------------------------------------- video, frame by frame
def open_video(path: Path, stream: str):
    import av

    if not path.is_file():
        raise MissingStreamError(f"stream {stream!r} has no file", file=path, key=stream)
    try:
        container = av.open(str(path))
    except av.error.FFmpegError as err:
        raise CorruptFileError(f"cannot open video ({err})", file=path, key=stream) from err
    if not container.streams.video:
        container.close()
        raise CorruptFileError("file holds no video stream", file=path, key=stream)
    return container


class FrameSource:
    """Decodes one camera in order, keeping only the current frame: ``get(i)`` for non-decreasing i.

    ``finish()`` decodes the rest of the file and checks that the frame count equals the timestamp
    count (container pts are ignored: the host timestamps are the truth). ``convert`` maps each
    used frame (uint8 (H, W, 3)) once, e.g. to resize it.
    """

    def __init__(self, episode: RawEpisode, camera: str, convert=None) -> None:
        self.stream = f"cameras/{camera}"
        self.episode, self.convert = episode, convert
        self.path = episode.file(self.stream, ".mp4")
        self.n_expected = len(episode.timestamps(self.stream))
        self._container = open_video(self.path, self.stream)
        video = self._container.streams.video[0]
        video.thread_type = "AUTO"
        self._frames = self._container.decode(video)
        self._index, self._image = -1, None

    def _next(self):
        import av

        try:
            frame = next(self._frames)
        except StopIteration:
            return None
        except av.error.FFmpegError as err:
            raise CorruptFileError(
                f"cannot decode video after frame {self._index + 1} ({err})", file=self.path, key=self.stream
            ) from err
        self._index += 1
        return frame

    def _count_error(self, decoded: int) -> SchemaError:
        return SchemaError(
            f"episode {self.episode.name!r}: video frame count differs from timestamp count",
            file=self.path,
            key=self.stream,
            value=decoded,
            expected=self.n_expected,
        )

    def get(self, i: int) -> np.ndarray:
        """Frame i (uint8, converted), decoding forward from the current one."""
        if i < self._index:
            raise ValueError(f"FrameSource.get({i}) after frame {self._index}: indices must not decrease")
        frame = None
        while self._index < i:
            frame = self._next()
            if frame is None:
                raise self._count_error(self._index + 1)
        if frame is not None:
            image = frame.to_ndarray(format="rgb24")  # (H, W, 3)
            self._image = self.convert(image) if self.convert else image
        return self._image

    def finish(self) -> None:
        while self._next() is not None:
            pass
        self.close()
        if self._index + 1 != self.n_expected:
            raise self._count_error(self._index + 1)

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
            self._container = None


# ----------------------------------------------------------------------------- directory level
def list_episodes(raw_dir: str | Path) -> list[Path]:
    """Episode directories, sorted by name for a deterministic order (hidden directories ignored).

    A directory without meta.json is still listed, so the converter reports it instead of skipping it.
    """
    root = Path(raw_dir)
    if not root.is_dir():
        raise MissingStreamError("raw directory does not exist", file=root)
    episodes = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not episodes:
        raise EmptyEpisodeError("raw directory holds no episode directory", file=root)
    return episodes


def read_task_table(raw_dir: str | Path) -> dict[str, str]:
    """``RAW_DIR/tasks.json`` ({episode_name: task}); empty if absent."""
    path = Path(raw_dir) / "tasks.json"
    if not path.is_file():
        return {}
    data = read_json(path)
    if not isinstance(data, dict) or not all(
        isinstance(k, str) and isinstance(v, str) and v.strip() for k, v in data.items()
    ):
        raise SchemaError("tasks.json must map episode names to non-empty task strings", file=path, value=data)
    return data


def add_to_task_table(raw_dir: str | Path, entries: Mapping[str, str]) -> Path:
    """Merge {episode_name: task} into ``RAW_DIR/tasks.json``; returns its path.

    The entries already there are kept as they are; an episode it already lists with another task is
    refused (``DatasetExistsError`` naming the file), and so is a tasks.json that does not read as
    one (``read_task_table``'s error): it is never replaced. The merged table is written to a temp
    file beside it and renamed over it, so a reader sees the old table or the new one, never a part.
    """
    path = Path(raw_dir) / "tasks.json"
    if path.exists() and not path.is_file():
        raise DatasetExistsError("tasks.json is not a file; refusing to replace it", file=path, expected="a JSON file")
    table = read_task_table(raw_dir)
    clash = {k: table[k] for k, v in entries.items() if k in table and table[k] != v}
    if clash:
        name = sorted(clash)[0]
        raise DatasetExistsError(
            "tasks.json already lists this episode with another task; refusing to change it",
            file=path,
            key=name,
            value=clash[name],
            expected=entries[name],
        )
    merged = {**table, **entries}
    if path.is_file() and merged == table:
        return path
    from datamodules.format.io import write_json

    write_json(path, merged)
    return path


# ----------------------------------------------------------------------------- reference writer
def save_npy(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.ascontiguousarray(array), allow_pickle=False)


RAW_EPISODE_MARKER = "tau_raw_episode.json"  # <episode>/tau_raw_episode.json: "write_raw_episode wrote this"
RAW_EPISODE_MARKER_CONTENT = {"written_by": "datamodules.raw.write_raw_episode", "format_version": FORMAT_VERSION}
# What write_raw_episode puts into an episode directory: the top level, and per stream folder the
# file names it writes (<name>.mp4 / <name>.npy and <name>.timestamps.npy).
RAW_EPISODE_ENTRIES = ("meta.json", RAW_EPISODE_MARKER, "cameras", "tactile", "robot")
_STREAM_SUFFIXES = {"cameras": (".mp4", ".timestamps.npy"), "tactile": (".npy", ".timestamps.npy")}
_ROBOT_FILES = tuple(f"{s.split('/')[1]}{x}" for s in JOINT_STREAMS for x in (".npy", ".timestamps.npy"))


def _shown(names: list[str]) -> list[str]:
    return names[:8] + ([f"... {len(names) - 8} more"] if len(names) > 8 else [])


def why_episode_not_replaceable(path: str | Path) -> str | None:
    """None if ``write_raw_episode(..., overwrite=True)`` may replace path (missing, an empty
    directory, or a raw episode it wrote: its marker, and nothing beside the files it writes), else
    what is there that forbids it, in words. An ``episode.json`` annotation, a teleop recording or
    any file someone added is never replaced."""
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return None
    if path.is_symlink() or not path.is_dir():
        return "it is a file or a link, not a directory"
    entries = sorted(p.name for p in path.iterdir())
    if not entries:
        return None
    if not (path / RAW_EPISODE_MARKER).is_file():
        return f"it is not a raw episode this program wrote (no {RAW_EPISODE_MARKER}); it holds {_shown(entries)}"
    foreign = [n for n in entries if n not in RAW_EPISODE_ENTRIES]
    if foreign:
        return f"beside the raw episode it holds entries write_raw_episode did not make: {_shown(foreign)}"
    for folder in ("cameras", "tactile", "robot"):
        sub = path / folder
        if not sub.exists():
            continue
        if sub.is_symlink() or not sub.is_dir():
            return f"its {folder} is not a directory"
        foreign = sorted(
            p.name
            for p in sub.iterdir()
            if p.is_symlink()
            or not p.is_file()
            or (p.name not in _ROBOT_FILES if folder == "robot" else not p.name.endswith(_STREAM_SUFFIXES[folder]))
        )
        if foreign:
            return f"its {folder}/ holds files write_raw_episode did not make: {_shown(foreign)}"
    return None


def check_episode_replaceable(path: str | Path) -> None:
    """Raise DatasetExistsError unless overwrite may replace path (see ``why_episode_not_replaceable``)."""
    why = why_episode_not_replaceable(path)
    if why is not None:
        raise DatasetExistsError(
            f"refusing to replace this raw episode directory: {why}",
            file=path,
            expected=f"a missing or empty directory, or a raw episode write_raw_episode wrote ({RAW_EPISODE_MARKER})",
        )


def _check_episode_target(root: Path, overwrite: bool) -> None:
    if overwrite:
        check_episode_replaceable(root)
    elif root.is_symlink() or (root.exists() and (not root.is_dir() or any(root.iterdir()))):
        raise DatasetExistsError(
            "raw episode directory already exists and is not empty (overwrite=True replaces a raw episode this "
            "program wrote, never anything else)",
            file=root,
            expected="a missing or empty directory",
        )


def write_raw_episode(
    path: str | Path,
    meta: RawEpisodeMeta,
    cameras: Mapping[str, tuple[np.ndarray, np.ndarray]],
    tactile: Mapping[str, tuple[np.ndarray, np.ndarray]],
    joint_state: tuple[np.ndarray, np.ndarray],
    leader_joints: tuple[np.ndarray, np.ndarray],
    camera_fps: int = 15,
    *,
    overwrite: bool = False,
    record: Mapping | None = None,
) -> Path:
    """Write one raw episode. Each stream is ``(values, host_timestamps)``.

    cameras: name -> (uint8 (N, H, W, 3), (N,)); tactile: name -> ((N, 3, H, W), (N,));
    joint_state / leader_joints: ((N, D), (N,)). ``camera_fps`` only sets the container's nominal
    rate; the host timestamps are what the converter uses. Values are written as given (the
    converter checks them), timestamps as float64.

    The episode is written into a hidden temporary directory beside path (``.<name>.tmp-*``; the
    converter ignores hidden directories) and renamed onto path when complete, so path is either
    absent or a whole episode. path must be missing or an empty directory; with overwrite=True it may
    also be a raw episode this function wrote (``why_episode_not_replaceable``), which is moved aside
    and deleted only after the new one is in place. Anything else raises ``DatasetExistsError``
    naming the directory, before anything is written. Beside ``meta.json`` the episode gets
    ``tau_raw_episode.json`` (the writer's marker, with ``record`` if given; the converter ignores it).
    """
    from datamodules.format.io import fsync_dir, rename_no_replace
    from datamodules.video import VideoConfig, VideoFileWriter

    if set(cameras) != set(meta.cameras) or set(tactile) != set(meta.tactile):
        raise ValueError(
            f"streams {sorted(cameras)} / {sorted(tactile)} do not match meta "
            f"{list(meta.cameras)} / {list(meta.tactile)}"
        )
    root = Path(path)
    _check_episode_target(root, overwrite)
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{root.name}.tmp-", dir=root.parent))  # new, never an existing dir
    aside = None
    try:
        (tmp / "meta.json").write_text(json.dumps(meta.to_json(), indent=2, sort_keys=True) + "\n")
        for name, (frames, ts) in cameras.items():
            writer = VideoFileWriter(
                tmp / f"cameras/{name}.mp4", camera_fps, frames.shape[1], frames.shape[2], VideoConfig(gop=camera_fps)
            )  # a realistic recorder GOP: 1 keyframe/s
            writer.append(frames)
            writer.close()
            save_npy(tmp / f"cameras/{name}.timestamps.npy", ts.astype(np.float64))
        streams = {f"tactile/{k}": v for k, v in tactile.items()}
        streams.update({"robot/joint_state": joint_state, "robot/leader_joints": leader_joints})
        for stream, (values, ts) in streams.items():
            save_npy(tmp / f"{stream}.npy", values)
            save_npy(tmp / f"{stream}.timestamps.npy", ts.astype(np.float64))
        marker = dict(RAW_EPISODE_MARKER_CONTENT, **({"record": dict(record)} if record is not None else {}))
        (tmp / RAW_EPISODE_MARKER).write_text(json.dumps(marker, indent=2, sort_keys=True) + "\n")
        _check_episode_target(root, overwrite)  # again: files may have appeared while the episode was written
        if root.is_dir():
            if any(root.iterdir()):  # overwrite of an episode this writer made (checked just above)
                aside = Path(tempfile.mkdtemp(prefix=f".{root.name}.old-", dir=root.parent))
                os.replace(root, aside / root.name)
            else:
                root.rmdir()  # empty: nothing is lost; rename_no_replace refuses any directory
        fsync_dir(tmp)
        rename_no_replace(tmp, root)
        fsync_dir(root.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if aside is not None and not root.exists():
            os.replace(aside / root.name, root)  # the old episode back where it was
            aside.rmdir()
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)
    return root
