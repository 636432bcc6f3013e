"""`backbone.init=DIR`: start a backbone (and τ) from pretrained weights in any supported layout.

    backbone = build_backbone(config, training=True)      # the seam's models call this (tau/models/pi05)
    config = backbone_config_for_init(DIR, config)       # the checkpoint's conventions over the config's
    report = init_backbone(model, DIR, strict=True)      # into an already-built backbone
    report = init_tau(tau_model, DIR, strict=True)       # + τ's own initialization step

Sizes: the backbone config names the architecture (`backbone=pi05`, `backbone=pi0`, or any size);
the checkpoint's weights must have exactly those sizes, else the error lists what differs.

Conventions: the checkpoint's (`conventions.py`) replace the config's values for how the weights
were trained (loss over padded dims, state encoding, state padding in the prompt, prompt length);
the data's own fields (action_dim, action_horizon) and the compute settings stay the config's.
Every replaced value is announced. `backbone.init_conventions=config` keeps the config's.

τ's step: the touch encoder E_tou (`tactile.touch_encoder.tower`) and the frozen SSL target
encoder (`ssl.target_encoder`) are deep copies of the vision tower made when τ is built (paper
Sec. 3.1: E_tou is initialized from the π0.5 vision encoder). `build_backbone` loads before τ makes
them, so they copy the loaded tower; a model built first and loaded afterwards needs `init_tau`,
which re-fills both from the loaded tower.

Weights load only when training: a model rebuilt for inference (`training=False`) gets its weights
from its own checkpoint, and its saved backbone config already holds the checkpoint's conventions.

Norm stats: `check_init_norm_stats(DIR, dims)` (called by `tau.train.train` once the DataModule knows
the data's dims, before the model is built) raises `NormStatsDimError` naming the key and both widths
when the checkpoint's stats (openpi `assets/<id>/norm_stats.json`, LeRobot's normalizer, the τ
layout's q01 / q99) were computed for other dims. Matching stats are reported, not applied: training
normalizes with the data set's own statistics (the DataModule's quantile normalizer).
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

from torch import nn

from tau.backbone import Pi05Config, Pi05Model, build_model
from tau.backbone.finetune import apply_finetune
from tau.checkpoints.errors import NormStatsDimError
from tau.checkpoints.load import LoadReport, load_weights, read_checkpoint
from tau.checkpoints.norm_stats import check_norm_stats_dims, stats_summary

TRAINED_WITH = ("loss_over_padded_dims", "state_encoding", "pad_state_in_prompt", "max_token_len")
ARCHITECTURE = ("arch", "vision_tower", "vision", "vlm", "expert", "image_size", "vocab_size", "max_action_dim")


def backbone_config_for_init(path: str | Path, config: Pi05Config, conventions: str | None = None) -> Pi05Config:
    """`config` with the checkpoint's training conventions (sizes checked equal to the checkpoint's)."""
    conventions = conventions or config.init_conventions
    info = read_checkpoint(path, vision_num_heads=config.vision.num_heads)
    weights = info.config
    differ = {
        f: (getattr(config, f), getattr(weights, f)) for f in ARCHITECTURE if getattr(config, f) != getattr(weights, f)
    }
    if differ:
        lines = "; ".join(f"{k}: config {a!r}, checkpoint {b!r}" for k, (a, b) in differ.items())
        raise ValueError(
            f"backbone.init={path}: the backbone config ({config.size_name}) is not the checkpoint's model: {lines}. "
            f"Choose the backbone size of these weights ({info.arch}: backbone={info.arch} for the reference sizes)"
        )
    if conventions == "config":
        return config
    replaced = {
        k: (getattr(config, k), getattr(weights, k)) for k in TRAINED_WITH if getattr(config, k) != getattr(weights, k)
    }
    if replaced:
        warnings.warn(
            f"backbone.init={path}: following the checkpoint's conventions ({info.layout}) over the config: "
            + ", ".join(f"{k}: {old!r} -> {new!r}" for k, (old, new) in replaced.items())
            + " (backbone.init_conventions=config keeps the config's)",
            stacklevel=2,
        )
    return dataclasses.replace(config, **{k: new for k, (_, new) in replaced.items()})


def check_init_norm_stats(path: str | Path, dims: dict[str, int], vision_num_heads: int | None = None) -> str:
    """Check the checkpoint's norm stats against the data's dims; returns the start-up message.

    dims: the data set's width per normalized key (`{"observation.state": 8, "action": 8}`).
    Raises NormStatsDimError naming the key, the checkpoint's width and the data's width. No tensor is read.
    """
    info = read_checkpoint(path, vision_num_heads=vision_num_heads)
    data = ", ".join(f"{k}: {int(v)} dims" for k, v in dims.items())
    if not info.norm_stats:
        return (
            f"backbone.init={path}: the checkpoint carries no norm stats; "
            f"training normalizes with the data set's own statistics ({data})"
        )
    asset = f", asset {info.asset_id!r}" if info.asset_id else ""
    source = f"backbone.init={path} ({info.layout} layout{asset})"
    try:
        check_norm_stats_dims(info.norm_stats, dims, source=source)
    except NormStatsDimError as err:
        raise NormStatsDimError(
            f"{err} (the weights were trained on data of other dims; checked before training: "
            "train on data of the checkpoint's dims, or set backbone.init_norm_stats=ignore "
            "to fine-tune deliberately on a robot of other dims)"
        ) from None
    return (
        f"{source}: its norm stats fit the data ({data}; {stats_summary(info.norm_stats)}); they are carried and "
        "reported, not applied: training normalizes with the data set's own statistics"
    )


def build_backbone(config: Pi05Config, *, training: bool = True) -> Pi05Model:
    """The backbone of `config`: weights from `config.init` when training, then the LoRA / freezing switches.

    The returned model's `.config` is the one to keep (the checkpoint's conventions applied).
    """
    load = bool(config.init) and training
    if load:
        config = backbone_config_for_init(config.init, config)
    model = build_model(config)
    if load:
        init_backbone(model, config.init, strict=config.init_strict)
    if config.finetune.any_switch:  # also at inference: a LoRA model's weights name its adapters
        apply_finetune(model, config.finetune)
    return model


def init_backbone(model: Pi05Model, path: str | Path, strict: bool = True) -> LoadReport:
    """Load a checkpoint into an already-built backbone (strict by default)."""
    report, _ = load_weights(model, path, strict=strict)
    return report


def vision_copies(model: nn.Module) -> dict[str, nn.Module]:
    """τ's build-time copies of the vision tower: E_tou and the frozen SSL target encoder, when built."""
    copies = {}
    tactile = getattr(model, "tactile", None)
    if tactile is not None:
        copies["tactile.touch_encoder.tower"] = tactile.touch_encoder.tower
    ssl = getattr(model, "ssl", None)
    if ssl is not None and getattr(ssl, "target_encoder", None) is not None:
        copies["ssl.target_encoder"] = ssl.target_encoder
    return copies


def refill_vision_copies(model: nn.Module) -> list[str]:
    """Copy the backbone's vision tower into every build-time copy (τ's initialization); returns their names."""
    source = model.backbone.vision_tower.state_dict()
    copies = vision_copies(model)
    for copy in copies.values():
        copy.load_state_dict(source, strict=True)
    return sorted(copies)


def init_tau(model: nn.Module, path: str | Path, strict: bool = True) -> LoadReport:
    """Load `path` into `model.backbone`, then re-fill E_tou and the SSL target encoder from the loaded tower."""
    report = init_backbone(model.backbone, path, strict=strict)
    refill_vision_copies(model)
    return report
