"""Gemma building blocks for the π0.5 VLM and action expert (written from the reference facts).

Reference facts implemented here (openpi `src/openpi/models/gemma.py` `RMSNorm`, and its PyTorch port
`src/openpi/models_pytorch/transformers_replace/models/gemma/modeling_gemma.py` `GemmaRMSNorm`;
github.com/Physical-Intelligence/openpi):
- Gemma RMSNorm, eps 1e-6, output `normed * (1 + weight)` with `weight` zero-initialized.
- π0.5 adaRMSNorm (expert only): `dense = Linear(cond, 3*dim)`, zero-initialized, no `weight`;
  output `normed * (1 + scale) + shift`, and a third chunk `gate` for the residual `x + y * gate`.
- Gated MLP `down(gelu_tanh(gate(x)) * up(x))`; q/k/v/o projections without bias.
- RoPE with theta 10000 on the two halves of each head (x1, x2) -> (x1 cos - x2 sin, x2 cos + x1 sin).
- The expert has no token embedding; each stack ends with its own final norm.
Module names follow the reference key layout (`self_attn.q_proj`, `mlp.gate_proj`,
`input_layernorm`, `post_attention_layernorm`, `norm`, `embed_tokens`, `.dense`).
Mixed precision as the reference keeps it (bf16 weights, fp32 norms): norms compute in float32 and
return the input's dtype, the adaRMS gate is cast to the input's dtype too, so a bf16 residual
stream stays bf16 around float32 norm weights.

Legend: B batch, N tokens, W width, Hq query heads, Hkv kv heads, D head_dim, C cond width.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from tau.backbone.config import GemmaSpec

RMS_EPS = 1e-6
ROPE_THETA = 10_000.0
INIT_STD = 0.02  # Gemma's initializer_range; only matters for random-init (tiny/small) models


def _rms_normalize(x: torch.Tensor) -> torch.Tensor:
    x32 = x.float()
    return x32 * torch.rsqrt(x32.pow(2).mean(-1, keepdim=True) + RMS_EPS)


class RMSNorm(nn.Module):
    """Gemma RMSNorm: the learned weight is an offset from 1, so zero-init is the identity scale."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(dim))

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None = None) -> tuple[torch.Tensor, None]:
        if cond is not None:
            raise ValueError("RMSNorm got a conditioning tensor; only the action expert uses AdaRMSNorm")
        out = _rms_normalize(x) * (1.0 + self.weight.float())
        return out.to(x.dtype), None


