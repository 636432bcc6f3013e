"""Writing π0.5 / π0 checkpoints in openpi's or LeRobot's layout, and converting between them.

    save_checkpoint(model, OUT, layout="openpi", norm_stats=stats, normalization="quantile")
    convert(IN, OUT, src="openpi", dst="lerobot")      # or src / dst "tau" (tau/models/checkpoint.py)

Files are written the way the target stack writes them, so its own loader takes them strictly:
the tied token embedding is stored once, as `paligemma_with_expert.paligemma.lm_head.weight`
(what `safetensors.torch.save_model` keeps), and the unused expert LM head is present (openpi's
`load_model` is strict). When the source has that unused head it is copied; a model built here has
none, so it is written as zeros (never read by either stack). Tensors keep their dtypes: a
conversion is a renaming, bit for bit.

The output directory is created from scratch through a temporary sibling and renamed into place
at the end; an existing path is never overwritten.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import warnings
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from tau.backbone import Pi05Model
from tau.backbone.config import variant_name
from tau.checkpoints.conventions import Conventions
from tau.checkpoints.errors import LayoutError
from tau.checkpoints.keys import EMBED, EXPERT_LM_HEAD, LM_HEAD, check_model_keys, file_only_keys, key_table
from tau.checkpoints.layouts import SIDECAR, SIDECAR_FORMAT, WEIGHTS_FILE, CheckpointMeta, get_layout
from tau.checkpoints.load import plan_load, read_checkpoint
from tau.checkpoints.norm_stats import NormStats, validate_norm_stats, write_text_atomic

CUSTOM_VARIANT = "custom"  # config.json's variant when the sizes are no openpi variant (the sidecar has them)


def save_checkpoint(
    model: Pi05Model,
    out: str | Path,
    layout: str = "openpi",
    *,
    norm_stats: NormStats | None = None,
    normalization: str | None = None,
    asset_id: str = "tau",
    provenance: dict | None = None,
) -> Path:
    """Write `model` as a `layout` checkpoint directory (weights, config.json, stats, tau_checkpoint.json)."""
    check_model_keys(model)
    config = model.config
    _check_exportable(config, layout)
    conventions = Conventions.of_config(config, normalization or ("mean_std" if config.arch == "pi0" else "quantile"))
    state = model.state_dict()
    tensors = {name: state[name] for name in key_table(config)}
    meta = _meta(config, conventions, tensors)
    return _write(out, layout, tensors, meta, conventions, config, norm_stats, asset_id, provenance or {})


def convert(
    src_dir: str | Path,
    out: str | Path,
    src: str,
    dst: str,
    *,
    asset_id: str | None = None,
    vision_num_heads: int | None = None,
) -> Path:
    """Rewrite a checkpoint in another layout: same tensors, bit for bit, under the target's names.

    The source must load strictly (the same checks as `load_model`), so the output does too.
    """
    info = read_checkpoint(src_dir, layout=src, asset_id=asset_id, vision_num_heads=vision_num_heads)
    plan_load(info, info.config)[1].raise_if_problems()
    tensors: dict[str, torch.Tensor] = {}
    with safe_open(str(info.weights_file), framework="pt") as f:
        for name, entry in info.entries.items():
            tensors[name] = f.get_tensor(entry.file_key)
    if LM_HEAD in tensors:  # the tied pair under the model's own name (plan_load checked two stored names equal)
        tensors[EMBED] = tensors.pop(LM_HEAD)
    lerobot_config = _lerobot_config(info)
    meta = _converted_meta(
        info.meta, info.arch, info.conventions, lerobot_config if dst == "lerobot" else info.meta.raw
    )
    provenance = {"converted_from": src, "source": str(Path(src_dir).resolve()), "source_config": info.meta.raw}
    if lerobot_config:
        provenance["lerobot_config"] = lerobot_config  # LeRobot's own fields survive a trip through openpi
    stats = info.norm_stats
    return _write(out, dst, tensors, meta, info.conventions, info.config, stats, info.asset_id or "tau", provenance)


def _lerobot_config(info) -> dict:
    """The LeRobot config.json behind a checkpoint: its own, or the one carried in the sidecar's provenance."""
    if info.meta.raw.get("type") in ("pi05", "pi0"):
        return info.meta.raw
    carried = ((info.sidecar or {}).get("provenance") or {}).get("lerobot_config")
    return carried if isinstance(carried, dict) else {}


