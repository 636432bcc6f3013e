"""The training-memory estimate: exact parameter terms, the meta trace vs a real one, a measured small run."""

import importlib.util
import json
from pathlib import Path

import torch
from backbone_testing import make_actions, make_obs

from tau.backbone import Pi05Config, build_model
from tau.backbone.finetune import FinetuneConfig, apply_finetune
from tau.backbone.memory import GIB, estimate_for_model, estimate_training_memory, saved_activation_bytes

REPO = Path(__file__).resolve().parents[2]


def test_parameter_gradient_and_optimizer_terms_are_exact():
    cfg = Pi05Config.from_size("tiny")
    lora = FinetuneConfig(lora_vlm=True, lora_expert=True)
    est = estimate_training_memory(cfg, lora, batch_size=4, num_images=2)
    model = build_model(cfg)
    counts = apply_finetune(model, lora)
    assert est.params == counts["total"] and est.trainable_params == counts["trainable"]
    assert est.params_bytes == 4 * counts["total"] and est.grads_bytes == 4 * counts["trainable"]
    assert est.optimizer_bytes == 2 * est.grads_bytes  # AdamW: two moments per trainable parameter
    assert (
        est.total_bytes
        == est.params_bytes + est.grads_bytes + est.optimizer_bytes + 4 * est.activations_per_sample_bytes
    )
    built = estimate_for_model(model, batch_size=4, num_images=2)
    assert built.to_dict() == est.to_dict()


def test_meta_trace_matches_the_real_saved_tensors():
    cfg = Pi05Config.from_size("tiny")
    torch.manual_seed(0)
    model = build_model(cfg).train()
    real = saved_activation_bytes(model, num_images=2, batch_size=3)
    meta = estimate_training_memory(cfg, batch_size=3, num_images=2).activations_bytes
    print(f"tiny, batch 3: saved activations real {real / 2**20:.2f} MiB, meta-device estimate {meta / 2**20:.2f} MiB")
    assert 0.85 < meta / real < 1.15  # attention kernels save slightly different tensors on each device
    loss = model.compute_loss(make_obs(model, 3), make_actions(model, 3)).mean()
    loss.backward()  # what was traced is a trainable graph


class _DiscardedBranch(torch.nn.Module):
    """compute_loss saves x (64 floats) for w * x, and computes a branch it discards (sin saves its input)."""

    def __init__(self) -> None:
        super().__init__()
        self.config = Pi05Config.from_size("tiny")
        self.w = torch.nn.Parameter(torch.ones(64))

    def compute_loss(self, obs, actions, extra_prefix=None):
        x = obs["state"].new_ones(64) * 2
        (x.exp() * self.w).sin()  # graph freed before the loss: its saved tensors are not held for backward
        return (self.w * x).sum()


def test_the_trace_counts_what_backward_holds_whatever_the_allocator_did():
    """Storages are keyed by address only while alive: the count neither includes a freed branch's saved
    tensors nor changes with what was allocated and freed before (it did, by up to 0.4 MiB on tiny)."""
    assert saved_activation_bytes(_DiscardedBranch(), num_images=1) == 64 * 4  # x only; w is a parameter
    cfg = Pi05Config.from_size("tiny")
    first = estimate_training_memory(cfg, batch_size=8, num_images=2).activations_bytes
    churn = [torch.empty(7 * i + 3, device="meta") for i in range(300)]
    del churn[::2]
    assert estimate_training_memory(cfg, batch_size=8, num_images=2).activations_bytes == first


def test_estimate_against_a_measured_small_run():
    """Loose sanity only: the growth of peak RSS over one run's steps vs estimated grads + AdamW + activations."""
    spec = importlib.util.spec_from_file_location("memory_benchmark", REPO / "benchmarks" / "memory.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)  # its measuring child runs in a fresh process
    est = estimate_training_memory(Pi05Config.from_size("tiny"), batch_size=8, num_images=2)
    got = bench.measure("tiny", "full", 8, 2, 1)
    estimated = est.grads_bytes + est.optimizer_bytes + est.activations_bytes
    measured = got["peak_rss"] - got["base_rss"]
    print(
        f"tiny full batch 8: estimated {estimated / 2**20:.1f} MiB, measured peak-RSS growth {measured / 2**20:.1f} MiB"
    )
    assert 0.5 < measured / estimated < 6.0


def test_pi05_estimates_are_printed_and_ordered():
    lora = FinetuneConfig(lora_vlm=True, lora_expert=True)
    cfg = Pi05Config.from_size("pi05", gradient_checkpointing=True, action_horizon=50)
    est_lora = estimate_training_memory(cfg, lora, batch_size=32, num_images=3, precision="bfloat16")
    est_full = estimate_training_memory(cfg, None, batch_size=32, num_images=3, precision="bfloat16")
    print(est_lora.format(), est_full.format(), "openpi's published minima: LoRA > 22.5 GB, full > 70 GB", sep="\n")
    assert est_lora.params > est_full.params  # LoRA adds adapters
    assert est_lora.grads_bytes < 0.2 * est_full.grads_bytes and est_lora.total_bytes < est_full.total_bytes
    assert 6.0 < est_full.params_bytes / GIB < 7.0  # 3.35B parameters, mostly bf16
    json.dumps(est_full.to_dict())
