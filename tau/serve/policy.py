"""`InferencePolicy`: a trained checkpoint as `infer(obs) -> {"actions", "policy_timing"}` on raw observations.

The observation is what a robot has, unprocessed, and is also the wire format of the server:

    {"images":  {camera: uint8 (H, W, 3)},             any H, W; one entry per policy camera
     "tactile": {"left"|"right": float (3, h, w)},     raw [normal, shear_x, shear_y]; τ only
     "state":   float (S,),                            raw joint positions + gripper
     "prompt":  str,                                   the task instruction
     "noise_seed": int (optional)}                     this request's flow-matching noise

`infer` validates every field (keys, dtypes, shapes, finite values) and raises `ObservationError`
naming the key, what it got and what it expected, then runs the processor of the checkpoint
(`tau.policy.TauPolicy.batch`: resize with pad, scaling, normalization with the checkpoint's
statistics), flow-matching sampling, and un-normalization. It returns `actions` (H, robot_dim)
float32 in robot units and `policy_timing` in milliseconds.

Noise: a request with `noise_seed` draws its noise from `torch.Generator().manual_seed(noise_seed)`,
so its answer depends only on the observation, whichever client sent it and in which order;
without it the noise comes from the policy's own generator, seeded with `seed` at load (and by
`reset(seed)`). The request key is our extension of the openpi protocol (openpi has no seed);
clients that do not send it get openpi's behaviour.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from datamodules.datamodule import ACTION_KEY, STATE_KEY
from tau import sensors
from tau.policy import TauPolicy, load_policy

OBS_KEYS = ("images", "tactile", "state", "prompt", "noise_seed")
MAX_PROMPT_CHARS = 2000
MAX_SEED = 2**63 - 1


class ObservationError(ValueError):
    """An observation the policy cannot run on; the message names the key, the value and what was expected."""


@dataclass(frozen=True)
class ObservationSpec:
    """What `infer` expects and returns; sent to clients as the server's metadata."""

    cameras: tuple[str, ...]
    sensors: tuple[str, ...]  # empty for a policy without tactile input (π0.5)
    state_dim: int
    action_horizon: int
    action_dim: int
    image_size: int

    def to_dict(self) -> dict:
        """Plain data: shapes with None for "any size"; dtypes as numpy names."""
        obs = {
            "images": {c: {"dtype": "uint8", "shape": [None, None, 3], "layout": "HWC"} for c in self.cameras},
            "state": {"dtype": "float32", "shape": [self.state_dim]},
            "prompt": {"type": "str", "max_chars": MAX_PROMPT_CHARS},
            "noise_seed": {"type": "int", "optional": True, "range": [0, MAX_SEED]},
        }
        if self.sensors:
            obs["tactile"] = {
                s: {"dtype": "float32", "shape": [3, None, None], "channels": ["normal", "shear_x", "shear_y"]}
                for s in self.sensors
            }
        return {
            "observation": obs,
            "actions": {"dtype": "float32", "shape": [self.action_horizon, self.action_dim]},
            "image_size": self.image_size,  # the model's resolution: clients may resize to it to save bandwidth
        }


def _array(value, where: str) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise ObservationError(f"{where} must be a numpy array, got {type(value).__name__}")
    return value


def _float_array(value, where: str, shape_ok, expected: str) -> np.ndarray:
    """A float array of an accepted shape, cast to float32 and checked finite."""
    x = _array(value, where)
    if x.dtype.kind != "f":
        raise ObservationError(f"{where} must be a float array, got dtype {x.dtype}")
    if not shape_ok(x.shape):
        raise ObservationError(f"{where} must have shape {expected}, got {x.shape}")
    with np.errstate(over="ignore"):  # an overflow becomes inf, reported just below
        x = x.astype(np.float32)  # a copy: the input may be a read-only view on a network buffer
    if not np.isfinite(x).all():
        bad = int((~np.isfinite(x)).sum())
        raise ObservationError(f"{where} has {bad} non-finite value(s) (NaN/inf, after the cast to float32)")
    return x


