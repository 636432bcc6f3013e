"""Inference: a trained checkpoint of any model of the seam as a policy that maps raw observations to raw actions.

`load_policy(path)` reads the safe inference checkpoint (`tau.models.checkpoint`: a directory with
model.safetensors + config.json; a run directory means its `checkpoints/last/`), builds the model
its config names without the training-only parts (τ: no predictive branch) and loads the weights;
nothing is unpickled. A Lightning `.ckpt` is read weights-only too; `trust_pickle=True` is the
explicit opt-in for a full pickle of a trusted origin.

The processor is the DataModule's (`tau.processor.Processor`, the checkpoint's config.json
"processor"), run on one observation: images resized with padding to the model resolution and
scaled to [-1, 1]; tactile maps (for models that read them) scaled with the training-set scales
and resized; state normalized with the training statistics; the sampled chunk un-normalized (and,
for delta actions, the state added back). Checkpoints from before the processor rebuild it from
their statistics. Non-finite inputs are named errors, at the raw observation and again at the
model's boundary.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from tau import sensors
from tau.models.base import BaseModel, NonFiniteError, check_batch
from tau.models.checkpoint import (
    CONFIG,
    load_inference_checkpoint,
    model_from_lightning_checkpoint,
    read_lightning_checkpoint,
)
from tau.processor import Processor

# "privileged": TacAura-Sim's object state, read only by the analysis model tau/models/privileged/ (the
# evaluator adds it to the observation for such a policy; no robot observes it).
OBSERVATION_KEYS = ("images", "image_masks", "state", "task", "tactile", "privileged")


def _finite(name: str, values: np.ndarray) -> np.ndarray:
    if not np.isfinite(values).all():
        bad = np.argwhere(~np.isfinite(values))
        raise NonFiniteError(
            f"{name} has {len(bad)} non-finite value(s) (NaN or inf), first at index {tuple(bad[0].tolist())}; "
            "expected finite raw values"
        )
    return values


def policy_processor(processor: Mapping | None, stats: Mapping, model: BaseModel) -> Processor:
    """The checkpoint's processor; from its statistics for checkpoints written before it existed."""
    if processor:
        return Processor.from_dict(processor)
    if not stats or not stats.get("norm_stats"):
        raise ValueError("the checkpoint carries no normalization statistics; it cannot run on raw observations")
    scale = stats.get("tactile_scale") or [1.0, 1.0, 1.0]  # only read by models with touch
    return Processor(model.image_size, model.image_size, list(scale), dict(stats["norm_stats"]))


class TauPolicy:
    def __init__(
        self,
        model: BaseModel,
        stats: Mapping,
        device: str | torch.device = "cpu",
        num_steps: int | None = None,
        config: Mapping | None = None,
        processor: Mapping | None = None,
    ) -> None:
        """processor: `Processor.to_dict()`; default: the config's "processor", else built from `stats`."""
        self.device = torch.device(device)
        self.config = dict(config or {})  # the checkpoint's config.json (model spec, processor, stats, provenance)
        self.processor = policy_processor(processor or self.config.get("processor"), stats, model)
        self.model = model.to(self.device).eval()
        self.num_steps = num_steps
        self.normalizer = self.processor.normalizer
        self.tactile_scale = self.processor.tactile_scale
        self.image_size, self.action_horizon = model.image_size, model.action_horizon
        self.cameras = list(model.cameras)
        self.input_keys = tuple(k for k in OBSERVATION_KEYS if k in model.batch_keys)
        self.uses_tactile = "tactile" in self.input_keys
        # TacAura-Sim's env record of the training data, when the checkpoint carries one (eval renders the same scene)
        self.sim_env = (self.config.get("dataset") or {}).get("sim_env")

    def reset(self) -> None:
        """Between episodes. The policy is stateless (no observation history); kept for the interface."""

    def _tactile(self, tactile: dict) -> torch.Tensor:
        missing = [s for s in sensors.SENSORS if s not in tactile]
        if missing:
            raise KeyError(f"obs['tactile'] lacks sensor(s) {missing}; expected {sensors.SENSORS}")
        maps = np.stack(
            [_finite(f"obs['tactile'][{s!r}]", np.asarray(tactile[s], dtype=np.float32)) for s in sensors.SENSORS]
        )
        return self.processor.tactile(maps)[None].to(self.device)  # (1, S, C, Rt, Rt)

    def batch(self, obs: dict) -> dict:
        """A raw observation -> the model's batch of one, through the processor."""
        missing = [c for c in self.cameras if c not in obs["images"]]
        if missing:
            raise KeyError(f"obs['images'] lacks camera(s) {missing}; the policy was trained on {self.cameras}")
        p = self.processor
        state = _finite("obs['state']", np.asarray(obs["state"], dtype=np.float32))
        for cam in self.cameras:
            frame = obs["images"][cam]
            if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[-1] != 3:
                raise ValueError(f"images[{cam!r}] must be uint8 (H, W, 3); got {frame.dtype} {frame.shape}")
        batch = {
            "images": {c: p.image(obs["images"][c])[None].to(self.device) for c in self.cameras},
            "image_masks": {c: torch.ones(1, dtype=torch.bool, device=self.device) for c in self.cameras},
            "state": p.state(state)[None].to(self.device),
            "task": [p.task(str(obs["task"]))],
        }
        if self.uses_tactile:
            batch["tactile"] = self._tactile(obs["tactile"])
        if "privileged" in self.input_keys:
            if "privileged" not in obs:
                raise KeyError("the policy reads obs['privileged'] (model=privileged); the observation has none")
            vec = _finite("obs['privileged']", np.asarray(obs["privileged"], dtype=np.float32))
            batch["privileged"] = torch.from_numpy(vec)[None].to(self.device)
        return batch

    def raw_actions(self, normalized: torch.Tensor, state) -> np.ndarray:
        """The model's normalized chunk (H, A) + the raw state it saw -> raw absolute actions (H, A)."""
        return self.processor.unnormalize_actions(normalized.float().cpu(), np.asarray(state, np.float32)).numpy()

    @torch.no_grad()
    def predict_action(self, obs: dict, noise: torch.Tensor | None = None) -> np.ndarray:
        """Raw observation -> (H, 8) float32 raw joint targets + gripper."""
        batch = self.batch(obs)
        check_batch(batch, self.input_keys)  # the model's boundary: what it reads is finite
        normalized = self.model.predict_action(batch, noise=noise, num_steps=self.num_steps)  # (1, H, A)
        return self.raw_actions(normalized[0], obs["state"])


