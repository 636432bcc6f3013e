"""Rollout videos: the three cameras side by side plus a panel with both pads' normal maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tau.sim.tactile import upsample


def tactile_panel(tactile: dict[str, np.ndarray], size: int, full_scale_kpa: float = 500.0) -> np.ndarray:
    """uint8 (size, size, 3): left pad's normal map on top, right pad's below (red = pressure)."""
    half = size // 2
    rows = []
    for p in ("left", "right"):
        n = upsample(np.asarray(tactile[p], np.float32)[:1], half, size)[0]
        v = np.clip(n / full_scale_kpa, 0.0, 1.0)
        rows.append(np.stack([v, 0.2 * v, 0.1 + 0.0 * v], axis=-1))
    img = np.concatenate(rows, axis=0)
    if img.shape[0] < size:
        img = np.pad(img, ((0, size - img.shape[0]), (0, 0), (0, 0)))
    return (255 * img).astype(np.uint8)


def mosaic(obs: dict) -> np.ndarray:
    images = [obs["images"][c] for c in sorted(obs["images"])]
    size = images[0].shape[0] if images else 64
    return np.concatenate(images + [tactile_panel(obs["tactile"], size)], axis=1)


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = 10) -> Path:
    from datamodules.video import VideoConfig, VideoFileWriter

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.stack(frames)
    h, w = arr.shape[1] // 2 * 2, arr.shape[2] // 2 * 2  # yuv420p needs even sizes
    writer = VideoFileWriter(path, fps, h, w, VideoConfig(gop=fps))
    writer.append(np.ascontiguousarray(arr[:, :h, :w]))
    writer.close()
    return path
