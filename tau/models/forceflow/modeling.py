"""ForceFlow† (Zhang et al. 2026, "Learning to feel and act via contact-driven flow matching"),
adapted to two vision-based tactile maps while preserving the original framework.

The original (not a VLA): a rectified-flow 1-D DiT over the action chunk (d_model 384, 6 heads,
depth 12) with cross-attention on image features (two ResNet-18 encoders, wrist and fixed view,
256-D each, 2 history frames) and adaptive LayerNorm on a global condition (pose + gripper
through an MLP to 64 per frame; a 10-step force history through an MLP to 128), a Fourier time
embedding, 20 Euler steps at inference, min-max normalization; each step predicts the actions
plus the next contact forces under one flow loss; the predicted forces are logged, not executed.

Adaptation (each an entry of the README's interpretations table):
- pose + gripper -> the τ sample's proprioception: the 8-D joint state (7 joint positions + gripper
  width) is the global condition's state input, and the flow predicts the data's 8-D action chunk
  (7 joint targets + gripper), the same actions as every Table 1 row; the τ sample carries no pose.
- force -> the per-sensor pseudo-wrench of the tactile maps (`forcevla/pseudo_wrench.py`),
  6 per sensor; the force history -> a history of these summaries (the τ sample has only the
  current frame: a 1-step history unless the batch carries `tactile_history`).
- predicted forces -> the predicted next summary: token h predicts the summary at t+h+1, trained
  where the τ sample has it (h+1 in the future offsets Δk, not past the episode end). Entries
  without data follow x_t = t * noise in training (target 0, outside the loss) and are held on
  that path in sampling, the backbone's rule for padded dims.
- the DiT details the paper leaves open (ours): DiT-style adaLN-Zero on self-attention and MLP,
  Mish in the condition MLPs (Diffusion Policy's choice),
  a plain pre-LN cross-attention, learned positions for action and context tokens, a sinusoidal
  time embedding of 1000 t through an MLP (DiT's TimestepEmbedder), the global condition added
  to the time embedding (DiT's class-label path).
- flow convention: the project's (t = 1 noise, x_t = t noise + (1 - t) x, u = noise - x), so the
  `time` a caller passes means the same for every model; drawn uniformly when not given.
- min-max: the processor quantile-normalizes actions and state; the model maps them affinely to
  the min-max range with the data statistics and maps sampled actions back.

Legend: B batch, H horizon, a action dims, D = a (+ 12 summary dims), F frames, V views (2),
T tactile-history steps, S sensors, C tactile channels (S, C = `tau.sensors.NUM_SENSORS`,
`NUM_CHANNELS`), W d_model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import timm
import torch
from safetensors.torch import load_file
from torch import nn

from datamodules.datamodule import ACTION_KEY, STATE_KEY
from tau import sensors
from tau.backbone.flow import euler_times, sample_time
from tau.models.base import BaseModel
from tau.models.forceflow.configuration import ForceFlowConfig
from tau.models.forcevla import vla_ops
from tau.models.forcevla.modeling import check_tactile
from tau.models.forcevla.pseudo_wrench import WRENCH_DIM, pseudo_wrench

TIME_SCALE = 1000.0  # DiT embeds integer-like timesteps; t in [0, 1] is scaled to [0, 1000]
TIME_FREQ_DIM = 256  # DiT TimestepEmbedder frequency_embedding_size
IMAGENET_MEAN, IMAGENET_STD = (0.485, 0.456, 0.406), (0.229, 0.224, 0.225)  # timm resnet18 default_cfg
MINMAX_EPS = 1e-6


def modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale[:, None]) + shift[:, None]


class TimestepEmbedder(nn.Module):
    """DiT: sinusoid of (1000 t) with max period 10^4, then Linear -> SiLU -> Linear."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(TIME_FREQ_DIM, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = TIME_FREQ_DIM // 2
        freqs = torch.exp(-math.log(10_000.0) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
        args = (t.float() * TIME_SCALE)[:, None] * freqs[None]  # (B, half)
        return self.mlp(torch.cat([args.cos(), args.sin()], dim=-1).to(self.mlp[0].weight.dtype))  # (B, W)


class DiTBlock(nn.Module):
    """adaLN-Zero self-attention and MLP (DiT) around a pre-LN cross-attention on the image context."""

    def __init__(self, width: int, num_heads: int, mlp_ratio: int, dropout: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.self_attn = nn.MultiheadAttention(width, num_heads, dropout=dropout, batch_first=True)
        self.norm_cross = nn.LayerNorm(width, eps=1e-6)
        self.cross_attn = nn.MultiheadAttention(width, num_heads, dropout=dropout, batch_first=True)
        self.norm2 = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.mlp = nn.Sequential(
            nn.Linear(width, mlp_ratio * width), nn.GELU(approximate="tanh"), nn.Linear(mlp_ratio * width, width)
        )
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 6 * width))
        nn.init.zeros_(self.adaLN_modulation[1].weight)  # adaLN-Zero: every block starts as the identity
        nn.init.zeros_(self.adaLN_modulation[1].bias)

    def forward(self, x: torch.Tensor, context: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """x (B, H, W), context (B, N, W), c (B, W)."""
        shift1, scale1, gate1, shift2, scale2, gate2 = self.adaLN_modulation(c).chunk(6, dim=-1)
        h = modulate(self.norm1(x), shift1, scale1)
        x = x + gate1[:, None] * self.self_attn(h, h, h, need_weights=False)[0]
        h = self.norm_cross(x)
        x = x + self.cross_attn(h, context, context, need_weights=False)[0]
        return x + gate2[:, None] * self.mlp(modulate(self.norm2(x), shift2, scale2))


class FinalLayer(nn.Module):
    """DiT final layer: adaLN (shift, scale), Linear to the output dims, zero-initialized."""

    def __init__(self, width: int, out_dim: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False, eps=1e-6)
        self.linear = nn.Linear(width, out_dim)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(width, 2 * width))
        for layer in (self.linear, self.adaLN_modulation[1]):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        shift, scale = self.adaLN_modulation(c).chunk(2, dim=-1)
        return self.linear(modulate(self.norm(x), shift, scale))


