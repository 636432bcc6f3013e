"""τ data: LeRobot v3 data sets (format, stats), the τ DataModule, the synthetic simulator, and
stream conversion (raw, sync, convert).

Public names are imported lazily so `import datamodules` stays cheap (no torch/pyarrow/av).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "DatasetWriter": "datamodules.format",
    "LeRobotDataset": "datamodules.format",
    "WriterConfig": "datamodules.format",
    "EpisodeInfo": "datamodules.format",
    "tau_features": "datamodules.format",
    "VideoConfig": "datamodules.video",
    "Normalizer": "datamodules.stats",
    "StatsConfig": "datamodules.stats",
    "StatsMetaWriter": "datamodules.stats",
    "compute_stats": "datamodules.stats",
    "tactile_change_norm": "tau.sensors",
    "normalize_tactile": "tau.sensors",
    "TacAuraDataModule": "datamodules.datamodule",
    "TacAuraDataConfig": "datamodules.datamodule",
    "TacAuraDataset": "datamodules.datamodule",
    "split_episodes": "datamodules.datamodule",
    "DataError": "datamodules.errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'datamodules' has no attribute {name!r}")
