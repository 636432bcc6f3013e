"""Tactile encoding and adaptation module (τ paper, Sec. 3.1, Eqs. 1-2).

    z_touch = [E_tou(T_L); E_tou(T_R)]          (Eq. 1, token-wise concatenation)
    Z_touch = A_tou(z_touch)                     (Eq. 2, learnable linear adapter)

E_tou is ONE encoder shared by the left and right sensor. It is initialized as a copy of the
backbone's vision tower (weights copied at construction) and trained independently afterwards.
Each sensor map is [normal; shear_x; shear_y] (3 channels, normalized separately by the
DataModule), so it enters the 3-channel vision tower unchanged. A_tou maps the vision width to
the language-model width; the adapted tokens are appended after the vision and language tokens
of the prefix (bidirectional), see `TauModel.extra_prefix`.

Legend: B batch, S sensors (2: left, right), C channels (3), R resolution, N patches per sensor,
W_vis vision width, W_vlm language-model width.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import nn

from tau import sensors
from tau.backbone import run_vision_tower

TOKEN_POOLING = ("none", "mean")
VISION_CHANNELS = 3  # E_tou copies the RGB vision tower (paper: "initialized from the π0.5 vision encoder")


@dataclass
class TactileConfig:
    """Args (the paper's "w/o Tactile Module" is π0.5 itself: `model=pi05`):
    token_pooling: "none" keeps every patch token of each sensor (the paper); "mean" pools each
        sensor's patch tokens into one token (2 tactile tokens in total), a cheaper switch.
    """

    token_pooling: str = "none"

    def __post_init__(self) -> None:
        if self.token_pooling not in TOKEN_POOLING:
            raise ValueError(f"tactile.token_pooling={self.token_pooling!r}: expected one of {TOKEN_POOLING}")


class TouchEncoder(nn.Module):
    """E_tou: a copy of the backbone's vision tower applied to one tactile map at a time."""

    def __init__(self, vision_tower: nn.Module) -> None:
        super().__init__()
        # deepcopy: same initial weights, independent parameters from here on (paper: "initialized
        # from the π0.5 vision encoder"); trained even when the backbone's tower is frozen.
        self.tower = copy.deepcopy(vision_tower).requires_grad_(True)

    def forward(self, tactile: torch.Tensor) -> torch.Tensor:
        """tactile (B', 3, R, R) -> patch features (B', N, W_vis)."""
        return run_vision_tower(self.tower, tactile)


class TactileModule(nn.Module):
    """Touch encoder (shared by both sensors) + linear adapter into the language-model width."""

    def __init__(self, cfg: TactileConfig, vision_tower: nn.Module, vision_width: int, vlm_width: int) -> None:
        super().__init__()
        if sensors.NUM_CHANNELS != VISION_CHANNELS:
            raise ValueError(
                f"tau.sensors.CHANNELS={list(sensors.CHANNELS)}: E_tou is a copy of the RGB vision tower, which "
                f"takes {VISION_CHANNELS} input channels; another channel count needs an input adapter (not built)"
            )
        self.cfg = cfg
        self.touch_encoder = TouchEncoder(vision_tower)
        self.tactile_adapter = nn.Linear(vision_width, vlm_width)  # A_tou, Eq. 2

    def forward(self, tactile: torch.Tensor) -> torch.Tensor:
        """tactile (B, 2, 3, R, R) [left, right] -> Z_touch (B, S*N, W_vlm) (or (B, 2, W_vlm) pooled)."""
        s, c = sensors.NUM_SENSORS, sensors.NUM_CHANNELS
        if tactile.ndim != 5 or tactile.shape[1] != s or tactile.shape[2] != c:
            raise ValueError(
                f"tactile must be (B, {s}, {c}, R, R) = {list(sensors.SENSORS)} x {list(sensors.CHANNELS)}; "
                f"got {tuple(tactile.shape)}"
            )
        b = tactile.shape[0]
        feats = self.touch_encoder(tactile.flatten(0, 1))  # (B*2, N, W_vis): one shared encoder for L and R
        feats = feats.unflatten(0, (b, s))  # (B, S, N, W_vis)
        if self.cfg.token_pooling == "mean":
            feats = feats.mean(dim=2, keepdim=True)  # (B, 2, 1, W_vis)
        z_touch = feats.flatten(1, 2)  # (B, 2*N, W_vis): [E(T_L); E(T_R)], Eq. 1
        return self.tactile_adapter(z_touch)  # (B, 2*N, W_vlm), Eq. 2

    def tokens_per_sensor(self, patches_per_image: int) -> int:
        return 1 if self.cfg.token_pooling == "mean" else patches_per_image
