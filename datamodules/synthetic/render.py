"""SynthSim's cameras: front, side and wrist views drawn with flat rectangles (numpy only)."""

from __future__ import annotations

import numpy as np

from datamodules.synthetic.world import MARK_BINS, TARGET_HALF, Scene, World

CAMERAS = ("front", "side", "wrist")

COLORS = {  # task -> (target, object) RGB
    "plug": ((60, 70, 120), (235, 235, 225)),
    "usb": ((25, 25, 30), (40, 90, 210)),
    "stamp": ((245, 245, 240), (200, 40, 40)),
    "wipe": ((250, 250, 250), (225, 190, 40)),
}
TABLE = np.array([150.0, 125.0, 100.0])
GRIPPER = np.array([70.0, 70.0, 75.0])


def cover(lo: float, hi: float, n: int) -> np.ndarray:
    """Anti-aliased coverage (n,) of pixel cells [i, i + 1) by the interval [lo, hi)."""
    cells = np.arange(n, dtype=np.float32)
    return np.clip(np.minimum(cells + 1, hi) - np.maximum(cells, lo), 0.0, 1.0)


def draw_rect(canvas: np.ndarray, rows: tuple[float, float], cols: tuple[float, float], color) -> None:
    """Blend a filled rectangle (pixel coordinates, rows/cols as (lo, hi)) into canvas (S, S, 3) float."""
    alpha = np.outer(cover(*rows, canvas.shape[0]), cover(*cols, canvas.shape[1]))[..., None]  # (S, S, 1)
    canvas += alpha * (np.asarray(color, dtype=np.float32) - canvas)


def make_backgrounds(rng: np.random.Generator, size: int) -> dict[str, np.ndarray]:
    """Per-episode static backgrounds: table below the horizon, wall above, lighting gradient, texture."""
    out = {}
    ramp = np.linspace(0.85, 1.15, size, dtype=np.float32)[:, None, None]
    for cam in CAMERAS:
        gain = rng.uniform(0.85, 1.15) * rng.uniform(0.95, 1.05, 3).astype(np.float32)
        base = np.broadcast_to(TABLE, (size, size, 3)).copy()
        if cam != "wrist":
            base[: int(0.35 * size)] = (185.0, 190.0, 195.0)  # wall behind the table
        texture = rng.normal(0.0, 5.0, (size, size, 1)).astype(np.float32)
        out[cam] = np.clip(base * gain * (ramp if cam != "wrist" else 1.0) + texture, 0, 255).astype(np.float32)
    return out


