"""Checkpoint layouts: how each stack names the tensors, writes config.json and keeps its stats.

One table (`LAYOUTS`) holds everything layout-specific; the loader, writer, converter and
inspector read it and nothing else, so adding a layout is one entry.

- `openpi` (openpi `examples/convert_jax_model_to_pytorch.py`, `scripts/train_pytorch.py`):
  `model.safetensors` with the canonical names (`keys.py`), written by `safetensors.torch.save_model`
  (the tied embedding stored once, as `LM_HEAD`; the unused `EXPERT_LM_HEAD` present);
  `config.json` = {action_dim, action_horizon, paligemma_variant, action_expert_variant, precision};
  stats in `assets/<asset_id>/norm_stats.json`.
- `lerobot` (LeRobot `src/lerobot/policies/pi05/modeling_pi05.py` `from_pretrained`,
  `configuration_pi05.py`, `policies/pi0/...`): the same names under `model.`; its loader also accepts
  π0's `action_time_mlp_*` for π0.5's `time_mlp_*` and the reverse for π0 (the aliases below);
  `config.json` is LeRobot's PreTrainedConfig (`type`, `chunk_size`, `max_action_dim`, variants,
  `dtype`, `tokenizer_max_length`, `normalization_mapping`, ...); stats in the processors'
  `*normalizer_processor.safetensors`.

- `tau` (`tau/models/checkpoint.py`): the project's inference checkpoint, `model.safetensors` with the
  backbone under `backbone.` (the embedding under its own name, no LM heads; τ's touch encoder and
  adapter beside it, not part of a π0.5 / π0 checkpoint) and `config.json` (format
  "tau-inference-checkpoint": the model spec, whose backbone config states every size and convention,
  and the data statistics). `tau_layout.py` reads and writes it.

Every openpi / LeRobot checkpoint this project writes also gets `tau_checkpoint.json` (`SIDECAR`): the
sizes a file's shapes and config.json cannot state (vision heads), the conventions, and provenance.
Third-party checkpoints need no sidecar: their conventions are the layout's reference ones.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from tau.checkpoints import tau_layout
from tau.checkpoints.errors import LayoutError
from tau.checkpoints.keys import EMBED, LM_HEAD
from tau.checkpoints.norm_stats import (
    NormStats,
    find_openpi_assets,
    read_lerobot_norm_stats,
    read_openpi_norm_stats,
    write_lerobot_norm_stats,
    write_openpi_norm_stats,
    write_text_atomic,
)

WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
SIDECAR = "tau_checkpoint.json"
SIDECAR_FORMAT = "tau.checkpoints/1"
PRECISIONS = ("bfloat16", "float32")


@dataclass
class CheckpointMeta:
    """What a layout's config.json says, in one vocabulary (None where a layout does not say)."""

    paligemma_variant: str
    action_expert_variant: str
    action_horizon: int
    max_action_dim: int
    precision: str
    arch: str | None = None
    max_token_len: int | None = None
    normalization: str | None = None
    raw: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- config.json
def read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise LayoutError(
            f"{path}: missing (a checkpoint directory needs {CONFIG_FILE} next to {WEIGHTS_FILE})"
        ) from err
    except json.JSONDecodeError as err:
        raise LayoutError(f"{path}: not valid JSON ({err})") from err
    if not isinstance(data, dict):
        raise LayoutError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _field(data: Mapping, name: str, kind: type, path: Path, default=None):
    value = data.get(name, default)
    if value is None or not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise LayoutError(f"{path}: field {name!r} must be {kind.__name__}, got {value!r}")
    return value


def _precision(value: str, path: Path) -> str:
    if value not in PRECISIONS:
        raise LayoutError(f"{path}: precision/dtype {value!r}; expected one of {PRECISIONS}")
    return value


def read_openpi_meta(directory: Path) -> CheckpointMeta:
    path = directory / CONFIG_FILE
    data = read_json(path)
    return CheckpointMeta(
        paligemma_variant=_field(data, "paligemma_variant", str, path),
        action_expert_variant=_field(data, "action_expert_variant", str, path),
        action_horizon=_field(data, "action_horizon", int, path),
        max_action_dim=_field(data, "action_dim", int, path),
        precision=_precision(_field(data, "precision", str, path), path),
        raw=data,
    )


def write_openpi_meta(directory: Path, meta: CheckpointMeta) -> None:
    payload = {
        "action_dim": meta.max_action_dim,
        "action_horizon": meta.action_horizon,
        "paligemma_variant": meta.paligemma_variant,
        "action_expert_variant": meta.action_expert_variant,
        "precision": meta.precision,
    }
    write_text_atomic(directory / CONFIG_FILE, json.dumps(payload, indent=2))


