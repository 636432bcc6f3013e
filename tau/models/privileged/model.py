"""Rung 3 of the learnability ladder: the π0.5 action head given the privileged object state, no images.

`model=privileged` is an analysis tool, never a policy to deploy: it reads `privileged`, the object
state TacAura-Sim records per frame as `observation.privileged` (the object, TCP and target poses,
the object-minus-TCP offset, the face force and the wiping coverage; `tau.sim.collect.PRIVILEGED_LAYOUT`),
which no real robot observes. With perception solved, what it loses against the expert is what the
action head and the demonstrations lose: the ceiling of a vision policy of the same size and data.

The prefix is [language; state token; privileged tokens]: the backbone and its flow-matching action
expert are π0.5's (`tau.models.pi05.Pi05`), the images are left out. The backbone's prefix has one
image slot at least, so it gets one blank image whose tokens are padding (no token attends to them).
The privileged vector enters through sign(x)·log(1 + |x|) (the recorded units are O(1); far offsets
are compressed, millimetre offsets kept), or with `input_norm=zscore` through (x - mean) / std with the
training set's statistics of `observation.privileged` (as rung 3b's MLP standardizes its inputs: a
millimetre of socket position is then 0.1 std instead of 0.01), then a 2-layer MLP to `num_tokens`
prefix tokens.

Legend: B batch, P privileged dims, K tokens, W the VLM width.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from tau.models.pi05 import Pi05, Pi05ModelConfig
from tau.sim.privileged import privileged_stats

PRIVILEGED_BATCH_KEY = "privileged"
INPUT_NORMS = ("log1p", "zscore")


@dataclass
class PrivilegedConfig(Pi05ModelConfig):
    """Args (plus Pi05ModelConfig's backbone and num_steps; `cameras` must stay empty):
    privileged_dim: P, the width of `observation.privileged` (tau.sim.collect.PRIVILEGED_DIM).
    num_tokens: K prefix tokens the vector is projected to.
    hidden: the MLP's hidden width (0 = the VLM width).
    input_norm: "log1p" (sign(x) log(1 + |x|), no statistics) | "zscore" (the training set's mean and std
        of `observation.privileged`, kept in the weights as buffers).
    """

    cameras: list[str] = field(default_factory=list)
    privileged_dim: int = 26
    num_tokens: int = 4
    hidden: int = 0
    input_norm: str = "log1p"

    def __post_init__(self) -> None:
        if self.cameras:
            raise ValueError(f"cameras={self.cameras}: the privileged model reads no image (cameras: [])")
        if self.object_aux:
            raise ValueError(f"object_aux={self.object_aux}: the privileged model has no image tokens to supervise")
        if self.input_norm not in INPUT_NORMS:
            raise ValueError(f"input_norm={self.input_norm!r}: expected one of {INPUT_NORMS}")
        if self.num_steps < 1 or self.privileged_dim < 1 or self.num_tokens < 1 or self.hidden < 0:
            raise ValueError(
                f"num_steps={self.num_steps}, privileged_dim={self.privileged_dim}, num_tokens={self.num_tokens} "
                f"must be >= 1 and hidden={self.hidden} >= 0"
            )


class PrivilegedPolicy(Pi05):
    config_class = PrivilegedConfig
    name = "privileged"
    linked_fields = ("backbone",)

    def __init__(self, config: PrivilegedConfig, *, training: bool = True) -> None:
        super().__init__(config, training=training)
        width = self.backbone.vlm_width
        hidden = config.hidden or width
        self.privileged_proj = nn.Sequential(
            nn.Linear(config.privileged_dim, hidden), nn.GELU(), nn.Linear(hidden, config.num_tokens * width)
        )
        if config.input_norm == "zscore":  # set from the data statistics; NaN until then (refused in use)
            self.register_buffer("privileged_mean", torch.full((config.privileged_dim,), float("nan")))
            self.register_buffer("privileged_std", torch.full((config.privileged_dim,), float("nan")))

    def set_data_stats(self, stats) -> None:
        """input_norm=zscore: the training set's mean / std of observation.privileged (`stats["privileged"]`)."""
        super().set_data_stats(stats)
        if self.config.input_norm != "zscore":
            return
        rec = stats.get(PRIVILEGED_BATCH_KEY)
        mean, std = (
            torch.from_numpy(v) for v in privileged_stats(rec, "input_norm=zscore", self.config.privileged_dim)
        )
        self.privileged_mean.copy_(mean)
        self.privileged_std.copy_(std.clamp(min=1e-3))  # constant dims (a task without them) stay 0, not inf

    @property
    def batch_keys(self) -> tuple[str, ...]:
        return ("task", "state", PRIVILEGED_BATCH_KEY, "actions", "action_is_pad")

    @property
    def cameras(self) -> tuple[str, ...]:
        return ()

    def observation(self, batch: dict) -> dict:
        """The backbone's observation with one blank, masked-out image (the prefix needs one image slot)."""
        state = batch["state"]
        r = self.backbone.config.image_size
        blank = torch.zeros(state.shape[0], 3, r, r, device=state.device, dtype=state.dtype)  # (B, 3, R, R)
        absent = torch.zeros(state.shape[0], dtype=torch.bool, device=state.device)  # (B,)
        return self.backbone.observation([blank], [absent], list(batch["task"]), state)

    def normalize_privileged(self, x: torch.Tensor) -> torch.Tensor:
        """(B, P) recorded units -> the MLP's input (`input_norm`)."""
        if self.config.input_norm == "log1p":
            return torch.sign(x) * torch.log1p(x.abs())
        if torch.isnan(self.privileged_mean).any():
            raise RuntimeError("input_norm=zscore: the privileged statistics are not set (call set_data_stats)")
        return (x - self.privileged_mean) / self.privileged_std

    def extra_prefix(self, batch: dict):
        x = batch[PRIVILEGED_BATCH_KEY]  # (B, P)
        if x.ndim != 2 or x.shape[1] != self.config.privileged_dim:
            raise ValueError(
                f"batch[{PRIVILEGED_BATCH_KEY!r}] must be (B, {self.config.privileged_dim}); got {tuple(x.shape)} "
                "(collect the data set with a TacAura-Sim that records observation.privileged)"
            )
        x = self.normalize_privileged(x)
        tokens = self.privileged_proj(x.to(self.privileged_proj[0].weight.dtype))  # (B, K * W)
        tokens = tokens.unflatten(1, (self.config.num_tokens, -1))  # (B, K, W)
        pad = torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)  # (B, K)
        return tokens, pad
