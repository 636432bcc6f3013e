"""T-Rex† (Niu et al. 2026, "Tactile-reactive dexterous manipulation"), adapted onto π0.5 and two
vision-based tactile maps while preserving the original framework.

The original (a Qwen3-VL mixture of transformers): three experts share joint attention per layer
(latent = vision + language, action, tactile). Tactile tokens: (1) a frozen temporal VQ-VAE over
16-frame 6-D force windows -> code tokens, (2) the force values Linear(6 -> W), one token per
finger, (3) a deformation-map encoder (ResNet-18 stem + layers 1-3 on the 1-channel map ->
[128, 15, 15] -> MLP) -> one token per finger. Cascaded flow matching: 10 Euler steps in all, the
action expert integrates t from 1 to 0.4, the tactile expert finishes 0.4 -> 0 with its own head.
Loss: the action expert's flow MSE over the full t range + the tactile expert's flow MSE for t in
[0, 0.4] from a no-grad partial rollout + an optional future-visual cosine term (weight 0.5);
tactile inputs are zeroed with probability 0.1.

Adaptation (README interpretations table):
- the three experts are π0.5's VLM and action expert plus a third Gemma stream of the action
  expert's shape for the tactile tokens (`PaliGemmaWithExpert.forward_streams`), time-conditioned
  by the same adaRMS condition; by default it starts as a copy of the action expert.
- force -> per-finger pseudo-wrench (`forcevla/pseudo_wrench.py`); windows of it feed the window
  tokenizer (linear by default, VQ-VAE as a switch); the normal map -> the deformation encoder, and a
  parallel 2-channel encoder of the same shape for the shear map. Per finger: [window token(s),
  force token, normal token, shear token]; left finger first.
- attention: the tactile tokens form a block after the prefix (they see the prefix and each other;
  the prefix does not see them); the action tokens see the prefix and the tactile tokens. After the
  split the action tokens are processed by the tactile expert's weights (appended to its stream)
  and read out by `tactile_out_proj`; the action embedding `action_in_proj` and the time MLP are
  shared.
- the tactile expert's training point: t2 = 0.4 * t of the caller's draw; "rollout" integrates the
  training noise with the action expert (no grad, cached prefix) from 1 to 0.4 and trains the
  straight flow from that x̂(0.4) to the data (x_t2 = (t2/0.4) x̂ + (1 - t2/0.4) a, u = (x̂ - a)/0.4).
- the tactile-expert pass reuses the prefix keys/values of the action-expert pass (with gradient),
  so a training step runs the VLM once.
- flare: learned future tokens in the action block; their pooled output predicts the pooled
  SigLIP features (stop-gradient, the live tower) of the future view; weight 0.5; off by default.

Legend: B batch, H horizon, A padded action dims, Np prefix tokens, Nt tactile tokens, S fingers,
L window, W = W_exp the expert width.
"""

from __future__ import annotations

import timm
import torch
import torch.nn.functional as F
from torch import nn

from tau import sensors
from tau.backbone.attention import make_attention_mask, position_ids_from_pad, suffix_attention_mask
from tau.backbone.flow import euler_times, flow_matching_loss, make_noisy_actions
from tau.backbone.gemma import GemmaExpertWrapper
from tau.models.forcevla import vla_ops
from tau.models.forcevla.modeling import check_tactile
from tau.models.forcevla.pseudo_wrench import WRENCH_DIM, pseudo_wrench
from tau.models.pi05 import Pi05
from tau.models.trex.configuration import TRexConfig
from tau.models.trex.vqvae import load_vqvae

SPLIT_TOL = 1e-6  # Euler times are floats: t <= split + tol belongs to the tactile expert


def conv_out(size: int, kernel: int, stride: int, pad: int) -> int:
    return (size + 2 * pad - kernel) // stride + 1