class ImageEncoder(nn.Module):
    """One view: a timm ResNet-18 (global-pooled, no head) -> Linear to the feature dim."""

    def __init__(self, name: str, feature_dim: int, weights: str | None) -> None:
        super().__init__()
        self.trunk = timm.create_model(name, pretrained=False, num_classes=0)
        if weights is not None:
            load_trunk_weights(self.trunk, weights)
        self.proj = nn.Linear(self.trunk.num_features, feature_dim)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, R, R) in [-1, 1] -> (B, feature_dim); ImageNet statistics as timm's ResNet-18 expects."""
        x = ((images + 1) / 2 - self.mean) / self.std
        return self.proj(self.trunk(x))


def load_trunk_weights(trunk: nn.Module, path: str) -> None:
    """Local timm weights (safetensors, weights only); the classifier head is not needed."""
    file = Path(path)
    if file.suffix != ".safetensors" or not file.is_file():
        raise FileNotFoundError(f"image_weights={path!r}: expected an existing .safetensors file of timm weights")
    state = {k: v for k, v in load_file(str(file)).items() if not k.startswith("fc.")}
    missing, unexpected = trunk.load_state_dict(state, strict=False)
    if missing or unexpected:
        raise ValueError(f"image_weights={path}: missing keys {missing}, unexpected keys {unexpected}")


