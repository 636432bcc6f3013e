"""Tiny π0.5 / π0 checkpoints written the way openpi and LeRobot write theirs (no project writer involved).

openpi: `safetensors.torch.save_model(PI0Pytorch)` where PaliGemma's `lm_head` is tied to the token
embedding and the expert's `lm_head` exists but is unused; config.json with the five fields;
`assets/<id>/norm_stats.json`. LeRobot: the same model under `model.`, its config.json, and the
normalizer's `<feature>.<stat>` tensors. The helpers attach the two heads exactly like that (tied
Parameter object), call `save_model`, and detach them again.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path

import torch
from safetensors.torch import save_file, save_model
from torch import nn

from tau.backbone import Pi05Config, Pi05Model, build_model
from tau.backbone.config import GEMMA_VARIANTS, SiglipSpec
from tau.backbone.gemma import AdaRMSNorm, RMSNorm

TINY_VISION = SiglipSpec(width=32, depth=1, mlp_dim=64, num_heads=2, patch_size=8)
VOCAB = 300
ACTION_DIM = 8
HORIZON = 4


def tiny_config(arch: str = "pi05", layout: str = "openpi", **overrides) -> Pi05Config:
    """openpi's `dummy` Gemma on both streams, a 1-layer SigLIP, the reference conventions of `layout`."""
    values = dict(
        vision=TINY_VISION,
        vlm=GEMMA_VARIANTS["dummy"],
        expert=GEMMA_VARIANTS["dummy"],
        image_size=32,
        vocab_size=VOCAB,
        arch=arch,
        state_encoding="suffix" if arch == "pi0" else "text",
        max_token_len=48 if arch == "pi0" else 200,
        action_dim=ACTION_DIM,
        action_horizon=HORIZON,
        loss_over_padded_dims=True,
        pad_state_in_prompt=layout == "lerobot" and arch == "pi05",
    )
    values.update(overrides)
    return Pi05Config(**values)


def tiny_model(arch: str = "pi05", layout: str = "openpi", seed: int = 0, **overrides) -> Pi05Model:
    """Random weights with every norm and adaRMS modulation non-trivial (zero init would hide a bad load)."""
    torch.manual_seed(seed)
    model = build_model(tiny_config(arch, layout, **overrides)).eval()
    gen = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for module in model.modules():
            if isinstance(module, AdaRMSNorm):
                module.dense.weight.copy_(torch.randn(module.dense.weight.shape, generator=gen) * 0.1)
                module.dense.bias.copy_(torch.randn(module.dense.bias.shape, generator=gen) * 0.5)
            elif isinstance(module, RMSNorm):
                module.weight.copy_(torch.randn(module.weight.shape, generator=gen) * 0.1)
    return model


def norm_stats(width: int = ACTION_DIM, seed: int = 0) -> dict:
    gen = torch.Generator().manual_seed(seed)
    out = {}
    for key in ("observation.state", "action"):
        lo = torch.rand(width, generator=gen) - 1.0
        hi = lo + 0.5 + torch.rand(width, generator=gen)
        out[key] = {
            "mean": ((lo + hi) / 2).tolist(),
            "std": ((hi - lo) / 4).tolist(),
            "q01": lo.tolist(),
            "q99": hi.tolist(),
        }
    return out


def _attach_heads(model: Pi05Model, seed: int) -> None:
    pg = model.paligemma_with_expert
    cfg = model.config
    pg.paligemma.lm_head = nn.Linear(cfg.vlm.width, cfg.vocab_size, bias=False)
    pg.paligemma.lm_head.weight = pg.paligemma.model.language_model.embed_tokens.weight  # tied, as in PaliGemma
    torch.manual_seed(seed + 7)
    pg.gemma_expert.lm_head = nn.Linear(cfg.expert.width, cfg.vocab_size, bias=False)  # present, unused


def _detach_heads(model: Pi05Model) -> None:
    del model.paligemma_with_expert.paligemma.lm_head
    del model.paligemma_with_expert.gemma_expert.lm_head


