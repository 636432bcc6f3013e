"""TacAuraEnv: one task, 10 Hz joint-position control over a physics-rate PD loop, 40 Hz tactile.

Action (8,): 7 absolute joint position targets (rad) + gripper width target (m, 0..0.08).
Within a control step the joint targets are ramped linearly from the previous command to the new one
over the 40 physics substeps (2.5 ms each), so a 10 Hz command stream moves the arm smoothly.
Observation: {"images": {camera: uint8 (S, S, 3)}, "tactile": {"left"/"right": float32 (3, H, W) kPa},
"state": float32 (8,) = joint positions + gripper width}. The tactile map is the latest of the four
40 Hz frames of the step (a `substep_hook` sees every frame, e.g. for raw 40 FPS recordings).
info: {"stage": latched stages reached (0..3), "stages": (bool, bool, bool), "success", "time",
"latent": the task's hidden factors}.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from tau.sim import robot, scene
from tau.sim.gl import check_renderable
from tau.sim.registry import get_task, make_task
from tau.sim.tactile import PADS, TactileConfig, TactileSensor
from tau.sim.tasks.base import RANDOMIZATION


@dataclass(frozen=True)
class EnvConfig:
    """Args:
    task: a registered task (tau/sim/registry.py): plug_insertion | usb_insertion | stamp_press |
        whiteboard_erasing.
    variant: nominal | unseen_objects | distractors; variant_index picks one of the two sets.
    randomization: wide (the placement ranges the data sets were collected with) | moderate (half as
        wide; tasks/base.py); the latent factors are the same under both.
    image_size: square camera resolution; cameras: which to render (empty = none, for speed).
    camera_preset: framing of the static cameras (scene.CAMERA_PRESETS): standard | close.
    control_hz: policy rate (paper: 10 Hz); physics runs at 1 / scene.PHYSICS_DT.
    max_steps: episode length in control steps (None = the task's default).
    shadows: render the key light's 256-px shadow map (about 3x slower rendering).
    init_joint_noise: std (rad) of the start pose around the ready pose.
    """

    task: str = "plug_insertion"
    variant: str = "nominal"
    variant_index: int = 0
    randomization: str = "wide"
    image_size: int = 128
    cameras: tuple[str, ...] = scene.CAMERAS
    camera_preset: str = "standard"
    control_hz: float = 10.0
    tactile: TactileConfig = field(default_factory=TactileConfig)
    max_steps: int | None = None
    shadows: bool = False
    init_joint_noise: float = 0.03

    def __post_init__(self):
        spec = get_task(self.task)  # raises with a did-you-mean
        if self.variant not in spec.variants:
            raise ValueError(f"EnvConfig.variant={self.variant!r}; task {self.task} has {spec.variants}")
        if self.randomization not in RANDOMIZATION:
            raise ValueError(f"EnvConfig.randomization={self.randomization!r}; expected one of {RANDOMIZATION}")
        if self.camera_preset not in scene.CAMERA_PRESETS:
            raise ValueError(
                f"EnvConfig.camera_preset={self.camera_preset!r}; expected one of {tuple(scene.CAMERA_PRESETS)}"
            )
        bad = [c for c in self.cameras if c not in scene.CAMERAS]
        if bad:
            raise ValueError(f"EnvConfig.cameras: unknown {bad}, expected a subset of {scene.CAMERAS}")
        steps = 1.0 / (self.control_hz * scene.PHYSICS_DT)
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"EnvConfig.control_hz={self.control_hz} must divide the physics rate {1 / scene.PHYSICS_DT:.0f} Hz"
            )
        per_tactile = 1.0 / (self.tactile.rate_hz * scene.PHYSICS_DT)
        if abs(per_tactile - round(per_tactile)) > 1e-6:
            raise ValueError(f"TactileConfig.rate_hz={self.tactile.rate_hz} must divide the physics rate")


class TacAuraEnv:
    def __init__(self, cfg: EnvConfig = EnvConfig()):
        self.cfg = cfg
        self.spec = get_task(cfg.task)
        self.task = make_task(cfg.task, cfg.variant, cfg.variant_index, cfg.randomization)
        self.xml = scene.build_scene_xml(self.task.scene_parts(), shadows=cfg.shadows, cameras=cfg.camera_preset)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.task.bind(self.model)
        self.tactile = TactileSensor(self.model, cfg.tactile)
        self.substeps = int(round(1.0 / (cfg.control_hz * scene.PHYSICS_DT)))
        self.tactile_every = int(round(1.0 / (cfg.tactile.rate_hz * scene.PHYSICS_DT)))
        self.max_steps = cfg.max_steps or self.spec.max_steps
        self.arm_qadr = np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in robot.JOINT_NAMES])
        self.arm_dadr = np.array([self.model.jnt_dofadr[self.model.joint(n).id] for n in robot.JOINT_NAMES])
        self.finger_qadr = [self.model.jnt_qposadr[self.model.joint(f"finger_{p}").id] for p in PADS]
        self._renderer = None
        self.substep_hook: Callable[[TacAuraEnv], None] | None = None  # raw recorder, called every substep
        self.rng = np.random.default_rng(0)
        self.last_cmd = np.r_[robot.READY_Q, robot.GRIPPER_MAX_WIDTH]
        self.physics_steps = 0

    @property
    def instruction(self) -> str:
        return self.spec.instruction

    @property
    def renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            check_renderable()
            self._renderer = mujoco.Renderer(self.model, self.cfg.image_size, self.cfg.image_size)
        return self._renderer

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ---- episode ----------------------------------------------------------------------------
    def reset(self, seed: int) -> dict:
        self.rng = np.random.default_rng(seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q0 = robot.READY_Q + self.cfg.init_joint_noise * self.rng.standard_normal(7)
        d.qpos[self.arm_qadr] = q0
        for a in self.finger_qadr:
            d.qpos[a] = robot.GRIPPER_MAX_WIDTH / 2
        self.task.reset(d, self.rng)
        self.last_cmd = np.r_[q0, robot.GRIPPER_MAX_WIDTH]
        d.ctrl[:8] = self.last_cmd
        mujoco.mj_forward(m, d)
        for _ in range(40):  # let objects settle on the table
            mujoco.mj_step(m, d)
        self.tactile.reset(self.rng)
        self.tactile.update(m, d)
        self.t_step = 0
        self.physics_steps = 0  # since reset: the tactile clock of `advance`
        self.stages = [False, False, False]
        return self.observe()

    def step(self, action: np.ndarray) -> tuple[dict, dict]:
        a = np.asarray(action, dtype=float).reshape(8)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"TacAuraEnv.step: non-finite action {a}")
        a = np.r_[np.clip(a[:7], robot.JOINT_MIN, robot.JOINT_MAX), np.clip(a[7], 0.0, robot.GRIPPER_MAX_WIDTH)]
        self.advance(a, self.substeps)
        self.t_step += 1
        obs = self.observe()
        success = self.stages[2]
        info = {
            "stage": int(sum(self.stages)),
            "stages": tuple(self.stages),
            "success": success,
            "time": self.t_step / self.cfg.control_hz,
            "latent": dict(self.task.latent),
            "truncated": self.t_step >= self.max_steps,
        }
        return obs, info

    def advance(self, target: np.ndarray, n_substeps: int, on_tactile: Callable[[], None] | None = None) -> None:
        """Drive the arm from the last command to `target` (8,) over `n_substeps` physics steps.

        The joint targets are interpolated linearly, the gripper is set at once. The tactile sensor,
        the task's own dynamics and the stages advance every `tactile_every` physics steps counted
        since reset, so any command rate (also one above the tactile rate, where a command spans
        fewer substeps than a tactile period) keeps the sensor at its rate. `on_tactile` is called
        after each tactile update (teleoperation's recorder); `substep_hook` after every substep.
        """
        m, d = self.model, self.data
        prev = self.last_cmd
        dt_tactile = self.tactile_every * scene.PHYSICS_DT
        for k in range(n_substeps):
            d.ctrl[:7] = prev[:7] + (k + 1) / n_substeps * (target[:7] - prev[:7])
            d.ctrl[7] = target[7]
            mujoco.mj_step(m, d)
            self.physics_steps += 1
            if self.physics_steps % self.tactile_every == 0:
                self.tactile.update(m, d)
                self.task.advance(d, dt_tactile, self.rng)
                self._update_stages()
                if on_tactile is not None:
                    on_tactile()
            if self.substep_hook is not None:
                self.substep_hook(self)
        self.last_cmd = np.array(target, dtype=float)

    def _update_stages(self) -> None:
        cond = self.task.stage_conditions(self.data)
        for k in range(3):
            if not self.stages[k] and (k == 0 or self.stages[k - 1]) and cond[k]:
                self.stages[k] = True

    # ---- observation ------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        d = self.data
        width = sum(d.qpos[a] for a in self.finger_qadr)
        return np.r_[d.qpos[self.arm_qadr], width].astype(np.float32)

    def render(self, camera: str) -> np.ndarray:
        r = self.renderer
        r.update_scene(self.data, camera=camera)
        return r.render().copy()

    def observe(self) -> dict:
        """The observation of the current simulator state (reset and step return it; `tau.sim.probe` re-reads
        it after moving a joint without stepping: the tactile map is the latest one the last step sensed)."""
        images = {c: self.render(c) for c in self.cfg.cameras}
        return {"images": images, "tactile": self.tactile.read(), "state": self.state(), "task": self.spec.instruction}

    def privileged(self) -> dict:
        d = self.data
        hand = self.model.body("hand").id
        tcp = self.model.site("tcp").id
        out = self.task.privileged(d)
        out.update(
            tcp_pos=d.site_xpos[tcp].copy(),
            tcp_mat=d.site_xmat[tcp].reshape(3, 3).copy(),
            hand_mat=d.xmat[hand].reshape(3, 3).copy(),
            q=d.qpos[self.arm_qadr].copy(),
            held=self.task.held(d),
            stages=tuple(self.stages),
        )
        return out
