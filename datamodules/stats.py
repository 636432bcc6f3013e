"""Data-set statistics, computed streaming (one bounded chunk in memory at a time), validated on load.

Two files beside the data (or in a run directory, see `TacAuraDataModule`):
- meta/stats.json (LeRobot convention, whole data set): per feature min, max, mean, std, count,
  q01, q10, q50, q90, q99. Vectors get per-dimension stats; (C, H, W) maps (tactile) and images
  get per-channel stats of shape (C, 1, 1) (images divided by 255), so LeRobot tools accept them.
- meta/tau_stats.json (τ): the tactile scales. Pooled over the sensors (same sensor model, keeps the
  fingers comparable), over contact pixels (normal > contact_threshold, raw units; default 1e-3),
  no mean subtraction (signed shear, and zero = no contact stays zero):
  * `tactile_scale` (per channel): normal -> q99 of normal; shear_x / shear_y -> q99 of |shear_x| /
    |shear_y|, each on its own (`shear_norm=per_channel`; this rescales x and y differently, so it
    rotates the shear direction);
  * `tactile_scale_shared_shear`: normal as above; both shear channels -> q99 of the shear magnitude
    sqrt(shear_x² + shear_y²) (`shear_norm=shared`, the default: the paper's "separately normalized
    single-channel normal and two-channel shear maps", Sec. 3.1, normalizes the normal map and the
    2-channel shear map as two units; one scale keeps the shear direction).
  A channel without contact pixels falls back to q99 of |x| over all pixels, and to 1.0 if that is 0.
  c̄ of Eq. 8 is not here: it depends on the model's tactile resolution and the training split, so
  the DataModule computes it on the maps the model sees (`TacAuraDataModule.cbar`).
Quantiles are streaming: pass 1 gathers count/sum/sumsq/min/max and log-spaced histograms of the
tactile contact values; pass 2 bins every unit into `num_bins` linear bins between its min and max
(quantile error <= (max - min) / num_bins). Both passes read the table by row group (bounded memory).

Loaded statistics are validated (`check_stats`, `check_tau_stats`, `Normalizer`): finite values,
q99 >= q01, scales > 0, shapes matching the features; every error names the file and the key.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datamodules.errors import NonFiniteError, StatsMismatchError
from datamodules.format.io import write_json
from datamodules.format.schema import (  # noqa: F401 (episode_stats: kept importable from here)
    QUANTILES,
    episode_stats,
    expected_stat_shape,
    numeric_keys,
    stat_units,
)
from tau import sensors

# the two functions stay importable from here
from tau.sensors import normalize_tactile, tactile_change_norm  # noqa: F401

NORM_KEYS = ("observation.state", "action")
TAU_STATS_VERSION = 2  # 2: shared shear scale; c̄ moved to the DataModule (model resolution, train split)
_LOG_LO, _LOG_HI, _LOG_PER_DECADE = -8.0, 8.0, 400  # |x| in [1e-8, 1e8], ~0.6 % relative bins


@dataclass(frozen=True)
class StatsConfig:
    """Args:
    contact_threshold: a tactile pixel is "in contact" when its normal value exceeds this (raw units).
    tactile_quantile: the quantile of contact values used as the tactile scales.
    num_bins: linear histogram bins per unit for the q01..q99 stats.
    image_frames_per_episode: frames decoded per episode and camera for the image stats.
    chunk_mb: rows read at once are bounded by the row groups and by about this much data.
    """

    contact_threshold: float = 1e-3
    tactile_quantile: float = 0.99
    num_bins: int = 4096
    image_frames_per_episode: int = 8
    chunk_mb: float = 64.0

    def __post_init__(self) -> None:
        if not self.contact_threshold >= 0:
            raise ValueError(f"StatsConfig.contact_threshold={self.contact_threshold}; expected >= 0")
        if not 0 < self.tactile_quantile <= 1:
            raise ValueError(f"StatsConfig.tactile_quantile={self.tactile_quantile}; expected in (0, 1]")
        if self.num_bins < 16:
            raise ValueError(f"StatsConfig.num_bins={self.num_bins}; expected >= 16")
        if self.image_frames_per_episode < 1:
            raise ValueError(f"StatsConfig.image_frames_per_episode={self.image_frames_per_episode}; expected >= 1")
        if not self.chunk_mb > 0:
            raise ValueError(f"StatsConfig.chunk_mb={self.chunk_mb}; expected > 0")


# ----------------------------------------------------------------------------- accumulators
class _Moments:
    """count / sum / sumsq / min / max per unit, merged chunk by chunk (float64)."""

    def __init__(self) -> None:
        self.n = 0
        self.frames = 0
        self.sum = self.sumsq = self.min = self.max = None
        self.shape: tuple[int, ...] = ()

    def add(self, units: np.ndarray, frames: int, shape: tuple[int, ...]) -> None:
        self.frames += frames
        if not len(units):
            return
        units = units.astype(np.float64, copy=False)
        s, s2 = units.sum(0), np.square(units).sum(0)
        lo, hi = units.min(0), units.max(0)
        if self.sum is None:
            self.sum, self.sumsq, self.min, self.max, self.shape = s, s2, lo, hi, shape
        else:
            self.sum, self.sumsq = self.sum + s, self.sumsq + s2
            self.min, self.max = np.minimum(self.min, lo), np.maximum(self.max, hi)
        self.n += len(units)

    def mean_std(self) -> tuple[np.ndarray, np.ndarray]:
        mean = self.sum / self.n
        var = np.maximum(self.sumsq / self.n - mean**2, 0.0)
        return mean, np.sqrt(var)


class _LinearHist:
    """Per-unit histograms over [min, max] with B bins -> quantiles within one bin width."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray, bins: int) -> None:
        self.lo, self.bins = lo, bins
        self.width = np.where(hi > lo, (hi - lo) / bins, 1.0)
        self.counts = np.zeros((len(lo), bins), dtype=np.int64)

    def add(self, units: np.ndarray) -> None:
        idx = np.clip(((units - self.lo) / self.width).astype(np.int64), 0, self.bins - 1)  # (N, U)
        flat = (idx + np.arange(units.shape[1]) * self.bins).reshape(-1)
        self.counts += np.bincount(flat, minlength=self.counts.size).reshape(self.counts.shape)

    def quantile(self, q: float) -> np.ndarray:
        return np.array(
            [
                _hist_quantile(c, self.lo[u] + self.width[u] * np.arange(self.bins + 1), q)
                for u, c in enumerate(self.counts)
            ]
        )


