"""Reading π0.5 / π0 checkpoints: layout detection, configuration from config.json + shapes, strict loading.

    info = read_checkpoint(DIR)                       # layout, arch, Pi05Config, conventions, norm stats
    model, report = load_model(DIR)                   # built on the meta device, then filled (bf16 + fp32 norms)
    report = load_weights(model, DIR, strict=True)    # into an already-built model (dtypes kept)

Sizes: the Gemma streams come from openpi's variant names in config.json (`gemma_2b`, `gemma_300m`,
`dummy`, `*_lora`); what config.json does not state is read from tensor shapes: the vision tower
(width, depth, mlp, patch, resolution), the vocabulary and the padded action width. The vision
tower's head count is not in any shape: it comes from `tau_checkpoint.json`, an override, or is 16
for the So400m width 1152 (the only tower openpi and LeRobot build). Every tensor is then checked
against the key table of that configuration, so a variant name that disagrees with the weights is
a ShapeMismatchError, not a silent mis-build.

Strict by default: the report lists missing, unexpected and mismatched keys and the embedding's
tying, then the named error for the worst problem is raised. `strict=False` warns with the same
report and returns it: what it lists as missing stays randomly initialized.

Precision "bfloat16" is openpi's policy (`tau/backbone/precision.py`): bf16 streams with float32
norms, patch / position embeddings and flow heads.
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import torch
from safetensors import safe_open
from torch import nn

from tau.backbone import Pi05Config, Pi05Model, build_model
from tau.backbone.config import PALIGEMMA_VOCAB_SIZE, SO400M, GemmaSpec, SiglipSpec, gemma_variant
from tau.backbone.precision import target_dtype
from tau.checkpoints.conventions import Conventions, reference_conventions
from tau.checkpoints.errors import (
    LayoutError,
    MissingKeysError,
    ShapeMismatchError,
    TiedEmbeddingError,
    UnexpectedKeysError,
)
from tau.checkpoints.keys import (
    EMBED,
    EXPERT,
    EXPERT_LM_HEAD,
    LM_HEAD,
    VISION,
    check_model_keys,
    file_only_keys,
    key_table,
)
from tau.checkpoints.layouts import (
    SIDECAR,
    WEIGHTS_FILE,
    CheckpointMeta,
    detect_layout,
    get_layout,
)
from tau.checkpoints.norm_stats import NormStats, stats_width

SO400M_NUM_HEADS = SO400M.num_heads
_LAYER = re.compile(re.escape(VISION) + r"encoder\.layers\.(\d+)\.")


@dataclass(frozen=True)
class TensorEntry:
    file_key: str
    shape: tuple[int, ...]
    dtype: str


@dataclass
class CheckpointInfo:
    """Everything known about a checkpoint directory before any tensor is read."""

    path: Path
    layout: str
    arch: str
    config: Pi05Config
    conventions: Conventions
    norm_stats: NormStats | None
    asset_id: str | None
    meta: CheckpointMeta
    sidecar: dict | None
    entries: dict[str, TensorEntry]  # canonical name (aliases resolved) -> the file's tensor
    renamed: list[tuple[str, str]]  # (file key, canonical) read through a layout alias
    outside: list[str]  # file keys outside the layout's naming (no canonical name)
    duplicates: list[str]  # file keys whose canonical name another key already holds
    foreign: list[str] = field(default_factory=list)  # file keys of other parts (τ's touch encoder), ignored

    @property
    def weights_file(self) -> Path:
        return self.path / WEIGHTS_FILE


@dataclass
class LoadReport:
    source: str
    layout: str
    loaded: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    unexpected: list[str] = field(default_factory=list)
    mismatched: list[tuple[str, tuple, tuple]] = field(default_factory=list)  # (name, file shape, model shape)
    renamed: list[tuple[str, str]] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    embedding: str = ""  # how the token embedding was found
    embedding_problem: str | None = None  # "missing" | "untied"

    @property
    def ok(self) -> bool:
        return not (self.missing or self.unexpected or self.mismatched or self.embedding_problem)

    def format(self, limit: int = 20) -> str:
        lines = [f"checkpoint {self.source} ({self.layout} layout): {len(self.loaded)} tensors loaded"]
        lines.append(f"  token embedding: {self.embedding}")
        for title, items in (
            ("missing (stay randomly initialized)", self.missing),
            ("unexpected (no place in the model)", self.unexpected),
            ("shape mismatch (file vs model)", [f"{k}: {a} vs {b}" for k, a, b in self.mismatched]),
            ("read under another name", [f"{a} -> {b}" for a, b in self.renamed]),
            ("ignored (present and unused)", self.ignored),
        ):
            if items:
                lines.append(f"  {title}: {len(items)}")
                lines.extend(f"    {item}" for item in items[:limit])
                if len(items) > limit:
                    lines.append(f"    ... and {len(items) - limit} more")
        return "\n".join(lines)

    def raise_if_problems(self) -> None:
        """The named error for the worst problem, carrying the whole report."""
        if self.ok:
            return
        if self.embedding_problem:
            error = TiedEmbeddingError
        elif self.mismatched:
            error = ShapeMismatchError
        elif self.missing:
            error = MissingKeysError
        else:
            error = UnexpectedKeysError
        raise error(self.format() + "\n  (pass strict=False / backbone.init_strict=false to load anyway)")


# ----------------------------------------------------------------------------- reading the directory
def read_checkpoint(
    path: str | Path,
    *,
    layout: str | None = None,
    asset_id: str | None = None,
    overrides: dict | None = None,
    vision_num_heads: int | None = None,
) -> CheckpointInfo:
    """Layout, arch, configuration, conventions and norm stats of a checkpoint directory (no tensors read).

    overrides: Pi05Config fields applied last (e.g. tokenizer_path, action_dim, attn_implementation).
    vision_num_heads: the vision tower's head count, used when neither the sidecar nor the So400m width
        states it (no tensor shape does).
    """
    path = Path(path)
    weights = path / WEIGHTS_FILE
    if not weights.is_file():
        raise LayoutError(
            f"{path}: no {WEIGHTS_FILE} (a π0.5 / π0 checkpoint directory holds {WEIGHTS_FILE} and config.json)"
        )
    raw = _file_entries(weights)
    detected = detect_layout(path, list(raw))
    if layout is not None and layout != detected:
        raise LayoutError(f"{path}: asked to read the {layout!r} layout but the tensor names are {detected!r}'s")
    spec = get_layout(detected)
    meta = spec.read_meta(path)
    sidecar = spec.read_sidecar(path)
    arch = _infer_arch(path, raw, spec, meta, sidecar)
    entries, renamed, outside, duplicates = _canonical_entries(raw, spec, arch)
    foreign = outside if spec.foreign == "ignored" else []
    outside = [] if spec.foreign == "ignored" else outside
    stats, found_asset = spec.read_stats(path, asset_id)
    config = _infer_config(path, entries, meta, sidecar, arch, vision_num_heads)
    conventions = _conventions(detected, arch, meta, sidecar, stats, config)
    config = conventions.apply(config)
    if overrides:
        config = dataclasses.replace(config, **_checked_overrides(overrides))
    return CheckpointInfo(
        path,
        detected,
        arch,
        config,
        conventions,
        stats,
        found_asset,
        meta,
        sidecar,
        entries,
        renamed,
        outside,
        duplicates,
        foreign,
    )


def _file_entries(weights: Path) -> dict[str, TensorEntry]:
    with safe_open(str(weights), framework="pt") as f:
        out = {}
        for key in f.keys():  # noqa: SIM118 - safe_open is not a mapping
            sl = f.get_slice(key)
            out[key] = TensorEntry(key, tuple(sl.get_shape()), sl.get_dtype())
    return out


def _infer_arch(path: Path, raw: dict, spec, meta: CheckpointMeta, sidecar: dict | None) -> str:
    names = {k[len(spec.prefix) :] for k in raw if k.startswith(spec.prefix)}
    if EXPERT + "norm.dense.weight" in names:
        arch = "pi05"  # adaRMSNorm expert
    elif EXPERT + "norm.weight" in names:
        arch = "pi0"
    else:
        raise MissingKeysError(
            f"{path}: neither {EXPERT}norm.dense.weight (π0.5) nor {EXPERT}norm.weight (π0) is in {WEIGHTS_FILE}"
        )
    for where, says in (("config.json type", meta.arch), (SIDECAR, (sidecar or {}).get("arch"))):
        if says is not None and says != arch:
            raise LayoutError(f"{path}: {where} says {says!r} but the expert's norms are {arch!r}'s")
    return arch


def _canonical_entries(raw: dict, spec, arch: str):
    entries: dict[str, TensorEntry] = {}
    renamed, outside, duplicates = [], [], []
    for key, entry in raw.items():
        mapped = spec.canonical(key, arch)
        if mapped is None:
            outside.append(key)
            continue
        name, was_renamed = mapped
        if name in entries:
            duplicates.append(key)
            continue
        entries[name] = entry
        if was_renamed:
            renamed.append((key, name))
    return entries, renamed, outside, duplicates


def _shape(entries: dict, name: str, path: Path) -> tuple[int, ...]:
    if name not in entries:
        raise MissingKeysError(f"{path}: {name} is missing, and the model's sizes are read from it")
    return entries[name].shape


def _infer_config(path, entries, meta: CheckpointMeta, sidecar, arch: str, vision_num_heads: int | None) -> Pi05Config:
    side = sidecar or {}
    vlm = GemmaSpec(**side["vlm"]) if "vlm" in side else _variant(meta.paligemma_variant, path)
    expert = GemmaSpec(**side["expert"]) if "expert" in side else _variant(meta.action_expert_variant, path)
    vision, image_size = _infer_vision(path, entries, side, vision_num_heads)
    embed_like = LM_HEAD if LM_HEAD in entries else EMBED
    vocab = _shape(entries, embed_like, path)[0] if embed_like in entries else PALIGEMMA_VOCAB_SIZE
    max_action_dim = _shape(entries, "action_in_proj.weight", path)[1]
    if max_action_dim != meta.max_action_dim:
        raise ShapeMismatchError(
            f"{path}: config.json gives {meta.max_action_dim} padded action dims but action_in_proj.weight "
            f"is {_shape(entries, 'action_in_proj.weight', path)}"
        )
    try:
        return Pi05Config(
            vision=vision,
            vision_tower=side.get("vision_tower", "siglip"),
            vlm=vlm,
            expert=expert,
            image_size=image_size,
            vocab_size=vocab,
            arch=arch,
            tokenizer="sentencepiece",
            state_encoding="suffix" if arch == "pi0" else "text",
            max_action_dim=max_action_dim,
            action_dim=max_action_dim,
            action_horizon=meta.action_horizon,
            max_token_len=48 if arch == "pi0" else 200,
            size_name=f"checkpoint:{path.name}",
        )
    except ValueError as err:
        raise LayoutError(
            f"{path}: config.json variants {meta.paligemma_variant!r} / {meta.action_expert_variant!r} give no valid model: {err}"
        ) from err


def _variant(name: str, path: Path) -> GemmaSpec:
    try:
        return gemma_variant(name)
    except ValueError as err:
        raise LayoutError(f"{path}/config.json: {err}") from err


def _infer_vision(path, entries, side: dict, vision_num_heads: int | None) -> tuple[SiglipSpec, int]:
    if side.get("vision_tower", "siglip") != "siglip":
        return _sidecar_vision(path, entries, side)
    width, _, patch, _ = _shape(entries, VISION + "embeddings.patch_embedding.weight", path)
    side_len = _grid_side(path, entries)
    depth = 1 + max((int(m.group(1)) for k in entries if (m := _LAYER.match(k))), default=-1)
    if depth == 0:
        raise MissingKeysError(f"{path}: no {VISION}encoder.layers.* tensors")
    mlp = _shape(entries, VISION + "encoder.layers.0.mlp.fc1.weight", path)[0]
    sidecar_heads = (side.get("vision") or {}).get("num_heads")
    heads = sidecar_heads or (SO400M_NUM_HEADS if width == SO400M.width else None) or vision_num_heads
    if heads is None:
        raise LayoutError(
            f"{path}: the vision tower is {width} wide; its head count is in no tensor shape and no {SIDECAR} "
            "states it: pass vision_num_heads"
        )
    spec = SiglipSpec(width=width, depth=depth, mlp_dim=mlp, num_heads=int(heads), patch_size=patch)
    if "vision" in side and SiglipSpec(**side["vision"]) != spec:
        raise ShapeMismatchError(f"{path}: {SIDECAR} vision {side['vision']} disagrees with the tensors ({spec})")
    return spec, side_len * patch


def _sidecar_vision(path, entries, side: dict) -> tuple[SiglipSpec, int]:
    """A τ checkpoint's conv tower (`vision_tower="cnn"`): its spec is the sidecar's, its grid the tensors'."""
    spec = SiglipSpec(**side["vision"])
    return spec, _grid_side(path, entries) * spec.patch_size


