"""ForceVLA† (Yu et al. 2025, "ForceVLA: force-aware MoE for contact-rich manipulation"), adapted
to two vision-based tactile maps while preserving the original framework.

Upstream (`openpi/models/pi0_force.py`): the prefix runs through the VLM as usual; the force is
projected to one token `force_in_proj(wrench)` that does NOT enter the VLM; the LIMoE block
(`moe.py`) fuses concat[prefix_out, force_token] after the VLM; the fused tokens are added to the
action expert's outputs before the action projection:

    v_t = action_out_proj(moe_out[selected] + suffix_out)         (upstream: moe_out[:, -H:])

and the loss is the flow-matching MSE only. Ours: the wrench is the per-sensor pseudo-wrench of
the tactile maps (`pseudo_wrench.py`) or a small CNN per sensor; the fused tokens added to the H
action outputs are, by default, the tactile tokens' fused outputs (their mean, broadcast to the H
steps), because upstream's `[:, -H:]` slice takes the last H fused tokens, which are mostly prompt
padding; `fused_select="upstream_last_h"` restores the slice. The base is π0.5 (see
`ForceVLAConfig.base`; upstream's π0 with `base=pi0 backbone=pi0`). With the fusion output at zero this
model computes exactly its base.

Legend: B batch, H horizon, A padded action dims, Np prefix tokens, T tactile tokens, S sensors,
W_vlm / W_exp the VLM and action-expert widths.
"""

from __future__ import annotations

import torch
from torch import nn

from tau import sensors
from tau.backbone.attention import make_attention_mask, position_ids_from_pad, suffix_attention_mask
from tau.backbone.flow import flow_matching_loss, make_noisy_actions
from tau.models.forcevla import vla_ops
from tau.models.forcevla.configuration import ForceVLAConfig
from tau.models.forcevla.moe import LIMoEBlock
from tau.models.forcevla.pseudo_wrench import WRENCH_DIM, pseudo_wrench
from tau.models.pi05 import Pi05


def check_tactile(tactile: torch.Tensor) -> None:
    s, c = sensors.NUM_SENSORS, sensors.NUM_CHANNELS
    if tactile.ndim != 5 or tactile.shape[1] != s or tactile.shape[2] != c:
        raise ValueError(
            f"tactile must be (B, {s}, {c}, R, R) = {list(sensors.SENSORS)} x {list(sensors.CHANNELS)}; "
            f"got {tuple(tactile.shape)}"
        )


