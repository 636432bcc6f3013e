"""π0.5 as a model of the seam: the backbone's two verbs on τ samples (no touch).

The backbone (`tau.backbone.Pi05Model`) works on its own observation dict; this class reads the τ
sample (docs/interfaces.md): the policy cameras in order, their masks, the task text and the
normalized state into the prefix; the normalized action chunk with `action_is_pad` into the
flow-matching loss (Eqs. 6-7 of the τ paper; π0.5's recipe). τ (`tau.model.TauModel`) extends it
with the tactile tokens and the predictive branch.

Legend: B batch, H horizon, A action dim, A32 the padded action width (backbone.max_action_dim).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import torch

from tau.backbone import SIZES, Pi05Config, Pi05Model
from tau.backbone.flow import sample_time
from tau.checkpoints.init import build_backbone
from tau.models.base import BaseModel

OBSERVATION_KEYS = ("images", "image_masks", "task", "state")
ACTION_HEADS = ("flow", "regression")
ACTION_KEYS = ("actions", "action_is_pad")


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
    """

    backbone: Pi05Config = field(default_factory=lambda: SIZES["tiny"])
    cameras: list[str] = field(default_factory=lambda: ["front", "side", "wrist"])
    num_steps: int = 10
    action_head: str = "flow"
    # the heads this model's verbs implement: a model that samples its own flow keeps ("flow",)
    action_heads: ClassVar[tuple[str, ...]] = ACTION_HEADS

    def __post_init__(self) -> None:
        if not self.cameras or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras={self.cameras}: expected at least one policy camera, no repeats")
        if self.num_steps < 1:
            raise ValueError(f"num_steps={self.num_steps}: expected >= 1")
        if self.action_head not in self.action_heads:
            raise ValueError(
                f"action_head={self.action_head!r}: {type(self).__name__} takes one of {self.action_heads}"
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

    def imitation_loss(self, batch: dict, noise, time, extra_prefix) -> dict:
        """L_IL (Eq. 7): the flow-matching MSE averaged over the real (unpadded) chunk steps (with
        action_head=regression the caller's noise and time are replaced: the chunk's MSE)."""
        if self.regression:
            noise, time = self._regression_inputs(len(batch["task"]), batch["state"].device)
        per_step = self.backbone.compute_loss(
            self.observation(batch), batch["actions"], noise=noise, time=time, extra_prefix=extra_prefix
        )  # (B, H)
        valid = (~batch["action_is_pad"]).float()  # (B, H)
        il_per_sample = (per_step * valid).sum(1) / valid.sum(1).clamp(min=1.0)  # (B,)
        return {"il": il_per_sample.mean(), "il_per_sample": il_per_sample.detach()}

    def compute_loss(self, batch: dict, noise: torch.Tensor | None = None, time: torch.Tensor | None = None) -> dict:
        out = self.imitation_loss(batch, noise, time, self.extra_prefix(batch))
        out["total"] = out["il"]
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
        return self.backbone.sample_actions(
            self.observation(batch),
            noise=noise,
            num_steps=num_steps or self.config.num_steps,
            extra_prefix=self.extra_prefix(batch),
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
