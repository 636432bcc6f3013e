"""`python -m tau.checkpoints inspect DIR`: layout, sizes, dtypes and conventions of a checkpoint (no tensor read)."""

from __future__ import annotations

from collections import Counter

from tau.checkpoints.keys import PARTS, part_of
from tau.checkpoints.load import plan_load, read_checkpoint
from tau.checkpoints.norm_stats import stats_summary

BYTES = {"BF16": 2, "F16": 2, "F32": 4, "F64": 8, "I64": 8, "I32": 4, "U8": 1, "BOOL": 1, "I8": 1}


def summarize(path, *, asset_id: str | None = None, vision_num_heads: int | None = None) -> dict:
    """Plain-data description of a checkpoint directory."""
    info = read_checkpoint(path, asset_id=asset_id, vision_num_heads=vision_num_heads)
    _, report = plan_load(info, info.config)
    parts: dict[str, dict] = {part: {"tensors": 0, "params": 0, "bytes": 0, "dtypes": Counter()} for part in PARTS}
    for name, entry in info.entries.items():
        count = _numel(entry.shape)
        part = parts[part_of(name)]
        part["tensors"] += 1
        part["params"] += count
        part["bytes"] += count * BYTES.get(entry.dtype, 0)
        part["dtypes"][entry.dtype] += 1
    cfg = info.config
    return {
        "path": str(info.path),
        "layout": info.layout,
        "arch": info.arch,
        "file_bytes": info.weights_file.stat().st_size,
        "tensors": len(info.entries),
        "parts": {k: {**v, "dtypes": dict(v["dtypes"])} for k, v in parts.items() if v["tensors"]},
        "sizes": {
            "vision": vars(cfg.vision) | {"image_size": cfg.image_size},
            "vlm": vars(cfg.vlm),
            "expert": vars(cfg.expert),
            "vocab_size": cfg.vocab_size,
            "variants": [info.meta.paligemma_variant, info.meta.action_expert_variant],
        },
        "precision": info.meta.precision,
        "conventions": info.conventions.to_dict(),
        "conventions_from": "tau_checkpoint.json"
        if info.sidecar and "conventions" in info.sidecar
        else f"{info.layout} reference",
        "norm_stats": {"asset_id": info.asset_id, "summary": stats_summary(info.norm_stats)},
        "strict_load": "ok" if report.ok else "problems",
        "report": report.format(),
    }


def format_summary(summary: dict) -> str:
    lines = [
        f"{summary['path']}",
        f"  layout {summary['layout']}, arch {summary['arch']}, {summary['tensors']} tensors, "
        f"{summary['file_bytes'] / 2**30:.3f} GiB on disk, precision {summary['precision']}",
        "  parts:",
    ]
    for part, p in summary["parts"].items():
        dtypes = ", ".join(f"{d} x{n}" for d, n in sorted(p["dtypes"].items()))
        lines.append(f"    {part:22s} {p['params']:>14,d} params {p['bytes'] / 2**20:>10.1f} MiB  [{dtypes}]")
    s = summary["sizes"]
    lines.append(
        f"  sizes: vision {s['vision']}, vlm {s['vlm']}, expert {s['expert']}, vocab {s['vocab_size']}, "
        f"config.json variants {s['variants']}"
    )
    lines.append(f"  conventions ({summary['conventions_from']}): {summary['conventions']}")
    lines.append(f"  norm stats (asset {summary['norm_stats']['asset_id']}): {summary['norm_stats']['summary']}")
    lines.append(f"  strict load: {summary['strict_load']}")
    lines.extend("  " + line for line in summary["report"].splitlines())
    return "\n".join(lines)


def _numel(shape) -> int:
    n = 1
    for d in shape:
        n *= d
    return n