class Renderer:
    """Draws the three cameras of one scene; front sees (x, z), side sees (y, z), wrist looks down."""

    def __init__(self, scene: Scene, backgrounds: dict[str, np.ndarray], rng: np.random.Generator) -> None:
        self.scene, self.backgrounds, self.rng = scene, backgrounds, rng
        self.size = next(iter(backgrounds.values())).shape[0]
        self.target_color, self.object_color = COLORS[scene.task]

    def col(self, u: float) -> float:  # horizontal workspace coordinate -> pixel column
        return self.size * (0.5 + 0.45 * u)

    def row(self, z: float) -> float:  # height -> pixel row (table surface at 0.9 S)
        return self.size * (0.9 - 0.85 * z)

    def render(self, world: World) -> dict[str, np.ndarray]:
        images = {"front": self.third_person(world, 0), "side": self.third_person(world, 1), "wrist": self.wrist(world)}
        noise = self.rng.normal(0.0, 2.0, (3, self.size, self.size, 3)).astype(np.float32)
        return {cam: np.clip(img + noise[i], 0, 255).astype(np.uint8) for i, (cam, img) in enumerate(images.items())}

    def span(self, centre: float, half: float) -> tuple[float, float]:
        return self.col(centre - half), self.col(centre + half)

    def third_person(self, world: World, axis: int) -> np.ndarray:
        canvas = self.backgrounds[("front", "side")[axis]].copy()
        s, table = self.scene, self.row(0.0)
        draw_rect(canvas, (table - 0.04 * self.size, table), self.span(s.goal_xy[axis], TARGET_HALF), self.target_color)
        if s.task == "wipe":
            self.draw_mark_side(canvas, world, axis, table)
        obj = np.r_[s.obj_xy, 0.0] if world.obj is None else world.obj
        draw_rect(canvas, (self.row(obj[2] + 0.14), self.row(obj[2])), self.span(obj[axis], 0.05), self.object_color)
        self.draw_gripper(canvas, world, axis)
        return canvas

    def draw_mark_side(self, canvas: np.ndarray, world: World, axis: int, table: float) -> None:
        if axis == 0:  # the front view sees the mark's extent along x, fading as it is wiped
            edges = self.scene.goal_xy[0] + np.linspace(-self.scene.mark_half, self.scene.mark_half, MARK_BINS + 1)
            for i in range(MARK_BINS):
                shade = np.asarray(COLORS["wipe"][0]) * world.wiped[i] + 20.0 * (1 - world.wiped[i])
                draw_rect(
                    canvas,
                    (table - 0.05 * self.size, table - 0.03 * self.size),
                    (self.col(edges[i]), self.col(edges[i + 1])),
                    shade,
                )

    def draw_gripper(self, canvas: np.ndarray, world: World, axis: int) -> None:
        u, z = world.ee[axis], world.ee[2]
        reach = 0.02 + 0.12 * world.opening if axis == 0 else 0.03  # fingers close along x in the front view
        for side in (-1.0, 1.0):
            draw_rect(canvas, (self.row(z + 0.14), self.row(z)), self.span(u + side * reach, 0.018), GRIPPER)
        draw_rect(canvas, (self.row(z + 0.19), self.row(z + 0.14)), self.span(u, reach + 0.02), GRIPPER)
        draw_rect(canvas, (0.0, self.row(z + 0.19)), self.span(u, 0.03), GRIPPER * 1.3)

    def wrist(self, world: World) -> np.ndarray:
        """Top-down view centred on the gripper; the field of view widens with height."""
        canvas = self.backgrounds["wrist"].copy()
        s, centre = self.scene, world.ee[:2]
        scale = self.size / (2.0 * (0.2 + 0.6 * max(world.ee[2], 0.0)))  # pixels per workspace unit

        def rect(xy, half_x, half_y, color):
            r, c = self.size / 2 + scale * (xy[1] - centre[1]), self.size / 2 + scale * (xy[0] - centre[0])
            draw_rect(canvas, (r - scale * half_y, r + scale * half_y), (c - scale * half_x, c + scale * half_x), color)

        rect(s.goal_xy, TARGET_HALF, TARGET_HALF, self.target_color)
        if s.task == "wipe":
            edges = s.goal_xy[0] + np.linspace(-s.mark_half, s.mark_half, MARK_BINS + 1)
            for i in np.flatnonzero(world.wiped < 1):
                rect(
                    np.r_[0.5 * (edges[i] + edges[i + 1]), s.goal_xy[1]],
                    0.5 * (edges[1] - edges[0]),
                    0.05,
                    (20, 20, 20),
                )
        if s.task == "stamp" and world.stamped:  # the print, hidden under the stamp while pressing
            rect(s.goal_xy + s.in_hand, 0.05, 0.05, (190, 30, 30))
        obj = np.r_[s.obj_xy, 0.0] if world.obj is None else world.obj
        rect(obj[:2], 0.05, 0.05, self.object_color)
        for side in (-1.0, 1.0):  # finger tips, moving with the opening
            c = self.size * (0.5 + side * (0.1 + 0.3 * world.opening))
            draw_rect(canvas, (0.4 * self.size, 0.6 * self.size), (c - 2, c + 2), GRIPPER)
        return canvas
