"""openpi's parameter precision policy for π0.5 / π0 (`PaliGemmaWithExpertModel.to_bfloat16_for_selected_params`,
openpi `src/openpi/models_pytorch/gemma_pytorch.py`; github.com/Physical-Intelligence/openpi).

"bfloat16": the two Gemma streams and SigLIP in bf16, except the patch / position embeddings and
every `input_layernorm`, `post_attention_layernorm` and final `norm` (the adaRMS `dense` layers
included, since they live under those names), which stay float32; the flow heads outside
`paligemma_with_expert` (action_in/out_proj, time MLPs, state_proj) stay float32 as in `PI0Pytorch`.
"float32": everything float32.
"""

from __future__ import annotations

import torch
from torch import nn

PRECISIONS = ("bfloat16", "float32")
# openpi's `params_to_keep_float32`: substrings of the parameter name inside paligemma_with_expert.
FLOAT32_SELECTORS = (
    "vision_tower.vision_model.embeddings.patch_embedding.weight",
    "vision_tower.vision_model.embeddings.patch_embedding.bias",
    "vision_tower.vision_model.embeddings.position_embedding.weight",
    "input_layernorm",
    "post_attention_layernorm",
    "model.norm",
)


def target_dtype(name: str, precision: str) -> torch.dtype:
    """The dtype openpi gives the parameter `name` (a Pi05Model state_dict name) under `precision`."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r}; expected one of {PRECISIONS}")
    if precision == "float32" or not name.startswith("paligemma_with_expert."):
        return torch.float32
    return torch.float32 if any(sel in name for sel in FLOAT32_SELECTORS) else torch.bfloat16


def apply_precision(model: nn.Module, precision: str) -> nn.Module:
    """Cast a built backbone's parameters to the policy, in place (names as in its state_dict)."""
    for name, param in model.named_parameters():
        param.data = param.data.to(target_dtype(name, precision))
    return model