def _grid_side(path, entries) -> int:
    """Patches per side of the vision tower's square token grid, from its position table."""
    positions = _shape(entries, VISION + "embeddings.position_embedding.weight", path)[0]
    side_len = math.isqrt(positions)
    if side_len * side_len != positions:
        raise ShapeMismatchError(f"{path}: {positions} vision positions are not a square grid of patches")
    return side_len


def _conventions(layout, arch, meta: CheckpointMeta, sidecar, stats, config: Pi05Config) -> Conventions:
    if sidecar and "conventions" in sidecar:
        return Conventions.from_dict(sidecar["conventions"], where=f"{SIDECAR} conventions")
    action_dim = stats_width(stats, "action") if stats and "action" in stats else None
    return reference_conventions(
        layout,
        arch,
        max_action_dim=config.max_action_dim,
        action_horizon=meta.action_horizon,
        action_dim=action_dim,
        max_token_len=meta.max_token_len,
        normalization=meta.normalization,
    )


def _checked_overrides(overrides: dict) -> dict:
    known = {f.name for f in dataclasses.fields(Pi05Config)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown Pi05Config override(s) {unknown}")
    return dict(overrides)


# ----------------------------------------------------------------------------- planning a load
def plan_load(info: CheckpointInfo, config: Pi05Config) -> tuple[dict[str, str], LoadReport]:
    """Which file key fills each of the model's tensors, and the report of everything else."""
    table, extra = key_table(config), file_only_keys(config)
    report = LoadReport(str(info.path), info.layout, renamed=list(info.renamed))
    report.unexpected = list(info.outside) + list(info.duplicates)
    report.ignored.extend(f"{key} (not part of the backbone)" for key in info.foreign)
    plan: dict[str, str] = {}
    head: TensorEntry | None = None
    for name, entry in info.entries.items():
        expected = table.get(name, extra.get(name))
        if expected is None:
            report.unexpected.append(entry.file_key)
        elif entry.shape != expected:
            report.mismatched.append((entry.file_key, entry.shape, expected))
        elif name == EXPERT_LM_HEAD:
            report.ignored.append(f"{entry.file_key} (the action expert has no LM head)")
        elif name == LM_HEAD:
            head = entry
        else:
            plan[name] = entry.file_key
    _resolve_embedding(info, plan, report, head)
    report.missing = [name for name in table if name not in plan and not (name == EMBED and report.embedding_problem)]
    report.loaded = sorted(plan)
    return plan, report


def _resolve_embedding(
    info: CheckpointInfo, plan: dict[str, str], report: LoadReport, head: TensorEntry | None
) -> None:
    """Fill EMBED from the tied LM_HEAD (openpi / LeRobot files), or check the two are equal when both exist."""
    if EMBED in plan and head is not None:
        with safe_open(str(info.weights_file), framework="pt") as f:
            same = torch.equal(f.get_tensor(plan[EMBED]), f.get_tensor(head.file_key))
        if same:
            report.embedding = f"{plan[EMBED]} (equal to the stored {head.file_key}: tied)"
        else:
            report.embedding_problem = "untied"
            report.embedding = f"UNTIED: {plan[EMBED]} and {head.file_key} differ, but π0.5 / π0 tie them"
            del plan[EMBED]
    elif EMBED in plan:
        report.embedding = f"{plan[EMBED]}"
    elif head is not None:
        plan[EMBED] = head.file_key
        report.embedding = f"{EMBED} <- {head.file_key} (tied; the file stores the pair once, as openpi and LeRobot do)"
    else:
        report.embedding_problem = "missing"
        report.embedding = f"MISSING: neither {EMBED} nor the tied {LM_HEAD} is in the file"


# ----------------------------------------------------------------------------- loading
def load_model(
    path: str | Path,
    *,
    strict: bool = True,
    precision: str = "bfloat16",
    device: str | torch.device = "cpu",
    layout: str | None = None,
    asset_id: str | None = None,
    overrides: dict | None = None,
    vision_num_heads: int | None = None,
) -> tuple[Pi05Model, LoadReport, CheckpointInfo]:
    """Build the checkpoint's model and fill it, one tensor at a time (peak memory ~ one model).

    Strict loads build on the meta device and materialize each parameter from the file; a
    non-strict load builds a randomly initialized model so what the file lacks has values.
    """
    info = read_checkpoint(
        path, layout=layout, asset_id=asset_id, overrides=overrides, vision_num_heads=vision_num_heads
    )
    plan, report = plan_load(info, info.config)
    _finish(report, strict)
    with torch.device("meta" if strict else "cpu"):
        model = build_model(info.config)
    check_model_keys(model)
    with safe_open(str(info.weights_file), framework="pt", device=str(device)) as f:
        for name, file_key in plan.items():
            _set_parameter(model, name, f.get_tensor(file_key).to(target_dtype(name, precision)))
    _materialize_buffers(model, device)
    model.to(device)
    for name, param in model.named_parameters():  # the random rest of a non-strict load
        if name not in plan:
            param.data = param.data.to(target_dtype(name, precision))
    return model.eval(), report, info


def load_weights(
    model: Pi05Model, path: str | Path, *, strict: bool = True, layout: str | None = None, asset_id: str | None = None
) -> tuple[LoadReport, CheckpointInfo]:
    """Copy a checkpoint into an already-built model (its dtypes and devices are kept)."""
    check_model_keys(model)
    info = read_checkpoint(path, layout=layout, asset_id=asset_id, vision_num_heads=model.config.vision.num_heads)
    plan, report = plan_load(info, model.config)
    _finish(report, strict)
    params = dict(model.named_parameters())
    with safe_open(str(info.weights_file), framework="pt") as f, torch.no_grad():
        for name, file_key in plan.items():
            params[name].copy_(f.get_tensor(file_key))
    return report, info


def _finish(report: LoadReport, strict: bool) -> None:
    if strict:
        report.raise_if_problems()
    elif not report.ok:
        warnings.warn("non-strict checkpoint load:\n" + report.format(), stacklevel=3)


def _set_parameter(model: nn.Module, name: str, tensor: torch.Tensor) -> None:
    module_name, _, leaf = name.rpartition(".")
    module = model.get_submodule(module_name)
    old = module._parameters[leaf]
    module._parameters[leaf] = nn.Parameter(tensor, requires_grad=old.requires_grad)


def _materialize_buffers(model: nn.Module, device) -> None:
    """Non-persistent buffers never come from a file: SigLIP's `position_ids` is the only one."""
    for module_name, module in model.named_modules():
        for name, buf in list(module._buffers.items()):
            if buf is None or not buf.is_meta:
                continue
            if name != "position_ids":
                raise RuntimeError(f"buffer {module_name}.{name} is still on the meta device after loading")
            module._buffers[name] = torch.arange(buf.shape[-1], device=device).expand(buf.shape).contiguous()
