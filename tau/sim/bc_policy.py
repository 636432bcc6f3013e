"""The policy side of ladder rung 3b (`tau.sim.bc`): the MLP, its input features and `eval.py policy=bc`.

Kept apart from tau/sim/bc.py (collection, training, the CLI), which imports the evaluation, so that
the evaluation can build this policy without an import loop.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

BC_FILE, WEIGHTS_FILE = "bc.json", "model.safetensors"


def features(state: np.ndarray, privileged: np.ndarray, task: np.ndarray, n_tasks: int) -> np.ndarray:
    """[state, sign(p) log(1 + |p|), task one-hot] (N, 8 + P + T), float32 (the privileged model's squash)."""
    squashed = np.sign(privileged) * np.log1p(np.abs(privileged))
    return np.concatenate([state, squashed, np.eye(n_tasks)[task]], axis=1).astype(np.float32)


def make_mlp(in_dim: int, out_dim: int, hidden: int, depth: int):
    from torch import nn

    layers, width = [], in_dim
    for _ in range(depth):
        layers += [nn.Linear(width, hidden), nn.GELU()]
        width = hidden
    return nn.Sequential(*layers, nn.Linear(width, out_dim))


def object_error(seed: int, mm: float) -> np.ndarray:
    """(3,) metres: `mm` millimetres in the table plane, its direction drawn from the trial's seed."""
    angle = np.random.default_rng([seed, 0x0B7E]).uniform(0.0, 2.0 * np.pi)
    return np.array([np.cos(angle), np.sin(angle), 0.0]) * mm / 1000.0


def object_noise(rng: np.random.Generator, rms_mm: float) -> np.ndarray:
    """(3,) metres: a Gaussian draw in the table plane whose 2-D norm has RMS `rms_mm` millimetres."""
    if rms_mm == 0:
        return np.zeros(3)
    xy = rng.normal(0.0, rms_mm / np.sqrt(2.0), size=2)
    return np.array([xy[0], xy[1], 0.0]) / 1000.0


class BCPolicy:
    """`eval.py policy=bc ckpt=DIR`: the saved MLP behind the eval policy interface (reads the env's
    privileged state, no image). Loads weights only (safetensors) and checks every shape.

    object_error_mm: the object's position in the state it reads is displaced by this many mm, in a
    direction of the table plane drawn per trial from the trial's seed and held for the trial (ours: the
    perception-error budget, what a vision encoder that locates the object this far off would feed an
    otherwise good controller; 0 = the true state).
    object_noise_mm: on top, a fresh Gaussian error in the table plane at every query (chunk), RMS this
    many mm, drawn from a generator seeded by the trial's seed (an encoder whose error varies from frame
    to frame rather than a bias; 0 = none)."""

    reads_images = False

    def __init__(self, ckpt: str | Path, object_error_mm: float = 0.0, object_noise_mm: float = 0.0):
        for name, mm in (("object_error_mm", object_error_mm), ("object_noise_mm", object_noise_mm)):
            if not (np.isfinite(mm) and mm >= 0):
                raise ValueError(f"BCPolicy: {name}={mm}; expected a finite value >= 0 (mm)")
        self.object_error_mm, self.object_noise_mm = float(object_error_mm), float(object_noise_mm)
        import torch
        from safetensors.torch import load_file

        d = Path(ckpt)
        try:
            rec = json.loads((d / BC_FILE).read_text())
            state = load_file(str(d / WEIGHTS_FILE))
        except (OSError, ValueError) as e:
            raise ValueError(f"{d}: not a tau.sim.bc checkpoint ({BC_FILE} + {WEIGHTS_FILE}): {e}") from e
        c = rec["config"]
        self.tasks, self.action_horizon = list(rec["tasks"]), int(c["horizon"])
        # the env its demonstrations were collected in: evaluation defaults to it, as for a τ checkpoint
        self.sim_env = {k: c[k] for k in ("randomization", "camera_preset") if c.get(k)}
        self.norm = {k: np.asarray(rec[k], np.float32) for k in ("x_mean", "x_std", "y_mean", "y_std")}
        in_dim, out_dim = len(self.norm["x_mean"]), len(self.norm["y_mean"])
        if out_dim != self.action_horizon * 8:
            raise ValueError(
                f"{d / BC_FILE}: y_mean has {out_dim} values; expected horizon x 8 = {self.action_horizon * 8}"
            )
        self.net = make_mlp(in_dim, out_dim, int(c["hidden"]), int(c["depth"])).eval()
        self.net.load_state_dict(state, strict=True)  # a shape or key mismatch raises, naming the tensor
        self.torch = torch

    def bind(self, env, seed: int) -> None:
        if env.spec.name not in self.tasks:
            raise ValueError(f"policy=bc was trained on tasks {self.tasks}; the env runs {env.spec.name!r}")
        self.env, self.task = env, self.tasks.index(env.spec.name)
        self.offset = object_error(seed, self.object_error_mm)
        self.rng = np.random.default_rng([seed, 0x0B7F])

    def predict_action(self, obs: dict) -> np.ndarray:
        from tau.sim.collect import displace_object, privileged_vector

        state = np.asarray(obs["state"], np.float32)[None]  # (1, 8)
        offset = self.offset + object_noise(self.rng, self.object_noise_mm)  # (3,) m
        privileged = displace_object(privileged_vector(self.env), offset)[None]  # (1, P)
        x = features(state, privileged, np.array([self.task]), len(self.tasks))  # (1, D)
        with self.torch.no_grad():
            y = self.net(self.torch.from_numpy((x - self.norm["x_mean"]) / self.norm["x_std"]))[0].numpy()
        return (y * self.norm["y_std"] + self.norm["y_mean"]).reshape(self.action_horizon, 8)  # (H, 8)
