"""Fitting the 2B backbone on one GPU: LoRA (through `peft`), freezing switches, gradient checkpointing.

    cfg = FinetuneConfig(lora_vlm=True, lora_expert=True)        # openpi's pi05 LoRA recipe (tau.backbone.config)
    apply_finetune(model, cfg)                                    # in place; returns trainable counts
    merge_lora(model)                                             # fold the adapters back (export)

openpi's LoRA (`src/openpi/models/gemma.py` variants `gemma_2b_lora`, `gemma_300m_lora`; freeze
filter `Pi0Config.get_freeze_filter`; github.com/Physical-Intelligence/openpi):
- rank 16 / alpha 16 on the VLM (`gemma_2b_lora`), rank 32 / alpha 32 on the action expert
  (`gemma_300m_lora`), on the attention (q, k, v, o) and the MLP (gate, up, down) of every layer;
- a stream with LoRA has all its own weights frozen (embeddings and norms included) and trains
  only the adapters; the vision tower, the projector and the flow heads keep training.
Adapters are peft's `LoraLayer`s injected into the modules (the model keeps its class and API).
One difference from openpi: peft starts `lora_B` at zero (the adapted model equals the base at
step 0); openpi draws both factors from N(0, 0.01).

Freezing switches (independent of LoRA): `freeze_vision` (SigLIP), `freeze_vlm` (language model +
projector), `freeze_expert` (the action expert's stream). `Pi05Config.gradient_checkpointing`
(or `set_gradient_checkpointing`) recomputes the mixture-of-transformers and SigLIP layers in backward.
"""

from __future__ import annotations

import dataclasses
import re

from torch import nn

from tau.backbone.config import GEMMA_PROJECTIONS, FinetuneConfig
from tau.backbone.pi05 import Pi05Model

__all__ = ["GEMMA_PROJECTIONS", "FinetuneConfig", "apply_finetune", "merge_lora", "set_gradient_checkpointing"]

STREAM_PATHS = {
    "vlm": r"paligemma_with_expert\.paligemma\.model\.language_model",
    "expert": r"paligemma_with_expert\.gemma_expert\.model",
}
_LAYER_MODULE = r"\.layers\.\d+\.(?:self_attn|mlp)\.({modules})"


def stream_modules(model: Pi05Model) -> dict[str, nn.Module]:
    pg = model.paligemma_with_expert.paligemma.model
    return {
        "vision": pg.vision_tower,
        "projector": pg.multi_modal_projector,
        "vlm": pg.language_model,
        "expert": model.paligemma_with_expert.gemma_expert,
    }


def lora_target_regex(cfg: FinetuneConfig, stream: str) -> str:
    return STREAM_PATHS[stream] + _LAYER_MODULE.format(modules="|".join(cfg.target_modules))


def apply_lora(model: Pi05Model, cfg: FinetuneConfig) -> None:
    """Inject peft LoRA adapters into the enabled streams (one adapter, per-stream rank and alpha)."""
    import peft

    streams = [s for s, on in (("vlm", cfg.lora_vlm), ("expert", cfg.lora_expert)) if on]
    ranks = {"vlm": (cfg.vlm_rank, cfg.vlm_alpha), "expert": (cfg.expert_rank, cfg.expert_alpha)}
    patterns = {s: lora_target_regex(cfg, s) for s in streams}
    first = ranks[streams[0]]
    lora = peft.LoraConfig(
        r=first[0],
        lora_alpha=first[1],
        target_modules="|".join(f"(?:{p})" for p in patterns.values()),
        rank_pattern={patterns[s]: ranks[s][0] for s in streams},
        alpha_pattern={patterns[s]: ranks[s][1] for s in streams},
        lora_dropout=cfg.lora_dropout,
        bias="none",
    )
    peft.inject_adapter_in_model(lora, model)


def apply_finetune(model: Pi05Model, cfg: FinetuneConfig) -> dict[str, int]:
    """LoRA and freezing in place; returns trainable / total / LoRA parameter counts.

    A stream with LoRA trains its adapters only; a frozen stream (freeze_vlm / freeze_expert)
    trains nothing, adapters included. Parameters outside every switch keep their requires_grad.
    """
    before = {name: p.requires_grad for name, p in model.named_parameters()}
    if cfg.uses_lora:
        apply_lora(model, cfg)
        for name, param in model.named_parameters():  # peft freezes everything else; openpi does not
            param.requires_grad_(before.get(name, True))
    frozen = {
        "vision": cfg.freeze_vision,
        "projector": cfg.freeze_vlm,
        "vlm": cfg.freeze_vlm,
        "expert": cfg.freeze_expert,
    }
    base_frozen = {**frozen, "vlm": cfg.freeze_vlm or cfg.lora_vlm, "expert": cfg.freeze_expert or cfg.lora_expert}
    for part, module in stream_modules(model).items():
        for name, param in module.named_parameters():
            if _is_lora(name):
                param.requires_grad_(not frozen[part])
            elif base_frozen[part]:
                param.requires_grad_(False)
    model.finetune_config = cfg  # what a meta-device twin needs to mirror the adapters (memory.py)
    return trainable_counts(model)


def _is_lora(name: str) -> bool:
    return ".lora_" in name


def trainable_counts(model: nn.Module) -> dict[str, int]:
    total = sum(p.numel() for p in model.parameters())
    trainable = sum(p.numel() for p in model.parameters() if p.requires_grad)
    lora = sum(p.numel() for n, p in model.named_parameters() if _is_lora(n))
    return {"total": total, "trainable": trainable, "lora": lora}


def set_gradient_checkpointing(model: Pi05Model, enabled: bool) -> None:
    """Recompute the MoT layers and the SigLIP layers in backward (training only)."""
    model.config = dataclasses.replace(model.config, gradient_checkpointing=enabled)
    model.paligemma_with_expert.config = model.config
    model.vision_tower.gradient_checkpointing = enabled


def merge_lora(model: nn.Module) -> int:
    """Fold every LoRA adapter into its base Linear and remove the adapter modules; returns how many."""
    from peft.tuners.lora import LoraLayer

    merged = 0
    for name, module in list(model.named_modules()):
        if isinstance(module, LoraLayer):
            module.merge()
            parent_name, _, child = name.rpartition(".")
            setattr(model.get_submodule(parent_name), child, module.get_base_layer())
            merged += 1
    return merged


def lora_parameter_count(model: Pi05Model, cfg: FinetuneConfig) -> int:
    """The adapter parameters LoRA adds: sum over target Linears of rank * (in + out)."""
    count = 0
    for stream, on in (("vlm", cfg.lora_vlm), ("expert", cfg.lora_expert)):
        if not on:
            continue
        rank = cfg.vlm_rank if stream == "vlm" else cfg.expert_rank
        pattern = re.compile(lora_target_regex(cfg, stream))
        for name, module in model.named_modules():
            if pattern.fullmatch(name) and isinstance(module, nn.Linear):
                count += rank * (module.in_features + module.out_features)
    return count
