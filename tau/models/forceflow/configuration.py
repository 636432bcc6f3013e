"""Configuration of ForceFlow† (ForceFlow adapted to two vision-based tactile maps)."""

from __future__ import annotations

from dataclasses import dataclass, field

from tau.backbone import SIZES, Pi05Config
from tau.models.forcevla.configuration import check_choice, check_positive
from tau.models.forcevla.pseudo_wrench import TORSION_ABOUT

# (d_model, heads, depth) per size. `pi05` (the name of the reference backbone size, so one
# `backbone=` override sizes every model) is ForceFlow's paper size: d_model 384, 6 heads, depth 12.
DIT_SIZES: dict[str, tuple[int, int, int]] = {"tiny": (64, 2, 2), "small": (192, 6, 6), "pi05": (384, 6, 12)}
NORMALIZATIONS = ("minmax", "quantile")
TIME_SAMPLING = ("uniform", "beta")


@dataclass
class ForceFlowConfig:
    """Args:
    backbone: the run's backbone config (`tau.backbone.Pi05Config`); ForceFlow is not a VLA and
        reads only its size name, `image_size`, `action_horizon` and `action_dim`, so the DataModule
        and this model agree.
    cameras: [wrist view, fixed view] (paper: one wrist and one fixed camera).
    d_model, num_heads, depth: DiT size; None = `DIT_SIZES[backbone.size_name]` (paper: 384, 6, 12;
        a custom backbone size needs all three).
    mlp_ratio, dropout: DiT MLP width ratio and dropout (ours: 4, 0.0).
    image_encoder: timm model name (paper: ResNet-18, one per view). image_weights: a local
        safetensors file of timm weights for it (None = random init; nothing is downloaded).
    image_feature_dim: per-view image feature (paper: 256). state_feature_dim: the state MLP's output
        per frame (paper: 64, on pose + gripper; here on the τ sample's 8-D joint state: 7 joint
        positions + gripper width). tactile_feature_dim: the tactile-history MLP output (paper: 128).
    obs_frames: image/state frames (paper: 2). The τ sample has one frame; with 2 the batch must
        carry `image_history` {camera: (B, 2, 3, R, R)} and `state_history` (B, 2, S), oldest first.
    tactile_history: tactile-summary steps in the condition (paper: 10 force samples). The τ sample
        has the current frame only (1, the default); with more the batch must carry
        `tactile_history` (B, T, S, C, R, R) ending at t (S, C = `tau.sensors.NUM_SENSORS`, `NUM_CHANNELS`).
    predict_summary: also predict the next tactile summary per step (paper: the next contact
        forces), trained where the data has it: token h predicts the summary at t+h+1, supervised
        for h+1 in `summary_offsets` (the data's future offsets); logged, never executed.
    summary_offsets: the offsets Δk of `future_tactile` in the batch (the DataModule's future_offsets).
    torsion_about: point of the pseudo-wrench's torsion ("cop" | "center").
    num_steps: Euler steps at inference (paper: 20).
    normalization: "minmax" (paper: actions and state min-max normalized to [-1, 1]; the model maps
        the processor's quantile-normalized values with the data statistics, `set_data_stats`)
        or "quantile" (use the processor's values as they are).
    time_sampling: flow time t (1 = noise) when the caller gives none: "uniform" (rectified flow,
        ours where the paper is silent) or "beta" (π0.5's Beta(1.5, 1)).
    """

    backbone: Pi05Config = field(default_factory=lambda: SIZES["tiny"])
    cameras: list[str] = field(default_factory=lambda: ["wrist", "front"])
    d_model: int | None = None
    num_heads: int | None = None
    depth: int | None = None
    mlp_ratio: int = 4
    dropout: float = 0.0
    image_encoder: str = "resnet18"
    image_weights: str | None = None
    image_feature_dim: int = 256
    state_feature_dim: int = 64
    tactile_feature_dim: int = 128
    obs_frames: int = 1
    tactile_history: int = 1
    predict_summary: bool = True
    summary_offsets: list[int] = field(default_factory=lambda: [3, 6, 9])
    torsion_about: str = "cop"
    num_steps: int = 20
    normalization: str = "minmax"
    time_sampling: str = "uniform"

    def __post_init__(self) -> None:
        size = self.backbone.size_name
        if size not in DIT_SIZES and None in (self.d_model, self.num_heads, self.depth):
            raise ValueError(
                f"forceflow: backbone size {size!r} has no DiT size ({sorted(DIT_SIZES)}); give d_model, num_heads, depth"
            )
        d, h, n = DIT_SIZES.get(size, (None, None, None))
        self.d_model = d if self.d_model is None else self.d_model
        self.num_heads = h if self.num_heads is None else self.num_heads
        self.depth = n if self.depth is None else self.depth
        check_positive(
            "forceflow",
            d_model=self.d_model,
            num_heads=self.num_heads,
            depth=self.depth,
            mlp_ratio=self.mlp_ratio,
            image_feature_dim=self.image_feature_dim,
            state_feature_dim=self.state_feature_dim,
            tactile_feature_dim=self.tactile_feature_dim,
            obs_frames=self.obs_frames,
            tactile_history=self.tactile_history,
            num_steps=self.num_steps,
        )
        if self.d_model % self.num_heads:
            raise ValueError(f"forceflow.d_model={self.d_model} is not divisible by num_heads={self.num_heads}")
        if len(self.cameras) != 2:
            raise ValueError(f"forceflow.cameras={self.cameras}: expected [wrist view, fixed view]")
        check_choice("forceflow.torsion_about", self.torsion_about, TORSION_ABOUT)
        check_choice("forceflow.normalization", self.normalization, NORMALIZATIONS)
        check_choice("forceflow.time_sampling", self.time_sampling, TIME_SAMPLING)
        self.summary_offsets = [int(o) for o in self.summary_offsets]
        if not 0 <= self.dropout < 1:
            raise ValueError(f"forceflow.dropout={self.dropout}: expected a value in [0, 1)")