def write_openpi(model: Pi05Model, out: Path, stats: dict | None = None, asset_id: str = "tiny_robot") -> Path:
    out.mkdir(parents=True)
    _attach_heads(model, 0)
    try:
        save_model(model, str(out / "model.safetensors"))
    finally:
        _detach_heads(model)
    cfg = model.config
    config = {
        "action_dim": cfg.max_action_dim,
        "action_horizon": cfg.action_horizon,
        "paligemma_variant": "dummy",
        "action_expert_variant": "dummy",
        "precision": "float32",
    }
    (out / "config.json").write_text(json.dumps(config, indent=2))
    if stats is not None:
        renamed = {{"observation.state": "state", "action": "actions"}[k]: v for k, v in stats.items()}
        (out / "assets" / asset_id).mkdir(parents=True)
        (out / "assets" / asset_id / "norm_stats.json").write_text(json.dumps({"norm_stats": renamed}, indent=2))
    return out


class _LeRobotPolicy(nn.Module):
    """PI05Policy / PI0Policy hold the openpi model as `.model`."""

    def __init__(self, model: Pi05Model) -> None:
        super().__init__()
        self.model = model


def write_lerobot(model: Pi05Model, out: Path, stats: dict | None = None, dtype: torch.dtype = torch.float32) -> Path:
    out.mkdir(parents=True)
    written = copy.deepcopy(model)
    _attach_heads(written, 0)
    written.to(dtype)  # the tied pair stays one Parameter
    save_model(_LeRobotPolicy(written), str(out / "model.safetensors"))
    cfg = model.config
    arch = cfg.arch
    norm = "MEAN_STD" if arch == "pi0" else "QUANTILES"
    config = {
        "type": arch,
        "n_obs_steps": 1,
        "chunk_size": cfg.action_horizon,
        "n_action_steps": cfg.action_horizon,
        "max_state_dim": cfg.max_action_dim,
        "max_action_dim": cfg.max_action_dim,
        "paligemma_variant": "dummy",
        "action_expert_variant": "dummy",
        "dtype": "bfloat16" if dtype == torch.bfloat16 else "float32",
        "tokenizer_max_length": cfg.max_token_len,
        "normalization_mapping": {"VISUAL": "IDENTITY", "STATE": norm, "ACTION": norm},
    }
    (out / "config.json").write_text(json.dumps(config, indent=2))
    if stats is not None:
        tensors = {f"{k}.{s}": torch.tensor(v, dtype=torch.float32) for k, e in stats.items() for s, v in e.items()}
        step = 6 if arch == "pi0" else 3
        save_file(tensors, str(out / f"policy_preprocessor_step_{step}_normalizer_processor.safetensors"))
    return out


def fixed_obs(model: Pi05Model, batch: int = 2, seed: int = 0) -> dict:
    gen = torch.Generator().manual_seed(seed)
    r = model.config.image_size
    images = [torch.rand(batch, 3, r, r, generator=gen) * 2 - 1 for _ in range(2)]
    masks = [torch.ones(batch, dtype=torch.bool), torch.tensor([False] + [True] * (batch - 1))]
    state = torch.rand(batch, model.config.action_dim, generator=gen) * 2 - 1
    return model.observation(images, masks, ["pick up the cube", "open_the drawer"][:batch], state)


def outputs(model: Pi05Model, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(sampled actions (B, H, a), per-step loss (B, H)) on fixed inputs."""
    cfg = model.config
    obs = fixed_obs(model)
    gen = torch.Generator().manual_seed(seed + 3)
    noise = torch.randn(2, cfg.action_horizon, cfg.max_action_dim, generator=gen)
    actions = torch.rand(2, cfg.action_horizon, cfg.action_dim, generator=gen) * 2 - 1
    with torch.no_grad():
        loss = model.compute_loss(obs, actions, noise=noise, time=torch.tensor([0.3, 0.8]))
    return model.sample_actions(obs, noise=noise, num_steps=3), loss  # 3 Euler steps keep the tests quick


def byte_tokenizer(config: Pi05Config) -> Pi05Config:
    return dataclasses.replace(config, tokenizer="byte")


LOAD_ARGS = {"precision": "float32", "overrides": {"tokenizer": "byte"}, "vision_num_heads": TINY_VISION.num_heads}
