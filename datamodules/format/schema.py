"""The LeRobot v3.0 schema: layout paths, τ's feature schema, arrow columns <-> numpy, stat shapes.

Every other part of the format (writer, reader) and the statistics take the shape of a feature, its
arrow encoding and the shape of its statistics from here.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from datamodules.errors import MissingStreamError, SchemaError
from datamodules.video import VideoConfig
from tau import sensors

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DEFAULT_FEATURES: dict[str, dict] = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
VISUAL_DTYPES = ("video", "image")  # features stored as frames


# ----------------------------------------------------------------------------- feature schema
def video_feature(height: int, width: int, fps: int, video: VideoConfig) -> dict:
    info = {
        "video.height": height,
        "video.width": width,
        "video.codec": video.codec,
        "video.pix_fmt": video.pix_fmt,
        "video.is_depth_map": False,
        "video.fps": fps,
        "video.channels": 3,
        "has_audio": False,
    }
    return {"dtype": "video", "shape": [height, width, 3], "names": ["height", "width", "channels"], "info": info}


def tau_features(
    cameras: Mapping[str, tuple[int, int]],
    tactile_shape: tuple[int, int, int] | None = (3, 24, 32),
    state_dim: int = 8,
    action_dim: int = 8,
    depth: Mapping[str, tuple[int, int]] | None = None,
    stage: bool = True,
) -> dict[str, dict]:
    """The τ feature schema (without the always-present index features, which the writer adds).

    cameras: name -> (height, width) of the stored video; tactile_shape: (3, H, W) float16 maps
    [normal, shear_x, shear_y] per fingertip, or None for a set without touch; depth: camera ->
    (height, width) of an optional uint16 depth map (stored as a parquet array, lossless).
    """
    features: dict[str, dict] = {}
    for name, (h, w) in cameras.items():
        # fps/codec are filled in by the writer, which knows them.
        features[f"observation.images.{name}"] = {
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
        }
    for name, (h, w) in (depth or {}).items():
        features[f"observation.depth.{name}"] = {"dtype": "uint16", "shape": [h, w], "names": ["height", "width"]}
    if tactile_shape is not None:
        if len(tactile_shape) != 3 or tactile_shape[0] != sensors.NUM_CHANNELS:
            raise SchemaError(
                f"tactile_shape must be (C, H, W) with C = {list(sensors.CHANNELS)}",
                key="tactile_shape",
                value=tuple(tactile_shape),
                expected=f"({sensors.NUM_CHANNELS}, H, W)",
            )
        for key in sensors.TACTILE_KEYS:
            features[key] = {
                "dtype": "float16",
                "shape": list(tactile_shape),
                "names": ["channels", "height", "width"],
                "info": {"channels": list(sensors.CHANNELS)},
            }
    features["observation.state"] = {"dtype": "float32", "shape": [state_dim], "names": None}
    features["action"] = {"dtype": "float32", "shape": [action_dim], "names": None}
    if stage:
        features["stage"] = {"dtype": "int64", "shape": [1], "names": None}
    return features


def feature_shape(feature: Mapping) -> tuple[int, ...]:
    return tuple(int(s) for s in feature["shape"])


def is_scalar(feature: Mapping) -> bool:
    return feature_shape(feature) in ((1,), ())


# ----------------------------------------------------------------------------- arrow conversion
def to_arrow(values: np.ndarray, feature: Mapping):
    """(T, *shape) numpy -> arrow column: scalars as plain values, arrays as nested fixed-size lists."""
    import pyarrow as pa

    if is_scalar(feature):
        return pa.array(values.reshape(len(values)))
    arr = pa.array(np.ascontiguousarray(values).reshape(-1))
    for dim in reversed(feature_shape(feature)):
        arr = pa.FixedSizeListArray.from_arrays(arr, dim)
    return arr


def from_arrow(column, feature: Mapping, *, file: Path, key: str) -> np.ndarray:
    """arrow column (any list nesting) -> numpy (T,) for scalars or (T, *shape), shape-checked."""
    import pyarrow as pa

    if feature["dtype"] == "string":
        return np.asarray(column.to_pylist(), dtype=object)
    if feature["dtype"] == "image":
        return _decode_images(column, file=file, key=key)
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n = len(arr)
    if arr.null_count:
        raise SchemaError("null values in a numeric column", file=file, key=key, value=arr.null_count)
    dims = []  # the stored shape of one row, one entry per list level
    while pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type) or pa.types.is_large_list(arr.type):
        dims.append(_list_size(arr, file=file, key=key))
        arr = arr.flatten()
    want = feature_shape(feature)
    stored = tuple(dims)
    if n and not (stored == want or (is_scalar(feature) and stored in ((), (1,)))):
        raise SchemaError(
            "column shape does not match the declared feature shape",
            file=file,
            key=key,
            value=f"{stored} per row",
            expected=list(feature["shape"]),
        )
    shape = () if is_scalar(feature) else want
    return arr.to_numpy(zero_copy_only=False).reshape((n, *shape))


def _list_size(arr, *, file: Path, key: str) -> int:
    """The length of every list at this nesting level (fixed-size, or variable with one common length)."""
    import pyarrow as pa

    if pa.types.is_fixed_size_list(arr.type):
        return int(arr.type.list_size)
    lengths = arr.value_lengths().to_numpy(zero_copy_only=False)
    if lengths.size and (lengths != lengths[0]).any():
        raise SchemaError(
            "rows of a list column differ in length",
            file=file,
            key=key,
            value=sorted(set(lengths.tolist()))[:4],
        )
    return int(lengths[0]) if lengths.size else 0


def _decode_images(column, *, file: Path, key: str) -> np.ndarray:
    """LeRobot "image" features: structs {bytes, path} of encoded PNG/JPEG -> uint8 (T, H, W, 3)."""
    import io

    from PIL import Image

    images = []
    for item in column.to_pylist():
        data = item.get("bytes") if isinstance(item, dict) else None
        if data is None:
            raise MissingStreamError("image without embedded bytes", file=file, key=key)
        images.append(np.asarray(Image.open(io.BytesIO(data)).convert("RGB")))
    return np.stack(images)


# ----------------------------------------------------------------------------- statistics layout
# LeRobot's per-feature statistics (meta/stats.json and the per-episode stats/... columns of
# meta/episodes): vectors per dimension, (C, H, W) maps and images per channel as (C, 1, 1).
QUANTILES = {"q01": 0.01, "q10": 0.10, "q50": 0.50, "q90": 0.90, "q99": 0.99}


def stat_units(values: np.ndarray, feature: Mapping) -> tuple[np.ndarray, tuple[int, ...]]:
    """(T, *shape) -> ((N, U) samples per stat unit, stat shape as LeRobot stores it)."""
    dtype = feature["dtype"]
    if dtype in ("video", "image"):  # (T, H, W, 3) -> per channel in [0, 1]
        return values.reshape(-1, values.shape[-1]) / 255.0, (values.shape[-1], 1, 1)
    if values.ndim == 1:  # scalar feature
        return values.reshape(-1, 1), (1,)
    if values.ndim == 2:  # vector (T, D)
        return values, (values.shape[1],)
    if values.ndim == 3:  # map (T, H, W): one unit
        return values.reshape(-1, 1), (1, 1)
    chans = values.shape[1]  # (T, C, H, W) -> per channel
    return np.moveaxis(values, 1, -1).reshape(-1, chans), (chans, 1, 1)


def numeric_keys(features: Mapping[str, Mapping]) -> list[str]:
    return [k for k, f in features.items() if f["dtype"] not in ("string", "video", "image")]


def episode_stats(arrays: Mapping[str, np.ndarray], features: Mapping[str, Mapping]) -> dict[str, dict]:
    """Exact stats of one in-memory episode (LeRobot's per-episode stats/... columns)."""
    out = {}
    for key, values in arrays.items():
        feat = features[key]
        if feat["dtype"] == "string":
            continue
        if feat["dtype"] in ("video", "image"):
            step = max(1, len(values) // 8)
            values = values[::step, ::4, ::4]  # a subsample is plenty for image stats
        units, shape = stat_units(np.asarray(values), feat)
        units = units.astype(np.float64)
        stats = {
            "min": units.min(0),
            "max": units.max(0),
            "mean": units.mean(0),
            "std": units.std(0),
            "count": np.array([len(values)]),
        }
        for name, q in QUANTILES.items():
            stats[name] = np.quantile(units, q, axis=0)
        out[key] = {k: (v if k == "count" else v.reshape(shape)) for k, v in stats.items()}
    return out


def expected_stat_shape(feature: Mapping) -> tuple[int, ...]:
    """The shape stats.json holds for a feature (see _units)."""
    shape = tuple(int(s) for s in feature["shape"])
    if feature["dtype"] in ("video", "image"):
        return (shape[-1], 1, 1)
    if shape in ((), (1,)):
        return (1,)
    return {1: shape, 2: (1, 1)}.get(len(shape), (shape[0], 1, 1))
