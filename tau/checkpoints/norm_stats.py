"""Normalization statistics as openpi and LeRobot store them, and openpi's normalization.

openpi (`src/openpi/shared/normalize.py`, `src/openpi/transforms.py` `Normalize` / `Unnormalize`;
github.com/Physical-Intelligence/openpi):
- `assets/<asset_id>/norm_stats.json` = `{"norm_stats": {"state": {"mean", "std", "q01", "q99"},
  "actions": {...}}}` (per-dimension lists; q01/q99 may be null for mean/std-only stats).
- quantile (π0.5): `(x - q01) / (q99 - q01 + 1e-6) * 2 - 1`; inverse `(x + 1) / 2 * (q99 - q01 + 1e-6) + q01`
  on the stats' width, dims beyond it pass through.
- mean/std (π0): `(x - mean) / (std + 1e-6)`; inverse `x * (std + 1e-6) + mean` with the stats
  padded to x's width by mean 0 and std 1 (so padded dims come back scaled by 1 + 1e-6, as in openpi).
- The statistics cover the robot's real dims (they are computed before padding to 32).

LeRobot (`src/lerobot/processor/normalize_processor.py`; github.com/huggingface/lerobot) keeps them
as float32 tensors `<feature>.<stat>` in the policy processors' `*normalizer_processor.safetensors`.

Here statistics are plain data keyed by the data set's feature names, what the processor consumes:
`{"observation.state": {"mean": [...], "std": [...], "q01": [...], "q99": [...]}, "action": {...}}`
(openpi's `state` / `actions` are renamed on the way in and back on the way out).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from tau.checkpoints.errors import NormStatsDimError, NormStatsError

OPENPI_TO_FEATURE = {"state": "observation.state", "actions": "action"}
FEATURE_TO_OPENPI = {v: k for k, v in OPENPI_TO_FEATURE.items()}
STAT_NAMES = ("mean", "std", "q01", "q99")
REQUIRED_STATS = ("mean", "std")  # openpi's NormStats: q01 / q99 are optional
STAT_PAIRS = (("mean", "std"), ("q01", "q99"))  # at least one complete pair (τ's normalizer keeps q01 / q99 only)
NORMALIZATIONS = ("quantile", "mean_std")
EPS = 1e-6  # openpi's, in both normalizations
NORM_STATS_FILE = "norm_stats.json"

NormStats = dict[str, dict[str, list[float]]]


# ----------------------------------------------------------------------------- validation
def validate_norm_stats(stats: Mapping, source: str | Path = "norm stats") -> NormStats:
    """Plain, checked copy: every key has mean and std (+ optional q01, q99) of one finite width."""
    if not isinstance(stats, Mapping) or not stats:
        raise NormStatsError(f"{source}: expected a non-empty mapping of feature -> stats, got {type(stats).__name__}")
    out: NormStats = {}
    for key, entry in stats.items():
        if not isinstance(entry, Mapping):
            raise NormStatsError(f"{source}: stats[{key!r}] must be a mapping of stat -> list, got {entry!r:.80}")
        complete = [pair for pair in STAT_PAIRS if all(entry.get(name) is not None for name in pair)]
        if not complete:
            missing = [name for name in REQUIRED_STATS if entry.get(name) is None]
            raise NormStatsError(
                f"{source}: stats[{key!r}] lacks {missing} (openpi's NormStats needs mean and std; "
                "a quantile normalizer alone needs q01 and q99)"
            )
        values = {
            name: _vector(entry[name], f"{source}: stats[{key!r}][{name!r}]")
            for name in STAT_NAMES
            if entry.get(name) is not None
        }
        widths = {name: len(v) for name, v in values.items()}
        if len(set(widths.values())) != 1:
            raise NormStatsError(f"{source}: stats[{key!r}] have different widths {widths}")
        out[str(key)] = values
    return out


def _vector(values, where: str) -> list[float]:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise NormStatsError(f"{where}: expected a non-empty list of numbers, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise NormStatsError(f"{where}: non-finite value at index {int(np.flatnonzero(~np.isfinite(array))[0])}")
    return [float(v) for v in array]


def stats_width(stats: NormStats, key: str) -> int:
    return len(next(iter(stats[key].values())))


def check_norm_stats_dims(stats: NormStats, dims: Mapping[str, int], source: str | Path = "norm stats") -> None:
    """Raise NormStatsDimError naming the key unless every data dim equals the stats' width for it."""
    for key, dim in dims.items():
        if key not in stats:
            raise NormStatsDimError(
                f"{source}: no statistics for {key!r} (have {sorted(stats)}); the data has {dim} dims"
            )
        width = stats_width(stats, key)
        if width != int(dim):
            raise NormStatsDimError(
                f"{source}: statistics for {key!r} have {width} dims but the data has {int(dim)}: "
                "these stats were computed for another robot or another data set"
            )


