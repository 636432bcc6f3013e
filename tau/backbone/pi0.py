"""π0 model: the π0.5 machinery with π0's suffix (state token, action-time MLP, plain RMSNorm expert).

Reference facts implemented here (openpi `src/openpi/models_pytorch/pi0_pytorch.py` `PI0Pytorch` with
`pi05=False`; github.com/Physical-Intelligence/openpi):
- The prompt is the task alone (`tokenizer.py`, style "pi0", 48 tokens); the prefix is π0.5's.
- Suffix = [`state_proj(state padded to A)` ; action tokens], ar = [1] + [1] + [0]*(H-1): the
  state token opens its own block (the prefix never sees it), the action block opens after it
  (the state never sees the actions; the actions see the prefix, the state and each other).
- Action tokens = `action_time_mlp_out(silu(action_time_mlp_in(concat[action_in_proj(x_t),
  sincos(t)])))`, the sinusoid of the expert width broadcast over the horizon.
- The expert has plain RMSNorm (`input_layernorm.weight`, ..., `norm.weight`) and no adaRMS condition.
- Keys: `state_proj`, `action_in_proj`, `action_out_proj`, `action_time_mlp_in`, `action_time_mlp_out`.

Everything else (prefix, mixture-of-transformers attention, KV-cached Euler sampling, the loss)
is `Pi05Model`'s code.

Legend: B batch, H action horizon, A = max_action_dim, W_exp expert width.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from tau.backbone.flow import time_sincos
from tau.backbone.pi05 import ExtraPrefix, Pi05Model, Prefix, Suffix, _action_block_masks


class Pi0Model(Pi05Model):
    ARCH = "pi0"

    def _build_heads(self) -> None:
        width, a = self.config.expert.width, self.config.max_action_dim
        self.state_proj = nn.Linear(a, width)
        self.action_time_mlp_in = nn.Linear(2 * width, width)
        self.action_time_mlp_out = nn.Linear(width, width)

    def head_modules(self) -> dict[str, nn.Module]:
        names = ["action_in_proj", "action_out_proj", "state_proj", "action_time_mlp_in", "action_time_mlp_out"]
        return {name: getattr(self, name) for name in names}

    def embed_prefix(self, obs: dict, extra_prefix: ExtraPrefix | None = None) -> Prefix:
        """π0.5's prefix, carrying the padded state (B, A) for the suffix's state token."""
        prefix = super().embed_prefix(obs, extra_prefix)
        state = F.pad(obs["state"], (0, self.config.max_action_dim - obs["state"].shape[1]))  # (B, A)
        return prefix._replace(state=state)

    def embed_suffix(self, x_t: torch.Tensor, time: torch.Tensor, state: torch.Tensor | None = None) -> Suffix:
        """[state token ; action-time tokens] (B, 1 + H, W_exp); no adaRMS condition."""
        if state is None:
            raise ValueError("π0's suffix needs the padded state (B, A): build the prefix with Pi0Model.embed_prefix")
        heads_dtype = self.state_proj.weight.dtype
        state_emb = self.state_proj(state.to(heads_dtype))[:, None, :]  # (B, 1, W_exp)
        action_emb = self.action_in_proj(x_t.to(heads_dtype))  # (B, H, W_exp)
        t_emb = time_sincos(time, self.config.expert.width).to(heads_dtype)  # (B, W_exp)
        mixed = torch.cat([action_emb, t_emb[:, None, :].expand_as(action_emb)], dim=-1)  # (B, H, 2 W_exp)
        action_time_emb = self.action_time_mlp_out(F.silu(self.action_time_mlp_in(mixed)))  # (B, H, W_exp)
        action_pad, action_ar = _action_block_masks(x_t)  # (B, H) each
        state_flag = torch.ones_like(action_pad[:, :1])  # (B, 1): pad True, ar True
        embs = torch.cat([state_emb, action_time_emb], dim=1)  # (B, 1 + H, W_exp)
        pad = torch.cat([state_flag, action_pad], dim=1)
        ar = torch.cat([state_flag, action_ar], dim=1)
        return Suffix(embs, pad, ar, None)
