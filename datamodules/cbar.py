"""c̄ of Eq. 8 on the maps the model sees, and the up-front check of the episodes a run reads.

Eq. 8 weights each offset by ‖T(t+Δk) − T(t)‖ / (c̄ + δ). The SSL branch computes the numerator on
the batch's tactile maps, i.e. normalized and resized with padding to the model's tactile resolution
Rt (`tau.processor.Processor.tactile`). c̄ is computed here with the same processor and the same
`tau.sensors.tactile_change_norm`, over every valid (t, t+Δ) pair of the training episodes and both
sensors, so that the ratio is the paper's ratio: its mean over the training set is 1 for every Δ
(per-offset c̄), whatever Rt. (c̄ on the native maps against w on resized, zero-padded ones made
the ratio depend on Rt: about 0.87x at the default sizes.)

Computed without materializing the resized maps: the processor's resize with padding is linear
and separable, R(Δ) = R_y Δ R_xᵀ per channel (zero rows and columns for the pad), so
‖R(Δ)‖² = Σ (G_y Δ G_x) ⊙ Δ with the small Gram matrices G_y = R_yᵀR_y (h×h), G_x = R_xᵀR_x (w×w),
read off the processor's own resize of basis maps. That is exact (up to rounding) and costs
O(C·h·w·(h + w)) per pair instead of O(C·Rt²) for every resized frame (224² maps for π0.5).

`scan_episodes` reads the numeric columns (state, action, tactile, timestamps) of every episode the
run reads, validated (finite values, timestamps on the grid), once at setup, and accumulates c̄ on
the training episodes in the same pass. Memory is bounded: the maps are read in chunks of about
`chunk_mb`, carrying the last max(Δ) frames across chunk boundaries.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import torch

from tau import sensors
from tau.processor import Processor
from tau.sensors import tactile_change_norm


class ModelMapChange:
    """tactile_change_norm(P(a), P(b)) for normalized native maps a, b, P = the processor's resize with padding."""

    def __init__(self, processor: Processor, height: int, width: int) -> None:
        self.numel = sensors.NUM_CHANNELS * processor.tactile_size**2  # the RMS runs over the whole padded map
        ry = self._axis(processor, height, width, axis=0)  # (Rt, h)
        rx = self._axis(processor, height, width, axis=1)  # (Rt, w)
        self.gy, self.gx = ry.T @ ry, rx.T @ rx  # (h, h), (w, w)

    @staticmethod
    def _axis(processor: Processor, h: int, w: int, axis: int) -> torch.Tensor:
        """The resize's matrix along one axis: the resized basis maps e_i 1ᵀ (axis 0) or 1 e_jᵀ (axis 1);
        interpolation keeps constants, so one line across the content reads the column of the matrix."""
        n = (h, w)[axis]
        basis = torch.zeros(n, 1, h, w, dtype=torch.float64)
        idx = torch.arange(n)
        if axis == 0:
            basis[idx, 0, idx, :] = 1.0
        else:
            basis[idx, 0, :, idx] = 1.0
        out = processor.resize_tactile(basis.float()).double()[:, 0]  # (n, Rt, Rt)
        content = out.sum(dim=0) > 0.5  # (Rt, Rt): the basis maps sum to 1 inside the content, 0 in the pad
        rows, cols = content.any(dim=1).nonzero().flatten(), content.any(dim=0).nonzero().flatten()
        line = out[:, :, cols[len(cols) // 2]] if axis == 0 else out[:, rows[len(rows) // 2], :]  # (n, Rt)
        return line.T

    def __call__(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """(..., C, h, w) normalized native maps -> (...): the RMS of P(a) - P(b)."""
        d = (a - b).double()
        energy = ((self.gy @ d @ self.gx) * d).sum(dim=(-3, -2, -1))
        return (energy.clamp(min=0.0) / self.numel).sqrt()


class CbarAccumulator:
    """Sums of the change norm over valid (t, t+Δ) pairs and sensors, per Δ, episode by episode."""

    def __init__(self, offsets: Sequence[int], change=tactile_change_norm) -> None:
        self.offsets = sorted({int(d) for d in offsets})
        self.change = change
        self.sums = dict.fromkeys(self.offsets, 0.0)
        self.counts = dict.fromkeys(self.offsets, 0)
        self._tail: torch.Tensor | None = None  # the last max(Δ) frames of the episode
        self._start = 0  # episode frame index of the next chunk

    def start_episode(self) -> None:
        self._tail, self._start = None, 0

    def add(self, maps: torch.Tensor) -> None:
        """The next frames of the current episode: (n, S, C, h, w)."""
        seq = maps if self._tail is None else torch.cat([self._tail, maps])
        base = self._start - (0 if self._tail is None else len(self._tail))  # frame index of seq[0]
        end = self._start + len(maps)
        for d in self.offsets:
            first = max(self._start, base + d)  # pairs whose later frame lies in this chunk
            if first >= end:
                continue
            change = self.change(seq[first - base :], seq[first - d - base : end - d - base])  # (m, S)
            self.sums[d] += float(change.double().sum())
            self.counts[d] += change.numel()
        self._tail = seq[-max(self.offsets) :]
        self._start = end

    def result(self) -> dict[int, float | None]:
        return {d: (self.sums[d] / self.counts[d] if self.counts[d] else None) for d in self.offsets}


def chunk_rows(shape: Sequence[int], chunk_mb: float) -> int:
    """Frames per chunk so both sensors' (C, h, w) maps, as float64 differences, take about chunk_mb."""
    frame_bytes = 8 * sensors.NUM_SENSORS * int(np.prod(shape))
    return max(1, int(chunk_mb * 1e6) // frame_bytes)


def scan_episodes(
    reader,
    episodes: Iterable[int],
    train_episodes: Iterable[int],
    processor: Processor,
    offsets: Sequence[int],
    numeric_keys: Sequence[str],
    chunk_mb: float = 64.0,
) -> dict[int, float | None]:
    """Validate the numeric columns of `episodes` (raises a DataError naming file, episode, frame and
    key) and return c̄ per offset over the training episodes, on the processor's maps."""
    train = set(train_episodes)
    shape = tuple(int(s) for s in reader.features[sensors.TACTILE_KEYS[0]]["shape"])  # (C, h, w)
    acc = CbarAccumulator(offsets, ModelMapChange(processor, shape[1], shape[2]))
    keys = list(dict.fromkeys([*numeric_keys, *sensors.TACTILE_KEYS]))
    for ep in episodes:
        acc.start_episode()
        for _, arrays in reader.episode_chunks(ep, keys, validate=True, max_rows=chunk_rows(shape, chunk_mb)):
            if ep in train:
                sides = [
                    processor.normalize_tactile(np.asarray(arrays[k], dtype=np.float32)) for k in sensors.TACTILE_KEYS
                ]
                acc.add(torch.stack(sides, dim=1))  # (n, S, C, h, w)
    return acc.result()
