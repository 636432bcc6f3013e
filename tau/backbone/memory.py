"""Training-memory estimate of a backbone: parameters, gradients, optimizer state, activations per sample.

    est = estimate_training_memory(config, finetune, batch_size=32, num_images=3, precision="bfloat16")
    est = estimate_for_model(tau_model, batch_size=8, num_images=3, extra_prefix_tokens=32)  # a built model
    print(est.format())

Parameters, gradients and AdamW's two moments are counted from the model built on the meta
device (no memory), with the precision policy and the LoRA / freezing switches applied: a
gradient and two moments per trainable parameter, in that parameter's dtype (torch's AdamW
keeps its state in the parameter's dtype).

Activations are what autograd saves for the backward pass: one training forward of one sample runs
on the meta device under `torch.autograd.graph.saved_tensors_hooks`, and the bytes of every saved
tensor's storage (parameters excluded, shared storages once) are summed. With gradient
checkpointing the layers' saved tensors are replaced by their inputs, plus one recomputed layer's
activations during backward (`saved_activation_bytes` says how that layer is sized). This is the
estimate's own accounting; allocator caching, temporaries of the backward pass and the data
loader come on top (the benchmark `benchmarks/memory.py` measures a real run against it).

Legend: B batch size.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import torch

from tau.backbone.config import Pi05Config
from tau.backbone.finetune import FinetuneConfig, apply_finetune
from tau.backbone.precision import apply_precision

GIB = 2**30


@dataclass
class MemoryEstimate:
    batch_size: int
    params_bytes: int
    grads_bytes: int
    optimizer_bytes: int
    activations_per_sample_bytes: int
    params: int
    trainable_params: int

    @property
    def activations_bytes(self) -> int:
        return self.activations_per_sample_bytes * self.batch_size

    @property
    def total_bytes(self) -> int:
        return self.params_bytes + self.grads_bytes + self.optimizer_bytes + self.activations_bytes

    def to_dict(self) -> dict:
        return {
            "batch_size": self.batch_size,
            "params": self.params,
            "trainable_params": self.trainable_params,
            "params_bytes": self.params_bytes,
            "grads_bytes": self.grads_bytes,
            "optimizer_bytes": self.optimizer_bytes,
            "activations_per_sample_bytes": self.activations_per_sample_bytes,
            "activations_bytes": self.activations_bytes,
            "total_bytes": self.total_bytes,
        }

    def format(self) -> str:
        return (
            f"training memory estimate (batch {self.batch_size}): "
            f"parameters {self.params_bytes / GIB:.2f} GiB ({self.params / 1e6:.1f}M, {self.trainable_params / 1e6:.1f}M trainable), "
            f"gradients {self.grads_bytes / GIB:.2f} GiB, AdamW state {self.optimizer_bytes / GIB:.2f} GiB, "
            f"activations {self.activations_per_sample_bytes / GIB:.3f} GiB/sample x {self.batch_size} = "
            f"{self.activations_bytes / GIB:.2f} GiB; total {self.total_bytes / GIB:.2f} GiB"
        )


def estimate_training_memory(
    config: Pi05Config,
    finetune: FinetuneConfig | None = None,
    *,
    batch_size: int,
    num_images: int,
    precision: str = "float32",
    extra_prefix_tokens: int = 0,
) -> MemoryEstimate:
    """The estimate for `config` (+ LoRA / freezing) trained with AdamW at `batch_size`.

    extra_prefix_tokens: tokens appended after the language tokens (τ's tactile tokens).
    """
    from tau.backbone import build_model  # the model classes import this package's siblings

    with torch.device("meta"):
        model = build_model(config)
        apply_precision(model, precision)
        if finetune is not None:
            apply_finetune(model, finetune)
    model.train()
    params = list(model.parameters())
    trainable = [p for p in params if p.requires_grad]
    activations = saved_activation_bytes(model, num_images, extra_prefix_tokens)
    return MemoryEstimate(
        batch_size=batch_size,
        params_bytes=_bytes(params),
        grads_bytes=_bytes(trainable),
        optimizer_bytes=2 * _bytes(trainable),
        activations_per_sample_bytes=activations,
        params=sum(p.numel() for p in params),
        trainable_params=sum(p.numel() for p in trainable),
    )


def estimate_for_model(model, *, batch_size: int, num_images: int, extra_prefix_tokens: int = 0) -> MemoryEstimate:
    """The estimate for a built model holding `.backbone` (τ) or being one: its own parameters as they
    are (dtypes, requires_grad, LoRA), activations of the backbone traced on a meta-device twin.

    Activations of modules outside the backbone (τ's touch encoder and SSL branch) are not traced;
    their parameters, gradients and optimizer state are counted.
    """
    backbone = getattr(model, "backbone", model)
    params = list(model.parameters())
    trainable = [p for p in params if p.requires_grad]
    return MemoryEstimate(
        batch_size=batch_size,
        params_bytes=_bytes(params),
        grads_bytes=_bytes(trainable),
        optimizer_bytes=2 * _bytes(trainable),
        activations_per_sample_bytes=saved_activation_bytes(_meta_twin(backbone), num_images, extra_prefix_tokens),
        params=sum(p.numel() for p in params),
        trainable_params=sum(p.numel() for p in trainable),
    )


def _meta_twin(backbone):
    """The backbone rebuilt on the meta device with the same LoRA, dtypes and requires_grad."""
    from tau.backbone import build_model

    with torch.device("meta"):
        twin = build_model(backbone.config)
        finetune = getattr(backbone, "finetune_config", None)
        if finetune is not None and finetune.uses_lora:
            apply_finetune(twin, finetune)
    real = dict(backbone.named_parameters())
    for name, param in twin.named_parameters():
        param.data = param.data.to(real[name].dtype)
        param.requires_grad_(real[name].requires_grad)
    return twin.train()


def _bytes(params) -> int:
    return sum(p.numel() * p.element_size() for p in params)


def saved_activation_bytes(model, num_images: int, extra_prefix_tokens: int = 0, batch_size: int = 1) -> int:
    """Bytes autograd saves for backward in one training forward of `batch_size` samples (model's device).

    With gradient checkpointing: the tensors saved outside the checkpointed layers, plus the larger
    of one SigLIP layer's and one mixture-of-transformers layer's activations (recomputed one at a
    time in backward); each is its trace without checkpointing divided by its depth.
    """
    from tau.backbone.finetune import set_gradient_checkpointing

    cfg = model.config
    saved = _trace_saved_bytes(model, num_images, extra_prefix_tokens, batch_size)
    if not cfg.gradient_checkpointing:
        return saved
    set_gradient_checkpointing(model, False)
    try:
        full = _trace_saved_bytes(model, num_images, extra_prefix_tokens, batch_size)
        vision = _trace_saved_bytes(model, num_images, extra_prefix_tokens, batch_size, vision_only=True)
    finally:
        set_gradient_checkpointing(model, True)
    mot = max(full - saved - vision, 0)
    return saved + max(vision // cfg.vision.depth, mot // cfg.vlm.depth)


def _trace_saved_bytes(
    model, num_images: int, extra_prefix_tokens: int, batch_size: int, vision_only: bool = False
) -> int:
    cfg = model.config
    device = next(model.parameters()).device
    obs, actions, extra = _dummy_batch(cfg, num_images, extra_prefix_tokens, batch_size, device)
    param_storages = {_storage_key(p) for p in model.parameters()}
    packed: list[weakref.ref] = []

    def pack(t: torch.Tensor):
        packed.append(weakref.ref(t))
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        if vision_only:
            outputs = [model.vision_features(image) for image in obs["images"]]
        else:
            outputs = model.compute_loss(obs, actions, extra_prefix=extra)
    # Counted while `outputs` holds the graph: a tensor saved by a part of the forward whose graph is already
    # freed is not held for backward, and a storage is keyed by its address only while it is alive (a freed
    # one's address is reused, which made the count depend on the allocator's history).
    alive = (ref() for ref in packed)
    saved = {_storage_key(t): t.untyped_storage().nbytes() for t in alive if t is not None}
    del outputs
    return sum(nbytes for key, nbytes in saved.items() if key not in param_storages)


def _storage_key(t: torch.Tensor) -> int:
    return t.untyped_storage()._cdata


def _dummy_batch(cfg: Pi05Config, num_images: int, extra_tokens: int, b: int, device):
    r, a = cfg.image_size, cfg.action_dim
    obs = {
        "images": [torch.zeros(b, 3, r, r, device=device) for _ in range(num_images)],
        "image_masks": [torch.ones(b, dtype=torch.bool, device=device) for _ in range(num_images)],
        "tokens": torch.zeros(b, cfg.max_token_len, dtype=torch.long, device=device),
        "token_masks": torch.ones(b, cfg.max_token_len, dtype=torch.bool, device=device),
        "state": torch.zeros(b, a, device=device),
    }
    actions = torch.zeros(b, cfg.action_horizon, a, device=device)
    extra = None
    if extra_tokens:
        extra = (
            torch.zeros(b, extra_tokens, cfg.vlm.width, device=device),
            torch.ones(b, extra_tokens, dtype=torch.bool, device=device),
        )
    return obs, actions, extra
