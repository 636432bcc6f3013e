"""The simulated FR3 in TacAura-Sim as the follower (the default), with its cameras and pads.

The env (``tau.sim.env.TacAuraEnv``) is driven through ``TacAuraEnv.advance``, the substep loop its
own 10 Hz ``step`` runs: each tick advances one control period (4 physics steps of 2.5 ms at
100 Hz; up to ``MAX_CATCH_UP_PERIODS`` after a host stall), ramping the joint targets across it.
The tactile sensor, the task's dynamics and the stages advance on the env's physics-step clock
since reset (every 10th step: 40 Hz), whatever the control rate; each tactile frame is pushed to
its stream with the host time (``advance``'s ``on_tactile``). ``step`` itself is not called: it
always spans the env's 10 Hz period and builds an observation; the cameras render in their own threads.

Threads: the control loop steps the physics under ``lock``; each camera recorder renders in its
own thread with its own renderer (an EGL context per thread) and holds the lock only while the
scene is copied (``update_scene``), so rendering never blocks the physics.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from tau.sim import scene
from tau.sim.env import EnvConfig, TacAuraEnv
from tau.sim.gl import check_renderable
from tau.sim.tactile import PADS, TactileConfig
from tau.teleop.clock import now
from tau.teleop.devices.base import Follower
from tau.teleop.streams import PolledSource, QueueSource, Source

MAX_CATCH_UP_PERIODS = 10  # a longer host stall is not replayed as a burst of physics


class SimFollower(Follower):
    robot_type = "franka_fr3"

    def __init__(
        self,
        task: str = "plug_insertion",
        control_hz: float = 100.0,
        image_size: int = 128,
        cameras: tuple[str, ...] = scene.CAMERAS,
        camera_fps: float = 15.0,
        tactile: TactileConfig | None = None,
        variant: str = "nominal",
    ) -> None:
        periods = 1.0 / (control_hz * scene.PHYSICS_DT)
        if abs(periods - round(periods)) > 1e-6 or round(periods) < 1:
            raise ValueError(
                f"sim follower: control_hz={control_hz} must divide the physics rate {1 / scene.PHYSICS_DT:.0f} Hz"
            )
        if image_size % 2:
            raise ValueError(f"sim follower: image_size={image_size} must be even (yuv420p video)")
        tactile = tactile or TactileConfig()
        self.env = TacAuraEnv(EnvConfig(task=task, variant=variant, image_size=image_size, cameras=(), tactile=tactile))
        self.substeps = round(periods)
        self.control_period = 1.0 / control_hz
        self.cameras, self.camera_fps, self.image_size = tuple(cameras), camera_fps, image_size
        self.lock = threading.Lock()
        self.tactile_sources = {p: QueueSource(f"tactile/{p}", "tactile", tactile.rate_hz) for p in PADS}
        self.seed = 0
        self.reset_scene(0)

    @property
    def instruction(self) -> str:
        return self.env.instruction

    def reset_scene(self, seed: int) -> None:
        """A new episode's scene (objects placed by ``seed``, arm near the ready pose)."""
        with self.lock:
            self.env.reset(seed)
            self.seed = seed

    def joint_state(self) -> tuple[float, np.ndarray]:
        with self.lock:
            return now(), self.env.state()

    def command(self, q: np.ndarray, periods: int = 1) -> None:
        q = np.asarray(q, dtype=np.float64)
        n = self.substeps * min(max(1, periods), MAX_CATCH_UP_PERIODS)
        frames = []
        with self.lock:
            self.env.advance(q, n, on_tactile=lambda: frames.append((now(), self.env.tactile.read())))
        for t, maps in frames:
            for pad in PADS:
                self.tactile_sources[pad].push(maps[pad], t)

    @property
    def stages(self) -> tuple[bool, bool, bool]:
        return tuple(self.env.stages)

    def sources(self) -> list[Source]:
        cams = [
            PolledSource(f"cameras/{c}", "camera", self.camera_fps, SimCameraSampler(self, c)) for c in self.cameras
        ]
        return cams + [self.tactile_sources[p] for p in PADS]

    def close(self) -> None:
        self.env.close()

    def status(self) -> dict:
        return {"seed": self.seed, "stages": list(self.stages), "sim_time_s": round(float(self.env.data.time), 3)}


class SimCameraSampler:
    """Renders one camera of the follower's scene; its renderer lives in the recorder's thread."""

    def __init__(self, follower: SimFollower, camera: str) -> None:
        self.follower, self.camera = follower, camera
        self.renderer: mujoco.Renderer | None = None

    def open(self) -> None:
        check_renderable()
        size = self.follower.image_size
        self.renderer = mujoco.Renderer(self.follower.env.model, size, size)

    def sample(self) -> tuple[float, np.ndarray]:
        with self.follower.lock:
            self.renderer.update_scene(self.follower.env.data, camera=self.camera)
            t = now()  # the scene snapshot is the image's instant
        return t, self.renderer.render().copy()

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
