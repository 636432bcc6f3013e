"""Prefix-LM + block-causal attention masks, position ids and the attention call.

Reference facts implemented here (openpi `src/openpi/models_pytorch/pi0_pytorch.py`, `make_att_2d_masks`
from big_vision, and `_prepare_attention_masks_4d`; github.com/Physical-Intelligence/openpi):
- Token i may attend token j iff cumsum(ar)[j] <= cumsum(ar)[i] and neither is padding.
- Position ids = cumsum(pad_mask) - 1.
- "Blocked" is a large negative additive value (the reference's -2.3819763e38, safe in bf16 too);
  an additive mask is used for both implementations because eager softmax needs it and a fully
  blocked row (a padding query) then stays finite instead of turning into NaN.
- Scores are scaled by head_dim**-0.5 (Gemma 1 convention).

Legend: B batch, N query tokens, M key tokens, Hq query heads, Hkv kv heads, D head_dim.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

BLOCKED = -2.3819763e38


def make_attention_mask(pad_masks: torch.Tensor, ar_masks: torch.Tensor) -> torch.Tensor:
    """Bool (B, N, N), True = query i may attend key j; from pad (B, N) and ar (B, N) flags."""
    blocks = torch.cumsum(ar_masks.long(), dim=1)  # (B, N)
    causal = blocks[:, None, :] <= blocks[:, :, None]  # (B, N, N)
    valid = pad_masks[:, None, :] & pad_masks[:, :, None]  # (B, N, N)
    return causal & valid


def position_ids_from_pad(pad_masks: torch.Tensor, offset: torch.Tensor | None = None) -> torch.Tensor:
    """Positions (B, N) = cumsum(pad) - 1, shifted by `offset` (B,) valid tokens already cached."""
    positions = torch.cumsum(pad_masks.long(), dim=1) - 1  # (B, N)
    return positions if offset is None else positions + offset[:, None]


def suffix_attention_mask(prefix_pad: torch.Tensor, suffix_pad: torch.Tensor, suffix_ar: torch.Tensor) -> torch.Tensor:
    """Rows of the joint mask for suffix queries over [prefix ; suffix] keys: (B, Ns, Np + Ns).

    Equals `make_attention_mask(cat(pads), cat(ars))[:, Np:]` whenever the suffix opens a new
    block (ar[0] = 1) and the prefix has ar = 0, which is the π0.5 layout.
    """
    n_suffix = suffix_pad.shape[1]
    to_prefix = prefix_pad[:, None, :].expand(-1, n_suffix, -1) & suffix_pad[:, :, None]  # (B, Ns, Np)
    within = make_attention_mask(suffix_pad, suffix_ar)  # (B, Ns, Ns)
    return torch.cat([to_prefix, within], dim=2)


def _additive(mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    zero = torch.zeros((), dtype=dtype, device=mask.device)
    blocked = torch.tensor(BLOCKED, dtype=dtype, device=mask.device)
    return torch.where(mask[:, None], zero, blocked)  # (B, 1, N, M)


def _repeat_kv(x: torch.Tensor, num_heads: int) -> torch.Tensor:
    return x.repeat_interleave(num_heads // x.shape[1], dim=1)  # (B, Hq, M, D)


def attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor, implementation: str
) -> torch.Tensor:
    """q (B, Hq, N, D), k/v (B, Hkv, M, D), bool mask (B, N, M) -> (B, N, Hq*D)."""
    k, v = _repeat_kv(k, q.shape[1]), _repeat_kv(v, q.shape[1])  # (B, Hq, M, D)
    bias = _additive(mask, q.dtype)  # (B, 1, N, M)
    if implementation == "sdpa":
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)  # (B, Hq, N, D)
    elif implementation == "eager":
        scores = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1]) + bias  # (B, Hq, N, M)
        out = torch.softmax(scores.float(), dim=-1).to(q.dtype) @ v  # (B, Hq, N, D)
    else:
        raise ValueError(f"attention implementation {implementation!r}; expected 'sdpa' or 'eager'")
    b, h, n, d = out.shape
    return out.transpose(1, 2).reshape(b, n, h * d)
