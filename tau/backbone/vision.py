"""SigLIP vision tower of the PaliGemma prefix (transformers' SigLIP modules, built from a config).

Reference facts implemented here (openpi `src/openpi/models_pytorch/transformers_replace/models/siglip/
modeling_siglip.py` `SiglipVisionTransformer` and `.../paligemma/modeling_paligemma.py` `get_image_features`;
github.com/Physical-Intelligence/openpi):
- SigLIP So400m/14 without the attention-pooling head (PaliGemma uses every patch token),
  activation gelu_pytorch_tanh, LayerNorm eps 1e-6; images in [-1, 1].
- The patch and position embeddings may be float32 while the encoder is bf16 (openpi's precision
  policy): the embeddings are cast to the encoder's dtype before the first layer, as openpi does.

Key names are owned here, not by transformers: the tower's parameters always read
`vision_model.{embeddings,encoder,post_layernorm}...` (the openpi layout). transformers 4.x nests
them one level deeper (`SiglipVisionModel.vision_model` is a `SiglipVisionTransformer`) and 5.x
holds them directly on `SiglipVisionModel`; `_siglip_transformer` picks the module that owns
`embeddings`, whichever version is installed, and `tau.checkpoints.keys` is the tested table.

τ's touch encoder deep-copies `Pi05Model.vision_tower` and runs 3-channel tactile maps through
it with `run_vision_tower`, so the wrapper has one documented call signature.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint
from transformers import SiglipVisionConfig, SiglipVisionModel

from tau.backbone.config import SiglipSpec


def siglip_config(spec: SiglipSpec, image_size: int, attn_implementation: str) -> SiglipVisionConfig:
    return SiglipVisionConfig(
        hidden_size=spec.width,
        intermediate_size=spec.mlp_dim,
        num_hidden_layers=spec.depth,
        num_attention_heads=spec.num_heads,
        image_size=image_size,
        patch_size=spec.patch_size,
        hidden_act="gelu_pytorch_tanh",
        layer_norm_eps=1e-6,
        vision_use_head=False,
        attn_implementation=attn_implementation,
    )


def _siglip_transformer(model: nn.Module) -> nn.Module:
    """The module holding `embeddings`, `encoder`, `post_layernorm` (transformers 4.x: `.vision_model`)."""
    inner = model if hasattr(model, "embeddings") else getattr(model, "vision_model", None)
    if inner is None or not all(hasattr(inner, name) for name in ("embeddings", "encoder", "post_layernorm")):
        raise RuntimeError(
            f"transformers' {type(model).__name__} has neither `embeddings` nor `vision_model.embeddings`: "
            "this transformers version nests SigLIP differently; update tau/backbone/vision.py"
        )
    return inner


class SiglipVisionTower(nn.Module):
    """forward(pixel_values (B, 3, R, R) in [-1, 1], interpolate_pos_encoding=False) -> (B, N, W_vis).

    N = (R / patch)^2 patch tokens after the post-LayerNorm. Other resolutions than the configured
    one need `interpolate_pos_encoding=True` (bicubic resampling of the position table).
    """

    def __init__(self, spec: SiglipSpec, image_size: int, attn_implementation: str) -> None:
        super().__init__()
        self.vision_model = _siglip_transformer(SiglipVisionModel(siglip_config(spec, image_size, attn_implementation)))
        self.gradient_checkpointing = False

    @property
    def width(self) -> int:
        return self.vision_model.config.hidden_size

    def forward(self, pixel_values: torch.Tensor, interpolate_pos_encoding: bool = False) -> torch.Tensor:
        if pixel_values.ndim != 4 or pixel_values.shape[1] != 3:
            raise ValueError(f"vision tower expects (B, 3, R, R) images, got {tuple(pixel_values.shape)}")
        vm = self.vision_model
        h = vm.embeddings(pixel_values, interpolate_pos_encoding=interpolate_pos_encoding)  # (B, N, W_vis)
        h = h.to(vm.post_layernorm.weight.dtype)  # fp32 embeddings into a bf16 encoder (openpi)
        for layer in vm.encoder.layers:
            if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
                h = checkpoint(_run_layer, layer, h, use_reentrant=False)
            else:
                h = _run_layer(layer, h)
        return vm.post_layernorm(h)  # (B, N, W_vis)


def _run_layer(layer: nn.Module, h: torch.Tensor) -> torch.Tensor:
    out = layer(h, None)  # no attention mask: every patch is real
    return out[0] if isinstance(out, tuple) else out  # transformers 4.x returns a tuple


def run_vision_tower(tower: nn.Module, images: torch.Tensor, interpolate_pos_encoding: bool = False) -> torch.Tensor:
    """The one way τ calls a (possibly deep-copied) vision tower: (B, 3, R, R) -> (B, N, W_vis)."""
    return tower(images, interpolate_pos_encoding=interpolate_pos_encoding)


class MultiModalProjector(nn.Module):
    """One Linear(W_vis -> W_vlm) held as `.linear`, matching `multi_modal_projector.linear`."""

    def __init__(self, vision_width: int, vlm_width: int) -> None:
        super().__init__()
        self.linear = nn.Linear(vision_width, vlm_width)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.linear(features)  # (B, N, W_vlm)
