"""The `tau` layout: the project's inference checkpoint (`tau/models/checkpoint.py`) in conversions.

Reading (`--from tau`): the backbone is the state dict under `backbone.` of the seam's π0.5 / π0 / τ
model; its config.json's model spec holds the backbone config, so every size and convention is
stated there (no shape guessing); the statistics are the quantile normalizer's q01 / q99. τ's own
parts (touch encoder, adapter) are listed as ignored: they are not part of a π0.5 / π0 checkpoint.
A backbone trained with LoRA adapters must be merged first (`tau.backbone.finetune.merge_lora`).

Writing (`--to tau`): the seam's `save_inference_checkpoint` of a π0.5 (`tau.models.pi05.Pi05`) or π0
(`tau.models.pi0.Pi0`) model built on the meta device (no memory) from the checkpoint's config, so
`load_policy(DIR)` and `load_inference_checkpoint(DIR)` run it. Its cameras are the source's:
LeRobot's `observation.images.<camera>` input features, else openpi's three image slots
(`base_0_rgb`, `left_wrist_0_rgb`, `right_wrist_0_rgb`, openpi `src/openpi/models/model.py` IMAGE_KEYS).
The inference checkpoint normalizes with quantiles; mean/std statistics (π0) are not written there.

Functions import `layouts` lazily: `layouts.LAYOUTS` holds them.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import torch
from safetensors import safe_open

FORMAT = "tau-inference-checkpoint"  # tau.models.checkpoint.FORMAT
OPENPI_CAMERAS = ["base_0_rgb", "left_wrist_0_rgb", "right_wrist_0_rgb"]
LEROBOT_IMAGE_PREFIX = "observation.images."


def claims(directory: Path) -> bool:
    from tau.checkpoints.layouts import CONFIG_FILE, read_json

    file = directory / CONFIG_FILE
    return file.is_file() and read_json(file).get("format") == FORMAT


def _backbone(directory: Path) -> tuple[dict, dict]:
    """(config.json, the model spec's backbone config) of an inference checkpoint."""
    from tau.checkpoints.errors import LayoutError
    from tau.checkpoints.layouts import CONFIG_FILE, read_json

    config = read_json(directory / CONFIG_FILE)
    backbone = (config.get("model") or {}).get("backbone")
    if not isinstance(backbone, dict):
        target = (config.get("model") or {}).get("_target_")
        raise LayoutError(f"{directory}: model {target!r} has no backbone config: not a π0.5 / π0 / τ checkpoint")
    if (backbone.get("finetune") or {}).get("lora_vlm") or (backbone.get("finetune") or {}).get("lora_expert"):
        raise LayoutError(
            f"{directory}: the backbone carries LoRA adapters; merge them first "
            "(tau.backbone.finetune.merge_lora, then save the inference checkpoint again)"
        )
    return config, backbone


def read_meta(directory: Path):
    from tau.backbone.config import GemmaSpec, variant_name
    from tau.checkpoints.layouts import WEIGHTS_FILE, CheckpointMeta

    config, bb = _backbone(directory)
    with safe_open(str(directory / WEIGHTS_FILE), framework="pt") as f:
        bf16 = any(f.get_slice(k).get_dtype() == "BF16" for k in f.keys() if k.startswith("backbone."))  # noqa: SIM118
    return CheckpointMeta(
        paligemma_variant=variant_name(GemmaSpec(**bb["vlm"])) or "custom",
        action_expert_variant=variant_name(GemmaSpec(**bb["expert"])) or "custom",
        action_horizon=int(bb["action_horizon"]),
        max_action_dim=int(bb["max_action_dim"]),
        precision="bfloat16" if bf16 else "float32",
        arch=bb["arch"],
        max_token_len=int(bb["max_token_len"]),
        normalization="quantile",
        raw=config,
    )


def read_sidecar(directory: Path) -> dict:
    """Sizes and conventions from the model spec, in the sidecar's vocabulary."""
    from tau.checkpoints.conventions import CONFIG_FIELDS
    from tau.checkpoints.layouts import SIDECAR_FORMAT

    _, bb = _backbone(directory)
    conventions = {name: bb[name] for name in CONFIG_FIELDS} | {"normalization": "quantile"}
    return {
        "format": SIDECAR_FORMAT,
        "arch": bb["arch"],
        "vision": bb["vision"],
        "vision_tower": bb.get("vision_tower", "siglip"),
        "vlm": bb["vlm"],
        "expert": bb["expert"],
        "conventions": conventions,
    }


def read_stats(directory: Path, asset_id: str | None):
    from tau.checkpoints.norm_stats import validate_norm_stats

    config, _ = _backbone(directory)
    norm = (config.get("stats") or {}).get("norm_stats") or {}
    stats = norm.get("stats")
    if not stats:
        return None, None
    return validate_norm_stats(stats, directory / "config.json"), None


def cameras(raw: dict) -> list[str]:
    """The source's policy cameras: a τ spec's, LeRobot's image input features, else openpi's image slots."""
    spec_cameras = (raw.get("model") or {}).get("cameras")
    if spec_cameras:
        return list(spec_cameras)
    features = raw.get("input_features") or {}
    lerobot = [k[len(LEROBOT_IMAGE_PREFIX) :] for k in features if k.startswith(LEROBOT_IMAGE_PREFIX)]
    return lerobot or list(OPENPI_CAMERAS)


def write(out: Path, tensors: dict, meta, conventions, config, norm_stats, asset_id: str, provenance: dict) -> None:
    """The seam's inference checkpoint of a π0.5 / π0 model holding these backbone tensors."""
    from tau.backbone.config import FinetuneConfig
    from tau.checkpoints.norm_stats import EPS
    from tau.models import Pi0, Pi05
    from tau.models.checkpoint import save_inference_checkpoint

    cls = Pi0 if config.arch == "pi0" else Pi05
    backbone = dataclasses.replace(config, init=None, finetune=FinetuneConfig())
    with torch.device("meta"):
        model = cls(cls.config_class(backbone=backbone, cameras=cameras(meta.raw)), training=False)
    stats = None
    if norm_stats and conventions.normalization == "quantile":
        q = {k: {"q01": v["q01"], "q99": v["q99"]} for k, v in norm_stats.items() if "q01" in v and "q99" in v}
        stats = {"norm_stats": {"stats": q, "eps": EPS}}
        if "mean" in norm_stats.get("action", {}):
            stats["action_mean"] = list(norm_stats["action"]["mean"])
    elif norm_stats:
        warnings.warn(
            f"{out}: the weights normalize with {conventions.normalization}; the inference checkpoint's "
            "normalizer is quantile-only, so no statistics are written (they are kept in the provenance)",
            stacklevel=3,
        )
    provenance = {**provenance, "norm_stats": norm_stats, "conventions": conventions.to_dict()}
    save_inference_checkpoint(out, model, state_dict=tensors, stats=stats, provenance=provenance)