# ----------------------------------------------------------------------------- openpi files
def read_openpi_norm_stats(path: str | Path) -> NormStats:
    """openpi's norm_stats.json (a file, or a directory holding one) -> stats keyed by feature name."""
    file = Path(path)
    file = file / NORM_STATS_FILE if file.is_dir() else file
    try:
        data = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise NormStatsError(f"{file}: cannot read openpi norm stats ({err})") from err
    if not isinstance(data, Mapping) or not isinstance(data.get("norm_stats"), Mapping):
        raise NormStatsError(f"{file}: expected {{'norm_stats': {{key: {{mean, std, q01, q99}}}}}} (openpi's format)")
    renamed = {OPENPI_TO_FEATURE.get(k, k): v for k, v in data["norm_stats"].items()}
    return validate_norm_stats(renamed, file)


def write_openpi_norm_stats(directory: str | Path, stats: NormStats) -> Path:
    """Write `<directory>/norm_stats.json` in openpi's format (atomically); returns the file."""
    stats = validate_norm_stats(stats)
    lacking = sorted(k for k, e in stats.items() if "mean" not in e or "std" not in e)
    if lacking:
        raise NormStatsError(f"openpi's norm_stats.json needs mean and std; {lacking} have q01 / q99 only")
    payload = {"norm_stats": {FEATURE_TO_OPENPI.get(k, k): _openpi_entry(v) for k, v in stats.items()}}
    file = Path(directory) / NORM_STATS_FILE
    write_text_atomic(file, json.dumps(payload, indent=2))
    return file


def _openpi_entry(entry: Mapping[str, list[float]]) -> dict:
    return {name: entry.get(name) for name in STAT_NAMES}  # q01 / q99 null when absent, like openpi


def find_openpi_assets(checkpoint_dir: str | Path) -> dict[str, Path]:
    """asset_id -> norm_stats.json under `<checkpoint_dir>/assets/`."""
    assets = Path(checkpoint_dir) / "assets"
    if not assets.is_dir():
        return {}
    return {f.parent.relative_to(assets).as_posix(): f for f in sorted(assets.rglob(NORM_STATS_FILE))}


# ----------------------------------------------------------------------------- LeRobot files
LEROBOT_STATS_GLOB = "*normalizer_processor.safetensors"
LEROBOT_STATS_FILES = {  # LeRobot's processor pipelines: the normalizer's step index per policy
    "pi05": ("policy_preprocessor_step_3_normalizer_processor.safetensors",),
    "pi0": ("policy_preprocessor_step_6_normalizer_processor.safetensors",),
}
LEROBOT_UNNORMALIZER_FILE = "policy_postprocessor_step_0_unnormalizer_processor.safetensors"


def read_lerobot_norm_stats(checkpoint_dir: str | Path) -> NormStats | None:
    """Stats from the policy preprocessor's normalizer state (`<feature>.<stat>` tensors), or None."""
    files = sorted(Path(checkpoint_dir).glob(LEROBOT_STATS_GLOB))
    pre = [f for f in files if f.name.startswith("policy_preprocessor")] or files
    if not pre:
        return None
    stats: dict[str, dict[str, list[float]]] = {}
    with safe_open(str(pre[0]), framework="pt") as f:
        for name in f.keys():  # noqa: SIM118 - safe_open is not a mapping
            feature, _, stat = name.rpartition(".")
            if stat in STAT_NAMES and feature:
                stats.setdefault(feature, {})[stat] = f.get_tensor(name).double().reshape(-1).tolist()
    return validate_norm_stats(stats, pre[0]) if stats else None


