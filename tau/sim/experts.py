"""Scripted experts with privileged state: task-space waypoints -> DLS IK -> 10 Hz joint targets.

Each expert is a generator of (tcp position, tcp rotation, gripper width) per control step that
reads the privileged state every step (object pose, in-hand pose, hole pose, contact forces), so
it is closed-loop like a teleoperator with tactile feedback. Noise (`ExpertConfig`) perturbs the
free-space waypoints, the speeds and the joint targets; it is reduced near contact.
This module holds the shared machinery; the task experts are in experts_insertion.py and
experts_contact.py, and the registry (tau/sim/registry.py, `make_expert`) says which task uses which.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from tau.sim import robot
from tau.sim.ik import IK
from tau.sim.tasks.base import rotz

DOWN = np.diag([1.0, -1.0, -1.0])  # TCP orientation pointing down with zero yaw (the ready pose)
PAD_ABOVE_TCP = 0.012  # pads' centre is this far behind the fingertip centre (robot.hand_xml)


@dataclass(frozen=True)
class ExpertConfig:
    """Args:
    noise: master switch; waypoint_std (m) on free-space waypoints, joint_std (rad) per step away
        from contact, speed_jitter relative, timing_jitter extra random wait steps (0..n).
    speed: free-space TCP speed (m/s); slow_speed near contact.
    dart_std: DART-style execution noise (Laskey et al. 2017, "DART: Noise Injection for Robust
        Imitation Learning"; ours: 0 = off, the default): the std (rad) of a perturbation added to the
        7 joint targets the env *executes*, while the data set records the expert's own target as the
        label. The expert keeps steering from its own commanded pose and re-reads the object state, so
        the labels show how to return to its path from states off it: the recovery data a policy needs
        once its own errors compound. The perturbation is an AR(1) process per joint,
        e_t = dart_rho e_{t-1} + sqrt(1 - dart_rho^2) dart_std xi_t (stationary std dart_std),
        scaled by dart_near_contact while the expert is near contact (grasp descent, insertion, pressing).
    """

    noise: bool = True
    waypoint_std: float = 0.004
    joint_std: float = 0.002
    speed_jitter: float = 0.2
    timing_jitter: int = 2
    speed: float = 0.25
    slow_speed: float = 0.03
    dart_std: float = 0.0
    dart_rho: float = 0.9
    dart_near_contact: float = 0.25

    def __post_init__(self) -> None:
        if self.dart_std < 0 or not 0 <= self.dart_rho < 1 or not 0 <= self.dart_near_contact <= 1:
            raise ValueError(
                f"ExpertConfig: dart_std={self.dart_std} must be >= 0, dart_rho={self.dart_rho} in [0, 1) and "
                f"dart_near_contact={self.dart_near_contact} in [0, 1]"
            )


Pose = tuple[np.ndarray, np.ndarray, float]


def hand_yaw_for(obj_mat: np.ndarray, symmetry: float = math.pi) -> float:
    """Hand yaw that closes the fingers across the object's y axis, chosen nearest to zero."""
    yaw = math.atan2(obj_mat[1, 0], obj_mat[0, 0])
    return (yaw + symmetry / 2) % symmetry - symmetry / 2


def nearest_symmetric(R_goal: np.ndarray, R_now: np.ndarray, symmetry: float) -> np.ndarray:
    """The rotation R_goal · Rz(k·symmetry) closest in yaw to R_now."""
    best, best_err = R_goal, np.inf
    for k in range(int(round(2 * math.pi / symmetry))):
        Rk = R_goal @ rotz(k * symmetry)
        err = np.arccos(np.clip((np.trace(Rk.T @ R_now) - 1) / 2, -1, 1))
        if err < best_err:
            best, best_err = Rk, err
    return best


class Expert:
    """Drives an env; `act()` returns the next action (8,)."""

    def __init__(self, env, cfg: ExpertConfig = ExpertConfig(), seed: int = 0):
        self.env, self.cfg = env, cfg
        self.rng = np.random.default_rng(seed + 7919)
        self.ik = IK(env.model)
        self.reset()

    def reset(self) -> None:
        self.q_cmd = self.env.state()[:7].astype(float)
        self.p_cmd, self.R_cmd = self.ik.fk(self.q_cmd)
        self.grip = robot.GRIPPER_MAX_WIDTH
        self.near_contact = False
        self.corr = np.zeros(3)
        self.plan: Iterator[Pose] = self.script()
        self.done = False
        self.dart_state: np.ndarray | None = None  # the AR(1) execution noise (7,), see ExpertConfig

    # ---- primitives -------------------------------------------------------------------------
    def priv(self) -> dict:
        return self.env.privileged()

    def jitter(self, std: float | None = None) -> np.ndarray:
        if not self.cfg.noise:
            return np.zeros(3)
        return (self.cfg.waypoint_std if std is None else std) * self.rng.standard_normal(3)

    def speed(self, base: float) -> float:
        if not self.cfg.noise:
            return base
        return base * (1.0 + self.cfg.speed_jitter * self.rng.uniform(-1, 1))

    def move(
        self, target_fn, speed: float, grip: float | None = None, tol: float = 1e-3, max_steps: int = 80
    ) -> Iterator[Pose]:
        """Step the commanded TCP pose towards target_fn() (re-evaluated each step) at `speed`."""
        v = self.speed(speed) / self.env.cfg.control_hz
        for _ in range(max_steps):
            p_t, R_t = target_fn()
            d = p_t - self.p_cmd
            n = float(np.linalg.norm(d))
            p = p_t if n <= v else self.p_cmd + d * (v / n)
            # orientation: slerp-like step, full rotation over the same number of steps as the translation
            frac = 1.0 if n <= v else v / n
            R = _interp_rot(self.R_cmd, R_t, min(1.0, max(frac, 0.15)))
            yield p, R, self.grip if grip is None else grip
            if n <= tol:
                return

    def wait(self, steps: int, grip: float | None = None) -> Iterator[Pose]:
        extra = int(self.rng.integers(0, self.cfg.timing_jitter + 1)) if self.cfg.noise else 0
        for _ in range(steps + extra):
            yield self.p_cmd, self.R_cmd, self.grip if grip is None else grip

    def set_grip(self, width: float, steps: int) -> Iterator[Pose]:
        self.grip = width
        yield from self.wait(steps)

    def act(self) -> np.ndarray:
        try:
            p, R, g = next(self.plan)
        except StopIteration:
            self.done = True
            p, R, g = self.p_cmd, self.R_cmd, self.grip
        q, _ = self.ik.solve(self.q_cmd, p, R)
        self.p_cmd, self.R_cmd, self.grip, self.q_cmd = p, R, g, q
        out = q.copy()
        if self.cfg.noise and not self.near_contact:
            out += self.cfg.joint_std * self.rng.standard_normal(7)
        return np.r_[out, g].astype(np.float32)

    def tcp_for_object(
        self, pr: dict, p_goal: np.ndarray, R_goal: np.ndarray, track: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """TCP pose that puts the object frame at (p_goal, R_goal), given the measured in-hand pose.

        track: integrate the object's position error (right in free space and for insertion; wrong
        when pressing, where the lag *is* the force)."""
        Ro, po = pr["obj_mat"], pr["obj_pos"]
        R_rel = Ro.T @ pr["tcp_mat"]
        p_rel = Ro.T @ (pr["tcp_pos"] - po)
        p = p_goal + R_goal @ p_rel
        if track:
            # Integral action on the object's own position error near the goal: removes the static
            # offset of the compliant arm, including the part due to wrist orientation lag.
            err = p_goal - po
            if np.linalg.norm(err) < 0.01:
                self.corr = np.clip(self.corr + 0.3 * err, -0.005, 0.005)
            p = p + self.corr
        return p, R_goal @ R_rel

    def script(self) -> Iterator[Pose]:
        raise NotImplementedError

    def execution_noise(self) -> np.ndarray:
        """The DART perturbation (7,) of the joint targets executed this step (zeros when dart_std = 0);
        call once per step, after `act()` (whose return value stays the label)."""
        c = self.cfg
        if not c.dart_std:
            return np.zeros(7)
        if self.dart_state is None:
            self.dart_state = c.dart_std * self.rng.standard_normal(7)  # start in the stationary law
        else:
            xi = self.rng.standard_normal(7)
            self.dart_state = c.dart_rho * self.dart_state + math.sqrt(1 - c.dart_rho**2) * c.dart_std * xi
        return self.dart_state * (c.dart_near_contact if self.near_contact else 1.0)

    def executed(self, action: np.ndarray) -> np.ndarray:
        """What the env executes for the label `action` (8,): the label plus this step's DART perturbation
        of the 7 joint targets (a copy; the label itself is unchanged)."""
        out = np.array(action, dtype=np.float32)
        out[:7] += self.execution_noise().astype(np.float32)
        return out

    def grasped(self) -> None:
        """Called once the fingers have closed on the object, before the lift (a hook for subclasses)."""

    # ---- shared: top-down grasp and lift of the task object ---------------------------------
    def grasp_and_lift(self, lift: float = 0.10) -> Iterator[Pose]:
        pr = self.priv()
        yaw = hand_yaw_for(pr["obj_mat"])
        R = rotz(yaw) @ DOWN
        grasp_z = pr["fin_center_z"] - PAD_ABOVE_TCP + pr.get("grasp_height_offset", 0.0)
        above = pr["obj_pos"] + pr["obj_mat"] @ np.array([0, 0, grasp_z]) + np.array([0, 0, 0.10])
        above = above + self.jitter()
        self.grip = robot.GRIPPER_MAX_WIDTH
        yield from self.move(lambda: (above, R), self.cfg.speed, tol=2e-3)
        self.near_contact = True

        def grasp_target():
            pr = self.priv()
            return pr["obj_pos"] + pr["obj_mat"] @ np.array([0, 0, grasp_z]), R

        yield from self.move(grasp_target, 0.12, tol=5e-4)
        yield from self.wait(1)
        yield from self.set_grip(0.0, 5)
        self.grasped()
        target = self.p_cmd + np.array([0, 0, lift])
        yield from self.move(lambda: (target, R), 0.15, tol=2e-3)
        self.near_contact = False


def _interp_rot(R0: np.ndarray, R1: np.ndarray, frac: float) -> np.ndarray:
    import mujoco

    q0, q1, dq = np.zeros(4), np.zeros(4), np.zeros(4)
    mujoco.mju_mat2Quat(q0, R0.reshape(9))
    mujoco.mju_mat2Quat(q1, R1.reshape(9))
    mujoco.mju_negQuat(dq, q0)
    rel = np.zeros(4)
    mujoco.mju_mulQuat(rel, q1, dq)
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, rel, 1.0)
    step = np.zeros(4)
    mujoco.mju_axisAngle2Quat(step, vel / (np.linalg.norm(vel) + 1e-12), np.linalg.norm(vel) * frac)
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, step, q0)
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, out)
    return m.reshape(3, 3)
