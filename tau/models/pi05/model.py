"""π0.5 as a model of the seam: the backbone's two verbs on τ samples (no touch).

The backbone (`tau.backbone.Pi05Model`) works on its own observation dict; this class reads the τ
sample (docs/interfaces.md): the policy cameras in order, their masks, the task text and the
normalized state into the prefix; the normalized action chunk with `action_is_pad` into the
flow-matching loss (Eqs. 6-7 of the τ paper; π0.5's recipe). τ (`tau.model.TauModel`) extends it
with the tactile tokens and the predictive branch.

Legend: B batch, H horizon, A action dim, A32 the padded action width (backbone.max_action_dim).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import torch
from torch import nn

from tau.backbone import SIZES, Pi05Config, Pi05Model
from tau.backbone.flow import sample_time
from tau.backbone.pi05 import Prefix, append_to_prefix
from tau.checkpoints.init import build_backbone
from tau.models.base import BaseModel
from tau.sim.privileged import PRIVILEGED_DIM, PRIVILEGED_SLICES, privileged_stats

OBSERVATION_KEYS = ("images", "image_masks", "task", "state")
ACTION_HEADS = ("flow", "regression")
ACTION_KEYS = ("actions", "action_is_pad")
# object_aux: the recorded quantities the image tokens regress (tau.sim.privileged; dm, dm, cm: O(1) units),
# those `tau.sim.perception` reads out: where the object rests, where it goes, and what a grasp must null
OBJECT_AUX_TARGETS = ("obj_pos_dm", "target_pos_dm", "obj_minus_tcp_cm")  # the default of object_aux_targets
# the least std a target is standardized with (recorded units; ours): an entry that barely varies, such as an
# orientation's tilt (obj_rot6 std 0.004 on the DART set, heavy-tailed when an object is knocked over), would
# otherwise dominate the MSE; the default targets' stds are 0.078 and above, so they are unaffected
OBJECT_AUX_STD_FLOOR = 0.05
OBJECT_AUX_KEY = "privileged"  # the τ-sample key of observation.privileged (datamodules PASSTHROUGH_KEYS)


@dataclass
class Pi05ModelConfig:
    """Args:
    backbone: the π0.5 backbone (`tau.backbone.Pi05Config`; conf/backbone/<size>.yaml starts from
        `tau.backbone.config.SIZES[size]`).
    cameras: policy cameras, in the order their tokens enter the prefix.
    num_steps: Euler steps of `predict_action` when the caller gives none (π0.5: 10).
    action_head: "flow" (π0.5's flow matching: the paper's, the default) | "regression" (ours, an
        analysis switch of the learnability ladder, never a paper row): the same network trained only
        at x_t = 0, t = 1, where the flow target is u = -a, so the loss is the chunk's mean-squared
        error; `predict_action` is that one pass (one Euler step of dt = -1 from zero noise), with no
        sampling. It separates the flow objective from the network and the data.
    object_aux: λ of an auxiliary loss on the image tokens (ours, default 0 = off; an analysis switch of
        the learnability ladder for TacAura-Sim, never a paper row): a linear head on the flattened
        tokens of every policy camera (SigLIP + projector: what the action expert attends to, and what
        `tau.sim.perception` reads out) regresses the recorded object state of the frame
        (`observation.privileged`: OBJECT_AUX_TARGETS, each standardized with the training set's mean and
        std), total = L_IL (+ τ's SSL term) + λ · MSE. The
        state is a training target only: the policy never reads it, and the head is training-only (not
        built for inference, not in the inference checkpoint). It asks whether a tower taught where the
        object is lets the action expert grasp.
    object_aux_targets: the PRIVILEGED_LAYOUT entries the head regresses (default OBJECT_AUX_TARGETS; e.g. add
        "obj_rot6", "target_rot6": the orientations the privileged head also reads).
    object_tokens: K (ours, default 0 = off; needs object_aux > 0): the head's prediction, the object
        state as the images show it (standardized, B x T), also enters the prefix as K tokens after the
        language and state tokens (and τ's tactile tokens), through a 2-layer MLP. A perception
        bottleneck: the action expert reads where the tower says the object is, not only the tokens it
        must decode it from. The policy still reads images only; the head is then part of the inference
        model and checkpoint.
    """

    backbone: Pi05Config = field(default_factory=lambda: SIZES["tiny"])
    cameras: list[str] = field(default_factory=lambda: ["front", "side", "wrist"])
    num_steps: int = 10
    action_head: str = "flow"
    object_aux: float = 0.0
    object_aux_targets: list[str] = field(default_factory=lambda: list(OBJECT_AUX_TARGETS))
    object_tokens: int = 0
    # the heads this model's verbs implement: a model that samples its own flow keeps ("flow",)
    action_heads: ClassVar[tuple[str, ...]] = ACTION_HEADS
    # whether this model's compute_loss adds the object_aux term (a model with a loss of its own does not)
    object_aux_capable: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras={self.cameras}: expected at least one policy camera, no repeats")
        if self.num_steps < 1:
            raise ValueError(f"num_steps={self.num_steps}: expected >= 1")
        if self.action_head not in self.action_heads:
            raise ValueError(
                f"action_head={self.action_head!r}: {type(self).__name__} takes one of {self.action_heads}"
            )
        if not (math.isfinite(self.object_aux) and self.object_aux >= 0):
            raise ValueError(f"object_aux={self.object_aux}: expected a finite weight >= 0 (0 = off)")
        if self.object_aux and not self.object_aux_capable:
            raise ValueError(f"object_aux={self.object_aux}: {type(self).__name__} has no object-state auxiliary loss")
        unknown = [k for k in self.object_aux_targets if k not in PRIVILEGED_SLICES]
        if not self.object_aux_targets or unknown or len(set(self.object_aux_targets)) != len(self.object_aux_targets):
            raise ValueError(
                f"object_aux_targets={self.object_aux_targets}: expected distinct names of {list(PRIVILEGED_SLICES)}"
            )
        if self.object_tokens < 0 or (self.object_tokens and not self.object_aux):
            raise ValueError(
                f"object_tokens={self.object_tokens}: expected >= 0, and > 0 only with object_aux > 0 (the head "
                f"the tokens come from is trained by that loss; object_aux={self.object_aux})"
            )


class Pi05(BaseModel):
    config_class = Pi05ModelConfig
    name = "pi05"
    linked_fields = ("backbone", "cameras")
    arch = "pi05"  # the backbone architecture this model runs (tau.backbone.config.ARCHS)

    def __init__(self, config: Pi05ModelConfig, *, training: bool = True) -> None:
        super().__init__(config, training=training)
        if config.backbone.arch != self.arch:
            raise ValueError(
                f"model={self.name} runs a {self.arch!r} backbone, but backbone.arch={config.backbone.arch!r} "
                f"(backbone.size_name={config.backbone.size_name!r}): choose the matching model and backbone"
            )
        # Pretrained weights (backbone.init) and LoRA / freezing (backbone.finetune); the resolved config
        # (the checkpoint's conventions) is the one this model keeps and its checkpoints save.
        self.backbone: Pi05Model = build_backbone(config.backbone, training=training)
        config.backbone = self.backbone.config
        n_tokens = len(config.cameras) * self.backbone.config.num_image_tokens
        keep = config.object_aux and (training or config.object_tokens)
        targets = tuple(config.object_aux_targets)
        self.object_aux_head = ObjectAuxHead(n_tokens * self.backbone.vlm_width, targets) if keep else None
        self.object_token_proj = self._object_token_proj() if config.object_tokens else None
        if self.object_aux_head is not None and not config.object_tokens:  # compute_loss only: not for inference
            self.training_only = (*type(self).training_only, "object_aux_head")

    def _object_token_proj(self) -> nn.Sequential:
        """object_tokens: the head's prediction (B, T) -> K prefix tokens (B, K * W_vlm)."""
        width, k = self.backbone.vlm_width, self.config.object_tokens
        n_targets = self.object_aux_head.linear.out_features
        return nn.Sequential(nn.Linear(n_targets, width), nn.GELU(), nn.Linear(width, k * width))

    def set_data_stats(self, stats) -> None:
        """object_aux: the training set's mean / std of observation.privileged standardize its targets."""
        super().set_data_stats(stats)
        if self.object_aux_head is not None:
            self.object_aux_head.set_stats(stats.get(OBJECT_AUX_KEY))

    # ------------------------------------------------------------------ what the policy reads
    @property
    def batch_keys(self) -> tuple[str, ...]:
        return OBSERVATION_KEYS + ACTION_KEYS

    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.config.cameras)

    @property
    def image_size(self) -> int:
        return self.backbone.config.image_size

    @property
    def action_horizon(self) -> int:
        return self.backbone.config.action_horizon

    @property
    def action_dim(self) -> int:
        return self.backbone.config.action_dim

    # ------------------------------------------------------------------ context (prefix) encoding
    def observation(self, batch: dict) -> dict:
        """The backbone's observation: images in camera order, prompt tokens with the state."""
        missing = [c for c in self.cameras if c not in batch["images"]]
        if missing:
            raise KeyError(f"batch lacks policy camera(s) {missing}; it has {sorted(batch['images'])}")
        return self.backbone.observation(
            [batch["images"][c] for c in self.cameras],
            [batch["image_masks"][c] for c in self.cameras],
            list(batch["task"]),
            batch["state"],
        )

    def extra_prefix(self, batch: dict):
        """Tokens appended to the prefix after the language tokens (none for π0.5; τ's tactile tokens)."""
        return None

    # ------------------------------------------------------------------ the two verbs
    @property
    def regression(self) -> bool:
        return self.config.action_head == "regression"

    def _regression_inputs(self, batch_size: int, device) -> tuple[torch.Tensor, torch.Tensor]:
        """action_head=regression: noise 0 (B, H, A32) and t = 1 (B,), where x_t = 0 and u = -a."""
        return torch.zeros(self.noise_shape(batch_size), device=device), torch.ones(batch_size, device=device)

    def embed_context(self, batch: dict, extra_prefix) -> tuple[dict, Prefix, torch.Tensor | None]:
        """(the backbone's observation, its prefix, object_aux's prediction (B, T) or None). With
        object_tokens the prediction's K tokens are appended to the prefix."""
        obs = self.observation(batch)
        prefix = self.backbone.embed_prefix(obs, extra_prefix)
        if self.object_aux_head is None:
            return obs, prefix, None
        n_tokens = len(self.cameras) * self.backbone.config.num_image_tokens  # the prefix's first (embed_prefix)
        pred = self.object_aux_head(prefix.embs[:, :n_tokens].flatten(1))  # (B, C * N * W_vlm) -> (B, T)
        if self.object_token_proj is not None:
            tokens = self.object_token_proj(pred).unflatten(1, (self.config.object_tokens, -1))  # (B, K, W_vlm)
            prefix = append_to_prefix(prefix, tokens)
        return obs, prefix, pred

    def imitation_loss(self, batch: dict, noise, time, extra_prefix) -> dict:
        """L_IL (Eq. 7): the flow-matching MSE averaged over the real (unpadded) chunk steps (with
        action_head=regression the caller's noise and time are replaced: the chunk's MSE); with
        object_aux also its unweighted term "object_aux", the same prefix's image tokens read out."""
        if self.regression:
            noise, time = self._regression_inputs(len(batch["task"]), batch["state"].device)
        obs, prefix, pred = self.embed_context(batch, extra_prefix)
        per_step = self.backbone.compute_loss(obs, batch["actions"], noise=noise, time=time, prefix=prefix)  # (B, H)
        valid = (~batch["action_is_pad"]).float()  # (B, H)
        il_per_sample = (per_step * valid).sum(1) / valid.sum(1).clamp(min=1.0)  # (B,)
        out = {"il": il_per_sample.mean(), "il_per_sample": il_per_sample.detach()}
        if pred is not None and (self.training or OBJECT_AUX_KEY in batch):  # (validation: when recorded)
            out["object_aux"] = self.object_aux_loss(pred, batch)
        return out

    def object_aux_loss(self, pred: torch.Tensor, batch: dict) -> torch.Tensor:
        """object_aux's MSE: the head's prediction (B, T) against its targets of batch["privileged"]
        (B, PRIVILEGED_DIM), standardized."""
        x = batch.get(OBJECT_AUX_KEY)
        if x is None or x.ndim != 2 or x.shape[1] != PRIVILEGED_DIM:
            raise ValueError(
                f"object_aux={self.config.object_aux} needs batch[{OBJECT_AUX_KEY!r}] (B, {PRIVILEGED_DIM}), the "
                f"recorded observation.privileged; got {None if x is None else tuple(x.shape)} (a data set "
                "collected by TacAura-Sim records it; others have no object state)"
            )
        return self.object_aux_head.loss(pred, x)

    def weighted_total(self, out: dict, total: torch.Tensor) -> torch.Tensor:
        """`total` plus object_aux's weighted term when it is on (the one place that weight is applied)."""
        return total + self.config.object_aux * out["object_aux"] if "object_aux" in out else total

    def compute_loss(self, batch: dict, noise: torch.Tensor | None = None, time: torch.Tensor | None = None) -> dict:
        out = self.imitation_loss(batch, noise, time, self.extra_prefix(batch))
        out["total"] = self.weighted_total(out, out["il"])
        return out

    @torch.no_grad()
    def predict_action(
        self, batch: dict, noise: torch.Tensor | None = None, num_steps: int | None = None
    ) -> torch.Tensor:
        """Normalized action chunk (B, H, A). action_head=regression takes no noise (or an all-zero one)."""
        if self.regression:
            if noise is not None and bool(noise.abs().max() > 0):
                raise ValueError("action_head=regression is deterministic: predict_action takes no noise")
            noise, num_steps = self._regression_inputs(len(batch["task"]), batch["state"].device)[0], 1
        obs, prefix, _ = self.embed_context(batch, self.extra_prefix(batch))
        return self.backbone.sample_actions(
            obs, noise=noise, num_steps=num_steps or self.config.num_steps, prefix=prefix
        )

    def noise_shape(self, batch_size: int) -> tuple[int, int, int]:
        """The flow's noise over the padded action width: (B, H, A32)."""
        c = self.backbone.config
        return (batch_size, c.action_horizon, c.max_action_dim)

    def sample_noise_and_time(self, batch_size: int, generator: torch.Generator):
        """ε ~ N(0, I) over the padded width (B, H, A32) and t ~ Beta(1.5, 1) (B,) (`tau.backbone.flow`);
        with action_head=regression the fixed 0 and 1 (nothing is drawn)."""
        device = generator.device
        if self.regression:
            return self._regression_inputs(batch_size, device)
        noise = torch.randn(self.noise_shape(batch_size), generator=generator, device=device)
        return noise, sample_time(batch_size, device, generator=generator)


def object_aux_slice(vector: torch.Tensor | list, keys=OBJECT_AUX_TARGETS) -> torch.Tensor:
    """The entries `keys` of privileged vectors (..., PRIVILEGED_DIM) -> (..., T), in that order."""
    vector = torch.as_tensor(vector, dtype=torch.float32)
    return torch.cat([vector[..., PRIVILEGED_SLICES[k]] for k in keys], dim=-1)


def target_columns(keys, key: str) -> slice | None:
    """The columns of PRIVILEGED_LAYOUT entry `key` in a prediction of the entries `keys` (None: not among them)."""
    if key not in keys:
        return None
    width = [PRIVILEGED_SLICES[k].stop - PRIVILEGED_SLICES[k].start for k in keys]
    start = sum(width[: list(keys).index(key)])
    return slice(start, start + width[list(keys).index(key)])


class ObjectAuxHead(nn.Module):
    """object_aux's linear read-out of the image tokens, with the standardization of its targets (buffers,
    NaN until `set_stats`: refused in use)."""

    def __init__(self, in_features: int, keys: tuple[str, ...] = OBJECT_AUX_TARGETS) -> None:
        super().__init__()
        self.keys = tuple(keys)  # the PRIVILEGED_LAYOUT entries it predicts, in order
        n_targets = sum(PRIVILEGED_SLICES[k].stop - PRIVILEGED_SLICES[k].start for k in self.keys)
        self.linear = nn.Linear(in_features, n_targets)
        self.register_buffer("target_mean", torch.full((n_targets,), float("nan")))
        self.register_buffer("target_std", torch.full((n_targets,), float("nan")))

    def set_stats(self, rec) -> None:
        """`rec`: {"mean", "std"} of observation.privileged (PRIVILEGED_DIM,), the data set's statistics."""
        mean, std = (torch.from_numpy(v) for v in privileged_stats(rec, "object_aux"))
        self.target_mean.copy_(object_aux_slice(mean, self.keys))
        self.target_std.copy_(object_aux_slice(std, self.keys).clamp(min=OBJECT_AUX_STD_FLOOR))

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Flattened image tokens (B, F) -> the standardized targets' prediction (B, T)."""
        return self.linear(images.to(self.linear.weight.dtype))

    def loss(self, pred: torch.Tensor, privileged: torch.Tensor) -> torch.Tensor:
        """MSE of the standardized targets: pred (B, T) from `forward`, privileged (B, PRIVILEGED_DIM)."""
        if torch.isnan(self.target_mean).any():
            raise RuntimeError("object_aux: the target statistics are not set (call set_data_stats)")
        target = (
            object_aux_slice(privileged, self.keys).to(self.target_mean.device) - self.target_mean
        ) / self.target_std
        return (pred - target.to(pred.dtype)).pow(2).mean()

    def to_recorded_units(self, pred: torch.Tensor) -> torch.Tensor:
        """The prediction (B, T) in its targets' recorded units (PRIVILEGED_LAYOUT's: dm, cm, ...)."""
        return pred * self.target_std + self.target_mean