def _converted_meta(meta: CheckpointMeta, arch: str, conventions: Conventions, raw: dict) -> CheckpointMeta:
    """The source's config.json facts with the arch and conventions made explicit for any layout."""
    return CheckpointMeta(
        paligemma_variant=meta.paligemma_variant,
        action_expert_variant=meta.action_expert_variant,
        action_horizon=meta.action_horizon,
        max_action_dim=meta.max_action_dim,
        precision=meta.precision,
        arch=arch,
        max_token_len=conventions.max_token_len,
        normalization=conventions.normalization,
        raw=raw,
    )


def _check_exportable(config, layout: str) -> None:
    if config.vision_tower != "siglip" and layout in ("openpi", "lerobot"):
        raise LayoutError(
            f"vision_tower={config.vision_tower!r} (the CPU-scale conv tower) has no equivalent in the {layout} "
            "layout: openpi and LeRobot π0.5 read images through SigLIP"
        )
    how = {"continuous": "a state_proj prefix token", "none": "no state input"}.get(config.state_encoding)
    if how and layout in ("openpi", "lerobot"):
        raise LayoutError(
            f"state_encoding={config.state_encoding!r} ({how}) has no equivalent in the {layout} layout: "
            "openpi and LeRobot π0.5 read the state from the prompt (state_encoding='text')"
        )


def _meta(config, conventions: Conventions, tensors: dict) -> CheckpointMeta:
    dtypes = {t.dtype for name, t in tensors.items() if name.startswith("paligemma_with_expert.")}
    return CheckpointMeta(
        paligemma_variant=variant_name(config.vlm) or CUSTOM_VARIANT,
        action_expert_variant=variant_name(config.expert) or CUSTOM_VARIANT,
        action_horizon=config.action_horizon,
        max_action_dim=config.max_action_dim,
        precision="bfloat16" if torch.bfloat16 in dtypes else "float32",
        arch=config.arch,
        max_token_len=conventions.max_token_len,
        normalization=conventions.normalization,
    )


def _sidecar(config, conventions: Conventions, layout: str, provenance: dict) -> dict:
    return {
        "format": SIDECAR_FORMAT,
        "arch": config.arch,
        "vision": _spec_dict(config.vision),
        "vlm": _spec_dict(config.vlm),
        "expert": _spec_dict(config.expert),
        "image_size": config.image_size,
        "vocab_size": config.vocab_size,
        "conventions": conventions.to_dict(),
        "provenance": {"written_by": "tau.checkpoints", "layout": layout, **provenance},
    }


def _spec_dict(spec) -> dict:
    return {name: getattr(spec, name) for name in spec.__dataclass_fields__}


def _layout_tensors(spec, tensors: dict, config) -> dict[str, torch.Tensor]:
    """Canonical tensors (EMBED, optionally the expert head) -> this layout's file names and extras."""
    tensors = dict(tensors)
    tensors[spec.embedding] = tensors.pop(EMBED)  # openpi / LeRobot: the tied pair once, as save_model keeps it
    if spec.writes_expert_head and EXPERT_LM_HEAD not in tensors:  # openpi's strict load_model expects it; never read
        tensors[EXPERT_LM_HEAD] = torch.zeros(
            file_only_keys(config)[EXPERT_LM_HEAD], dtype=tensors[spec.embedding].dtype
        )
    elif not spec.writes_expert_head:
        tensors.pop(EXPERT_LM_HEAD, None)
    return {spec.file_key(name): t.contiguous() for name, t in tensors.items()}


def _write(out, layout, tensors, meta, conventions, config, norm_stats, asset_id, provenance) -> Path:
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists; a checkpoint is written into a new directory only")
    spec = get_layout(layout)
    named = _layout_tensors(spec, tensors, config)
    if (
        norm_stats is not None
        and layout == "openpi"
        and not all("mean" in e and "std" in e for e in norm_stats.values())
    ):
        warnings.warn(
            f"{out}: the statistics hold no mean / std (a τ checkpoint keeps q01 / q99); openpi's norm_stats.json "
            "needs both, so none is written",
            stacklevel=3,
        )
        norm_stats = None
    if spec.writer is not None:
        spec.writer(out, named, meta, conventions, config, norm_stats, asset_id, provenance)
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        save_file(named, str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        spec.write_meta(tmp, meta)
        if norm_stats is not None:
            spec.write_stats(tmp, validate_norm_stats(norm_stats), config.arch, asset_id)
        sidecar = _sidecar(config, conventions, layout, provenance)
        write_text_atomic(tmp / SIDECAR, json.dumps(sidecar, indent=2, default=str))
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
