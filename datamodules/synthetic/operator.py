"""SynthSim's scripted teleoperator (the leader's commanded pose, reacting to felt contact) and
the fixed arm kinematics that turn poses into the 7 joint values of state and action."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datamodules.synthetic.world import (
    F_CONTACT,
    K_CHAMFER,
    Z_GRASP,
    Z_HIGH,
    Scene,
    World,
    step_physics,
)


@dataclass
class Trajectory:
    """Per 10 Hz step t: the world observed at t and the command issued at t."""

    worlds: list[World]
    cmds: np.ndarray  # (T, 3) commanded end-effector position
    grip_cmds: np.ndarray  # (T,)
    stages: np.ndarray  # (T,) int64


def move_towards(pos: np.ndarray, goal: np.ndarray, max_step: float) -> np.ndarray:
    delta = goal - pos
    dist = np.linalg.norm(delta)
    return goal.copy() if dist <= max_step else pos + delta * (max_step / dist)


class Operator:
    """The scripted teleoperator: decides the next command from what it sees and feels."""

    def __init__(self, scene: Scene, rng: np.random.Generator) -> None:
        self.scene, self.rng = scene, rng
        self.cmds: list[np.ndarray] = []
        self.grips: list[float] = []
        self.stages: list[int] = []
        self.worlds: list[World] = []
        self.world = World(ee=np.array([0.0, 0.0, 0.7]) + rng.uniform(-0.1, 0.1, 3), opening=1.0)

    def issue(self, cmd: np.ndarray, grip: float, stage: int) -> None:
        cmd = cmd + np.r_[self.rng.normal(0.0, 0.004, 2), 0.0]  # hand tremor, not in the state
        self.worlds.append(self.world)
        self.cmds.append(cmd)
        self.grips.append(grip)
        self.stages.append(stage)
        self.world = step_physics(self.scene, self.world, cmd, grip)

    def go_to(self, goal: np.ndarray, grip: float, stage: int, speed: float = 0.11) -> None:
        for _ in range(40):
            cmd = move_towards(self.world.ee, goal, speed * self.scene.speed)
            self.issue(cmd, grip, stage)
            if np.array_equal(cmd, goal):
                return

    def close_gripper(self, stage: int) -> None:
        grip = self.grips[-1] if self.grips else 1.0
        while self.world.grip_force < self.scene.grip_target and grip > 0:
            grip = max(grip - 0.15, 0.0)
            self.issue(self.world.ee.copy(), grip, stage)

    def descend_to_contact(self, grip: float, stage: int) -> None:
        cmd = self.world.ee.copy()
        for _ in range(40):
            if self.world.force[2] >= F_CONTACT:
                return
            cmd = np.r_[cmd[:2], cmd[2] - 0.06 * self.scene.speed]
            self.issue(cmd, grip, stage)

    def run(self) -> Trajectory:
        s, grip = self.scene, 0.0
        self.go_to(np.r_[s.obj_xy, Z_HIGH], 1.0, 1)
        self.go_to(np.r_[s.obj_xy, Z_GRASP], 1.0, 1, speed=0.1)
        self.close_gripper(1)
        grip = self.grips[-1]
        self.go_to(np.r_[self.world.ee[:2], Z_HIGH], grip, 2)
        self.go_to(np.r_[s.goal_xy, Z_HIGH], grip, 2)
        self.descend_to_contact(grip, 2)
        {"plug": self.insert, "usb": self.insert, "stamp": self.press, "wipe": self.wipe}[s.task](grip)
        self.retreat(grip)
        return Trajectory(self.worlds, np.array(self.cmds), np.array(self.grips), np.array(self.stages))

    def insert(self, grip: float) -> None:
        """Follow the shear (chamfer push) until aligned, then push down to the bottom."""
        bottom = self.scene.surface_h - self.scene.depth
        for _ in range(30):
            lateral = self.world.force[:2] / K_CHAMFER  # felt misalignment, towards the hole
            cmd = np.r_[self.world.ee[:2] + 0.6 * lateral, self.world.ee[2] - self.scene.push]
            self.issue(cmd, grip, 3)
            if self.world.ee[2] <= bottom + 1e-6 and self.world.force[2] >= F_CONTACT:
                break
        for _ in range(2):
            self.issue(np.r_[self.world.ee[:2], bottom - self.scene.push], grip, 3)

    def press(self, grip: float) -> None:
        """Press deeper until the felt force reaches the stamping force, hold, release the pressure."""
        cmd = self.cmds[-1].copy()
        target = self.rng.uniform(1.2, 3.0)
        for _ in range(20):
            if self.world.force[2] >= target:
                break
            cmd = np.r_[cmd[:2], cmd[2] - 0.04]
            self.issue(cmd, grip, 3)
        for _ in range(3):
            self.issue(cmd, grip, 3)

    def wipe(self, grip: float) -> None:
        """Sweep across the visible mark twice, keeping a felt contact force."""
        s = self.scene
        depth = self.scene.push
        ends = [s.goal_xy[0] - s.mark_half - 0.04, s.goal_xy[0] + s.mark_half + 0.04] * 2
        for x_end in ends:
            for _ in range(12):
                xy = move_towards(self.world.ee[:2], np.array([x_end, s.goal_xy[1]]), 0.07 * s.speed)
                self.issue(np.r_[xy, s.surface_h - depth], grip, 3)
                if abs(self.world.ee[0] - x_end) < 0.02:
                    break

    def retreat(self, grip: float) -> None:
        if self.scene.task in ("plug", "usb"):
            for g in (0.5, 1.0):
                grip = g
                self.issue(self.world.ee.copy(), grip, 0)
        self.go_to(np.r_[self.world.ee[:2], Z_HIGH], grip, 0, speed=0.1)


def simulate(scene: Scene, rng: np.random.Generator) -> Trajectory:
    return Operator(scene, rng).run()


# ----------------------------------------------------------------------------- kinematics
def arm_joints(ee: np.ndarray) -> np.ndarray:
    """A fixed smooth map from end-effector positions (..., 3) to 7 arm joints (..., 7) (base at x = -1.5)."""
    x, y, z = ee[..., 0] + 1.5, ee[..., 1], ee[..., 2]
    yaw = np.arctan2(y, x)
    reach = np.hypot(x, y) - 1.5
    return np.stack(
        [
            yaw,
            0.8 * reach + 0.5 * z,
            0.1 * np.sin(yaw),
            -1.2 * (z - 0.4) - 0.5 * reach - 1.8,
            0.2 * y,
            1.5 + 0.6 * (z - 0.4) + 0.3 * reach,
            0.785 + 0.5 * yaw,
        ],
        axis=-1,
    )


def joint_vector(ee: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    return np.concatenate([arm_joints(ee), np.asarray(gripper)[..., None]], axis=-1).astype(np.float32)  # (..., 8)
