"""Every model of Table 1 side by side (π0, π0.5, τ, the three baselines): parameter counts (tiny, small, pi05 — pi05 built on the meta
device, nothing allocated) and the train-step and inference time at tiny and small, as ratios to
π0.5 measured in one run (the models interleaved round-robin so machine noise hits all alike).

    python benchmarks/models.py [--sizes tiny small] [--batch 8] [--steps 10] [--threads 1] [--params-only]

Train step = compute_loss + backward + AdamW step on one fixed τ sample batch. Inference =
predict_action of one batch with each model's own number of Euler steps (10; ForceFlow† 20).
Prints tables, writes benchmarks/results/models.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import torch

from tau.backbone import SIZES, Pi05Config
from tau.model import TauConfig, TauModel
from tau.models import (
    ForceFlowConfig,
    ForceFlowModel,
    ForceVLAConfig,
    ForceVLAModel,
    Pi0,
    Pi0ModelConfig,
    Pi05,
    Pi05ModelConfig,
    TRexConfig,
    TRexModel,
)
from tau.testing import make_batch

# `tau.module.data_stats`-shaped statistics (values do not affect speed): ForceFlow†'s min-max, τ's c̄
KEYS = ("observation.state", "action")
STATS = {
    "norm_stats": {"stats": {key: {"q01": [-1.5] * 8, "q99": [1.5] * 8} for key in KEYS}, "eps": 1e-6},
    "minmax": {key: {"min": [-2.0] * 8, "max": [2.0] * 8} for key in KEYS},
    "cbar_per_offset": [0.1] * 16,
}
MODELS = {
    "pi05": (Pi05, Pi05ModelConfig),
    "pi0": (Pi0, Pi0ModelConfig),
    "tau": (TauModel, TauConfig),
    "forcevla": (ForceVLAModel, ForceVLAConfig),
    "forceflow": (ForceFlowModel, ForceFlowConfig),
    "trex": (TRexModel, TRexConfig),
}


def backbone_config(name: str, size: str) -> Pi05Config:
    """The size in the model's architecture: π0 at tiny / small is that size with π0's architecture (as the
    studies run it), π0 at `pi05` the reference π0 (`SIZES["pi0"]`: the same widths, 48 prompt tokens)."""
    if Pi0 is not MODELS[name][0]:
        return SIZES[size]
    if size == "pi05":
        return SIZES["pi0"]
    return Pi05Config.from_size(size, arch="pi0", state_encoding="suffix")


def make(name: str, size: str) -> torch.nn.Module:
    cls, config = MODELS[name]
    return cls(config(backbone=backbone_config(name, size)))


def build(name: str, size: str) -> torch.nn.Module:
    torch.manual_seed(0)
    model = make(name, size)
    model.set_data_stats(STATS)
    return model


def backbone_params(model: torch.nn.Module) -> int:
    bb = getattr(model, "backbone", None)
    return 0 if bb is None else sum(p.numel() for p in bb.parameters())


def parameter_counts(sizes: list[str]) -> dict:
    """{size: {model: {"total", "beyond_pi05_backbone"}}}; pi05 on the meta device. π0's backbone is its own
    (π0's), so its "beyond" is 0: compare its total with π0.5's."""
    out = {}
    for size in sizes:
        out[size] = {}
        for name in MODELS:
            with torch.device("meta") if size == "pi05" else torch.device("cpu"):
                model = make(name, size)  # no statistics needed to count
            total = sum(p.numel() for p in model.parameters())
            out[size][name] = {"total": total, "beyond_pi05_backbone": total - backbone_params(model)}
            del model
    return out


def train_step(model, opt, batch) -> float:
    t0 = time.perf_counter()
    loss = model.compute_loss(batch)["total"]
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return time.perf_counter() - t0


def infer(model, batch) -> float:
    t0 = time.perf_counter()
    model.predict_action(batch)
    return time.perf_counter() - t0


def bench_size(size: str, batch_size: int, steps: int) -> dict:
    models = {name: build(name, size) for name in MODELS}
    opts = {
        name: torch.optim.AdamW([p for p in m.parameters() if p.requires_grad], lr=1e-4) for name, m in models.items()
    }
    res = models["pi05"].backbone.config.image_size
    batch = make_batch(b=batch_size, r=res)
    for name, m in models.items():  # warm-up
        train_step(m.train(), opts[name], batch)
        infer(m.eval(), batch)
    times = {name: {"train": [], "infer": []} for name in models}
    for _ in range(steps):
        for name, m in models.items():
            times[name]["train"].append(train_step(m.train(), opts[name], batch))
        for name, m in models.items():
            times[name]["infer"].append(infer(m.eval(), batch))
    med = {name: {k: statistics.median(v) for k, v in t.items()} for name, t in times.items()}
    return {
        name: {
            "train_s": med[name]["train"],
            "train_ratio_vs_pi05": med[name]["train"] / med["pi05"]["train"],
            "infer_s": med[name]["infer"],
            "infer_ratio_vs_pi05": med[name]["infer"] / med["pi05"]["infer"],
            "num_steps": models[name].config.num_steps,
        }
        for name in models
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["tiny", "small"])
    parser.add_argument("--param-sizes", nargs="+", default=["tiny", "small", "pi05"])
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (0 = torch default)")
    parser.add_argument("--params-only", action="store_true")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "models.json"))
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    results = {"batch": args.batch, "steps": args.steps, "threads": torch.get_num_threads()}
    results["params"] = parameter_counts(args.param_sizes)
    print(f"{'parameters':<12}" + "".join(f"{s:>26}" for s in args.param_sizes))
    for name in MODELS:
        cells = [results["params"][s][name] for s in args.param_sizes]
        print(f"{name:<12}" + "".join(f"{c['total']:>14,} (+{c['beyond_pi05_backbone']:>9,})" for c in cells))
    if not args.params_only:
        results["timing"] = {}
        for size in args.sizes:
            r = bench_size(size, args.batch, args.steps)
            results["timing"][size] = r
            print(f"\n== {size}: batch {args.batch}, median of {args.steps}, {torch.get_num_threads()} thread(s)")
            print(f"{'model':<12}{'train s':>10}{'x pi05':>8}{'infer s':>10}{'x pi05':>8}{'steps':>7}")
            for name, v in r.items():
                print(
                    f"{name:<12}{v['train_s']:>10.4f}{v['train_ratio_vs_pi05']:>8.2f}"
                    f"{v['infer_s']:>10.4f}{v['infer_ratio_vs_pi05']:>8.2f}{v['num_steps']:>7}"
                )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
