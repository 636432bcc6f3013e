"""The processor: raw observations and actions <-> what the model reads, one code path for training
(`datamodules.TacAuraDataset`) and inference (`tau.policy.TauPolicy`).

- images: uint8 (H, W, 3) -> resize with padding to R (aspect kept, black bars), [0, 1] -> [-1, 1]
  (openpi's resize_with_pad, SigLIP's range); training augmentation, when asked, runs in [0, 1]
  between the two (`images(..., augment=fn)`).
- tactile: raw (C, h, w) maps -> each channel divided by its training-set scale
  (`tau.sensors.normalize_tactile`; `tactile_scale` holds the scales the chosen shear normalization
  gives, see datamodules.stats) -> resize with padding to Rt (zero pad = no contact).
- state: quantile normalization with the training statistics, (x − q01)/(q99 − q01 + ε)·2 − 1.
- actions: `action_mode` (issue 14's lever, openpi's DeltaActions): "absolute" (default) normalizes
  the action chunk a[t : t+H] as it is; "delta" first subtracts the state at t from the dims where
  `delta_dims` is True (the 7 joint targets; the gripper stays absolute), and the normalization
  statistics are those of the delta actions (`datamodules.stats.action_chunk_stats`). At inference
  `unnormalize_actions(chunk, state)` undoes both: un-normalize, then add the raw state back.
- prompt: the task text is passed on as a string (checked non-empty); the model's tokenizer formats
  it (π0.5: strip, "_" and newlines to spaces, `tau.backbone.tokenizer.clean_task`).

The processor is plain data: `to_dict()` is JSON (it travels in the checkpoint's config.json) and
`from_dict()` validates it (image sizes, finite scales > 0, finite q01 <= q99, a delta mask of the
action width), naming the key. Every input is checked finite, naming what was not.
Legend: N frames, C tactile channels, R / Rt image / tactile resolution, H horizon, A action dim.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from datamodules.stats import NORM_KEYS, Normalizer
from datamodules.transforms import resize_with_pad, to_signed, uint8_to_float
from tau import sensors
from tau.sensors import check_scales, normalize_tactile

STATE_KEY, ACTION_KEY = NORM_KEYS
ACTION_MODES = ("absolute", "delta")
PROCESSOR_VERSION = 1


class ProcessorError(ValueError):
    """A processor dict that does not validate, or an input the processor cannot take."""


def delta_mask(action_dim: int, delta_joints: int) -> list[bool]:
    """The first `delta_joints` action dims relative to the state, the rest absolute (openpi's make_bool_mask)."""
    if not 0 <= delta_joints <= action_dim:
        raise ProcessorError(f"delta_joints={delta_joints}: expected 0..{action_dim} (the action width)")
    return [True] * delta_joints + [False] * (action_dim - delta_joints)


@dataclass
class Processor:
    """Args (all plain data, see the module docstring):
    image_size: R. tactile_size: Rt.
    tactile_scale: the C scales the raw tactile channels are divided by.
    norm_stats: `Normalizer.to_dict()` of state and action (of the delta actions when action_mode=delta).
    action_mode: "absolute" | "delta". delta_dims: per action dim, True = relative to the state
        (required for delta, e.g. 7 x True + gripper False).
    shear_norm: the shear normalization that gave tactile_scale (a record; "shared" | "per_channel").
    tactile_sensors, tactile_channels: the sensor spec the maps follow (`tau.sensors` when built); a
        processor of another spec (a checkpoint trained with another sensor set) is refused.
    """

    image_size: int
    tactile_size: int
    tactile_scale: list[float]
    norm_stats: dict
    action_mode: str = "absolute"
    delta_dims: list[bool] | None = None
    shear_norm: str = "shared"
    tactile_sensors: list[str] = field(default_factory=lambda: list(sensors.SENSORS))
    tactile_channels: list[str] = field(default_factory=lambda: list(sensors.CHANNELS))
    version: int = PROCESSOR_VERSION
    normalizer: Normalizer = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("image_size", "tactile_size"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ProcessorError(f"processor.{name}={value!r}: expected an integer >= 1")
        try:
            self.tactile_scale = check_scales(self.tactile_scale, "processor.tactile_scale")
        except (TypeError, ValueError) as err:
            raise ProcessorError(str(err)) from err
        spec = {"tactile_sensors": list(sensors.SENSORS), "tactile_channels": list(sensors.CHANNELS)}
        for name, expected in spec.items():
            if list(getattr(self, name)) != expected:
                raise ProcessorError(
                    f"processor.{name}={getattr(self, name)}: the maps follow another sensor spec than "
                    f"tau.sensors ({expected}); use the spec it was trained with (README 'Extending τ')"
                )
        if self.action_mode not in ACTION_MODES:
            raise ProcessorError(f"processor.action_mode={self.action_mode!r}: expected one of {ACTION_MODES}")
        try:
            self.normalizer = Normalizer.from_dict(self.norm_stats)
        except (KeyError, TypeError, ValueError) as err:
            raise ProcessorError(f"processor.norm_stats: {err}") from err
        for key in NORM_KEYS:
            if key not in self.normalizer.q01:
                raise ProcessorError(f"processor.norm_stats lacks {key!r}")
        self._check_delta_dims()

    def _check_delta_dims(self) -> None:
        if self.action_mode == "absolute":
            if self.delta_dims is not None and any(self.delta_dims):
                raise ProcessorError("processor.delta_dims must be None (or all False) with action_mode=absolute")
            self.delta_dims = None
            return
        action_dim, state_dim = self.normalizer.dim(ACTION_KEY), self.normalizer.dim(STATE_KEY)
        dims = self.delta_dims
        if dims is None or len(dims) != action_dim or not all(isinstance(d, bool) for d in dims):
            raise ProcessorError(
                f"processor.delta_dims={dims}: action_mode=delta needs one bool per action dim ({action_dim})"
            )
        if sum(dims) and max(i for i, d in enumerate(dims) if d) >= state_dim:
            raise ProcessorError(f"processor.delta_dims={dims}: a delta dim has no state dim (state width {state_dim})")
        self.delta_dims = list(dims)

    # ------------------------------------------------------------------ plain data
    def to_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k != "normalizer"}
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Processor:
        if not isinstance(data, Mapping):
            raise ProcessorError(f"processor: expected a mapping, got {type(data).__name__}")
        known = {f for f in cls.__dataclass_fields__ if f != "normalizer"}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ProcessorError(f"processor: unknown keys {unknown}; known: {sorted(known)}")
        missing = sorted({"image_size", "tactile_size", "tactile_scale", "norm_stats"} - set(data))
        if missing:
            raise ProcessorError(f"processor: missing keys {missing}")
        if int(data.get("version", PROCESSOR_VERSION)) != PROCESSOR_VERSION:
            raise ProcessorError(f"processor.version={data.get('version')}: this code reads {PROCESSOR_VERSION}")
        return cls(**dict(data))

    # ------------------------------------------------------------------ images
    def images(
        self, frames: np.ndarray | torch.Tensor, augment: Callable[[torch.Tensor], torch.Tensor] | None = None
    ) -> torch.Tensor:
        """uint8 (N, H, W, 3) -> float32 (N, 3, R, R) in [-1, 1]; augment: (3, R, R) [0, 1] -> same."""
        frames = torch.as_tensor(np.ascontiguousarray(frames) if isinstance(frames, np.ndarray) else frames)
        if frames.dtype != torch.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise ProcessorError(f"images must be uint8 (N, H, W, 3); got {frames.dtype} {tuple(frames.shape)}")
        img = resize_with_pad(uint8_to_float(frames), self.image_size)  # (N, 3, R, R) in [0, 1]
        if augment is not None:
            img = torch.stack([augment(x) for x in img])
        return to_signed(img)

    def image(self, frame: np.ndarray | torch.Tensor, augment=None) -> torch.Tensor:
        """uint8 (H, W, 3) -> (3, R, R) in [-1, 1]."""
        return self.images(torch.as_tensor(np.asarray(frame))[None], augment)[0]

    # ------------------------------------------------------------------ touch
    def tactile(self, maps: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Raw (..., C, h, w) maps -> (..., C, Rt, Rt) normalized and pad-resized (what the model sees)."""
        return self.resize_tactile(self.normalize_tactile(maps))

    def normalize_tactile(self, maps: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Raw (..., C, h, w) -> (..., C, h, w) divided by the channel scales (the first step of `tactile`)."""
        maps = _finite_tensor("tactile", maps)
        if maps.ndim < 3 or maps.shape[-3] != sensors.NUM_CHANNELS:
            raise ProcessorError(f"tactile maps must be (..., {sensors.NUM_CHANNELS}, H, W); got {tuple(maps.shape)}")
        return normalize_tactile(maps, self.tactile_scale)

    def resize_tactile(self, maps: torch.Tensor) -> torch.Tensor:
        """(..., C, h, w) -> (..., C, Rt, Rt): resize with padding (the second step; linear in the maps)."""
        return resize_with_pad(maps, self.tactile_size)

    # ------------------------------------------------------------------ state and actions
    def state(self, state: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Raw (..., S) -> normalized (..., S)."""
        return self.normalizer.normalize(STATE_KEY, _finite_tensor("state", state))

    def actions(self, actions: np.ndarray | torch.Tensor, state: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Raw absolute chunk (..., H, A) and the raw state at its first frame (..., S) -> normalized (..., H, A)."""
        actions = _finite_tensor("actions", actions)
        if self.action_mode == "delta":
            actions = actions - self._state_part(_finite_tensor("state", state))[..., None, :]
        return self.normalizer.normalize(ACTION_KEY, actions)

    def unnormalize_actions(self, actions: torch.Tensor, state: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Normalized chunk (..., H, A) from the model + the raw state it was predicted from (..., S)
        -> raw absolute actions (..., H, A)."""
        raw = self.normalizer.unnormalize(ACTION_KEY, actions.float())
        if self.action_mode == "delta":
            raw = raw + self._state_part(_finite_tensor("state", state).to(raw.device))[..., None, :]
        return raw

    def _state_part(self, state: torch.Tensor) -> torch.Tensor:
        """(..., S) -> (..., A): the state in the delta dims, 0 elsewhere."""
        mask = torch.tensor(self.delta_dims, dtype=torch.bool, device=state.device)  # (A,)
        out = torch.zeros((*state.shape[:-1], mask.numel()), dtype=state.dtype, device=state.device)
        idx = mask.nonzero().flatten()
        out[..., idx] = state[..., idx]
        return out

    # ------------------------------------------------------------------ prompt
    @staticmethod
    def task(text: Any) -> str:
        """The task text, as a non-empty string (the tokenizer formats it)."""
        if not isinstance(text, str) or not text.strip():
            raise ProcessorError(f"task must be a non-empty string; got {text!r}")
        return text


def _finite_tensor(name: str, values: np.ndarray | torch.Tensor | Sequence[float]) -> torch.Tensor:
    """float32 tensor (a copy for numpy input: arrow buffers are read-only), non-finite values an error."""
    t = values.float() if isinstance(values, torch.Tensor) else torch.tensor(np.asarray(values, dtype=np.float32))
    if not torch.isfinite(t).all():
        bad = (~torch.isfinite(t)).nonzero()[0].tolist()
        raise ProcessorError(f"{name} has {int((~torch.isfinite(t)).sum())} non-finite value(s), first at {bad}")
    return t
