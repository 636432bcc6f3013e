"""The tactile sensor spec: one source for what a tactile observation is, and the functions on it.

τ reads two fingertip vision-based tactile sensors, T_t = {T_L, T_R}, each "formed by concatenating
separately normalized single-channel normal and two-channel shear maps" (paper Sec. 3.1): a
(3, H, W) map [normal; shear_x; shear_y]. Everything that counts sensors or channels, or names
their feature keys, reads them here: the data format (`observation.tactile.<name>`), the
statistics, the processor, the tactile module (Eq. 1: one shared encoder applied per sensor) and
the predictive branch (Eq. 8: the mean over sensors). A sensor set of another size or channel
layout is a change of `SENSORS` / `CHANNELS`.

Beside the spec, the two functions every user of the maps shares:
- `normalize_tactile(maps, scales)`: each channel divided by its scale (no shift: 0 = no contact
  stays 0); the scales come from the training data's statistics (`datamodules.stats`).
- `tactile_change_norm(a, b)`: ‖a − b‖ of Eq. 8, the RMS over the (C, H, W) map. c̄ and the weights
  w are computed with it on the same maps (normalized and resized as the model sees them).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

SENSORS: tuple[str, ...] = ("left", "right")  # T_L, T_R (paper Sec. 3.1)
CHANNELS: tuple[str, ...] = ("normal", "shear_x", "shear_y")
NUM_SENSORS = len(SENSORS)
NUM_CHANNELS = len(CHANNELS)
NORMAL_CHANNELS: tuple[int, ...] = (CHANNELS.index("normal"),)
SHEAR_CHANNELS: tuple[int, ...] = (CHANNELS.index("shear_x"), CHANNELS.index("shear_y"))
FEATURE_PREFIX = "observation.tactile."
TACTILE_KEYS: tuple[str, ...] = tuple(FEATURE_PREFIX + name for name in SENSORS)
# How the two shear channels are scaled: "shared" = one scale for the 2-channel shear map (keeps the
# shear direction), "per_channel" = each its own (datamodules.stats; README "Interpretations").
SHEAR_NORMS = ("shared", "per_channel")


def feature_key(sensor: str) -> str:
    """`observation.tactile.<sensor>`, the data set feature of one sensor."""
    if sensor not in SENSORS:
        raise KeyError(f"unknown tactile sensor {sensor!r}; expected one of {SENSORS}")
    return FEATURE_PREFIX + sensor


def check_scales(scales: Sequence[float], where: str = "tactile_scale") -> list[float]:
    """One finite scale > 0 per channel, as plain floats; a ValueError naming `where` otherwise."""
    values = [float(s) for s in scales]
    if len(values) != NUM_CHANNELS or not all(np.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"{where}={list(scales)}: expected {NUM_CHANNELS} finite scales > 0, one per {CHANNELS}")
    return values


def normalize_tactile(maps, scales):
    """(..., C, H, W) raw -> normalized: each channel divided by its scale (no shift: 0 stays 0)."""
    if hasattr(maps, "pow"):  # torch
        import torch

        s = torch.as_tensor(scales, dtype=torch.float32, device=maps.device)
        return maps.float() / s[:, None, None]
    return maps.astype(np.float32) / np.asarray(scales, dtype=np.float32)[:, None, None]


def tactile_change_norm(a, b):
    """‖a − b‖ of Eq. 8: the RMS over the last three dims (C, H, W), ‖a − b‖₂ / sqrt(numel).

    numpy or torch, any leading batch dims: (..., C, H, W) -> (...). The RMS makes the number
    comparable across map sizes; the ratio ‖ΔT‖ / c̄ is resolution-free only because c̄ is computed
    with this function on the same maps as w (`tau.processor`).
    """
    diff = a - b
    if hasattr(diff, "pow"):  # torch
        return diff.float().pow(2).mean(dim=(-3, -2, -1)).sqrt()
    return np.sqrt(np.mean(np.square(diff, dtype=np.float64), axis=(-3, -2, -1)))
