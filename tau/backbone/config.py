"""Configuration of the π0.5 / π0 backbone: one dataclass, sizes from `tiny` to the reference `pi05`.

Reference facts implemented here (openpi, `src/openpi/models/gemma.py` `get_config` and
`src/openpi/models_pytorch/gemma_pytorch.py` `PaliGemmaWithExpertModel`; github.com/Physical-Intelligence/openpi):
- `gemma_2b` VLM: width 2048, depth 18, mlp 16384, 8 heads, 1 kv head, head_dim 256.
- `gemma_300m` action expert: width 1024, depth 18, mlp 4096, 8 heads, 1 kv head, head_dim 256.
- `dummy` (openpi's test size): width 64, depth 4, mlp 128, 8 heads, 1 kv head, head_dim 16.
- SigLIP So400m/14: width 1152, depth 27, mlp 4304, 16 heads, 224 px, patch 14 (256 tokens).
- Vocabulary 257152 (PaliGemma SentencePiece); action/state padded to 32 dims; max_token_len 200
  for π0.5 and 48 for π0 (openpi `Pi0Config.__post_init__`).
- The two experts share heads / kv heads / head_dim because their attention is joint.

`tiny` and `small` follow the same code path with smaller numbers and the byte tokenizer.
`arch="pi0"` selects π0 (`tau/backbone/pi0.py`): the state is a suffix token and the time enters
through the action-time MLP instead of adaRMSNorm.
"""

from __future__ import annotations

import dataclasses
import difflib
from dataclasses import dataclass, field

ATTN_IMPLEMENTATIONS = ("sdpa", "eager")
TOKENIZERS = ("byte", "sentencepiece")
ARCHS = ("pi05", "pi0")
STATE_ENCODINGS = ("text", "continuous", "suffix", "none")  # "suffix" is π0's and only π0's; "none" is ours
VISION_TOWERS = ("siglip", "cnn")  # "cnn" is ours, a CPU-scale analysis lever (tau/backbone/cnn.py)
BYTE_VOCAB_SIZE = 259  # 256 bytes + pad, bos, eos (see tokenizer.ByteTokenizer)


def _check_positive(owner: str, **values: int) -> None:
    for name, value in values.items():
        if not isinstance(value, int) or value <= 0:
            raise ValueError(f"{owner}.{name} must be a positive int, got {value!r}")


@dataclass(frozen=True)
class SiglipSpec:
    """SigLIP vision tower.

    Args:
        width: hidden size (1152 for So400m).
        depth: number of encoder layers.
        mlp_dim: MLP hidden size.
        num_heads: attention heads (head_dim = width / num_heads).
        patch_size: square patch side in pixels.
    """

    width: int
    depth: int
    mlp_dim: int
    num_heads: int
    patch_size: int

    def __post_init__(self) -> None:
        _check_positive(
            "SiglipSpec",
            width=self.width,
            depth=self.depth,
            mlp_dim=self.mlp_dim,
            num_heads=self.num_heads,
            patch_size=self.patch_size,
        )
        if self.width % self.num_heads:
            raise ValueError(f"SiglipSpec.width={self.width} is not divisible by num_heads={self.num_heads}")


def check_cnn_spec(spec: SiglipSpec) -> None:
    """The conv tower (`vision_tower="cnn"`) needs a power-of-two patch >= 2 and a width it can halve back."""
    p = spec.patch_size
    if p < 2 or p & (p - 1):
        raise ValueError(f"vision_tower='cnn' needs vision.patch_size a power of two >= 2, got {p}")
    stages = p.bit_length() - 1
    if spec.width % (1 << (stages - 1)):
        raise ValueError(
            f"vision_tower='cnn': vision.width={spec.width} must be divisible by {1 << (stages - 1)} "
            f"(its {stages} stride-2 stages halve the channels back from the width)"
        )