LEROBOT_NORMALIZATION = {"QUANTILES": "quantile", "MEAN_STD": "mean_std"}


def read_lerobot_meta(directory: Path) -> CheckpointMeta:
    path = directory / CONFIG_FILE
    data = read_json(path)
    arch = _field(data, "type", str, path)
    if arch not in ("pi05", "pi0"):
        raise LayoutError(f"{path}: LeRobot policy type {arch!r}; only 'pi05' and 'pi0' are π0.5 / π0 weights")
    mapping = data.get("normalization_mapping") or {}
    modes = {LEROBOT_NORMALIZATION.get(str(mapping.get(k))) for k in ("STATE", "ACTION") if k in mapping}
    if len(modes) > 1 or None in modes:
        raise LayoutError(
            f"{path}: normalization_mapping {mapping} (state and action must both be QUANTILES or MEAN_STD)"
        )
    return CheckpointMeta(
        paligemma_variant=_field(data, "paligemma_variant", str, path),
        action_expert_variant=_field(data, "action_expert_variant", str, path),
        action_horizon=_field(data, "chunk_size", int, path),
        max_action_dim=_field(data, "max_action_dim", int, path),
        precision=_precision(_field(data, "dtype", str, path, default="float32"), path),
        arch=arch,
        max_token_len=_field(data, "tokenizer_max_length", int, path, default=48 if arch == "pi0" else 200),
        normalization=modes.pop() if modes else None,
        raw=data,
    )


def write_lerobot_meta(directory: Path, meta: CheckpointMeta) -> None:
    """LeRobot's config.json: the fields that describe the weights, over any LeRobot config carried along."""
    norm = {"quantile": "QUANTILES", "mean_std": "MEAN_STD"}[meta.normalization or "quantile"]
    payload = dict(meta.raw if meta.raw.get("type") in ("pi05", "pi0") else {})
    payload.update(
        {
            "type": meta.arch,
            "paligemma_variant": meta.paligemma_variant,
            "action_expert_variant": meta.action_expert_variant,
            "dtype": meta.precision,
            "chunk_size": meta.action_horizon,
            "n_action_steps": min(int(payload.get("n_action_steps", meta.action_horizon)), meta.action_horizon),
            "max_state_dim": meta.max_action_dim,
            "max_action_dim": meta.max_action_dim,
            "tokenizer_max_length": meta.max_token_len,
            "normalization_mapping": {"VISUAL": "IDENTITY", "STATE": norm, "ACTION": norm},
        }
    )
    write_text_atomic(directory / CONFIG_FILE, json.dumps(payload, indent=2))


# ----------------------------------------------------------------------------- stats
def read_openpi_stats(directory: Path, asset_id: str | None) -> tuple[NormStats | None, str | None]:
    assets = find_openpi_assets(directory)
    if asset_id is not None:
        if asset_id not in assets:
            raise LayoutError(f"{directory}/assets: no {asset_id!r}/norm_stats.json; found {sorted(assets)}")
        return read_openpi_norm_stats(assets[asset_id]), asset_id
    if len(assets) > 1:
        raise LayoutError(f"{directory}/assets holds norm stats for {sorted(assets)}: choose one with asset_id")
    if not assets:
        return None, None
    ((only, file),) = assets.items()
    return read_openpi_norm_stats(file), only


def write_openpi_stats(directory: Path, stats: NormStats, arch: str, asset_id: str) -> None:
    write_openpi_norm_stats(directory / "assets" / asset_id, stats)


def read_lerobot_stats(directory: Path, asset_id: str | None) -> tuple[NormStats | None, str | None]:
    return read_lerobot_norm_stats(directory), None


def write_lerobot_stats(directory: Path, stats: NormStats, arch: str, asset_id: str) -> None:
    write_lerobot_norm_stats(directory, stats, arch)


# ----------------------------------------------------------------------------- the table
def read_sidecar(directory: Path) -> dict | None:
    """`tau_checkpoint.json`, written beside every openpi / LeRobot checkpoint this project writes."""
    file = directory / SIDECAR
    if not file.is_file():
        return None
    data = read_json(file)
    if data.get("format") != SIDECAR_FORMAT:
        raise LayoutError(f"{file}: format {data.get('format')!r}; expected {SIDECAR_FORMAT!r}")
    return data