class InferencePolicy:
    """Args:
    policy: the loaded checkpoint (`tau.policy.TauPolicy`).
    seed: seeds the noise of requests without `noise_seed`.
    compile: torch.compile the transformer, the vision tower and the tactile module (first call compiles).
    """

    def __init__(self, policy: TauPolicy, seed: int = 0, compile: bool = False) -> None:
        self.policy = policy
        self.seed = seed
        self._generator = torch.Generator().manual_seed(seed)
        self._lock = threading.Lock()  # one inference at a time: callers may be threads
        model = policy.model
        self.spec = ObservationSpec(
            cameras=tuple(policy.cameras),
            sensors=sensors.SENSORS if policy.uses_tactile else (),
            state_dim=policy.normalizer.dim(STATE_KEY),
            action_horizon=model.action_horizon,
            action_dim=policy.normalizer.dim(ACTION_KEY),
            image_size=model.image_size,
        )
        self.noise_shape = (1, model.action_horizon, model.backbone.config.max_action_dim)  # (1, H, A)
        self.num_steps = policy.num_steps or model.config.num_steps
        self.compiled = compile
        if compile:
            self._compile()

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, device: str = "cpu", num_steps: int | None = None, seed: int = 0, compile: bool = False
    ) -> InferencePolicy:
        return cls(load_policy(path, device=device, num_steps=num_steps), seed=seed, compile=compile)

    def _compile(self) -> None:
        model = self.policy.model
        model.backbone.paligemma_with_expert.compile()
        model.backbone.vision_tower.compile()
        if getattr(model, "tactile", None) is not None:
            model.tactile.compile()

    # ------------------------------------------------------------------ the interface
    def reset(self, seed: int | None = None) -> None:
        """Re-seed the policy's generator (to `seed`, or the load-time seed)."""
        with self._lock:
            self._generator.manual_seed(self.seed if seed is None else seed)

    def metadata(self) -> dict:
        model = self.policy.model
        sim_env = getattr(self.policy, "sim_env", None)  # the training set's simulator options, when recorded
        return {
            **self.spec.to_dict(),
            **({"sim_env": sim_env} if sim_env else {}),
            "policy": {
                "kind": "tau" if self.policy.uses_tactile else "pi05",
                "model": type(model).__name__,
                "ablation": getattr(model.config, "ablation", None),
                "size": model.backbone.config.size_name,
                "num_steps": self.num_steps,
                "parameters": sum(p.numel() for p in model.parameters()),
                "device": str(self.policy.device),
                "compiled": self.compiled,
            },
        }

    def infer(self, obs: dict) -> dict:
        t0 = time.perf_counter()
        clean = self.validate(obs)
        with self._lock:
            t1 = time.perf_counter()
            batch = self.policy.batch(clean)
            noise = self._noise(clean.get("noise_seed"))
            t2 = time.perf_counter()
            with torch.no_grad():
                normalized = self.policy.model.predict_action(batch, noise=noise, num_steps=self.num_steps)
            if normalized.is_cuda:
                torch.cuda.synchronize(normalized.device)
            t3 = time.perf_counter()
            actions = self.policy.raw_actions(normalized[0], clean["state"])  # (H, a) raw (delta actions: + state)
        t4 = time.perf_counter()
        ms = 1000.0
        return {
            "actions": np.ascontiguousarray(actions, dtype=np.float32),
            "policy_timing": {
                "infer_ms": (t4 - t0) * ms,
                "validate_ms": (t1 - t0) * ms,
                "preprocess_ms": (t2 - t1) * ms,
                "model_ms": (t3 - t2) * ms,
                "postprocess_ms": (t4 - t3) * ms,
            },
        }

    def warmup(self) -> None:
        """One inference on a neutral observation (with compile=True this is where compilation happens)."""
        self.infer(self.example_observation())

    def example_observation(self) -> dict:
        r, s = self.spec.image_size, self.spec
        obs = {
            "images": {c: np.zeros((r, r, 3), np.uint8) for c in s.cameras},
            "state": np.zeros(s.state_dim, np.float32),
            "prompt": "warm up",
            "noise_seed": 0,
        }
        if s.sensors:
            obs["tactile"] = {side: np.zeros((3, r, r), np.float32) for side in s.sensors}
        return obs

    # ------------------------------------------------------------------ validation
    def _noise(self, noise_seed: int | None) -> torch.Tensor:
        gen = self._generator if noise_seed is None else torch.Generator().manual_seed(noise_seed)
        noise = torch.randn(self.noise_shape, generator=gen)  # (1, H, A), drawn on CPU: same on every device
        return noise.to(self.policy.device)

    def validate(self, obs) -> dict:
        """The observation checked field by field; returns the processor's input (float32 copies, "task")."""
        if not isinstance(obs, dict):
            raise ObservationError(f"the observation must be a dict (msgpack map), got {type(obs).__name__}")
        unknown = sorted(str(k) for k in obs if k not in OBS_KEYS or (k == "tactile" and not self.spec.sensors))
        if unknown:
            raise ObservationError(f"obs has unknown key(s) {unknown}; this policy reads {self._expected_keys()}")
        missing = [k for k in self._expected_keys() if k not in obs]
        if missing:
            raise ObservationError(f"obs lacks key(s) {missing}; this policy reads {self._expected_keys()}")
        clean = {
            "images": self._images(obs["images"]),
            "state": _float_array(
                obs["state"], "obs['state']", lambda s: s == (self.spec.state_dim,), f"({self.spec.state_dim},)"
            ),
            "task": self._prompt(obs["prompt"]),
        }
        if self.spec.sensors:
            clean["tactile"] = self._tactile(obs["tactile"])
        if obs.get("noise_seed") is not None:
            clean["noise_seed"] = self._seed(obs["noise_seed"])
        return clean

    def _expected_keys(self) -> list[str]:
        return ["images", *(["tactile"] if self.spec.sensors else []), "state", "prompt"]

    def _named_maps(self, value, key: str, names: tuple[str, ...]) -> dict:
        if not isinstance(value, dict):
            raise ObservationError(f"obs[{key!r}] must be a dict {{name: array}}, got {type(value).__name__}")
        if sorted(map(str, value)) != sorted(names):
            raise ObservationError(f"obs[{key!r}] has {sorted(map(str, value))}; expected exactly {list(names)}")
        return value

    def _images(self, value) -> dict:
        out = {}
        for cam, frame in self._named_maps(value, "images", self.spec.cameras).items():
            where = f"obs['images'][{cam!r}]"
            x = _array(frame, where)
            if x.dtype != np.uint8 or x.ndim != 3 or x.shape[-1] != 3 or min(x.shape[:2]) < 1:
                raise ObservationError(f"{where} must be uint8 (H, W, 3); got {x.dtype} {x.shape}")
            out[cam] = x if x.flags.writeable else x.copy()  # torch wants writable memory
        return out

    def _tactile(self, value) -> dict:
        return {
            side: _float_array(
                m, f"obs['tactile'][{side!r}]", lambda s: len(s) == 3 and s[0] == 3 and min(s[1:]) >= 1, "(3, h, w)"
            )
            for side, m in self._named_maps(value, "tactile", self.spec.sensors).items()
        }

    @staticmethod
    def _prompt(value) -> str:
        if not isinstance(value, str) or not value.strip():
            raise ObservationError(f"obs['prompt'] must be a non-empty str, got {type(value).__name__} {value!r:.80}")
        if len(value) > MAX_PROMPT_CHARS:
            raise ObservationError(f"obs['prompt'] has {len(value)} characters; at most {MAX_PROMPT_CHARS}")
        return value

    @staticmethod
    def _seed(value) -> int:
        if isinstance(value, np.integer):
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_SEED:
            raise ObservationError(f"obs['noise_seed'] must be an int in [0, 2**63 - 1], got {value!r}")
        return value
