"""A tiny deterministic data set for tests (not the synthetic benchmark set: see datamodules.synthetic).

`write_tiny_dataset(root)` writes a few short episodes with every τ feature through the public
writer API, fast enough for unit tests (< 1 s). Values are simple functions of (episode, frame)
so tests can recompute what a sample must contain.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from datamodules.format import DatasetWriter, WriterConfig, tau_features
from datamodules.stats import StatsMetaWriter
from tau import sensors

TINY_TASKS = ("insert the plug into the socket", "press the stamp")


def tiny_state(ep: int, t: int) -> np.ndarray:
    return (np.arange(8) * 0.1 + ep + 0.01 * t).astype(np.float32)  # (8,)


def tiny_action(ep: int, t: int) -> np.ndarray:
    return (np.arange(8) * -0.2 + ep + 0.02 * t).astype(np.float32)  # (8,)


def tiny_tactile(ep: int, t: int, side: int, shape: tuple[int, int, int]) -> np.ndarray:
    """A contact blob that grows with t (its centre moves with the sensor's index `side`); shear signed
    around the blob centre. (3, H, W) float16 [normal, shear_x, shear_y]."""
    _, h, w = shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cy, cx = h / 2 + side, w / 2 + ep % 3
    radius = 1.0 + 0.5 * t
    blob = np.clip(1.0 - ((yy - cy) ** 2 + (xx - cx) ** 2) / radius**2, 0.0, None)
    out = np.stack([2.0 * blob, 0.3 * blob * (xx - cx) / w, -0.3 * blob * (yy - cy) / h])
    return out.astype(np.float16)


def tiny_image(ep: int, t: int, cam: int, hw: tuple[int, int]) -> np.ndarray:
    """Flat-coloured frames with a moving bar: survive lossy h264 within a few levels. (H, W, 3)."""
    h, w = hw
    img = np.empty((h, w, 3), dtype=np.uint8)
    img[:] = (np.array([40 + 20 * cam, 80 + 10 * ep, 30 + 8 * t]) % 256).astype(np.uint8)
    img[:, (4 * t) % w : (4 * t) % w + 4] = 255
    return img


def write_tiny_dataset(
    root: str | Path,
    lengths: Sequence[int] = (12, 9, 15, 10),
    cameras: Sequence[str] = ("front", "side", "wrist"),
    image_hw: tuple[int, int] = (32, 32),
    tactile_shape: tuple[int, int, int] = (3, 8, 10),
    fps: int = 10,
    overwrite: bool = False,
    config: WriterConfig | None = None,
) -> Path:
    features = tau_features(cameras=dict.fromkeys(cameras, image_hw), tactile_shape=tactile_shape)
    writer = DatasetWriter.create(
        root,
        fps=fps,
        features=features,
        robot_type="franka_fr3",
        overwrite=overwrite,
        config=config,
        meta_writer=StatsMetaWriter(),
    )
    for ep, length in enumerate(lengths):
        for t in range(length):
            frame = {f"observation.images.{c}": tiny_image(ep, t, i, image_hw) for i, c in enumerate(cameras)}
            frame.update({key: tiny_tactile(ep, t, i, tactile_shape) for i, key in enumerate(sensors.TACTILE_KEYS)})
            frame["observation.state"] = tiny_state(ep, t)
            frame["action"] = tiny_action(ep, t)
            frame["stage"] = t * 3 // length
            writer.add_frame(frame, task=TINY_TASKS[ep % len(TINY_TASKS)])
        writer.save_episode()
    return writer.finalize()


def one_episode_writer(root: str | Path, **create_kwargs) -> DatasetWriter:
    """A writer holding one saved 3-frame episode of zeros (one 16x16 camera, 4x4 tactile), not finalized."""
    features = tau_features({"front": (16, 16)}, tactile_shape=(3, 4, 4))
    w = DatasetWriter.create(root, fps=10, features=features, **create_kwargs)
    frame = {key: np.zeros(f["shape"], f["dtype"]) for key, f in features.items() if f["dtype"] != "video"}
    frame.update({"observation.images.front": np.zeros((16, 16, 3), np.uint8), "stage": 0})
    for _ in range(3):
        w.add_frame(dict(frame), task="t")
    w.save_episode()
    return w