@dataclass(frozen=True)
class Layout:
    """Args:
    name: layout name used on the command line.
    prefix: prepended to every canonical name in the weights file.
    read_aliases: per arch, file-name prefixes (after `prefix`) accepted for a canonical prefix.
    read_meta / write_meta: config.json in this layout's vocabulary.
    read_stats / write_stats: normalization statistics in this layout's files.
    embedding: the canonical name the (tied) token embedding is stored under.
    writes_expert_head: the unused expert LM head is written (openpi's strict `load_model` needs it).
    foreign: what tensors outside `prefix` are: "unexpected" (an error) or "ignored" (not the backbone's).
    read_sidecar: the sizes and conventions the layout's own files cannot state.
    writer: a whole-directory writer replacing the default one (weights + config.json + stats + sidecar).
    claims: recognizes the layout from config.json before the tensor names are looked at.
    """

    name: str
    prefix: str
    read_aliases: Mapping[str, Mapping[str, str]]
    read_meta: Callable[[Path], CheckpointMeta]
    write_meta: Callable[[Path, CheckpointMeta], None] | None
    read_stats: Callable[[Path, str | None], tuple[NormStats | None, str | None]]
    write_stats: Callable[[Path, NormStats, str, str], None] | None
    embedding: str = LM_HEAD
    writes_expert_head: bool = True
    foreign: str = "unexpected"
    read_sidecar: Callable[[Path], dict | None] = read_sidecar
    writer: Callable | None = None
    claims: Callable[[Path], bool] | None = None

    def file_key(self, canonical: str) -> str:
        return self.prefix + canonical

    def canonical(self, file_key: str, arch: str) -> tuple[str, bool] | None:
        """(canonical name, renamed?) of a file key, or None when the key is outside this layout."""
        if not file_key.startswith(self.prefix):
            return None
        name = file_key[len(self.prefix) :]
        for alias, target in self.read_aliases.get(arch, {}).items():
            if name.startswith(alias):
                return target + name[len(alias) :], True
        return name, False


LAYOUTS: dict[str, Layout] = {
    "openpi": Layout(
        name="openpi",
        prefix="",
        read_aliases={},
        read_meta=read_openpi_meta,
        write_meta=write_openpi_meta,
        read_stats=read_openpi_stats,
        write_stats=write_openpi_stats,
    ),
    "lerobot": Layout(
        name="lerobot",
        prefix="model.",
        read_aliases={
            "pi05": {"action_time_mlp_in.": "time_mlp_in.", "action_time_mlp_out.": "time_mlp_out."},
            "pi0": {"time_mlp_in.": "action_time_mlp_in.", "time_mlp_out.": "action_time_mlp_out."},
        },
        read_meta=read_lerobot_meta,
        write_meta=write_lerobot_meta,
        read_stats=read_lerobot_stats,
        write_stats=write_lerobot_stats,
    ),
    # The project's own inference checkpoint (tau/models/checkpoint.py): the seam's π0.5 / π0 / τ models
    # keep the backbone as `.backbone`; τ's other parts (touch encoder, adapter) are not the backbone's.
    "tau": Layout(
        name="tau",
        prefix="backbone.",
        read_aliases={},
        read_meta=tau_layout.read_meta,
        write_meta=None,
        read_stats=tau_layout.read_stats,
        write_stats=None,
        embedding=EMBED,
        writes_expert_head=False,
        foreign="ignored",
        read_sidecar=tau_layout.read_sidecar,
        writer=tau_layout.write,
        claims=tau_layout.claims,
    ),
}


def get_layout(name: str) -> Layout:
    if name not in LAYOUTS:
        raise LayoutError(f"unknown checkpoint layout {name!r}; known: {sorted(LAYOUTS)}")
    return LAYOUTS[name]


def detect_layout(directory: Path, file_keys: list[str]) -> str:
    """The layout config.json claims, else the one whose naming the weights follow (cross-checked)."""
    claimed = [name for name, layout in LAYOUTS.items() if layout.claims is not None and layout.claims(directory)]
    if claimed:
        return claimed[0]
    by_keys = {
        name
        for name, layout in LAYOUTS.items()
        if layout.prefix and layout.claims is None and all(k.startswith(layout.prefix) for k in file_keys)
    }
    if not by_keys:
        by_keys = {name for name, layout in LAYOUTS.items() if not layout.prefix}
    (guess,) = by_keys
    config = directory / CONFIG_FILE
    if config.is_file():
        data = read_json(config)
        says = "lerobot" if "type" in data else "openpi" if "paligemma_variant" in data else None
        if says is not None and says != guess:
            raise LayoutError(
                f"{directory}: the tensor names follow the {guess!r} layout but {CONFIG_FILE} is {says!r}'s; "
                "the directory mixes two layouts"
            )
    return guess