@dataclass(frozen=True)
class GemmaSpec:
    """One Gemma decoder stack (the VLM language model or the action expert).

    Args:
        width: residual width.
        depth: number of decoder layers.
        mlp_dim: gated-MLP hidden size.
        num_heads: query heads.
        num_kv_heads: key/value heads (multi-query attention when 1).
        head_dim: per-head size; q has num_heads*head_dim channels, which need not equal width.
    """

    width: int
    depth: int
    mlp_dim: int
    num_heads: int
    num_kv_heads: int
    head_dim: int

    def __post_init__(self) -> None:
        _check_positive(
            "GemmaSpec",
            width=self.width,
            depth=self.depth,
            mlp_dim=self.mlp_dim,
            num_heads=self.num_heads,
            num_kv_heads=self.num_kv_heads,
            head_dim=self.head_dim,
        )
        if self.num_heads % self.num_kv_heads:
            raise ValueError(
                f"GemmaSpec.num_heads={self.num_heads} is not a multiple of num_kv_heads={self.num_kv_heads}"
            )
        if self.head_dim % 2:
            raise ValueError(f"GemmaSpec.head_dim={self.head_dim} must be even for rotary embeddings")


GEMMA_PROJECTIONS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")
INIT_CONVENTIONS = ("checkpoint", "config")
INIT_NORM_STATS = ("check", "ignore")


@dataclass
class FinetuneConfig:
    """LoRA and freezing switches (`tau/backbone/finetune.py` applies them; openpi's recipe in its docstring).

    Args:
        lora_vlm / lora_expert: LoRA adapters on the VLM / action-expert stream (its base weights frozen).
        vlm_rank, vlm_alpha: openpi's gemma_2b_lora (16, 16).
        expert_rank, expert_alpha: openpi's gemma_300m_lora (32, 32).
        target_modules: Gemma projections that get adapters.
        lora_dropout: dropout on the adapters' input (openpi: none).
        freeze_vision, freeze_vlm, freeze_expert: no gradients for SigLIP / language model + projector / expert.
    """

    lora_vlm: bool = False
    lora_expert: bool = False
    vlm_rank: int = 16
    vlm_alpha: float = 16.0
    expert_rank: int = 32
    expert_alpha: float = 32.0
    target_modules: list[str] = field(default_factory=lambda: list(GEMMA_PROJECTIONS))
    lora_dropout: float = 0.0
    freeze_vision: bool = False
    freeze_vlm: bool = False
    freeze_expert: bool = False

    def __post_init__(self) -> None:
        unknown = sorted(set(self.target_modules) - set(GEMMA_PROJECTIONS))
        if unknown or not self.target_modules:
            raise ValueError(f"finetune.target_modules={list(self.target_modules)}: choose from {GEMMA_PROJECTIONS}")
        for name in ("vlm_rank", "expert_rank"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"finetune.{name} must be positive, got {getattr(self, name)}")
        if not 0.0 <= self.lora_dropout < 1.0:
            raise ValueError(f"finetune.lora_dropout={self.lora_dropout} must be in [0, 1)")

    @property
    def uses_lora(self) -> bool:
        return self.lora_vlm or self.lora_expert

    @property
    def any_switch(self) -> bool:
        return self.uses_lora or self.freeze_vision or self.freeze_vlm or self.freeze_expert


