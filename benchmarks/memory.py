"""Training memory: the estimate (`tau.backbone.memory`) against a measured training step, and at π0.5 size.

Each measured variant runs in a fresh subprocess (so one run's peak does not hide the next): build
the model (+ LoRA / freezing), AdamW, one batch; record the resident set size; run two training
steps; the growth of the peak RSS over that baseline is the measured gradients + optimizer state +
activations, compared with the estimate of the same three terms. RSS includes allocator slack and
backward temporaries, so the ratio is a sanity check, not an identity.

The π0.5-size rows are estimates only (the 2B model does not fit this machine's training budget);
they are what README "Pretrained weights" compares with openpi's published minima
(> 22.5 GB for LoRA, > 70 GB for full fine-tuning).

    python benchmarks/memory.py                         # writes benchmarks/results/memory.json
    python benchmarks/memory.py --sizes tiny --batches 2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import platform
import subprocess
import sys
from pathlib import Path

import torch

from tau.backbone import Pi05Config
from tau.backbone.finetune import FinetuneConfig
from tau.backbone.memory import GIB, estimate_training_memory

MODES = {  # name -> (finetune switches, gradient checkpointing)
    "full": (None, False),
    "lora": (FinetuneConfig(lora_vlm=True, lora_expert=True), False),
    "full_ckpt": (None, True),
}
CHILD = r"""
import json, resource, sys, psutil, torch
from tau.backbone import Pi05Config, build_model
from tau.backbone.finetune import FinetuneConfig, apply_finetune
size, mode, batch, num_images, threads = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
torch.set_num_threads(threads)
torch.manual_seed(0)
cfg = Pi05Config.from_size(size, gradient_checkpointing=mode.endswith("_ckpt"))
model = build_model(cfg).train()
if mode == "lora":
    apply_finetune(model, FinetuneConfig(lora_vlm=True, lora_expert=True))
opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-5)
r = cfg.image_size
obs = {"images": [torch.rand(batch, 3, r, r) * 2 - 1 for _ in range(num_images)],
       "image_masks": [torch.ones(batch, dtype=torch.bool) for _ in range(num_images)],
       "tokens": torch.randint(0, cfg.vocab_size, (batch, cfg.max_token_len)),
       "token_masks": torch.ones(batch, cfg.max_token_len, dtype=torch.bool),
       "state": torch.rand(batch, cfg.action_dim) * 2 - 1}
actions = torch.rand(batch, cfg.action_horizon, cfg.action_dim) * 2 - 1
base = psutil.Process().memory_info().rss
for _ in range(2):
    loss = model.compute_loss(obs, actions).mean()
    opt.zero_grad(set_to_none=False)
    loss.backward()
    opt.step()
def peak_rss():
    # VmHWM: the peak of this address space. ru_maxrss also keeps the peak of the process that forked this one
    # (Linux carries it across exec), so under a large parent (a long pytest session) it measured the parent.
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # no /proc (macOS: bytes there, KiB here)
peak = peak_rss()
print(json.dumps({"base_rss": base, "peak_rss": peak}))
"""


def measure(size: str, mode: str, batch: int, num_images: int, threads: int) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", CHILD, size, mode, str(batch), str(num_images), str(threads)],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", nargs="+", default=["tiny", "small"])
    parser.add_argument("--batches", nargs="+", type=int, default=[2, 8])
    parser.add_argument("--num-images", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", default="benchmarks/results/memory.json")
    args = parser.parse_args()
    rows = []
    for size in args.sizes:
        for mode, (finetune, ckpt) in MODES.items():
            for batch in args.batches:
                est = estimate_training_memory(
                    Pi05Config.from_size(size, gradient_checkpointing=ckpt),
                    finetune,
                    batch_size=batch,
                    num_images=args.num_images,
                )
                got = measure(size, mode, batch, args.num_images, args.threads)
                estimated = est.grads_bytes + est.optimizer_bytes + est.activations_bytes
                measured = got["peak_rss"] - got["base_rss"]
                rows.append(
                    {
                        "size": size,
                        "mode": mode,
                        "batch": batch,
                        "estimate": est.to_dict(),
                        "estimated_step_bytes": estimated,
                        "measured_step_bytes": measured,
                        "measured_over_estimated": measured / estimated,
                    }
                )
                print(
                    f"{size:6s} {mode:9s} batch {batch:3d}: estimated grads+AdamW+activations "
                    f"{estimated / 2**20:8.1f} MiB, measured peak-RSS growth {measured / 2**20:8.1f} MiB "
                    f"(ratio {measured / estimated:.2f})"
                )
    reference = []
    pi05_modes = {
        "full": None,
        "lora": FinetuneConfig(lora_vlm=True, lora_expert=True),
        "lora_frozen_vision": FinetuneConfig(lora_vlm=True, lora_expert=True, freeze_vision=True),
    }
    for mode, finetune in pi05_modes.items():
        for gc in (False, True):
            for precision in ("bfloat16", "float32"):
                cfg = Pi05Config.from_size("pi05", gradient_checkpointing=gc, action_horizon=50)
                one = estimate_training_memory(cfg, finetune, batch_size=1, num_images=3, precision=precision)
                for batch in (1, 8, 32):  # the activations are traced per sample once
                    est = dataclasses.replace(one, batch_size=batch)
                    reference.append(
                        {"mode": mode, "gradient_checkpointing": gc, "precision": precision, **est.to_dict()}
                    )
                    print(f"pi05 {mode:18s} ckpt={gc!s:5s} {precision:8s}: {est.format()}")
    result = {
        "machine": platform.platform(),
        "torch": torch.__version__,
        "threads": args.threads,
        "measured": rows,
        "pi05_estimates": reference,
        "openpi_published_minimum_gib": {"lora": 22.5, "full": 70.0},
        "gib": GIB,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
