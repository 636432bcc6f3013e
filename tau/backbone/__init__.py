"""π0.5 / π0 backbone (PaliGemma + Gemma action expert, flow matching); see docs/interfaces.md "Backbone".

model = build_model(Pi05Config.from_size("tiny"))            # "tiny" | "small" | "pi05" | "pi0"
obs = model.observation(images, image_masks, tasks, state)   # state normalized (B, S)
per_step = model.compute_loss(obs, actions)                   # (B, H)
actions = model.sample_actions(obs)                           # (B, H, action_dim)
feats = run_vision_tower(copy.deepcopy(model.vision_tower), tactile_maps)  # (B, N, W_vis)
"""

from tau.backbone.config import SIZES, GemmaSpec, Pi05Config, SiglipSpec, gemma_variant
from tau.backbone.pi0 import Pi0Model
from tau.backbone.pi05 import Pi05Model, Prefix, Suffix
from tau.backbone.tokenizer import ByteTokenizer, PromptTokenizer, discretize_state, format_prompt
from tau.backbone.vision import SiglipVisionTower, run_vision_tower

MODEL_CLASSES: dict[str, type[Pi05Model]] = {"pi05": Pi05Model, "pi0": Pi0Model}


def build_model(config: Pi05Config) -> Pi05Model:
    """The backbone class for `config.arch` ("pi05" -> Pi05Model, "pi0" -> Pi0Model)."""
    return MODEL_CLASSES[config.arch](config)


__all__ = [
    "MODEL_CLASSES",
    "SIZES",
    "ByteTokenizer",
    "GemmaSpec",
    "Pi0Model",
    "Pi05Config",
    "Pi05Model",
    "Prefix",
    "PromptTokenizer",
    "SiglipSpec",
    "SiglipVisionTower",
    "Suffix",
    "build_model",
    "discretize_state",
    "format_prompt",
    "gemma_variant",
    "run_vision_tower",
]
