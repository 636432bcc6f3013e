"""The tactile sensor spec: one source for what a tactile observation is, and the functions on it.

τ reads two fingertip vision-based tactile sensors, T_t = {T_L, T_R}, each "formed by concatenating
separately normalized single-channel normal and two-channel shear maps" (paper Sec. 3.1): a
(3, H, W) map [normal; shear_x; shear_y]. Everything that counts sensors or channels, or names
their feature keys, reads them here: the data format (`observation.tactile.<name>`), the
statistics, the processor, the tactile module (Eq. 1: one shared encoder applied per sensor) and
the predictive branch (Eq. 8: the mean over sensors). A sensor set of another size or channel
layout is a change of `SENSORS` / `CHANNELS`: every user reads `tau.sensors.<NAME>` when it runs
(never a copy made at import), and `_derive` sets the counts, channel groups and feature keys from
the two. `sensor_spec(...)` swaps the spec for a block (tests, one-off runs). Recipe: README
"Extending τ"; demonstrated by `tests/tau/test_extend_sensor.py`.

Beside the spec, the two functions every user of the maps shares:
- `normalize_tactile(maps, scales)`: each channel divided by its scale (no shift: 0 = no contact
  stays 0); the scales come from the training data's statistics (`datamodules.stats`).
- `tactile_change_norm(a, b)`: ‖a − b‖ of Eq. 8, the RMS over the (C, H, W) map. c̄ and the weights
  w are computed with it on the same maps (normalized and resized as the model sees them).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import numpy as np

SENSORS: tuple[str, ...] = ("left", "right")  # T_L, T_R (paper Sec. 3.1)
CHANNELS: tuple[str, ...] = ("normal", "shear_x", "shear_y")
FEATURE_PREFIX = "observation.tactile."
# How the shear channels are scaled: "shared" = one scale for the 2-channel shear map (keeps the
# shear direction), "per_channel" = each its own (datamodules.stats; README "Interpretations").
SHEAR_NORMS = ("shared", "per_channel")


# Set by `_derive` from SENSORS / CHANNELS, never by hand: NUM_SENSORS, NUM_CHANNELS,
# NORMAL_CHANNELS, SHEAR_CHANNELS, TACTILE_KEYS.
def _derive(sensors: Sequence[str], channels: Sequence[str]) -> None:
    """Sets SENSORS, CHANNELS and every name derived from them; a ValueError for a spec no user can read."""
    global SENSORS, CHANNELS, NUM_SENSORS, NUM_CHANNELS, NORMAL_CHANNELS, SHEAR_CHANNELS, TACTILE_KEYS
    sensors, channels = tuple(str(s) for s in sensors), tuple(str(c) for c in channels)
    if not sensors or len(set(sensors)) != len(sensors) or not all(s.isidentifier() for s in sensors):
        raise ValueError(f"tau.sensors.SENSORS={sensors}: expected distinct, non-empty identifiers")
    if len(set(channels)) != len(channels) or "normal" not in channels:
        raise ValueError(f"tau.sensors.CHANNELS={channels}: expected distinct names, one of them 'normal'")
    SENSORS, CHANNELS = sensors, channels
    NUM_SENSORS, NUM_CHANNELS = len(sensors), len(channels)
    NORMAL_CHANNELS = (channels.index("normal"),)  # the contact mask of the statistics
    SHEAR_CHANNELS = tuple(i for i, c in enumerate(channels) if c.startswith("shear"))  # one map for shear_norm=shared
    TACTILE_KEYS = tuple(FEATURE_PREFIX + s for s in sensors)  # `observation.tactile.<sensor>`, in SENSORS order


_derive(SENSORS, CHANNELS)


@contextmanager
def sensor_spec(sensors: Sequence[str] | None = None, channels: Sequence[str] | None = None) -> Iterator[None]:
    """Within the block, the spec is `sensors` / `channels` (None keeps the current one); restored after.

    For tests and one-off experiments: a sensor set that stays is an edit of SENSORS / CHANNELS
    above. Both work because every user reads `tau.sensors.<NAME>` when it runs, not at import.
    A model built or a data set written inside the block has its sensors' shapes; use it inside.
    """
    saved = (SENSORS, CHANNELS)
    _derive(saved[0] if sensors is None else sensors, saved[1] if channels is None else channels)
    try:
        yield
    finally:
        _derive(*saved)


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
