"""JEPA-style predictive self-supervised branch (τ paper, Sec. 3.1 Eqs. 3-5 and Sec. 3.2 Eqs. 8-10).

    Z_action          = E_act(vec(a[t:t+H]))                        (Eq. 4, MLP with two linear layers)
    {Δẑ(t+Δk)}_k      = P(Z_touch, Z_action)                         (Eq. 3, MLP with three linear layers + GELU)
    z(t+Δk)           = E_vis(I(t+Δk))                               (Eq. 5, the backbone's vision encoder)
    Δz = sg(z(t+Δk) - z(t))
    w(t+Δk)           = mean_{i∈{L,R}} clip(‖T_i(t+Δk) - T_i(t)‖ / (c̄ + δ), w_min, w_max)   (Eq. 8)
    L_SSL             = Σ_k w_k (1 - cos(Δẑ_k, Δz_k)) / (Σ_k w_k + δ)                       (Eq. 9)

The branch runs only in training; inference never calls it (`TauModel.predict_action`).

Choices where the paper is silent (each is a field of `SSLConfig`; README "Interpretations"):
- P's output: "delta" (default) = P outputs the change Δẑ(t+Δk) itself: the introduction says the
  predictor "forecasts the resulting change in future visual features", and Sec. 3.2 supervises
  "future visual feature changes relative to the current observation" "instead of directly
  supervising absolute visual features". "absolute" = Eq. 3 read literally: P outputs ẑ(t+Δk) and
  Δẑ = ẑ(t+Δk) - z(t); as P never sees z(t) (only touch and actions), this asks touch and actions to
  regress the current visual latent as well.
- visual latent: SigLIP patch features average-pooled onto a `latent_grid` x `latent_grid` grid of
  cells (default 1 = one vector per image, pooled over all patches; latent_grid = patches per side
  = per-token targets). The cosine is taken per cell and averaged over cells.
- target encoder: "frozen" (default) = a frozen copy of the initial vision tower, so the targets of
  a data set are fixed and can be cached; "online" = the backbone's current vision tower under
  stop-gradient.
- action tokens: E_act emits `num_action_tokens` tokens of the language-model width (default 1).
- fusion before P: "pool_concat" (default) mean-pools the tactile tokens of each sensor (2 vectors)
  and concatenates them with the action tokens into one vector; "flatten" concatenates every
  tactile token (only sensible with tactile.token_pooling=mean or tiny models).
- dual view: "separate" (default) gives each view its own cosine term and averages the views;
  "concat" concatenates both views' latents into one vector per cell before the cosine.
- ‖·‖ in Eq. 8 is `tau.sensors.tactile_change_norm` (RMS over the CxHxW map, i.e. ‖·‖₂/sqrt(numel));
  c̄ is computed with the same function on the same maps (the training split, normalized and
  resized as the model sees them: datamodules.cbar), so the ratio is the paper's ratio and its
  mean over the training set is 1 whatever the tactile resolution.
- c̄: "pooled" (default, one scalar for all offsets, as the paper writes c̄) or "per_offset".
- offsets past the episode end get w = 0 (they leave numerator and denominator); a sample with no
  valid offset contributes nothing, and the batch loss is the mean over samples with >= 1 valid offset.

Legend: B batch, K offsets, V supervision views, G cells (latent_grid^2), D vision width,
W language-model width, H horizon, A action dim.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from tau import sensors
from tau.backbone import run_vision_tower
from tau.sensors import tactile_change_norm

VIEWS = {"wrist": ("wrist",), "front": ("front",), "dual": ("front", "wrist")}
TARGET_ENCODERS = ("frozen", "online")
FUSIONS = ("pool_concat", "flatten")
VIEW_COMBINES = ("separate", "concat")
CBAR_MODES = ("pooled", "per_offset")
PREDICTS = ("delta", "absolute")


@dataclass
class SSLConfig:
    """Args (the ablations "w/o SSL" and "w/o Action Seq." are `TauConfig.ablation`):
    view: supervision view, "wrist" | "front" | "dual" (paper Table 1 rows τ-Wrist/Front/DualView).
    weight: λ in L_total = L_IL + λ L_SSL (paper: 0.3, Eq. 10).
    offsets: Δk in frames at the data rate (10 Hz); each must lie inside the action horizon.
    w_min, w_max: weight clipping (paper: 0.2 and 5.0, Eq. 8). delta: δ (paper: 1e-6).
    predict: what P outputs, "delta" (Δẑ) | "absolute" (ẑ, then Δẑ = ẑ - z(t)); see the module docstring.
    The others (ours; README "Interpretations"): num_action_tokens, action_encoder_hidden,
    predictor_hidden (None = the language-model width), latent_grid, target_encoder, cache_targets,
    fusion, view_combine, cbar_mode.
    """

    view: str = "wrist"
    weight: float = 0.3
    offsets: list[int] = field(default_factory=lambda: [3, 6, 9])
    w_min: float = 0.2
    w_max: float = 5.0
    delta: float = 1e-6
    predict: str = "delta"
    num_action_tokens: int = 1
    action_encoder_hidden: int | None = None  # None = the language-model width
    predictor_hidden: int | None = None  # None = the language-model width
    latent_grid: int = 1
    target_encoder: str = "frozen"
    cache_targets: bool = False
    fusion: str = "pool_concat"
    view_combine: str = "separate"
    cbar_mode: str = "pooled"

    def __post_init__(self) -> None:
        _check_choice("ssl.view", self.view, tuple(VIEWS))
        _check_choice("ssl.target_encoder", self.target_encoder, TARGET_ENCODERS)
        _check_choice("ssl.fusion", self.fusion, FUSIONS)
        _check_choice("ssl.view_combine", self.view_combine, VIEW_COMBINES)
        _check_choice("ssl.cbar_mode", self.cbar_mode, CBAR_MODES)
        _check_choice("ssl.predict", self.predict, PREDICTS)
        self.offsets = list(self.offsets)
        if not self.offsets or any(int(o) < 1 for o in self.offsets) or len(set(self.offsets)) != len(self.offsets):
            raise ValueError(f"ssl.offsets={self.offsets}: expected distinct integers >= 1")
        if not 0 < self.w_min <= self.w_max:
            raise ValueError(f"ssl.w_min={self.w_min}, ssl.w_max={self.w_max}: expected 0 < w_min <= w_max")
        for name in ("num_action_tokens", "action_encoder_hidden", "predictor_hidden", "latent_grid"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"ssl.{name}={getattr(self, name)}: expected >= 1")
        if self.cache_targets and self.target_encoder != "frozen":
            raise ValueError(
                "ssl.cache_targets=true needs ssl.target_encoder=frozen (online targets change every step)"
            )

    @property
    def target_cameras(self) -> tuple[str, ...]:
        return VIEWS[self.view]


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name}={value!r}: expected one of {choices}")


# ----------------------------------------------------------------------------------- pure functions
def ssl_weights(
    tactile: torch.Tensor,  # (B, S, C, R, R) at t
    future_tactile: torch.Tensor,  # (B, K, S, C, R, R) at t+Δk
    future_is_pad: torch.Tensor,  # (B, K) bool
    cbar: torch.Tensor,  # (K,) or () training-set scale of the tactile change
    w_min: float = 0.2,
    w_max: float = 5.0,
    delta: float = 1e-6,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 8. Returns (w (B, K) with 0 at padded offsets, unclipped ratio (B, K, S) for diagnostics)."""
    change = tactile_change_norm(future_tactile, tactile.unsqueeze(1))  # (B, K, S)
    ratio = change / (cbar.reshape(1, -1, 1) + delta)  # (B, K, S)
    w = ratio.clamp(w_min, w_max).mean(dim=-1)  # (B, K): mean over the two sensors
    return w.masked_fill(future_is_pad, 0.0), ratio


