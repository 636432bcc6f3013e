"""PaliGemma + Gemma action expert as a mixture of transformers with joint attention.

Reference facts implemented here (openpi `src/openpi/models_pytorch/gemma_pytorch.py`,
`PaliGemmaWithExpertModel.forward`; github.com/Physical-Intelligence/openpi):
per layer, each stream (prefix through the VLM weights, suffix through the expert weights) applies
its own input norm and q/k/v projections; q, k, v are concatenated along the sequence; RoPE with
shared position ids; ONE attention over the joint sequence; the output is split back per stream;
each stream's own o_proj, residual, post-attention norm, MLP, residual; each stream ends with its
own final norm. Only π0.5's expert is time-conditioned (adaRMSNorm); π0's expert has plain RMSNorm.
Each stream's input is cast to its weights' dtype (the reference casts both to bf16 when the
language model is bf16), so bf16 weights with float32 norms and heads run without autocast.

Three calls share one code path (the openpi pattern):
- prefix and suffix together (training, uncached sampling);
- prefix only with `fill_cache=True`: returns the per-layer (k, v) of the prefix after RoPE;
- suffix only with `past_kv`: suffix queries attend [cached prefix ; suffix].
The prefix never attends the suffix, so its cached keys/values equal those of the joint pass.

`forward_streams` is the same layer loop over any list of streams (each a `GemmaStack` with its
own tokens and adaRMS condition, all sharing heads / kv heads / head_dim): `forward` is its
two-stream case [VLM, action expert]; T-Rex† adds a third expert stream for tactile tokens.

Legend: B batch, Np prefix tokens, Ns suffix tokens, N = Np + Ns, W width, C cond width.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from tau.backbone.attention import attention
from tau.backbone.cnn import CnnVisionTower
from tau.backbone.config import Pi05Config
from tau.backbone.gemma import GemmaDecoderLayer, GemmaExpertWrapper, GemmaStack, apply_rotary, rotary_cos_sin
from tau.backbone.vision import MultiModalProjector, SiglipVisionTower

KVCache = list[tuple[torch.Tensor, torch.Tensor]]  # per layer (k, v), each (B, Hkv, Np, D)


def vision_tower(config: Pi05Config) -> nn.Module:
    """SigLIP (π0.5's) or the CPU-scale conv tower (`config.vision_tower`), one interface."""
    if config.vision_tower == "cnn":
        return CnnVisionTower(config.vision, config.image_size)
    return SiglipVisionTower(config.vision, config.image_size, config.attn_implementation)


class PaliGemmaModel(nn.Module):
    """The reference `paligemma.model`: vision_tower, multi_modal_projector, language_model."""

    def __init__(self, config: Pi05Config) -> None:
        super().__init__()
        self.vision_tower = vision_tower(config)
        self.vision_tower.gradient_checkpointing = config.gradient_checkpointing  # openpi checkpoints SigLIP too
        self.multi_modal_projector = MultiModalProjector(config.vision.width, config.vlm.width)
        self.language_model = GemmaStack(config.vlm, vocab_size=config.vocab_size, cond_dim=None)


class PaliGemma(nn.Module):
    """Holds `.model` so keys read `paligemma.model.language_model...` like the reference."""

    def __init__(self, config: Pi05Config) -> None:
        super().__init__()
        self.model = PaliGemmaModel(config)


class PaliGemmaWithExpert(nn.Module):
    def __init__(self, config: Pi05Config) -> None:
        super().__init__()
        self.config = config
        self.paligemma = PaliGemma(config)
        self.expert_uses_adarms = config.arch == "pi05"
        cond_dim = config.expert.width if self.expert_uses_adarms else None
        self.gemma_expert = GemmaExpertWrapper(config.expert, cond_dim=cond_dim)

    @property
    def streams(self) -> tuple[GemmaStack, GemmaStack]:
        return self.paligemma.model.language_model, self.gemma_expert.model

    def forward(
        self,
        prefix_embs: torch.Tensor | None,
        suffix_embs: torch.Tensor | None,
        attention_mask: torch.Tensor,
        position_ids: torch.Tensor,
        adarms_cond: torch.Tensor | None = None,
        past_kv: KVCache | None = None,
        fill_cache: bool = False,
    ) -> tuple[torch.Tensor | None, torch.Tensor | None, KVCache | None]:
        """prefix (B, Np, W_vlm) and/or suffix (B, Ns, W_exp); mask bool (B, Nq, Nkv); positions (B, Nq).

        Returns the final-normed prefix and suffix outputs (None for an absent stream) and, with
        `fill_cache`, the per-layer prefix (k, v).
        """
        if suffix_embs is not None and (adarms_cond is None) == self.expert_uses_adarms:
            need = (
                "needs adarms_cond (B, W_exp) for its adaRMSNorm" if self.expert_uses_adarms else "takes no adarms_cond"
            )
            raise ValueError(f"the action expert ({self.config.arch}) {need}")
        (prefix_out, suffix_out), cache = self.forward_streams(
            [prefix_embs, suffix_embs], [None, adarms_cond], attention_mask, position_ids, past_kv, fill_cache
        )
        return prefix_out, suffix_out, cache

    def forward_streams(
        self,
        xs: list[torch.Tensor | None],
        conds: list[torch.Tensor | None],
        attention_mask: torch.Tensor,
        position_ids: torch.Tensor,
        past_kv: KVCache | None = None,
        fill_cache: bool = False,
        stacks: list[GemmaStack] | None = None,
    ) -> tuple[list[torch.Tensor | None], KVCache | None]:
        """Joint attention over any streams: xs[s] (B, N_s, W_s) or None (absent), conds[s] (B, C) or None.

        `stacks` defaults to [VLM, action expert]; the tokens of the present streams are joined
        along the sequence in stream order, so `attention_mask` (B, Nq, Nkv) and `position_ids`
        (B, Nq) follow that order. Returns the final-normed outputs per stream and, with
        `fill_cache`, the per-layer (k, v) of the joint sequence.
        """
        stacks = list(self.streams) if stacks is None else list(stacks)
        if not len(xs) == len(conds) == len(stacks):
            raise ValueError(f"got {len(xs)} stream inputs, {len(conds)} conditions and {len(stacks)} stacks")
        xs = [_to_weight_dtype(x, stack) for x, stack in zip(xs, stacks)]
        cos, sin = rotary_cos_sin(position_ids, self.config.vlm.head_dim)  # (B, 1, Nq, D)
        cache: KVCache = []
        for i in range(self.config.vlm.depth):
            past = None if past_kv is None else past_kv[i]
            xs, kv = self._run_layer(i, stacks, xs, conds, cos, sin, attention_mask, past)
            if fill_cache:
                cache.append(kv)
        outs = [None if x is None else stack.final_norm(x, c) for stack, x, c in zip(stacks, xs, conds)]
        return outs, (cache if fill_cache else None)

    def _run_layer(self, i, stacks, xs, conds, cos, sin, mask, past):
        if self.config.gradient_checkpointing and self.training and torch.is_grad_enabled():
            return checkpoint(self._joint_layer, i, stacks, xs, conds, cos, sin, mask, past, use_reentrant=False)
        return self._joint_layer(i, stacks, xs, conds, cos, sin, mask, past)

    def _joint_layer(self, i: int, stacks: list, xs: list, conds: list, cos, sin, mask, past):
        layers: list[GemmaDecoderLayer] = [stack.layers[i] for stack in stacks]
        active = [s for s in range(len(xs)) if xs[s] is not None]
        inputs = [layers[s].attention_inputs(xs[s], conds[s]) for s in active]
        q = torch.cat([inp[0] for inp in inputs], dim=2)  # (B, Hq, Nq, D)
        k = torch.cat([inp[1] for inp in inputs], dim=2)  # (B, Hkv, Nq, D)
        v = torch.cat([inp[2] for inp in inputs], dim=2)  # (B, Hkv, Nq, D)
        q, k = apply_rotary(q, cos, sin), apply_rotary(k, cos, sin)
        new_kv = (k, v)
        if past is not None:
            k, v = torch.cat([past[0], k], dim=2), torch.cat([past[1], v], dim=2)  # (B, Hkv, Nkv, D)
        out = attention(q, k, v, mask, self.config.attn_implementation)  # (B, Nq, Hq*D)
        chunks = out.split([xs[s].shape[1] for s in active], dim=1)
        new_xs = [None] * len(xs)
        for s, inp, chunk in zip(active, inputs, chunks):
            new_xs[s] = layers[s].finish(xs[s], chunk, inp[3], conds[s])  # (B, Ns, W_s)
        return new_xs, new_kv


def _to_weight_dtype(x: torch.Tensor | None, stack: GemmaStack) -> torch.Tensor | None:
    return None if x is None else x.to(stack.layers[0].self_attn.q_proj.weight.dtype)
