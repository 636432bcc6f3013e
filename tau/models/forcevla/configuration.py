"""Configuration of ForceVLA† (ForceVLA adapted to two vision-based tactile maps)."""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

from tau import sensors
from tau.models.forcevla.pseudo_wrench import TORSION_ABOUT
from tau.models.pi05 import Pi05ModelConfig

BASES = ("pi05", "pi0")
TACTILE_ENCODERS = ("pseudo_wrench", "cnn")
WRENCH_TOKENS = ("joint", "per_sensor")
FUSED_SELECT = ("tactile", "upstream_last_h")


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    """A config value outside its choices is an error naming the field, the value and the closest choice."""
    if value not in choices:
        hint = difflib.get_close_matches(str(value), choices, n=1)
        raise ValueError(
            f"{name}={value!r}: expected one of {choices}" + (f" (did you mean {hint[0]!r}?)" if hint else "")
        )


def check_positive(owner: str, **values: float) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0:
            raise ValueError(f"{owner}.{name}={value!r}: expected a positive number")


@dataclass
class ForceVLAConfig(Pi05ModelConfig):
    """Args (plus those of `Pi05ModelConfig`: backbone, cameras, num_steps):
    base: the VLA the fusion sits on: "pi05" (default: the one τ uses, which makes the comparison
        isolate the tactile pathway) or "pi0" (upstream ForceVLA's base; needs a π0 backbone,
        `backbone=pi0`). The fusion reads the VLM prefix outputs and the last H expert outputs,
        which both bases provide.
    tactile_encoder: "pseudo_wrench" (default, closest to upstream's 6-D wrench: 6 numbers per
        sensor, `pseudo_wrench.py`) or "cnn" (a small CNN per sensor, one token per sensor).
    wrench_tokens: "joint" (default: both sensors' 12 numbers -> `force_in_proj` -> one token,
        like upstream's single force token) or "per_sensor" (one Linear(6 -> W_vlm) and token per sensor).
    torsion_about: "cop" (default) or "center": the point the pseudo-wrench's torsion is taken about.
    cnn_channels: channels of the CNN's three stride-2 convolutions (ours).
    fused_select: which fused tokens are added to the H action-expert outputs. "tactile" (default):
        the mean of the tactile tokens' fused outputs, broadcast to the H steps. "upstream_last_h":
        upstream's `moe_out[:, -H:]`, the last H fused tokens (mostly prompt/state tokens + the
        tactile tokens).
    num_experts, capacity_factor, min_expert_capacity, max_group_size, jitter_noise, dropout:
        the MoE's numbers (upstream: 4, 1.0, 4, 16, 0.01, 0.1).
    expert_mlp_dim: hidden width of each expert MLP; None = the VLM width (upstream: flaxformer's
        default 2048, which is gemma_2b's width).
    deterministic_fusion: True reproduces upstream's call of the block with deterministic=True
        (no dropout and no router jitter, also in training); False (default) trains them.
    padded_prefix_grad: whether the fusion's gradient reaches the VLM through the padded prompt positions'
        outputs. False (default, ours): those outputs still enter the block (the forward is upstream's) but
        are detached. True: upstream's end-to-end gradient. Trained from scratch at the CPU recipe, that
        gradient alone (8 % of the prefix positions) carries the training gradient norm to 1e5-1e11 (against
        ~1 for every other Table 1 row; clipped to 1, the action expert barely learns: results/sim/table1/).
    """

    action_heads = ("flow",)  # it samples its own flow (its own verbs): no action_head=regression
    object_aux_capable = False  # its own compute_loss: no object_aux term

    base: str = "pi05"
    tactile_encoder: str = "pseudo_wrench"
    wrench_tokens: str = "joint"
    torsion_about: str = "cop"
    cnn_channels: list[int] = field(default_factory=lambda: [32, 64, 128])
    fused_select: str = "tactile"
    num_experts: int = 4
    capacity_factor: float = 1.0
    min_expert_capacity: int = 4
    max_group_size: int = 16
    jitter_noise: float = 0.01
    dropout: float = 0.1
    expert_mlp_dim: int | None = None
    deterministic_fusion: bool = False
    padded_prefix_grad: bool = False

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("forcevla.base", self.base, BASES)
        if self.backbone.arch != self.base:
            raise ValueError(
                f"forcevla.base={self.base!r} needs a {self.base} backbone, got backbone.arch={self.backbone.arch!r} "
                f"(backbone={self.base} for the reference size)"
            )
        check_choice("forcevla.tactile_encoder", self.tactile_encoder, TACTILE_ENCODERS)
        check_choice("forcevla.wrench_tokens", self.wrench_tokens, WRENCH_TOKENS)
        check_choice("forcevla.torsion_about", self.torsion_about, TORSION_ABOUT)
        check_choice("forcevla.fused_select", self.fused_select, FUSED_SELECT)
        self.cnn_channels = [int(c) for c in self.cnn_channels]
        if len(self.cnn_channels) != 3 or min(self.cnn_channels) < 1:
            raise ValueError(f"forcevla.cnn_channels={self.cnn_channels}: expected three positive channel counts")
        check_positive(
            "forcevla",
            num_experts=self.num_experts,
            capacity_factor=self.capacity_factor,
            min_expert_capacity=self.min_expert_capacity,
            max_group_size=self.max_group_size,
        )
        if not 0 <= self.dropout < 1 or not 0 <= self.jitter_noise < 1:
            raise ValueError(
                f"forcevla.dropout={self.dropout}, forcevla.jitter_noise={self.jitter_noise}: expected values in [0, 1)"
            )
        if self.expert_mlp_dim is not None:
            check_positive("forcevla", expert_mlp_dim=self.expert_mlp_dim)

    @property
    def num_tactile_tokens(self) -> int:
        joint = self.tactile_encoder == "pseudo_wrench" and self.wrench_tokens == "joint"
        return 1 if joint else sensors.NUM_SENSORS  # else one token per sensor