class DeformationEncoder(nn.Module):
    """ResNet-18 stem + layers 1-3 (timm, random init) -> 1x1 conv to `channels` -> flatten -> MLP -> one token."""

    def __init__(self, in_chans: int, channels: int, image_size: int, width: int) -> None:
        super().__init__()
        net = timm.create_model("resnet18", pretrained=False, num_classes=0, in_chans=in_chans)
        self.stem = nn.Sequential(net.conv1, net.bn1, net.act1, net.maxpool)
        self.layer1, self.layer2, self.layer3 = net.layer1, net.layer2, net.layer3
        self.reduce = nn.Conv2d(self.layer3[-1].conv2.out_channels, channels, 1)
        side = image_size
        for k, s, p in ((7, 2, 3), (3, 2, 1), (3, 2, 1), (3, 2, 1)):  # conv1, maxpool, layer2, layer3
            side = conv_out(side, k, s, p)
        self.mlp = nn.Sequential(nn.Linear(channels * side * side, width), nn.GELU(), nn.Linear(width, width))

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        """(B, C, R, R) -> (B, W); at R = 240 the map before the MLP is [128, 15, 15] as in the paper."""
        x = self.layer3(self.layer2(self.layer1(self.stem(maps))))
        return self.mlp(self.reduce(x).flatten(1))


class TactileTokenizer(nn.Module):
    """Per finger: window token(s), force token, normal-map token, shear-map token -> (B, S * (K + 3), W)."""

    def __init__(self, cfg: TRexConfig, width: int, image_size: int) -> None:
        super().__init__()
        self.config = cfg
        self.normal_encoder = DeformationEncoder(1, cfg.deformation_channels, image_size, width)
        self.shear_encoder = DeformationEncoder(2, cfg.deformation_channels, image_size, width)
        self.force_proj = nn.Linear(WRENCH_DIM, width)  # T-Rex: force values Linear(6 -> W)
        if cfg.tokenizer == "linear":
            self.window_proj = nn.Linear(cfg.window * WRENCH_DIM, width)
        else:
            self.vqvae = load_vqvae(cfg.vqvae_path)  # frozen
            if self.vqvae.cfg.window != cfg.window:
                raise ValueError(f"{cfg.vqvae_path}: VQ-VAE window {self.vqvae.cfg.window} != trex.window {cfg.window}")
            self.code_proj = nn.Linear(self.vqvae.cfg.code_dim, width)

    @property
    def tokens_per_finger(self) -> int:
        return (1 if self.config.tokenizer == "linear" else self.vqvae.cfg.num_tokens) + 3

    def window_tokens(self, windows: torch.Tensor) -> torch.Tensor:
        """windows (B', L, 6) -> (B', K, W)."""
        if self.config.tokenizer == "linear":
            return self.window_proj(windows.flatten(1))[:, None]
        with torch.no_grad():
            codes, _ = self.vqvae.quantize(self.vqvae.encode(windows.float()))  # (B', K, C) frozen code vectors
        return self.code_proj(codes.to(self.code_proj.weight.dtype))

    def forward(self, maps: torch.Tensor, window_maps: torch.Tensor) -> torch.Tensor:
        """maps (B, S, C, R, R) at t; window_maps (B, L, S, C, R, R) ending at t -> tokens (B, Nt, W)
        (S, C = `tau.sensors.NUM_SENSORS`, `NUM_CHANNELS`)."""
        b = maps.shape[0]
        wrench = pseudo_wrench(window_maps, self.config.torsion_about).to(maps.dtype)  # (B, L, 2, 6)
        fingers = maps.flatten(0, 1)  # (B*S, C, R, R): one encoder for every finger
        tokens = [
            self.window_tokens(wrench.transpose(1, 2).flatten(0, 1)),  # (B*2, K, W)
            self.force_proj(wrench[:, -1].flatten(0, 1))[:, None],  # (B*2, 1, W)
            self.normal_encoder(fingers[:, :1])[:, None],  # (B*2, 1, W)
            self.shear_encoder(fingers[:, 1:])[:, None],  # (B*2, 1, W)
        ]
        return torch.cat(tokens, dim=1).unflatten(0, (b, sensors.NUM_SENSORS)).flatten(1, 2)  # (B, 2*(K+3), W)