def _hist_quantile(counts: np.ndarray, edges: np.ndarray, q: float) -> float:
    """Quantile of histogrammed data, linear inside the bin (edges: len(counts) + 1)."""
    total = counts.sum()
    if total == 0:
        return float("nan")
    cdf = np.cumsum(counts)
    target = q * total
    b = int(np.searchsorted(cdf, target, side="left"))
    b = min(b, len(counts) - 1)
    before = cdf[b] - counts[b]
    frac = 0.0 if counts[b] == 0 else (target - before) / counts[b]
    return float(edges[b] + frac * (edges[b + 1] - edges[b]))


class _LogHist:
    """Histogram of |x| on log-spaced bins plus a zero bucket: range-free, relative accuracy ~0.6%."""

    def __init__(self) -> None:
        self.bins = int((_LOG_HI - _LOG_LO) * _LOG_PER_DECADE)
        self.counts = np.zeros(self.bins + 1, dtype=np.int64)  # [0] = exact zeros / below 1e-8

    def add(self, values: np.ndarray) -> None:
        mag = np.abs(values.astype(np.float64, copy=False)).reshape(-1)
        pos = mag[mag >= 10.0**_LOG_LO]
        self.counts[0] += mag.size - pos.size
        idx = np.clip(((np.log10(pos) - _LOG_LO) * _LOG_PER_DECADE).astype(np.int64), 0, self.bins - 1)
        self.counts[1:] += np.bincount(idx, minlength=self.bins)

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def quantile(self, q: float) -> float:
        edges = np.concatenate([[0.0], 10.0 ** (_LOG_LO + np.arange(self.bins + 1) / _LOG_PER_DECADE)])
        return _hist_quantile(self.counts, edges, q)