@dataclass(frozen=True)
class Pi05Config:
    """π0.5 backbone configuration.

    Args:
        arch: "pi05" (π0.5: adaRMSNorm expert, no state token in the suffix) or "pi0" (π0: a
            `state_proj` token opens the suffix and `action_time_mlp_in/out` mix time and actions).
        vision: SigLIP vision tower spec.
        vision_tower: "siglip" (π0.5's, the default) or "cnn" (ours, an analysis lever of the CPU-scale
            ladder, never a paper row: a from-scratch convolutional trunk with the same token interface,
            reading `vision.width`, `depth` and `patch_size`; `tau/backbone/cnn.py`). Only SigLIP
            towers are exported to or loaded from the openpi / LeRobot layouts.
        vlm: Gemma language model spec (prefix stream).
        expert: Gemma action expert spec (suffix stream); same depth/heads/head_dim as `vlm`.
        image_size: square input resolution in pixels (224 for the reference).
        vocab_size: token embedding rows (257152 for PaliGemma).
        tokenizer: "byte" (no files, tiny/small) or "sentencepiece" (needs `tokenizer_path`).
        tokenizer_path: SentencePiece model file for tokenizer="sentencepiece".
        state_encoding: "text" = the reference: the state's 256 bins written into the prompt;
            "continuous" = the prompt carries the task only and the normalized state enters as one
            prefix token `state_proj(state)` (π0's state projection, placed where π0.5 puts the
            state: after the language tokens). Randomly initialized models (tiny, small) cannot
            learn to read numbers in the prompt from a few hundred demonstrations, so they default
            to "continuous"; `pi05` (pretrained Gemma) keeps "text". See the README, "Learnability".
            "suffix" = π0: the prompt is the task alone and `state_proj(state)` is the first suffix
            token (required by, and only valid with, arch="pi0").
            "none" (ours, an ablation of the CPU-scale ladder): the prompt is the task alone and the
            policy never reads the robot state; it must infer the arm's pose from the images.
        action_dim: real action (and state) dims of the robot.
        max_action_dim: padded action/state width the model sees (32 in the reference).
        action_horizon: actions per chunk (reference 50; our 10 Hz data uses 10).
        max_token_len: prompt length after right-padding (reference 200).
        attn_implementation: "sdpa" (fast) or "eager" (explicit softmax, for checking).
        gradient_checkpointing: recompute the MoT layers and the SigLIP layers in backward while training.
        loss_over_padded_dims: average the loss over all `max_action_dim` dims as upstream does;
            False (default) averages over the real `action_dim` dims only.
        pad_state_in_prompt: discretize the state zero-padded to `max_action_dim` (LeRobot's
            pi05 processor) instead of at its real width (openpi's transform order).
        init: a pretrained checkpoint directory (openpi, LeRobot or τ layout) the weights start from
            (`tau/checkpoints/init.py`); its sizes must be this config's, its training conventions
            replace this config's (announced) unless `init_conventions="config"`.
        init_strict: a checkpoint that lacks, adds or reshapes a tensor is an error (False: load
            anyway and list what stays random).
        init_conventions: "checkpoint" or "config": whose loss / state / prompt conventions win.
        init_norm_stats: "check" (default): the checkpoint's norm stats must have the data's state /
            action widths, checked at start-up; "ignore": fine-tune deliberately on a robot of other
            dims (training always normalizes with the data set's own statistics).
        finetune: LoRA and freezing switches (`FinetuneConfig`).
    """

    vision: SiglipSpec
    vlm: GemmaSpec
    expert: GemmaSpec
    image_size: int
    vocab_size: int
    vision_tower: str = "siglip"
    arch: str = "pi05"
    tokenizer: str = "byte"
    tokenizer_path: str | None = None
    state_encoding: str = "text"
    # robot / data
    action_dim: int = 8
    max_action_dim: int = 32
    action_horizon: int = 10
    max_token_len: int = 200
    # compute
    attn_implementation: str = "sdpa"
    gradient_checkpointing: bool = False
    # conventions with a documented upstream alternative
    loss_over_padded_dims: bool = False
    pad_state_in_prompt: bool = False
    # where the weights come from and what trains (not the architecture)
    init: str | None = None
    init_strict: bool = True
    init_conventions: str = "checkpoint"
    init_norm_stats: str = "check"
    finetune: FinetuneConfig = field(default_factory=FinetuneConfig)
    size_name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        _check_positive(
            "Pi05Config",
            image_size=self.image_size,
            vocab_size=self.vocab_size,
            action_dim=self.action_dim,
            max_action_dim=self.max_action_dim,
            action_horizon=self.action_horizon,
            max_token_len=self.max_token_len,
        )
        self._check_choices()
        self._check_joint_attention()
        if self.image_size % self.vision.patch_size:
            raise ValueError(
                f"Pi05Config.image_size={self.image_size} is not a multiple of "
                f"vision.patch_size={self.vision.patch_size}"
            )
        if self.action_dim > self.max_action_dim:
            raise ValueError(f"Pi05Config.action_dim={self.action_dim} exceeds max_action_dim={self.max_action_dim}")

    def _check_choices(self) -> None:
        if self.attn_implementation not in ATTN_IMPLEMENTATIONS:
            raise ValueError(
                f"Pi05Config.attn_implementation={self.attn_implementation!r}; expected one of {ATTN_IMPLEMENTATIONS}"
            )
        if self.vision_tower not in VISION_TOWERS:
            raise ValueError(f"Pi05Config.vision_tower={self.vision_tower!r}; expected one of {VISION_TOWERS}")
        if self.vision_tower == "cnn":
            check_cnn_spec(self.vision)
        if self.arch not in ARCHS:
            raise ValueError(f"Pi05Config.arch={self.arch!r}; expected one of {ARCHS}")
        if self.state_encoding not in STATE_ENCODINGS:
            raise ValueError(f"Pi05Config.state_encoding={self.state_encoding!r}; expected one of {STATE_ENCODINGS}")
        if (self.arch == "pi0") != (self.state_encoding == "suffix"):
            raise ValueError(
                f"Pi05Config.state_encoding={self.state_encoding!r} with arch={self.arch!r}: π0 puts the state in "
                "the suffix (state_encoding='suffix'), π0.5 never does ('text', 'continuous' or 'none')"
            )
        if self.init_conventions not in INIT_CONVENTIONS:
            raise ValueError(
                f"Pi05Config.init_conventions={self.init_conventions!r}; expected one of {INIT_CONVENTIONS}"
            )
        if self.init_norm_stats not in INIT_NORM_STATS:
            raise ValueError(f"Pi05Config.init_norm_stats={self.init_norm_stats!r}; expected one of {INIT_NORM_STATS}")
        if self.tokenizer not in TOKENIZERS:
            raise ValueError(f"Pi05Config.tokenizer={self.tokenizer!r}; expected one of {TOKENIZERS}")
        if self.tokenizer == "byte" and self.vocab_size < BYTE_VOCAB_SIZE:
            raise ValueError(
                f"Pi05Config.vocab_size={self.vocab_size} is smaller than the byte tokenizer's {BYTE_VOCAB_SIZE} ids"
            )

    def _check_joint_attention(self) -> None:
        for name in ("depth", "num_heads", "num_kv_heads", "head_dim"):
            a, b = getattr(self.vlm, name), getattr(self.expert, name)
            if a != b:
                raise ValueError(
                    f"vlm.{name}={a} != expert.{name}={b}: the mixture-of-transformers "
                    "attention is joint, so both streams need the same layer/head layout"
                )

    @property
    def num_image_tokens(self) -> int:
        return (self.image_size // self.vision.patch_size) ** 2

    @classmethod
    def from_size(cls, name: str, **overrides: object) -> Pi05Config:
        """The registered size `name` with some fields replaced (unknown field names raise)."""
        if name not in SIZES:
            hint = difflib.get_close_matches(name, list(SIZES), n=1)
            tip = f"; did you mean {hint[0]!r}?" if hint else ""
            raise ValueError(f"unknown Pi05Config size {name!r}; known sizes: {sorted(SIZES)}{tip}")
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            hints = {k: difflib.get_close_matches(k, list(fields), n=1) for k in unknown}
            raise ValueError(f"unknown Pi05Config field(s) {unknown}; closest: {hints}")
        return dataclasses.replace(SIZES[name], **overrides)


# openpi's Gemma variants by name (`gemma.get_config`); a `_lora` suffix names the same sizes.
GEMMA_VARIANTS: dict[str, GemmaSpec] = {
    "dummy": GemmaSpec(width=64, depth=4, mlp_dim=128, num_heads=8, num_kv_heads=1, head_dim=16),
    "gemma_300m": GemmaSpec(width=1024, depth=18, mlp_dim=4096, num_heads=8, num_kv_heads=1, head_dim=256),
    "gemma_2b": GemmaSpec(width=2048, depth=18, mlp_dim=16384, num_heads=8, num_kv_heads=1, head_dim=256),
}
# The one vision tower openpi and LeRobot build (PaliGemma's SigLIP So400m/14 at 224 px).
SO400M = SiglipSpec(width=1152, depth=27, mlp_dim=4304, num_heads=16, patch_size=14)
PALIGEMMA_VOCAB_SIZE = 257152


def gemma_variant(name: str) -> GemmaSpec:
    """openpi's Gemma size by variant name (`gemma_2b`, `gemma_300m_lora`, `dummy`, ...)."""
    base = name.removesuffix("_lora")
    if base not in GEMMA_VARIANTS:
        hint = difflib.get_close_matches(base, list(GEMMA_VARIANTS), n=1)
        tip = f"; did you mean {hint[0]!r}?" if hint else ""
        raise ValueError(f"unknown Gemma variant {name!r}; known: {sorted(GEMMA_VARIANTS)} (+ '_lora'){tip}")
    return GEMMA_VARIANTS[base]


def variant_name(spec: GemmaSpec) -> str | None:
    """The openpi variant with exactly these sizes, or None."""
    return next((name for name, known in GEMMA_VARIANTS.items() if known == spec), None)


# Sizes. `tiny` keeps CI fast (~1.5M parameters); `cpu` is the CPU-scale size between them (~5M,
# ours: the learnability ladder's width rung, tau/experiments); `small` is for CPU experiments (~30M);
# `pi05` is the reference π0.5 (PaliGemma 3B + Gemma 300M expert with adaRMSNorm), `pi0` the
# reference π0 (same sizes, plain RMSNorm expert, state token in the suffix, 48 prompt tokens).
SIZES: dict[str, Pi05Config] = {
    "tiny": Pi05Config(
        vision=SiglipSpec(width=128, depth=2, mlp_dim=256, num_heads=4, patch_size=16),
        vlm=GemmaSpec(width=128, depth=3, mlp_dim=512, num_heads=4, num_kv_heads=1, head_dim=32),
        expert=GemmaSpec(width=64, depth=3, mlp_dim=256, num_heads=4, num_kv_heads=1, head_dim=32),
        image_size=64,
        vocab_size=BYTE_VOCAB_SIZE,
        max_token_len=64,  # task-only byte prompts run ~60 ids
        state_encoding="continuous",
        size_name="tiny",
    ),
    "cpu": Pi05Config(
        vision=SiglipSpec(width=192, depth=3, mlp_dim=768, num_heads=4, patch_size=16),
        vlm=GemmaSpec(width=256, depth=3, mlp_dim=1024, num_heads=4, num_kv_heads=1, head_dim=64),
        expert=GemmaSpec(width=128, depth=3, mlp_dim=512, num_heads=4, num_kv_heads=1, head_dim=64),
        image_size=96,
        vocab_size=BYTE_VOCAB_SIZE,
        max_token_len=64,
        state_encoding="continuous",
        size_name="cpu",
    ),
    "small": Pi05Config(
        vision=SiglipSpec(width=384, depth=4, mlp_dim=1536, num_heads=6, patch_size=16),
        vlm=GemmaSpec(width=512, depth=4, mlp_dim=2048, num_heads=8, num_kv_heads=1, head_dim=64),
        expert=GemmaSpec(width=256, depth=4, mlp_dim=1024, num_heads=8, num_kv_heads=1, head_dim=64),
        image_size=112,
        vocab_size=BYTE_VOCAB_SIZE,
        max_token_len=64,
        state_encoding="continuous",
        size_name="small",
    ),
    "pi05": Pi05Config(
        vision=SO400M,
        vlm=GEMMA_VARIANTS["gemma_2b"],
        expert=GEMMA_VARIANTS["gemma_300m"],
        image_size=224,
        vocab_size=PALIGEMMA_VOCAB_SIZE,
        tokenizer="sentencepiece",
        max_token_len=200,
        size_name="pi05",
    ),
    "pi0": Pi05Config(
        vision=SO400M,
        vlm=GEMMA_VARIANTS["gemma_2b"],
        expert=GEMMA_VARIANTS["gemma_300m"],
        image_size=224,
        vocab_size=PALIGEMMA_VOCAB_SIZE,
        arch="pi0",
        tokenizer="sentencepiece",
        state_encoding="suffix",
        max_token_len=48,
        size_name="pi0",
    ),
}