class AdaRMSNorm(nn.Module):
    """π0.5 adaptive RMSNorm: scale, shift and residual gate are predicted from the time condition."""

    def __init__(self, dim: int, cond_dim: int) -> None:
        super().__init__()
        self.dense = nn.Linear(cond_dim, 3 * dim)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        # Zero modulation makes this a plain RMSNorm and closes every residual gate at init.
        nn.init.zeros_(self.dense.weight)
        nn.init.zeros_(self.dense.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        if cond is None:
            raise ValueError("AdaRMSNorm needs the time condition `cond` (B, C)")
        modulation = self.dense(cond.to(self.dense.weight.dtype))[:, None, :]  # (B, 1, 3W)
        scale, shift, gate = modulation.chunk(3, dim=-1)  # (B, 1, W) each
        out = _rms_normalize(x) * (1.0 + scale.float()) + shift.float()
        return out.to(x.dtype), gate.to(x.dtype)


def gated_residual(x: torch.Tensor, y: torch.Tensor, gate: torch.Tensor | None) -> torch.Tensor:
    return x + y if gate is None else x + y * gate


def rotary_cos_sin(position_ids: torch.Tensor, head_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """cos/sin tables (B, 1, N, D) for integer positions (B, N)."""
    exponent = torch.arange(0, head_dim, 2, device=position_ids.device, dtype=torch.float32) / head_dim
    inv_freq = ROPE_THETA**-exponent  # (D/2,)
    angles = position_ids.float()[..., None] * inv_freq  # (B, N, D/2)
    angles = torch.cat([angles, angles], dim=-1)[:, None]  # (B, 1, N, D)
    return angles.cos(), angles.sin()


def apply_rotary(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate (B, H, N, D) by the half-split convention of the reference."""
    x1, x2 = x.float().chunk(2, dim=-1)
    rotated = torch.cat([-x2, x1], dim=-1)
    return (x.float() * cos + rotated * sin).to(x.dtype)


class GemmaMLP(nn.Module):
    def __init__(self, width: int, mlp_dim: int) -> None:
        super().__init__()
        self.gate_proj = nn.Linear(width, mlp_dim, bias=False)
        self.up_proj = nn.Linear(width, mlp_dim, bias=False)
        self.down_proj = nn.Linear(mlp_dim, width, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.down_proj(F.gelu(self.gate_proj(x), approximate="tanh") * self.up_proj(x))


class GemmaAttentionProjections(nn.Module):
    """q/k/v/o of one stream; the attention itself is computed jointly over both streams."""

    def __init__(self, spec: GemmaSpec) -> None:
        super().__init__()
        self.num_heads, self.num_kv_heads, self.head_dim = spec.num_heads, spec.num_kv_heads, spec.head_dim
        self.q_proj = nn.Linear(spec.width, spec.num_heads * spec.head_dim, bias=False)
        self.k_proj = nn.Linear(spec.width, spec.num_kv_heads * spec.head_dim, bias=False)
        self.v_proj = nn.Linear(spec.width, spec.num_kv_heads * spec.head_dim, bias=False)
        self.o_proj = nn.Linear(spec.num_heads * spec.head_dim, spec.width, bias=False)

    def _heads(self, x: torch.Tensor, n_heads: int) -> torch.Tensor:
        b, n, _ = x.shape
        return x.view(b, n, n_heads, self.head_dim).transpose(1, 2)  # (B, H, N, D)

    def qkv(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        q = self._heads(self.q_proj(x), self.num_heads)  # (B, Hq, N, D)
        k = self._heads(self.k_proj(x), self.num_kv_heads)  # (B, Hkv, N, D)
        v = self._heads(self.v_proj(x), self.num_kv_heads)  # (B, Hkv, N, D)
        return q, k, v


class GemmaDecoderLayer(nn.Module):
    """One stream's weights of a mixture-of-transformers layer (see paligemma_with_expert)."""

    def __init__(self, spec: GemmaSpec, cond_dim: int | None) -> None:
        super().__init__()
        self.self_attn = GemmaAttentionProjections(spec)
        self.mlp = GemmaMLP(spec.width, spec.mlp_dim)
        self.input_layernorm = _make_norm(spec.width, cond_dim)
        self.post_attention_layernorm = _make_norm(spec.width, cond_dim)

    def attention_inputs(self, x: torch.Tensor, cond: torch.Tensor | None):
        """Pre-norm and project: returns q, k, v (B, H, N, D) and the attention residual gate."""
        normed, gate = self.input_layernorm(x, cond)
        q, k, v = self.self_attn.qkv(normed)
        return q, k, v, gate

    def finish(
        self, x: torch.Tensor, attn: torch.Tensor, gate: torch.Tensor | None, cond: torch.Tensor | None
    ) -> torch.Tensor:
        """o_proj + residual, then post-attention norm, MLP, residual. attn: (B, N, Hq*D)."""
        h = gated_residual(x, self.self_attn.o_proj(attn), gate)  # (B, N, W)
        normed, mlp_gate = self.post_attention_layernorm(h, cond)
        return gated_residual(h, self.mlp(normed), mlp_gate)  # (B, N, W)


def _make_norm(width: int, cond_dim: int | None) -> nn.Module:
    return RMSNorm(width) if cond_dim is None else AdaRMSNorm(width, cond_dim)


class GemmaStack(nn.Module):
    """Gemma decoder weights: optional `embed_tokens`, `layers`, final `norm` (the reference `model`)."""

    def __init__(self, spec: GemmaSpec, vocab_size: int | None, cond_dim: int | None) -> None:
        super().__init__()
        self.embed_tokens = nn.Embedding(vocab_size, spec.width) if vocab_size is not None else None
        self.layers = nn.ModuleList(GemmaDecoderLayer(spec, cond_dim) for _ in range(spec.depth))
        self.norm = _make_norm(spec.width, cond_dim)
        self.apply(_init_gemma_weights)
        for module in self.modules():
            if isinstance(module, AdaRMSNorm):
                module.reset_parameters()  # undo the generic Linear init on `dense`

    def final_norm(self, x: torch.Tensor, cond: torch.Tensor | None) -> torch.Tensor:
        return self.norm(x, cond)[0]


def _init_gemma_weights(module: nn.Module) -> None:
    if isinstance(module, (nn.Linear, nn.Embedding)):
        nn.init.normal_(module.weight, std=INIT_STD)
    if isinstance(module, nn.Linear) and module.bias is not None:
        nn.init.zeros_(module.bias)


class GemmaExpertWrapper(nn.Module):
    """Holds the stack as `.model` so keys read `gemma_expert.model.layers...` like the reference."""

    def __init__(self, spec: GemmaSpec, cond_dim: int | None) -> None:
        super().__init__()
        self.model = GemmaStack(spec, vocab_size=None, cond_dim=cond_dim)
