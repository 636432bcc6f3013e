"""SynthSim's fingertip sensors: gel-like [normal, shear_x, shear_y] maps from the contact forces."""

from __future__ import annotations

import numpy as np

from datamodules.synthetic.world import Scene, World
from tau.sensors import SENSORS


class TactileModel:
    """Fingertip maps (3, H, W) = [normal, shear_x, shear_y] from the forces on the grasped object."""

    def __init__(self, scene: Scene, shape: tuple[int, int], rng: np.random.Generator) -> None:
        self.scene, self.rng = scene, rng
        h, w = shape
        self.rows = np.arange(h, dtype=np.float32)[:, None]
        self.cols = np.arange(w, dtype=np.float32)[None, :]
        # The in-hand offset moves the contact patch on the gel (x along the width, y along the height).
        self.centre = (h / 2 + 0.35 * h * scene.in_hand[1] / 0.08, w / 2 + 0.35 * w * scene.in_hand[0] / 0.08)
        self.sigma = 0.18 * min(h, w)

    def blob(self) -> np.ndarray:
        r0, c0 = self.centre
        return np.exp(-((self.rows - r0) ** 2 + (self.cols - c0) ** 2) / (2 * self.sigma**2))  # (H, W)

    def sense(self, world: World) -> dict[str, np.ndarray]:
        shape = (3, len(self.rows), self.cols.shape[1])
        noise = self.rng.normal(0.0, 0.01, (2, *shape)).astype(np.float32)
        if not world.grasped:
            return {name: noise[i].astype(np.float16) for i, name in enumerate(SENSORS)}
        fx, fy, fz = world.force
        blob = self.blob()
        out = {}
        for i, (name, sign) in enumerate(zip(SENSORS, (1.0, -1.0))):
            normal = world.grip_force + 0.3 * fz + sign * 0.5 * fy  # a sideways push loads one finger more
            maps = np.stack([normal * blob, sign * fx * blob, fz * blob]) + noise[i]
            out[name] = maps.astype(np.float16)
        return out