def _block_masks(n: int, b: int, device) -> tuple[torch.Tensor, torch.Tensor]:
    """pad ones (B, n) and ar [1, 0, ...] (B, n): a block after everything before it."""
    pad = torch.ones(b, n, dtype=torch.bool, device=device)
    ar = torch.zeros_like(pad)
    ar[:, 0] = True
    return pad, ar


class TRexModel(Pi05):
    """π0.5 + a tactile expert stream in the joint attention + cascaded flow matching."""

    config_class = TRexConfig
    name = "trex"
    linked_fields = ("backbone", "cameras")
    training_only = ("flare_head",)  # the flare prediction head (flare=true); its future tokens stay

    def __init__(self, config: TRexConfig, *, training: bool = True) -> None:
        super().__init__(config, training=training)
        bcfg = self.backbone.config
        w = bcfg.expert.width
        self.tactile_tokenizer = TactileTokenizer(config, w, bcfg.image_size)
        self.tactile_expert = GemmaExpertWrapper(bcfg.expert, cond_dim=w)  # same heads / head_dim: joint attention
        if config.expert_init == "copy":
            self.tactile_expert.load_state_dict(self.backbone.paligemma_with_expert.gemma_expert.state_dict())
        self.tactile_out_proj = nn.Linear(w, bcfg.max_action_dim)  # the tactile expert's own head
        if config.flare:
            self.flare_queries = nn.Parameter(torch.randn(config.flare_tokens, w) * 0.02)
            self.flare_head = nn.Linear(w, bcfg.vision.width) if training else None

    @property
    def batch_keys(self) -> tuple[str, ...]:
        keys = [*super().batch_keys, "tactile"]
        if self.config.window > 1:
            keys.append("tactile_history")
        if self.config.flare and self.flare_head is not None:
            keys += ["future_images", "future_is_pad"]
        return tuple(keys)

    @property
    def streams(self) -> list:
        pwe = self.backbone.paligemma_with_expert
        return [pwe.paligemma.model.language_model, self.tactile_expert.model, pwe.gemma_expert.model]

    # ------------------------------------------------------------------ tactile tokens
    def tactile_tokens(self, batch: dict, drop: bool) -> torch.Tensor:
        """(B, Nt, W); with `drop`, each sample's tactile inputs are zeroed with probability tactile_dropout."""
        maps = batch["tactile"]
        check_tactile(maps)
        if self.config.window == 1:
            window = maps[:, None]  # (B, 1, S, C, R, R)
        else:
            window = batch["tactile_history"]
            if window.ndim != 6 or window.shape[1] != self.config.window:
                s, c = sensors.NUM_SENSORS, sensors.NUM_CHANNELS
                raise ValueError(
                    f"tactile_history must be (B, window={self.config.window}, {s}, {c}, R, R) ending at t; "
                    f"got {tuple(window.shape)}"
                )
        if drop and self.config.tactile_dropout > 0:
            keep = (torch.rand(maps.shape[0], device=maps.device) >= self.config.tactile_dropout).to(maps.dtype)
            maps, window = maps * keep.view(-1, 1, 1, 1, 1), window * keep.view(-1, 1, 1, 1, 1, 1)
        return self.tactile_tokenizer(maps, window)

    # ------------------------------------------------------------------ expert passes
    def _suffix(self, z: torch.Tensor, x_t: torch.Tensor, time: torch.Tensor, phase: int):
        """Query tokens after the prefix, in sequence order [tactile ; actions (; flare)].

        phase 1: tactile tokens in the tactile stream, actions (+ flare tokens) in the action stream;
        phase 2: tactile tokens and actions both in the tactile stream. Returns the per-stream inputs
        for [VLM, tactile, action], their pad and ar masks (B, Ns) and the adaRMS condition.
        """
        suffix = self.backbone.embed_suffix(x_t, time)  # action_in_proj(x_t), cond
        act = suffix.embs  # (B, H, W)
        b, dev = act.shape[0], act.device
        if phase == 1 and self.config.flare:
            act = torch.cat([act, self.flare_queries.to(act.dtype).expand(b, -1, -1)], dim=1)  # same block
        z_pad, z_ar = _block_masks(z.shape[1], b, dev)
        a_pad, a_ar = _block_masks(act.shape[1], b, dev)
        xs = [None, z, act] if phase == 1 else [None, torch.cat([z, act], dim=1), None]
        return xs, torch.cat([z_pad, a_pad], dim=1), torch.cat([z_ar, a_ar], dim=1), suffix.cond

    def _joint_pass(self, prefix, z, x_t, time):
        """[prefix ; tactile ; actions] through the three streams, phase 1, with the per-layer (k, v)."""
        xs, pad, ar, cond = self._suffix(z, x_t, time, phase=1)
        xs[0] = prefix.embs
        pad, ar = torch.cat([prefix.pad_masks, pad], dim=1), torch.cat([prefix.ar_masks, ar], dim=1)
        pwe = self.backbone.paligemma_with_expert
        mask, positions = make_attention_mask(pad, ar), position_ids_from_pad(pad)
        return pwe.forward_streams(xs, [None, cond, cond], mask, positions, fill_cache=True, stacks=self.streams)

    def _cached_pass(self, prefix, cache, z, x_t, time, phase: int) -> list:
        xs, pad, ar, cond = self._suffix(z, x_t, time, phase)
        mask = suffix_attention_mask(prefix.pad_masks, pad, ar)  # (B, Ns, Np + Ns)
        positions = position_ids_from_pad(pad, offset=prefix.pad_masks.sum(dim=1))
        pwe = self.backbone.paligemma_with_expert
        outs, _ = pwe.forward_streams(xs, [None, cond, cond], mask, positions, past_kv=cache, stacks=self.streams)
        return outs

    def _velocity(self, outs: list, n_tactile: int, phase: int) -> torch.Tensor:
        h = self.backbone.config.action_horizon
        if phase == 1:
            return self.backbone.action_out_proj(outs[2][:, :h])  # (B, H, A)
        return self.tactile_out_proj(outs[1][:, n_tactile : n_tactile + h])  # (B, H, A)

    def _cached_velocity(self, prefix, cache, z, x_t: torch.Tensor, t: float) -> torch.Tensor:
        phase = 1 if t > self.config.cascade_split + SPLIT_TOL else 2
        outs = self._cached_pass(prefix, cache, z, x_t, vla_ops.full_time(t, x_t), phase)
        return self._velocity(outs, z.shape[1], phase)

    @torch.no_grad()
    def _partial_rollout(self, prefix, cache, z, noise: torch.Tensor) -> torch.Tensor:
        """The action expert's Euler steps from the noise at t = 1 down to t = cascade_split: x̂ (B, H, A)."""
        bcfg = self.backbone.config
        dt, x = -1.0 / self.config.num_steps, noise
        for t in euler_times(self.config.num_steps)[: self.config.action_expert_steps]:
            x = x + dt * self._cached_velocity(prefix, cache, z, x, t)
            if not bcfg.loss_over_padded_dims:
                x = torch.cat([x[..., : bcfg.action_dim], (t + dt) * noise[..., bcfg.action_dim :]], dim=-1)
        return x

    # ------------------------------------------------------------------ the two verbs
    def compute_loss(self, batch: dict, noise: torch.Tensor | None = None, time: torch.Tensor | None = None) -> dict:
        """il (action expert, full t) + tactile_flow (tactile expert, t <= split) [+ 0.5 flare] = total."""
        bb, bcfg, cfg = self.backbone, self.backbone.config, self.config
        actions = vla_ops.pad_actions(bcfg, batch["actions"])  # (B, H, A)
        noise, time = vla_ops.noise_and_time(tuple(actions.shape), actions.device, actions.dtype, noise, time)
        prefix = bb.embed_prefix(self.observation(batch))
        z = self.tactile_tokens(batch, drop=self.training)  # (B, Nt, W)
        real_dims = None if bcfg.loss_over_padded_dims else bcfg.action_dim
        x_t, target = make_noisy_actions(actions, noise, time)
        outs, joint_kv = self._joint_pass(prefix, z, x_t, time)
        v_t = self._velocity(outs, z.shape[1], phase=1)
        il, il_per_sample = vla_ops.masked_step_mean(flow_matching_loss(target, v_t, real_dims), batch["action_is_pad"])
        out = {"il": il, "il_per_sample": il_per_sample}

        n_p = prefix.embs.shape[1]
        cache = [(k[:, :, :n_p], v[:, :, :n_p]) for k, v in joint_kv]  # the prefix keys/values, with gradient
        t2 = cfg.cascade_split * time  # (B,) in (0, split]
        if cfg.tactile_flow_source == "rollout":
            x_hat = self._partial_rollout(prefix, [(k.detach(), v.detach()) for k, v in cache], z.detach(), noise)
            r = (t2 / cfg.cascade_split)[:, None, None]
            x_t2, target2 = r * x_hat + (1 - r) * actions, (x_hat - actions) / cfg.cascade_split
        else:
            x_t2, target2 = make_noisy_actions(actions, noise, t2)
        outs2 = self._cached_pass(prefix, cache, z, x_t2, t2, phase=2)
        v2 = self._velocity(outs2, z.shape[1], phase=2)
        out["tactile_flow"], _ = vla_ops.masked_step_mean(
            flow_matching_loss(target2, v2, real_dims), batch["action_is_pad"]
        )
        out["total"] = out["il"] + cfg.tactile_loss_weight * out["tactile_flow"]
        if cfg.flare:
            if self.flare_head is None:
                raise RuntimeError(
                    "trex: the flare term needs flare_head, which a model built with training=False lacks"
                )
            out["flare"] = self._flare_loss(batch, outs[2][:, bcfg.action_horizon :])
            out["total"] = out["total"] + cfg.flare_weight * out["flare"]
        return out

    def _flare_loss(self, batch: dict, flare_out: torch.Tensor) -> torch.Tensor:
        """1 - cos(flare_head(pooled future tokens), sg(pooled SigLIP features of the future view)), valid samples."""
        k = self.config.flare_offset_index
        images = batch["future_images"][self.config.flare_view][:, k]  # (B, 3, R, R)
        with torch.no_grad():
            target = self.backbone.vision_features(images).mean(dim=1)  # (B, W_vis)
        pred = self.flare_head(flare_out.mean(dim=1))  # (B, W_vis)
        valid = (~batch["future_is_pad"][:, k]).to(pred.dtype)  # (B,)
        loss = 1 - F.cosine_similarity(pred.float(), target.float(), dim=-1)
        return (loss * valid).sum() / valid.sum().clamp(min=1.0)

    @torch.no_grad()
    def predict_action(self, batch: dict, noise: torch.Tensor | None = None, num_steps: int | None = None):
        """Normalized action chunk (B, H, a): action expert for t > split, tactile expert after."""
        bb, bcfg = self.backbone, self.backbone.config
        prefix = bb.embed_prefix(self.observation(batch))
        cache = bb.fill_prefix_cache(prefix)
        z = self.tactile_tokens(batch, drop=False)
        x = vla_ops.noise_or_draw(self.noise_shape(prefix.embs.shape[0]), prefix.embs.device, prefix.embs.dtype, noise)

        def velocity(x_t: torch.Tensor, t: float) -> torch.Tensor:
            return self._cached_velocity(prefix, cache, z, x_t, t)

        steps = num_steps or self.config.num_steps
        return vla_ops.euler_sample(velocity, x, steps, bcfg.action_dim, not bcfg.loss_over_padded_dims)