# ----------------------------------------------------------------------------- tactile scales
class _TactileScales:
    """Pass 1: contact-pixel histograms per channel and of the shear magnitude, pooled over sensors."""

    def __init__(self, threshold: float) -> None:
        self.threshold = threshold
        self.contact = [_LogHist() for _ in sensors.CHANNELS]
        self.everything = [_LogHist() for _ in sensors.CHANNELS]
        self.shear_contact, self.shear_everything = _LogHist(), _LogHist()

    def add(self, maps: np.ndarray) -> None:  # (T, C, H, W)
        maps = maps.astype(np.float32, copy=False)
        mask = maps[:, sensors.CHANNELS.index("normal")] > self.threshold  # (T, H, W)
        some = slice(None, None, max(1, len(maps) // 8))
        for c in range(len(sensors.CHANNELS)):
            self.contact[c].add(maps[:, c][mask])
            self.everything[c].add(maps[some, c])
        magnitude = np.sqrt(np.square(maps[:, list(sensors.SHEAR_CHANNELS)]).sum(axis=1))  # (T, H, W)
        self.shear_contact.add(magnitude[mask])
        self.shear_everything.add(magnitude[some])

    @staticmethod
    def _scale(contact: _LogHist, everything: _LogHist, q: float) -> float:
        scale = contact.quantile(q) if contact.total else everything.quantile(q)
        return scale if np.isfinite(scale) and scale > 0 else 1.0

    def scales(self, q: float) -> tuple[list[float], list[float], int]:
        """(per-channel scales, scales with one shared shear scale, contact pixels)."""
        per = [self._scale(c, e, q) for c, e in zip(self.contact, self.everything)]
        shared = list(per)
        for c in sensors.SHEAR_CHANNELS:
            shared[c] = self._scale(self.shear_contact, self.shear_everything, q)
        return per, shared, self.contact[sensors.CHANNELS.index("normal")].total


def tactile_scales(tau_stats: Mapping, shear_norm: str, file: str | Path | None = None) -> list[float]:
    """The three scales a run divides the tactile channels by, for `shear_norm` (shared | per_channel)."""
    if shear_norm not in sensors.SHEAR_NORMS:
        raise ValueError(f"shear_norm={shear_norm!r}; expected one of {sensors.SHEAR_NORMS}")
    key = "tactile_scale_shared_shear" if shear_norm == "shared" else "tactile_scale"
    values = tau_stats.get(key)
    _check_scale_list(values, key, file)
    return [float(v) for v in values]


# ----------------------------------------------------------------------------- the two passes
def compute_stats(dataset, config: StatsConfig | None = None, progress: bool = False) -> tuple[dict, dict]:
    """Stream over the episodes of a LeRobotDataset -> (stats.json dict, tau_stats.json dict)."""
    config = config or StatsConfig()
    features = dataset.features
    numeric = numeric_keys(features)
    tactile = [k for k in sensors.TACTILE_KEYS if k in features]
    moments = {k: _Moments() for k in numeric + dataset.video_keys}
    image_hist = {k: np.zeros((3, 256), dtype=np.int64) for k in dataset.video_keys}
    scales_acc = _TactileScales(config.contact_threshold)
    rows = _chunk_rows(features, numeric, config)
    for ep in _progress(range(dataset.num_episodes), progress, "stats pass 1/2"):
        for _, arrays in dataset.episode_chunks(ep, numeric, validate=True, max_rows=rows):  # NaN/inf, timestamps
            for key in numeric:
                units, shape = stat_units(arrays[key], features[key])
                moments[key].add(units, len(arrays[key]), shape)
            for key in tactile:
                scales_acc.add(arrays[key])
        _image_moments(dataset, ep, moments, image_hist, config)
    hists = {k: _LinearHist(moments[k].min, moments[k].max, config.num_bins) for k in numeric}
    for ep in _progress(range(dataset.num_episodes), progress, "stats pass 2/2"):
        for _, arrays in dataset.episode_chunks(ep, numeric, validate=False, max_rows=rows):
            for key in numeric:
                hists[key].add(stat_units(arrays[key], features[key])[0].astype(np.float64))
    stats = {k: _finish(moments[k], hists[k].quantile) for k in numeric}
    stats.update({k: _finish(moments[k], _uint8_quantile(image_hist[k])) for k in dataset.video_keys})
    return stats, _tau_stats(dataset, config, tactile, scales_acc)


def _chunk_rows(features: Mapping[str, Mapping], keys: Sequence[str], config: StatsConfig) -> int:
    row_bytes = sum(8 * int(np.prod(features[k]["shape"])) for k in keys)  # float64 units
    return max(1, int(config.chunk_mb * 1e6) // max(row_bytes, 1))


def _progress(items, enabled: bool, desc: str):
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc)


def _image_moments(dataset, ep, moments, image_hist, config) -> None:
    length = dataset.episodes[ep].length
    pick = np.unique(np.linspace(0, length - 1, min(length, config.image_frames_per_episode)).astype(int))
    for key in dataset.video_keys:
        frames = dataset.video_frames(ep, key, pick)  # (n, H, W, 3) uint8
        moments[key].add(frames.reshape(-1, 3) / 255.0, len(pick), (3, 1, 1))
        for c in range(3):
            image_hist[key][c] += np.bincount(frames[..., c].reshape(-1), minlength=256)


def _uint8_quantile(hist: np.ndarray):
    edges = np.arange(257) / 255.0

    def quantile(q: float) -> np.ndarray:
        return np.array([_hist_quantile(h, edges, q) for h in hist])

    return quantile


def _finish(m: _Moments, quantile) -> dict[str, list]:
    mean, std = m.mean_std()
    out = {"min": m.min, "max": m.max, "mean": mean, "std": std}
    out.update({name: quantile(q) for name, q in QUANTILES.items()})
    stats = {k: np.asarray(v, dtype=np.float64).reshape(m.shape).tolist() for k, v in out.items()}
    stats["count"] = [int(m.frames)]
    return stats


def _tau_stats(dataset, config: StatsConfig, tactile: list[str], scales_acc: _TactileScales) -> dict:
    per, shared, contact_pixels = scales_acc.scales(config.tactile_quantile) if tactile else (None, None, 0)
    q = f"q{round(config.tactile_quantile * 100)}"
    return {
        "version": TAU_STATS_VERSION,
        "num_episodes": dataset.num_episodes,
        "num_frames": dataset.num_frames,
        "tactile_keys": tactile,
        "tactile_shape": list(dataset.features[tactile[0]]["shape"]) if tactile else None,
        "tactile_channels": list(sensors.CHANNELS),
        "tactile_scale": per,
        "tactile_scale_shared_shear": shared,
        "tactile_scale_method": f"{q} over contact pixels (normal > contact_threshold), pooled over the sensors: "
        "tactile_scale = normal, |shear_x|, |shear_y| each; tactile_scale_shared_shear = normal, and the shear "
        "magnitude sqrt(shear_x^2 + shear_y^2) for both shear channels",
        "contact_threshold": config.contact_threshold,
        "contact_pixels": int(contact_pixels),
    }


class StatsMetaWriter:
    """The writer's `meta_writer`: stats.json and tau_stats.json of the finished (temporary) set."""

    def __init__(self, config: StatsConfig | None = None) -> None:
        self.config = config or StatsConfig()

    def __call__(self, dataset) -> dict[str, dict]:
        stats, tau = compute_stats(dataset, self.config)
        return {"stats.json": stats, "tau_stats.json": tau}


def write_stats(directory: str | Path, stats: Mapping, tau_stats: Mapping) -> tuple[Path, Path]:
    """stats.json and tau_stats.json into `directory` (a data set's meta/ or a run's stats dir)."""
    directory = Path(directory)
    paths = directory / "stats.json", directory / "tau_stats.json"
    write_json(paths[0], stats)
    write_json(paths[1], tau_stats)
    return paths


# ----------------------------------------------------------------------------- action chunks
def action_chunk_stats(
    dataset,
    episodes: Sequence[int],
    horizon: int,
    delta_dims: Sequence[bool],
    config: StatsConfig | None = None,
    state_key: str = NORM_KEYS[0],
    action_key: str = NORM_KEYS[1],
) -> dict[str, list]:
    """Stats (stats.json fields) of the action chunk entries a[t+h] - mask * s[t], h < H, t+h < T.

    The statistics of delta actions (`action_mode=delta`): dims where delta_dims is True are relative to
    the state at the chunk's first frame (openpi's DeltaActions), the others absolute. Only the chunk
    entries inside the episode count (the padded ones are masked out of the loss).
    """
    config = config or StatsConfig()
    mask = np.asarray(delta_dims, dtype=bool)
    moments = _Moments()
    for chunk in _action_chunks(dataset, episodes, horizon, mask, state_key, action_key):
        moments.add(chunk, 0, (mask.size,))
    moments.frames = sum(dataset.episodes[e].length for e in episodes)
    hist = _LinearHist(moments.min, moments.max, config.num_bins)
    for chunk in _action_chunks(dataset, episodes, horizon, mask, state_key, action_key):
        hist.add(chunk)
    return _finish(moments, hist.quantile)


def _action_chunks(dataset, episodes, horizon, mask, state_key, action_key):
    """Per episode: (N, A) float64 entries a[t+h] - mask * s[t] over valid (t, h)."""
    for ep in episodes:
        data = dataset.episode_frames(ep, [state_key, action_key], validate=False)
        state, action = data[state_key].astype(np.float64), data[action_key].astype(np.float64)  # (T, A)
        if state.shape[1] != mask.size or action.shape[1] != mask.size:
            raise StatsMismatchError(
                "delta actions need state and action of the mask's width",
                key=action_key,
                episode=ep,
                value=(state.shape[1], action.shape[1]),
                expected=mask.size,
            )
        for h in range(min(horizon, len(action))):
            yield action[h:] - mask * state[: len(action) - h]


# ----------------------------------------------------------------------------- validation on load
def _check_scale_list(values, key: str, file) -> None:
    if values is None or len(values) != len(sensors.CHANNELS):
        raise StatsMismatchError(
            "tactile scales must hold one scale per channel",
            file=file,
            key=key,
            value=values,
            expected=list(sensors.CHANNELS),
        )
    bad = [v for v in values if v is None or not np.isfinite(float(v)) or float(v) <= 0]
    if bad:
        raise StatsMismatchError(
            "tactile scales must be finite and > 0 (a 0 scale divides by zero)",
            file=file,
            key=key,
            value=list(values),
            expected="finite values > 0",
        )


def check_stats(
    stats: Mapping | None, features: Mapping[str, Mapping], keys: Sequence[str], file: str | Path | None = None
) -> None:
    """Raise StatsMismatchError unless stats has every key, with the shape its feature implies,
    finite values, std >= 0 and q01 <= q99."""
    if stats is None:
        raise StatsMismatchError("statistics file missing (run `python -m datamodules.stats ROOT`)", file=file)
    for key in keys:
        if key not in stats:
            raise StatsMismatchError("statistics lack a feature", file=file, key=key, expected=sorted(features))
        want = expected_stat_shape(features[key])
        for name in ("mean", "std", "q01", "q99"):
            if name not in stats[key]:
                raise StatsMismatchError("statistics lack a field", file=file, key=f"{key}/{name}")
            values = np.asarray(stats[key][name], dtype=np.float64)
            if values.shape != want:
                raise StatsMismatchError(
                    "statistics shape does not match the feature",
                    file=file,
                    key=f"{key}/{name}",
                    value=values.shape,
                    expected=want,
                )
            if not np.isfinite(values).all():
                raise StatsMismatchError("non-finite statistics", file=file, key=f"{key}/{name}", value=values)
        if (np.asarray(stats[key]["std"]) < 0).any():
            raise StatsMismatchError("negative std", file=file, key=f"{key}/std", value=stats[key]["std"])
        if (np.asarray(stats[key]["q99"]) < np.asarray(stats[key]["q01"])).any():
            raise StatsMismatchError(
                "q99 below q01", file=file, key=f"{key}/q99", value=stats[key]["q99"], expected=">= q01"
            )


def check_tau_stats(
    tau: Mapping | None, features: Mapping[str, Mapping], shear_norm: str, file: str | Path | None = None
) -> None:
    """Raise StatsMismatchError unless tau_stats.json matches the tactile maps and holds the scales
    `shear_norm` uses, finite and > 0."""
    hint = "recompute with `python -m datamodules.stats ROOT`"
    if tau is None:
        raise StatsMismatchError(f"tau_stats.json missing ({hint})", file=file)
    shape = list(features[sensors.TACTILE_KEYS[0]]["shape"])
    if list(tau.get("tactile_shape") or []) != shape:
        raise StatsMismatchError(
            "tau_stats tactile_shape does not match the data",
            file=file,
            key="tactile_shape",
            value=tau.get("tactile_shape"),
            expected=shape,
        )
    _check_scale_list(tau.get("tactile_scale"), "tactile_scale", file)
    if shear_norm == "shared" and "tactile_scale_shared_shear" not in tau:
        raise StatsMismatchError(
            f"tau_stats.json predates the shared shear scale ({hint})",
            file=file,
            key="tactile_scale_shared_shear",
            expected=f"version {TAU_STATS_VERSION}",
        )
    tactile_scales(tau, shear_norm, file)


# ----------------------------------------------------------------------------- normalizer
class Normalizer:
    """π0.5 quantile normalization of state and action: (x - q01) / (q99 - q01 + eps) * 2 - 1.

    Built from the data set's stats.json; the processor keeps `to_dict()` in the checkpoint and
    unnormalizes actions at inference. Every call checks the last dim against the stats; the stats
    are validated here (finite, q99 >= q01), naming `file` and the key.
    """

    def __init__(
        self,
        stats: Mapping[str, Mapping[str, Sequence[float]]],
        keys: Sequence[str] = NORM_KEYS,
        eps: float = 1e-6,
        file: str | Path | None = None,
    ) -> None:
        if not (np.isfinite(eps) and eps > 0):
            raise StatsMismatchError("normalization eps must be finite and > 0", file=file, key="eps", value=eps)
        self.eps = float(eps)
        self.q01: dict[str, np.ndarray] = {}
        self.q99: dict[str, np.ndarray] = {}
        for key in keys:
            if key not in stats or "q01" not in stats[key] or "q99" not in stats[key]:
                raise StatsMismatchError(
                    "stats lack q01/q99 for a normalized key",
                    file=file,
                    key=key,
                    expected=f"stats[{key!r}] with q01 and q99",
                )
            self.q01[key] = np.asarray(stats[key]["q01"], dtype=np.float32).reshape(-1)
            self.q99[key] = np.asarray(stats[key]["q99"], dtype=np.float32).reshape(-1)
            if self.q01[key].shape != self.q99[key].shape:
                raise StatsMismatchError(
                    "q01 and q99 differ in length",
                    file=file,
                    key=key,
                    value=self.q01[key].shape,
                    expected=self.q99[key].shape,
                )
            if not (np.isfinite(self.q01[key]).all() and np.isfinite(self.q99[key]).all()):
                raise NonFiniteError("non-finite q01/q99 in stats", file=file, key=key)
            if (self.q99[key] < self.q01[key]).any():
                raise StatsMismatchError("q99 below q01", file=file, key=f"{key}/q99", expected=">= q01")

    @classmethod
    def from_dict(cls, state: Mapping) -> Normalizer:
        return cls(state["stats"], keys=list(state["stats"]), eps=float(state["eps"]))

    def to_dict(self) -> dict:
        stats = {k: {"q01": self.q01[k].tolist(), "q99": self.q99[k].tolist()} for k in self.q01}
        return {"stats": stats, "eps": self.eps}

    def dim(self, key: str) -> int:
        return int(self.q01[key].shape[0])

    def check_dim(self, key: str, dim: int, file: str | Path | None = None) -> None:
        if key not in self.q01:
            raise StatsMismatchError("no normalization stats for key", key=key, expected=sorted(self.q01), file=file)
        if int(dim) != self.dim(key):
            raise StatsMismatchError(
                "stats dimension does not match the data",
                key=key,
                file=file,
                value=f"data dim {int(dim)}",
                expected=f"stats dim {self.dim(key)}",
            )

    def _params(self, key: str, x):
        self.check_dim(key, x.shape[-1])
        lo, hi = self.q01[key], self.q99[key]
        if hasattr(x, "pow"):  # torch
            import torch

            lo = torch.as_tensor(lo, device=x.device, dtype=x.dtype)
            hi = torch.as_tensor(hi, device=x.device, dtype=x.dtype)
        return lo, hi

    def normalize(self, key: str, x):
        lo, hi = self._params(key, x)
        return (x - lo) / (hi - lo + self.eps) * 2 - 1

    def unnormalize(self, key: str, x):
        lo, hi = self._params(key, x)
        return (x + 1) / 2 * (hi - lo + self.eps) + lo


# ----------------------------------------------------------------------------- CLI
def main(argv: Sequence[str] | None = None) -> int:
    """python -m datamodules.stats DIR [--out OUT]: (re)compute stats.json + tau_stats.json of any v3
    data set, into DIR/meta (asked for explicitly here) or into OUT."""
    import argparse

    from datamodules.format.reader import LeRobotDataset

    parser = argparse.ArgumentParser(prog="python -m datamodules.stats", description=main.__doc__)
    parser.add_argument("root")
    parser.add_argument("--out", default=None, help="write the two files here instead of ROOT/meta")
    parser.add_argument("--contact-threshold", type=float, default=StatsConfig.contact_threshold)
    args = parser.parse_args(argv)
    config = StatsConfig(contact_threshold=args.contact_threshold)
    dataset = LeRobotDataset(args.root)
    out = Path(args.out) if args.out else Path(args.root) / "meta"
    paths = write_stats(out, *compute_stats(dataset, config, progress=True))
    print(f"wrote {paths[0]} and {paths[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