def inference_directory(path: Path) -> Path:
    """A checkpoint directory, or a run directory (-> its checkpoints/last/)."""
    if (path / CONFIG).is_file():
        return path
    for candidate in (path / "checkpoints" / "last", path / "last"):
        if (candidate / CONFIG).is_file():
            return candidate
    raise FileNotFoundError(
        f"{path}: no {CONFIG} here, in {path / 'checkpoints' / 'last'} or in {path / 'last'} "
        "(a checkpoint is a directory with model.safetensors + config.json, e.g. outputs/train/runs/<time>/checkpoints/last)"
    )


def load_policy(
    ckpt_path: str | Path,
    device: str | torch.device = "cpu",
    num_steps: int | None = None,
    trust_pickle: bool = False,
) -> TauPolicy:
    """A policy from an inference checkpoint directory (or a run directory, or a Lightning .ckpt)."""
    path = Path(ckpt_path)
    if path.is_dir():
        model, config = load_inference_checkpoint(inference_directory(path))
        return TauPolicy(model, config.get("stats") or {}, device=device, num_steps=num_steps, config=config)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    ckpt = read_lightning_checkpoint(path, trust_pickle=trust_pickle)
    model, stats = model_from_lightning_checkpoint(ckpt, path)
    processor = (ckpt.get("hyper_parameters") or {}).get("processor")
    return TauPolicy(model, stats or {}, device=device, num_steps=num_steps, processor=processor)


def check_checkpoint(ckpt_path: str | Path, trust_pickle: bool = False) -> Path:
    """Reads what a policy load reads, without building the model: fails early, naming the file."""
    from safetensors import SafetensorError, safe_open

    from tau.models.base import model_config
    from tau.models.checkpoint import WEIGHTS, CheckpointError, read_config

    path = Path(ckpt_path)
    if path.is_dir():
        directory = inference_directory(path)
        config = read_config(directory)
        try:
            model_config(config["model"])
        except (ValueError, TypeError) as e:
            raise CheckpointError(f"{directory / CONFIG}: its model spec does not build ({e})") from None
        weights = directory / WEIGHTS
        try:
            with safe_open(str(weights), framework="pt") as f:
                f.keys()
        except (SafetensorError, OSError) as e:
            raise CheckpointError(f"{weights}: not a readable safetensors file ({e})") from None
        return directory
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    ckpt = read_lightning_checkpoint(path, trust_pickle=trust_pickle)
    spec = (ckpt.get("hyper_parameters") or {}).get("model")
    if not isinstance(spec, Mapping):
        raise CheckpointError(f"{path}: its hyper-parameters hold no model spec (not written by tau.module.TauModule)")
    return path