class ForceFlowModel(BaseModel):
    """Rectified-flow 1-D DiT over [actions ; next tactile summary] per step."""

    config_class = ForceFlowConfig
    name = "forceflow"
    linked_fields = ("backbone", "summary_offsets")

    def __init__(self, config: ForceFlowConfig, *, training: bool = True) -> None:
        super().__init__(config, training=training)
        cfg = config
        self.summary_steps = (
            self._summary_steps(cfg.summary_offsets, self.action_horizon) if cfg.predict_summary else []
        )
        self.summary_dim = sensors.NUM_SENSORS * WRENCH_DIM  # 12: the pseudo-wrench of both sensors
        self.x_dim = self.action_dim + (self.summary_dim if cfg.predict_summary else 0)
        w = cfg.d_model
        self.image_encoders = nn.ModuleList(
            ImageEncoder(cfg.image_encoder, cfg.image_feature_dim, cfg.image_weights) for _ in cfg.cameras
        )
        self.context_proj = nn.Linear(cfg.image_feature_dim, w)
        self.context_pos = nn.Parameter(torch.zeros(1, len(cfg.cameras) * cfg.obs_frames, w))
        self.state_mlp = nn.Sequential(
            nn.Linear(self.action_dim, cfg.state_feature_dim),
            nn.Mish(),
            nn.Linear(cfg.state_feature_dim, cfg.state_feature_dim),
        )
        self.tactile_mlp = nn.Sequential(
            nn.Linear(cfg.tactile_history * self.summary_dim, cfg.tactile_feature_dim),
            nn.Mish(),
            nn.Linear(cfg.tactile_feature_dim, cfg.tactile_feature_dim),
        )
        self.cond_proj = nn.Linear(cfg.obs_frames * cfg.state_feature_dim + cfg.tactile_feature_dim, w)
        self.time_embedder = TimestepEmbedder(w)
        self.x_proj = nn.Linear(self.x_dim, w)
        self.x_pos = nn.Parameter(torch.zeros(1, self.action_horizon, w))
        self.blocks = nn.ModuleList(DiTBlock(w, cfg.num_heads, cfg.mlp_ratio, cfg.dropout) for _ in range(cfg.depth))
        self.final_layer = FinalLayer(w, self.x_dim)
        nn.init.normal_(self.context_pos, std=0.02)
        nn.init.normal_(self.x_pos, std=0.02)
        # a x_q + b maps quantile- to min-max-normalized values per dim; NaN until the statistics arrive
        for key in ("action", "state"):
            self.register_buffer(f"{key}_scale", torch.full((self.action_dim,), float("nan")))
            self.register_buffer(f"{key}_shift", torch.full((self.action_dim,), float("nan")))

    # ------------------------------------------------------------------ what the policy reads
    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.config.cameras)

    @property
    def image_size(self) -> int:
        return self.config.backbone.image_size

    @property
    def action_horizon(self) -> int:
        return self.config.backbone.action_horizon

    @property
    def action_dim(self) -> int:
        return self.config.backbone.action_dim

    @staticmethod
    def _summary_steps(offsets: list[int], horizon: int) -> list[int]:
        if not offsets or len(set(offsets)) != len(offsets) or min(offsets) < 1 or max(offsets) > horizon:
            raise ValueError(
                f"forceflow.summary_offsets={offsets}: expected distinct offsets in [1, H={horizon}] "
                "(the data's future_offsets)"
            )
        return [o - 1 for o in offsets]  # token h predicts the summary at t + h + 1

    @property
    def batch_keys(self) -> tuple[str, ...]:
        keys = ["images", "state", "task", "tactile", "actions", "action_is_pad"]  # task: the batch size only
        if self.config.predict_summary:
            keys += ["future_tactile", "future_is_pad"]
        if self.config.obs_frames > 1:
            keys += ["image_history", "state_history"]
        if self.config.tactile_history > 1:
            keys += ["tactile_history"]
        return tuple(keys)

    def noise_shape(self, batch_size: int) -> tuple[int, int, int]:
        return (batch_size, self.action_horizon, self.x_dim)

    def sample_noise_and_time(self, batch_size: int, generator: torch.Generator):
        """ε ~ N(0, I) (B, H, D) and t (B,): uniform (rectified flow) or Beta(1.5, 1), from `generator`."""
        device = generator.device
        noise = torch.randn(self.noise_shape(batch_size), generator=generator, device=device)
        if self.config.time_sampling == "uniform":
            return noise, torch.rand(batch_size, generator=generator, device=device)
        return noise, sample_time(batch_size, device, generator=generator)

    # ------------------------------------------------------------------ normalization
    def set_data_stats(self, stats: Mapping[str, Any]) -> None:
        """The quantile-to-min-max maps from the training data's statistics (`tau.module.data_stats`):
        q01/q99 of the processor's normalization (`norm_stats`) and the per-dim min/max (`minmax`)."""
        if self.config.normalization == "quantile":
            return
        norm, minmax = stats.get("norm_stats"), stats.get("minmax")
        if not norm or not minmax:
            raise ValueError(
                "ForceFlow† min-max normalization needs stats['norm_stats'] (q01/q99) and stats['minmax'] "
                f"(per-dim min/max of state and action); got keys {sorted(stats)} (or set normalization=quantile)"
            )
        for key, name in ((ACTION_KEY, "action"), (STATE_KEY, "state")):
            s = {q: norm["stats"][key][q] for q in ("q01", "q99")} | {q: minmax[key][q] for q in ("min", "max")}
            s = {q: torch.as_tensor(v, dtype=torch.float32).reshape(-1) for q, v in s.items()}
            if any(v.shape != (self.action_dim,) for v in s.values()):
                raise ValueError(f"stats for {key!r}: min/max/q01/q99 must have {self.action_dim} dims each")
            if not all(torch.isfinite(v).all() for v in s.values()):
                raise ValueError(f"stats for {key!r}: non-finite min/max/q01/q99")
            # x = (x_q + 1)/2 (q99 - q01 + eps) + q01;  x_m = 2 (x - min)/(max - min + eps_m) - 1
            span_q, span_m = s["q99"] - s["q01"] + float(norm["eps"]), s["max"] - s["min"] + MINMAX_EPS
            getattr(self, f"{name}_scale").copy_(span_q / span_m)
            getattr(self, f"{name}_shift").copy_((span_q + 2 * (s["q01"] - s["min"])) / span_m - 1)

    def _to_model(self, x: torch.Tensor, name: str) -> torch.Tensor:
        if self.config.normalization == "quantile":
            return x
        scale, shift = getattr(self, f"{name}_scale"), getattr(self, f"{name}_shift")
        if torch.isnan(scale).any():
            raise RuntimeError(
                "ForceFlow† min-max normalization needs the data statistics: call set_data_stats(stats) "
                "(or set normalization=quantile)"
            )
        return x * scale + shift

    def _to_processor(self, x: torch.Tensor) -> torch.Tensor:
        if self.config.normalization == "quantile":
            return x
        return (x - self.action_shift) / self.action_scale

    # ------------------------------------------------------------------ condition and context
    def _frames(self, batch: dict) -> tuple[list[torch.Tensor], torch.Tensor]:
        """Per view (B, F, 3, R, R) and the states (B, F, a), oldest first."""
        f = self.config.obs_frames
        if f == 1:
            return [batch["images"][c][:, None] for c in self.config.cameras], batch["state"][:, None]
        views = [_check_history(batch["image_history"][c], f, f"image_history[{c!r}]") for c in self.config.cameras]
        return views, _check_history(batch["state_history"], f, "state_history")

    def _tactile_history(self, batch: dict) -> torch.Tensor:
        """(B, T, 12): the pseudo-wrench of both sensors at the last T steps."""
        if self.config.tactile_history == 1:
            check_tactile(batch["tactile"])
            maps = batch["tactile"][:, None]  # (B, 1, S, C, R, R)
        else:
            maps = _check_history(batch["tactile_history"], self.config.tactile_history, "tactile_history")
        return pseudo_wrench(maps, self.config.torsion_about).flatten(2)  # (B, T, 12)

    def encode(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """-> cross-attention context (B, V*F, W) and the global condition (B, W)."""
        views, states = self._frames(batch)
        feats = [enc(v.flatten(0, 1)).unflatten(0, v.shape[:2]) for enc, v in zip(self.image_encoders, views)]
        context = self.context_proj(torch.cat(feats, dim=1)) + self.context_pos  # (B, V*F, W)
        state_feat = self.state_mlp(self._to_model(states, "state")).flatten(1)  # (B, F*64)
        tactile_feat = self.tactile_mlp(self._tactile_history(batch).flatten(1).to(state_feat.dtype))  # (B, 128)
        return context, self.cond_proj(torch.cat([state_feat, tactile_feat], dim=-1))  # (B, W)

    def velocity(self, x_t: torch.Tensor, time: torch.Tensor, context: torch.Tensor, cond: torch.Tensor):
        """x_t (B, H, D), time (B,) -> v (B, H, D)."""
        c = self.time_embedder(time) + cond  # (B, W)
        h = self.x_proj(x_t) + self.x_pos
        for block in self.blocks:
            h = block(h, context, c)
        return self.final_layer(h, c)

    # ------------------------------------------------------------------ targets
    def targets(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B, H, D) in the model's units and the loss mask (B, H, D) (1 where the data has a target)."""
        actions = batch["actions"]
        if actions.ndim != 3 or actions.shape[1:] != (self.action_horizon, self.action_dim):
            raise ValueError(
                f"actions must be (B, {self.action_horizon}, {self.action_dim}), got {tuple(actions.shape)}"
            )
        x = self._to_model(actions, "action")
        mask = (~batch["action_is_pad"])[..., None].expand_as(x).to(x.dtype)  # (B, H, a)
        if not self.config.predict_summary:
            return x, mask
        future = batch["future_tactile"]  # (B, K, S, C, R, R)
        if future.ndim != 6 or future.shape[1] != len(self.summary_steps):
            s, c = sensors.NUM_SENSORS, sensors.NUM_CHANNELS
            raise ValueError(
                f"future_tactile must be (B, K={len(self.summary_steps)}, {s}, {c}, R, R) for summary_offsets="
                f"{self.config.summary_offsets}; got {tuple(future.shape)}"
            )
        b = x.shape[0]
        summary = x.new_zeros(b, self.action_horizon, self.summary_dim)
        summary_mask = x.new_zeros(b, self.action_horizon, self.summary_dim)
        wrench = pseudo_wrench(future, self.config.torsion_about).flatten(2).to(x.dtype)  # (B, K, 12)
        summary[:, self.summary_steps] = wrench
        summary_mask[:, self.summary_steps] = (~batch["future_is_pad"])[..., None].to(x.dtype).expand_as(wrench)
        return torch.cat([x, summary], dim=-1), torch.cat([mask, summary_mask], dim=-1)

    # ------------------------------------------------------------------ the two verbs
    def compute_loss(self, batch: dict, noise: torch.Tensor | None = None, time: torch.Tensor | None = None) -> dict:
        """One flow loss over actions and the supervised summary entries (il = total) + diagnostics."""
        x, mask = self.targets(batch)
        b = x.shape[0]
        if time is None and self.config.time_sampling == "uniform":
            time = torch.rand(b, device=x.device).to(x.dtype)
        elif time is None:
            time = sample_time(b, x.device).to(x.dtype)
        noise, time = vla_ops.noise_and_time(self.noise_shape(b), x.device, x.dtype, noise, time)
        t = time[:, None, None]
        x_t = t * noise + (1 - t) * x  # entries without a target have x = 0: x_t = t * noise
        context, cond = self.encode(batch)
        v_t = self.velocity(x_t, time, context, cond)
        sq = (v_t.float() - (noise - x).float()).pow(2) * mask  # (B, H, D)
        per_sample = sq.flatten(1).sum(1) / mask.flatten(1).sum(1).clamp(min=1.0)  # (B,)
        out = {"il": sq.sum() / mask.sum().clamp(min=1.0), "il_per_sample": per_sample.detach()}
        out["total"] = out["il"]
        with torch.no_grad():
            a = self.action_dim
            out["flow/actions"] = (sq[..., :a].sum() / mask[..., :a].sum().clamp(min=1.0)).detach()
            if self.config.predict_summary:
                m = mask[..., a:]
                out["flow/summary"] = sq[..., a:].sum() / m.sum().clamp(min=1.0)
                x0_hat = x_t - t * v_t  # the model's one-step data estimate at this t
                out["summary/x0_mse"] = ((x0_hat[..., a:] - x[..., a:]).pow(2) * m).sum() / m.sum().clamp(min=1.0)
        return out

    @torch.no_grad()
    def sample(self, batch: dict, noise: torch.Tensor | None = None, num_steps: int | None = None) -> dict:
        """{"actions": (B, H, a) processor-normalized, "summary": (B, H, 12) predicted next summaries or None}."""
        context, cond = self.encode(batch)
        b = context.shape[0]
        x = vla_ops.noise_or_draw(self.noise_shape(b), context.device, context.dtype, noise)
        hold = torch.ones_like(x[:1])  # (1, H, D): 1 where the entry is integrated, 0 where held at t * noise
        if self.config.predict_summary:
            hold[..., self.action_dim :] = 0
            hold[:, self.summary_steps, self.action_dim :] = 1
        x0 = x.clone()
        steps = num_steps or self.config.num_steps
        dt = -1.0 / steps
        for t in euler_times(steps):
            x = x + dt * self.velocity(x, vla_ops.full_time(t, x), context, cond)
            x = hold * x + (1 - hold) * (t + dt) * x0
        actions = self._to_processor(x[..., : self.action_dim])
        summary = x[..., self.action_dim :] if self.config.predict_summary else None
        return {"actions": actions, "summary": summary}

    @torch.no_grad()
    def predict_action(self, batch: dict, noise: torch.Tensor | None = None, num_steps: int | None = None):
        """Normalized action chunk (B, H, a) in the processor's (quantile) units; the summary is not executed."""
        return self.sample(batch, noise=noise, num_steps=num_steps)["actions"]


def _check_history(x: torch.Tensor, steps: int, name: str) -> torch.Tensor:
    if x.ndim < 3 or x.shape[1] != steps:
        raise ValueError(f"batch[{name}] must have {steps} steps on dim 1 (oldest first), got {tuple(x.shape)}")
    return x
