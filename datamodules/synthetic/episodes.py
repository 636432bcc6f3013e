"""SynthSim's episodes: the generator's config, and one seeded episode = scene + operator + sensors."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from datamodules.synthetic.operator import Trajectory, joint_vector, simulate
from datamodules.synthetic.render import CAMERAS, Renderer, make_backgrounds
from datamodules.synthetic.touch import TactileModel
from datamodules.synthetic.world import Scene, sample_scene
from tau.sensors import SENSORS
from tau.sim.registry import get_task

# The four tasks of the paper's suite, short scene names -> the registry's tasks (their instructions).
REGISTRY_TASKS = {
    "plug": "plug_insertion",
    "usb": "usb_insertion",
    "stamp": "stamp_press",
    "wipe": "whiteboard_erasing",
}
TASKS = {short: get_task(name).instruction for short, name in REGISTRY_TASKS.items()}
TASK_ORDER = ("plug", "usb", "stamp", "wipe")
# Bump when the generated content changes, so caches are rebuilt. 2: the registry's instructions.
GENERATOR_VERSION = 2


@dataclass(frozen=True)
class SyntheticConfig:
    """Args:
    episodes: number of episodes (tasks cycle plug, usb, stamp, wipe).
    seed: episode i uses the stream ``default_rng([seed, i])``, so episodes do not depend on the count.
    image_size: side of the square camera images.
    tactile_shape: (H, W) of each fingertip map.
    """

    episodes: int = 40
    seed: int = 0
    image_size: int = 64
    tactile_shape: tuple[int, int] = (24, 32)

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ValueError(f"SyntheticConfig.episodes={self.episodes}; expected >= 1")
        if self.image_size < 16 or self.image_size % 2:
            raise ValueError(f"SyntheticConfig.image_size={self.image_size}; expected an even number >= 16")
        if len(self.tactile_shape) != 2 or min(self.tactile_shape) < 8:
            raise ValueError(f"SyntheticConfig.tactile_shape={self.tactile_shape}; expected (H, W) >= 8")

    def params(self) -> dict:
        return {"generator_version": GENERATOR_VERSION, **asdict(self), "tactile_shape": list(self.tactile_shape)}


@dataclass
class Episode:
    """One generated episode at 10 Hz, ready for the data set writer."""

    task: str  # instruction text
    images: dict[str, np.ndarray]  # camera -> uint8 (T, S, S, 3)
    tactile: dict[str, np.ndarray]  # sensor -> float16 (T, 3, H, W)
    state: np.ndarray  # (T, 8) float32
    action: np.ndarray  # (T, 8) float32
    stage: np.ndarray  # (T,) int64

    def __len__(self) -> int:
        return len(self.stage)


def episode_rng(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng([seed, index])


def plan_episode(config: SyntheticConfig, index: int) -> tuple[Scene, Trajectory, Renderer, TactileModel]:
    """Scene, scripted trajectory and the episode's sensors (all seeded from (seed, index))."""
    rng = episode_rng(config.seed, index)
    scene = sample_scene(rng, TASK_ORDER[index % len(TASK_ORDER)])
    trajectory = simulate(scene, rng)
    renderer = Renderer(scene, make_backgrounds(rng, config.image_size), rng)
    return scene, trajectory, renderer, TactileModel(scene, config.tactile_shape, rng)


def generate_episode(config: SyntheticConfig, index: int) -> Episode:
    scene, traj, renderer, touch = plan_episode(config, index)
    views = [renderer.render(w) for w in traj.worlds]
    touches = [touch.sense(w) for w in traj.worlds]
    ee = np.stack([w.ee for w in traj.worlds])  # (T, 3)
    opening = np.array([w.opening for w in traj.worlds])  # (T,)
    return Episode(
        task=TASKS[scene.task],
        images={cam: np.stack([v[cam] for v in views]) for cam in CAMERAS},
        tactile={name: np.stack([t[name] for t in touches]) for name in SENSORS},
        state=joint_vector(ee, opening),
        action=joint_vector(traj.cmds, traj.grip_cmds),
        stage=traj.stages.astype(np.int64),
    )
