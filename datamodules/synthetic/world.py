"""SynthSim's world: the scene of one episode, its physical state, and the contact physics.

Workspace x, y in [-1, 1], z up from the table at 0. The follower end effector tracks the commanded
(leader) pose one step later but is blocked by surfaces, so during contact the command penetrates
the surface and the penetration is the contact force (units are arbitrary but consistent).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Scene geometry (workspace x, y in [-1, 1], z up from the table at 0).
Z_HIGH = 0.6  # transport height
Z_GRASP = 0.08  # gripper height when grasping an object on the table
TARGET_HALF = 0.15  # half-size of the target region
MARK_BINS = 16  # wipe progress resolution across the marked region
# Contact model (arbitrary but consistent units).
K_CONTACT = 10.0  # reaction force per unit command penetration
K_GRIP = 6.0  # grip force per unit of commanded closing beyond the object width
K_CHAMFER = 8.0  # lateral force per unit misalignment while pushing on the socket
FRICTION = 0.6  # wiping friction coefficient
F_CONTACT = 0.3  # force at which the operator recognises contact


@dataclass
class Scene:
    """Per-episode latent and visible layout."""

    task: str
    obj_xy: np.ndarray  # (2,) object start on the table (visible)
    goal_xy: np.ndarray  # (2,) target centre (visible)
    surface_h: float  # target surface height (invisible: drawn flat)
    in_hand: np.ndarray  # (2,) object offset in the grasp (invisible, felt as contact location)
    obj_width: float  # gripper opening at which the fingers touch the object
    mark_half: float  # half-width of the whiteboard mark (visible)
    speed: float  # operator speed factor
    grip_target: float  # grip force the operator squeezes to (invisible: the fingers stop at the object)
    push: float  # how far the operator pushes the leader past the felt surface (invisible, felt)
    depth: float = 0.12  # insertion depth once aligned


@dataclass
class World:
    """Physical state after a step (what the sensors see at the next frame)."""

    ee: np.ndarray  # (3,) measured end-effector position
    opening: float  # measured gripper opening in [0, 1]
    grasped: bool = False
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) environment force on the object
    grip_force: float = 0.0
    wiped: np.ndarray = field(default_factory=lambda: np.zeros(MARK_BINS))  # (MARK_BINS,) in [0, 1]
    stamped: bool = False
    obj: np.ndarray | None = None  # (3,) object position (bottom centre); None = still at its start

    def copy(self) -> World:
        return World(
            self.ee.copy(),
            self.opening,
            self.grasped,
            self.force.copy(),
            self.grip_force,
            self.wiped.copy(),
            self.stamped,
            None if self.obj is None else self.obj.copy(),
        )


def sample_scene(rng: np.random.Generator, task: str) -> Scene:
    obj = rng.uniform(-0.6, 0.6, 2)
    goal = rng.uniform(-0.6, 0.6, 2)
    while np.linalg.norm(goal - obj) < 0.5:
        goal = rng.uniform(-0.6, 0.6, 2)
    offset_scale = 0.08 if task in ("plug", "usb") else 0.04
    return Scene(
        task=task,
        obj_xy=obj,
        goal_xy=goal,
        surface_h=float(rng.uniform(0.08, 0.3)),
        in_hand=rng.uniform(-offset_scale, offset_scale, 2),
        obj_width=float(rng.uniform(0.25, 0.45)),
        mark_half=float(rng.uniform(0.08, 0.14)),
        speed=float(rng.uniform(0.85, 1.0)),
        grip_target=float(rng.uniform(0.5, 3.0)),
        push=float(rng.uniform(0.05, 0.4)),
    )


def inserted(scene: Scene, world: World) -> bool:
    return scene.task in ("plug", "usb") and world.grasped and world.ee[2] < scene.surface_h - 1e-6


def surface_floor(scene: Scene, world: World, ee_xy: np.ndarray) -> float:
    """Lowest reachable end-effector height at ee_xy: the target surface, or the hole once aligned."""
    if not world.grasped or np.abs(ee_xy - scene.goal_xy).max() > TARGET_HALF:
        return 0.0
    aligned = np.abs(ee_xy + scene.in_hand - scene.goal_xy).max() < 0.02
    if scene.task in ("plug", "usb") and (aligned or inserted(scene, world)):
        return scene.surface_h - scene.depth
    return scene.surface_h


def step_physics(scene: Scene, world: World, cmd: np.ndarray, grip_cmd: float) -> World:
    """Follower tracks the command, blocked by surfaces; returns the new world (forces included)."""
    new = world.copy()
    floor = surface_floor(scene, world, cmd[:2])
    xy = scene.goal_xy - scene.in_hand if inserted(scene, world) else cmd[:2]  # the hole holds the object
    new.ee = np.array([xy[0], xy[1], max(cmd[2], floor)])
    fz = K_CONTACT * (new.ee[2] - cmd[2])
    fxy = contact_lateral(scene, world, new.ee, fz)
    new.force = np.array([fxy[0], fxy[1], fz])
    update_grip(scene, new, grip_cmd)
    update_marks(scene, world, new, fz)
    if new.grasped:  # a released object stays where it was let go (e.g. in the socket)
        new.obj = new.ee + np.r_[scene.in_hand, 0.0]
    return new


def contact_lateral(scene: Scene, world: World, ee: np.ndarray, fz: float) -> np.ndarray:
    if fz <= 0:
        return np.zeros(2)
    if scene.task in ("plug", "usb"):  # the chamfer pushes the object towards the hole centre
        return -K_CHAMFER * np.clip(ee[:2] + scene.in_hand - scene.goal_xy, -0.1, 0.1) * min(fz, 1.0)
    velocity = ee[:2] - world.ee[:2]
    speed = np.linalg.norm(velocity)
    return -FRICTION * fz * velocity / speed if speed > 1e-6 else np.zeros(2)


def update_grip(scene: Scene, world: World, grip_cmd: float) -> None:
    near = np.linalg.norm(world.ee[:2] - scene.obj_xy) < 0.05 and world.ee[2] <= Z_GRASP + 0.01
    holding = world.grasped or (near and grip_cmd < scene.obj_width)
    world.grasped = bool(holding and grip_cmd < scene.obj_width)
    world.opening = max(grip_cmd, scene.obj_width) if world.grasped else grip_cmd
    world.grip_force = K_GRIP * (scene.obj_width - grip_cmd) if world.grasped else 0.0


def update_marks(scene: Scene, old: World, new: World, fz: float) -> None:
    if fz <= 0:
        return
    if scene.task == "stamp" and fz >= 1.5:
        new.stamped = True
    if scene.task == "wipe":
        lo, hi = sorted((old.ee[0], new.ee[0]))
        edges = scene.goal_xy[0] + np.linspace(-scene.mark_half, scene.mark_half, MARK_BINS + 1)
        centres = 0.5 * (edges[:-1] + edges[1:])  # (MARK_BINS,)
        new.wiped[(centres >= lo - 0.06) & (centres <= hi + 0.06)] = 1.0