def write_lerobot_norm_stats(checkpoint_dir: str | Path, stats: NormStats, arch: str) -> list[Path]:
    """LeRobot's normalizer and unnormalizer state files (float32 `<feature>.<stat>` tensors)."""
    stats = validate_norm_stats(stats)
    tensors = {
        f"{feature}.{stat}": torch.tensor(values, dtype=torch.float32)
        for feature, entry in stats.items()
        for stat, values in entry.items()
    }
    paths = [Path(checkpoint_dir) / name for name in (*LEROBOT_STATS_FILES[arch], LEROBOT_UNNORMALIZER_FILE)]
    for path in paths:
        save_file(tensors, str(path))
    return paths


# ----------------------------------------------------------------------------- normalization
def normalize(x, entry: Mapping[str, list[float]], mode: str = "quantile"):
    """openpi's Normalize on the last dim of x (numpy or torch); stats cut to x's width."""
    width = x.shape[-1]
    if mode == "quantile":
        q01, q99 = _stat(entry, "q01", x)[..., :width], _stat(entry, "q99", x)[..., :width]
        return (x - q01) / (q99 - q01 + EPS) * 2.0 - 1.0
    _check_mode(mode)
    mean, std = _stat(entry, "mean", x)[..., :width], _stat(entry, "std", x)[..., :width]
    return (x - mean) / (std + EPS)


def unnormalize(x, entry: Mapping[str, list[float]], mode: str = "quantile"):
    """openpi's Unnormalize: the stats' width is mapped back, dims beyond it pass through."""
    dim = len(next(iter(entry.values())))
    cat = torch.cat if isinstance(x, torch.Tensor) else np.concatenate
    if mode == "mean_std":
        mean = _padded(_stat(entry, "mean", x), x.shape[-1], 0.0)
        std = _padded(_stat(entry, "std", x), x.shape[-1], 1.0)
        return x * (std + EPS) + mean
    _check_mode(mode)
    head, tail = x[..., :dim], x[..., dim:]
    q01, q99 = _stat(entry, "q01", x), _stat(entry, "q99", x)
    restored = (head + 1.0) / 2.0 * (q99 - q01 + EPS) + q01
    return cat([restored, tail], -1) if tail.shape[-1] else restored


def _padded(values, width: int, fill: float):
    """Stats vector padded with `fill` to `width` (openpi's `pad_to_dim`); unchanged when wide enough."""
    pad = max(width - values.shape[-1], 0)
    if isinstance(values, torch.Tensor):
        return torch.nn.functional.pad(values, (0, pad), value=fill)
    return np.pad(values, (0, pad), constant_values=fill)


def _stat(entry: Mapping[str, list[float]], name: str, like):
    if entry.get(name) is None:
        raise NormStatsError(f"{name} statistics are required for this normalization but are absent")
    if isinstance(like, torch.Tensor):
        return torch.tensor(entry[name], dtype=like.dtype, device=like.device)
    return np.asarray(entry[name], dtype=np.float64)  # numpy promotes as openpi's float64 NormStats do


def _check_mode(mode: str) -> None:
    if mode not in NORMALIZATIONS:
        raise NormStatsError(f"normalization {mode!r}; expected one of {NORMALIZATIONS}")


# ----------------------------------------------------------------------------- files
def write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def stats_summary(stats: NormStats | None) -> str:
    if not stats:
        return "none"
    parts = []
    for key, entry in stats.items():
        kinds = "+".join(name for name in STAT_NAMES if name in entry)
        spread = max((abs(v) for v in entry.get("std", [])), default=math.nan)
        parts.append(f"{key}: {stats_width(stats, key)} dims ({kinds}, max std {spread:.3g})")
    return "; ".join(parts)