class TactileCNN(nn.Module):
    """ours: three stride-2 convolutions with GELU, global average pool, Linear -> one token."""

    def __init__(self, channels: list[int], out_dim: int) -> None:
        super().__init__()
        layers, c_in = [], sensors.NUM_CHANNELS
        for i, c in enumerate(channels):
            k = 5 if i == 0 else 3
            layers += [nn.Conv2d(c_in, c, k, stride=2, padding=k // 2), nn.GELU()]
            c_in = c
        self.convs = nn.Sequential(*layers)
        self.proj = nn.Linear(c_in, out_dim)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        """(B, 3, R, R) -> (B, out_dim)."""
        return self.proj(self.convs(maps).mean(dim=(-2, -1)))


class ForceTokens(nn.Module):
    """Tactile maps -> the tokens that replace upstream's force token, in the VLM width."""

    def __init__(self, cfg: ForceVLAConfig, width: int) -> None:
        super().__init__()
        self.config = cfg
        if cfg.tactile_encoder == "cnn":
            self.tactile_cnn = nn.ModuleList(TactileCNN(cfg.cnn_channels, width) for _ in range(sensors.NUM_SENSORS))
        elif cfg.wrench_tokens == "joint":
            self.force_in_proj = nn.Linear(sensors.NUM_SENSORS * WRENCH_DIM, width)  # upstream: Linear(6 -> W_vlm)
        else:
            self.force_in_proj = nn.ModuleList(nn.Linear(WRENCH_DIM, width) for _ in range(sensors.NUM_SENSORS))

    def forward(self, tactile: torch.Tensor) -> torch.Tensor:
        """tactile (B, 2, 3, R, R) -> tokens (B, T, W_vlm), T = cfg.num_tactile_tokens."""
        check_tactile(tactile)
        if self.config.tactile_encoder == "cnn":
            return torch.stack([cnn(tactile[:, s]) for s, cnn in enumerate(self.tactile_cnn)], dim=1)  # (B, 2, W)
        wrench = pseudo_wrench(tactile, self.config.torsion_about).to(tactile.dtype)  # (B, 2, 6)
        if self.config.wrench_tokens == "joint":
            return self.force_in_proj(wrench.flatten(1))[:, None]  # (B, 1, W)
        return torch.stack([proj(wrench[:, s]) for s, proj in enumerate(self.force_in_proj)], dim=1)  # (B, 2, W)


class ForceVLAModel(Pi05):
    """π0.5 + tactile tokens fused with the VLM outputs by the LIMoE block, added before action_out_proj."""

    config_class = ForceVLAConfig
    name = "forcevla"
    linked_fields = ("backbone", "cameras")

    @property
    def arch(self) -> str:
        """The base VLA's backbone (`ForceVLAConfig.base`): upstream's π0 or π0.5."""
        return self.config.base

    def __init__(self, config: ForceVLAConfig, *, training: bool = True) -> None:
        super().__init__(config, training=training)
        bcfg = self.backbone.config
        self.force_tokens = ForceTokens(config, bcfg.vlm.width)
        self.limoe = LIMoEBlock(
            width=bcfg.vlm.width,
            num_heads=bcfg.vlm.num_heads,
            out_dim=bcfg.expert.width,
            mlp_dim=bcfg.vlm.width,
            expert_mlp_dim=config.expert_mlp_dim or bcfg.vlm.width,
            num_experts=config.num_experts,
            capacity_factor=config.capacity_factor,
            min_capacity=config.min_expert_capacity,
            max_group_size=config.max_group_size,
            jitter_noise=config.jitter_noise,
            dropout=config.dropout,
            deterministic=config.deterministic_fusion,
        )

    @property
    def batch_keys(self) -> tuple[str, ...]:
        return (*super().batch_keys, "tactile")

    # ------------------------------------------------------------------ fusion
    def fuse(
        self, prefix_out: torch.Tensor, tactile: torch.Tensor, prefix_pad: torch.Tensor
    ) -> tuple[torch.Tensor, dict]:
        """prefix_out (B, Np, W_vlm), tactile maps, prefix_pad (B, Np) True = real token -> the fused tokens
        added to the H expert outputs (B, H, W_exp)."""
        if not self.config.padded_prefix_grad:  # the padded positions' outputs enter, without their gradient
            prefix_out = torch.where(prefix_pad[..., None], prefix_out, prefix_out.detach())
        z = self.force_tokens(tactile).to(prefix_out.dtype)  # (B, T, W_vlm)
        fused, stats = self.limoe(torch.cat([prefix_out, z], dim=1))  # (B, Np + T, W_exp)
        h = self.backbone.config.action_horizon
        if self.config.fused_select == "tactile":
            return fused[:, -z.shape[1] :].mean(dim=1, keepdim=True).expand(-1, h, -1), stats  # (B, H, W_exp)
        if fused.shape[1] < h:
            raise ValueError(f"fused_select=upstream_last_h needs >= H={h} fused tokens, got {fused.shape[1]}")
        return fused[:, -h:], stats  # upstream: moe_out[:, -H:]

    # ------------------------------------------------------------------ the two verbs
    def compute_loss(self, batch: dict, noise: torch.Tensor | None = None, time: torch.Tensor | None = None) -> dict:
        """il (flow-matching MSE over the unpadded steps) = total; "router": statistics, logged only."""
        bb, bcfg = self.backbone, self.backbone.config
        obs = self.observation(batch)
        actions = vla_ops.pad_actions(bcfg, batch["actions"])  # (B, H, A)
        noise, time = vla_ops.noise_and_time(tuple(actions.shape), actions.device, actions.dtype, noise, time)
        x_t, target = make_noisy_actions(actions, noise, time)  # (B, H, A)
        prefix = bb.embed_prefix(obs)
        suffix = bb.embed_suffix(x_t, time, prefix.state)  # π0: [state token ; actions]
        pad = torch.cat([prefix.pad_masks, suffix.pad_masks], dim=1)  # (B, Np + Ns)
        ar = torch.cat([prefix.ar_masks, suffix.ar_masks], dim=1)
        prefix_out, suffix_out, _ = bb.paligemma_with_expert(
            prefix.embs, suffix.embs, make_attention_mask(pad, ar), position_ids_from_pad(pad), suffix.cond
        )
        selected, stats = self.fuse(prefix_out, batch["tactile"], prefix.pad_masks)
        v_t = bb.action_out_proj(selected + suffix_out[:, -bcfg.action_horizon :])  # (B, H, A)
        real_dims = None if bcfg.loss_over_padded_dims else bcfg.action_dim
        il, il_per_sample = vla_ops.masked_step_mean(flow_matching_loss(target, v_t, real_dims), batch["action_is_pad"])
        return {"total": il, "il": il, "il_per_sample": il_per_sample, "router": stats}

    @torch.no_grad()
    def predict_action(self, batch: dict, noise: torch.Tensor | None = None, num_steps: int | None = None):
        """Normalized action chunk (B, H, a): the prefix and the fusion run once, the expert every step."""
        bb, bcfg = self.backbone, self.backbone.config
        prefix = bb.embed_prefix(self.observation(batch))
        prefix_out, _, cache = bb.paligemma_with_expert(
            prefix.embs,
            None,
            make_attention_mask(prefix.pad_masks, prefix.ar_masks),
            position_ids_from_pad(prefix.pad_masks),
            fill_cache=True,
        )
        selected, _ = self.fuse(prefix_out, batch["tactile"], prefix.pad_masks)  # (B, H, W_exp)
        shape = self.noise_shape(prefix.embs.shape[0])
        x = vla_ops.noise_or_draw(shape, prefix.embs.device, prefix.embs.dtype, noise)

        def velocity(x_t: torch.Tensor, t: float) -> torch.Tensor:
            suffix = bb.embed_suffix(x_t, vla_ops.full_time(t, x_t), prefix.state)
            mask = suffix_attention_mask(prefix.pad_masks, suffix.pad_masks, suffix.ar_masks)
            positions = position_ids_from_pad(suffix.pad_masks, offset=prefix.pad_masks.sum(dim=1))
            _, out, _ = bb.paligemma_with_expert(None, suffix.embs, mask, positions, suffix.cond, past_kv=cache)
            return bb.action_out_proj(selected + out[:, -bcfg.action_horizon :])  # (B, H, A)

        steps = num_steps or self.config.num_steps
        return vla_ops.euler_sample(velocity, x, steps, bcfg.action_dim, not bcfg.loss_over_padded_dims)
