"""LeRobot v3.0 on-disk format: `schema` (layout, τ's features, arrow <-> numpy, stat shapes),
`writer` (the atomic `DatasetWriter` and what it may replace), `reader` (`LeRobotDataset`, any v3 set).

Layout (root/):
    meta/info.json                                  written LAST: its presence marks a complete set
    meta/stats.json                                 LeRobot per-feature stats (datamodules.stats)
    meta/tau_stats.json                             τ extras: tactile scales (datamodules.stats)
    meta/tau_dataset.json                           the writer's marker: "this program wrote it"
    meta/tasks.parquet                              index "task" (string) + column task_index
    meta/episodes/chunk-000/file-000.parquet        one row per episode
    data/chunk-{c:03d}/file-{f:03d}.parquet         many episodes per file, row groups of <= flush_mb
    videos/<key>/chunk-{c:03d}/file-{f:03d}.mp4     many episodes per file, concatenated in time

Tactile maps (float16 (3, H, W)) are parquet fixed-size-list columns, zstd, no dictionary: exact,
and measured smaller and faster to decode than FFV1 gray16le video (numbers in the README).
"""

from datamodules.format.reader import EpisodeInfo, LeRobotDataset
from datamodules.format.schema import (
    CODEBASE_VERSION,
    DATA_PATH,
    DEFAULT_FEATURES,
    EPISODES_PATH,
    VIDEO_PATH,
    tau_features,
    video_feature,
)
from datamodules.format.writer import DatasetWriter, WriterConfig, check_replaceable, why_not_replaceable

__all__ = [
    "CODEBASE_VERSION",
    "DATA_PATH",
    "DEFAULT_FEATURES",
    "EPISODES_PATH",
    "VIDEO_PATH",
    "DatasetWriter",
    "EpisodeInfo",
    "LeRobotDataset",
    "WriterConfig",
    "check_replaceable",
    "tau_features",
    "video_feature",
    "why_not_replaceable",
]