def ssl_loss(
    delta_pred: torch.Tensor,  # (B, K, V, G, D) Δẑ
    delta_target: torch.Tensor,  # (B, K, V, G, D) Δz (already detached)
    w: torch.Tensor,  # (B, K), 0 at padded offsets
    delta: float = 1e-6,
    view_combine: str = "separate",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 9. Returns (batch loss (), per-offset cosine loss 1 - cos (B, K))."""
    if view_combine == "concat":
        delta_pred = delta_pred.movedim(2, -2).flatten(-2)  # (B, K, G, V*D)
        delta_target = delta_target.movedim(2, -2).flatten(-2)
        cos = F.cosine_similarity(delta_pred, delta_target, dim=-1, eps=1e-8)  # (B, K, G)
    else:
        cos = F.cosine_similarity(delta_pred, delta_target, dim=-1, eps=1e-8).flatten(2)  # (B, K, V*G)
    cos_loss = 1.0 - cos.mean(dim=-1)  # (B, K)
    per_sample = (w * cos_loss).sum(dim=1) / (w.sum(dim=1) + delta)  # (B,)
    has_valid = (w > 0).any(dim=1)  # (B,)
    loss = per_sample[has_valid].sum() / has_valid.sum().clamp(min=1)
    return loss, cos_loss


def pool_to_grid(features: torch.Tensor, grid: int) -> torch.Tensor:
    """Patch features (B, N, D) of a square patch grid -> cell latents (B, grid*grid, D)."""
    b, n, d = features.shape
    side = math.isqrt(n)
    if side * side != n:
        raise ValueError(f"vision features have {n} patches; expected a square patch grid")
    if grid > side or side % grid:
        raise ValueError(f"ssl.latent_grid={grid} must divide the patch grid side {side}")
    maps = features.transpose(1, 2).reshape(b, d, side, side)  # (B, D, side, side)
    cells = F.adaptive_avg_pool2d(maps, grid)  # (B, D, grid, grid)
    return cells.flatten(2).transpose(1, 2)  # (B, G, D)


# ----------------------------------------------------------------------------------- modules
class ActionEncoder(nn.Module):
    """E_act (Eq. 4): two linear layers on vec(a[t:t+H]) -> num_action_tokens tokens of width W."""

    def __init__(self, horizon: int, action_dim: int, hidden: int, width: int, num_tokens: int) -> None:
        super().__init__()
        self.num_tokens, self.width = num_tokens, width
        self.fc1 = nn.Linear(horizon * action_dim, hidden)
        self.fc2 = nn.Linear(hidden, num_tokens * width)

    def forward(self, actions: torch.Tensor) -> torch.Tensor:
        """actions (B, H, A) -> Z_action (B, num_tokens, W)."""
        h = F.gelu(self.fc1(actions.flatten(1)))  # (B, hidden)
        return self.fc2(h).unflatten(1, (self.num_tokens, self.width))


class Predictor(nn.Module):
    """P (Eq. 3): three linear layers with GELU, predicting Δẑ(t+Δk) (or ẑ) for all K offsets at once."""

    def __init__(self, in_dim: int, hidden: int, num_offsets: int, num_views: int, cells: int, latent_dim: int) -> None:
        super().__init__()
        self.out_shape = (num_offsets, num_views, cells, latent_dim)
        self.fc1 = nn.Linear(in_dim, hidden)
        self.fc2 = nn.Linear(hidden, hidden)
        self.fc3 = nn.Linear(hidden, math.prod(self.out_shape))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, in_dim) -> (B, K, V, G, D)."""
        h = F.gelu(self.fc2(F.gelu(self.fc1(x))))
        return self.fc3(h).unflatten(1, self.out_shape)


class PredictiveBranch(nn.Module):
    """Action encoder + predictor + target encoder; computes L_SSL and its diagnostics.

    use_action_tokens: False = the "w/o Action Seq." ablation (E_act is not built; P sees touch only).
    """

    def __init__(
        self,
        cfg: SSLConfig,
        vision_tower: nn.Module,
        vision_features_fn,
        *,
        horizon: int,
        action_dim: int,
        vlm_width: int,
        vision_width: int,
        tactile_tokens_per_sensor: int,
        use_action_tokens: bool = True,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        act_hidden = cfg.action_encoder_hidden or vlm_width
        pred_hidden = cfg.predictor_hidden or vlm_width
        self.action_encoder = (
            ActionEncoder(horizon, action_dim, act_hidden, vlm_width, cfg.num_action_tokens)
            if use_action_tokens
            else None
        )
        per_sensor = vlm_width if cfg.fusion == "pool_concat" else tactile_tokens_per_sensor * vlm_width
        tactile_in = sensors.NUM_SENSORS * per_sensor
        action_in = cfg.num_action_tokens * vlm_width if use_action_tokens else 0
        self.predictor = Predictor(
            tactile_in + action_in,
            pred_hidden,
            len(cfg.offsets),
            len(cfg.target_cameras),
            cfg.latent_grid**2,
            vision_width,
        )
        # Frozen target encoder: a copy of the *initial* vision tower, never trained.
        self.target_encoder = (
            copy.deepcopy(vision_tower).requires_grad_(False) if cfg.target_encoder == "frozen" else None
        )
        self._online_features = vision_features_fn  # the backbone's E_vis, used when target_encoder=online
        self._cache: dict[tuple[int, int, str], torch.Tensor] = {}

    def fuse(self, tactile_tokens: torch.Tensor, actions: torch.Tensor | None) -> torch.Tensor:
        """Z_touch (B, 2*N, W) [+ actions (B, H, A)] -> predictor input (B, in_dim)."""
        b = tactile_tokens.shape[0]
        if self.cfg.fusion == "pool_concat":
            per_sensor = tactile_tokens.unflatten(1, (sensors.NUM_SENSORS, -1))  # (B, S, N, W)
            tac = per_sensor.mean(dim=2).flatten(1)  # (B, S*W): per-sensor mean
        else:
            tac = tactile_tokens.flatten(1)  # (B, 2*N*W)
        if self.action_encoder is None:
            return tac
        z_action = self.action_encoder(actions)  # (B, n_act, W)
        return torch.cat([tac, z_action.reshape(b, -1)], dim=1)

    def visual_latents(self, images: torch.Tensor) -> torch.Tensor:
        """E_vis on target images (B', 3, R, R) -> cell latents (B', G, D), never differentiated."""
        with torch.no_grad():
            if self.target_encoder is not None:
                feats = run_vision_tower(self.target_encoder, images)
            else:
                feats = self._online_features(images)
            return pool_to_grid(feats.float(), self.cfg.latent_grid)

    def targets(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """z(t) (B, 1, V, G, D) and z(t+Δk) (B, K, V, G, D) of the supervision view(s)."""
        now, fut = [], []
        for cam in self.cfg.target_cameras:
            cur_img = batch["current_target_images"][cam]  # (B, 3, R, R)
            fut_img = batch["future_images"][cam]  # (B, K, 3, R, R)
            now.append(self._latents_cached(cur_img.unsqueeze(1), batch, cam, [0]))  # (B, 1, G, D)
            fut.append(self._latents_cached(fut_img, batch, cam, list(self.cfg.offsets)))  # (B, K, G, D)
        return torch.stack(now, dim=2), torch.stack(fut, dim=2)

    def _latents_cached(self, images: torch.Tensor, batch: dict, cam: str, offsets: list[int]) -> torch.Tensor:
        """images (B, K', 3, R, R) -> (B, K', G, D), looking frames up by (episode, frame) when caching."""
        b, k = images.shape[:2]
        if not self.cfg.cache_targets:
            return self.visual_latents(images.flatten(0, 1)).unflatten(0, (b, k))
        ep, fr = batch["episode_index"].tolist(), batch["frame_index"].tolist()
        keys = [(ep[i], fr[i] + o, cam) for i in range(b) for o in offsets]
        missing = [j for j, key in enumerate(keys) if key not in self._cache]
        if missing:
            flat = images.flatten(0, 1)
            lat = self.visual_latents(flat[missing])  # (M, G, D)
            for j, z in zip(missing, lat):
                self._cache[keys[j]] = z
        # Frames past the episode end repeat the last frame under another key; their weight is 0.
        return torch.stack([self._cache[key] for key in keys]).unflatten(0, (b, k))

    def predicted_change(
        self, tactile_tokens: torch.Tensor, actions: torch.Tensor | None, z_now: torch.Tensor
    ) -> torch.Tensor:
        """Δẑ (B, K, V, G, D): P's output (predict=delta), or P's ẑ(t+Δk) - z(t) (predict=absolute)."""
        out = self.predictor(self.fuse(tactile_tokens, actions))  # (B, K, V, G, D)
        return out if self.cfg.predict == "delta" else out - z_now

    def forward(self, tactile_tokens: torch.Tensor, batch: dict, cbar: torch.Tensor) -> dict[str, torch.Tensor]:
        """Z_touch (B, 2N, W) + batch -> {"ssl": (), "ssl_w": (B, K), "ssl_cos": (B, K), "ssl_ratio": (B, K, S)}."""
        z_now, z_future = self.targets(batch)  # (B, 1, V, G, D), (B, K, V, G, D)
        delta_pred = self.predicted_change(tactile_tokens, batch.get("actions"), z_now)  # Δẑ (B, K, V, G, D)
        delta_target = (z_future - z_now).detach()  # Δz = sg(z(t+Δk) - z(t))
        w, ratio = ssl_weights(
            batch["tactile"],
            batch["future_tactile"],
            batch["future_is_pad"],
            cbar,
            self.cfg.w_min,
            self.cfg.w_max,
            self.cfg.delta,
        )
        loss, cos_loss = ssl_loss(delta_pred, delta_target, w, self.cfg.delta, self.cfg.view_combine)
        return {"ssl": loss, "ssl_w": w.detach(), "ssl_cos": cos_loss.detach(), "ssl_ratio": ratio.detach()}
