"""τ: a π0.5 backbone + tactile encoding and adaptation + JEPA-style predictive branch (paper Sec. 3).

`TauModel` is a model of the seam (`tau.models.base.BaseModel`) that extends π0.5
(`tau.models.pi05.Pi05`) with its two verbs: `compute_loss(batch)` (training: L_IL, L_SSL and
L_total = L_IL + λ L_SSL, Eq. 10) and `predict_action(batch)` (inference: flow-matching sampling;
the predictive branch is never run, and `TauModel(config, training=False)` does not build it).

The prefix is Z_t = [Z_vision; Z_language; Z_touch] (paper Sec. 3.1): the tactile tokens go after
the language tokens through the backbone's `extra_prefix` hook, bidirectional (ar = 0).

Ablations (paper Table 2, an incremental removal protocol) are the one field `ablation`:
"full"; "no_action_seq" (P sees the tactile tokens only: E_act is not built); "no_ssl" (the
predictive branch is not built). The table's last row, "w/o Tactile Module", is π0.5 itself
(`model=pi05`; `ablation=no_tactile` selects it).

Legend: B batch, H horizon, A action dim, K offsets, S sensors, N tokens, W width.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import torch

from tau.models.pi05 import Pi05, Pi05ModelConfig
from tau.ssl import PredictiveBranch, SSLConfig
from tau.tactile import TactileConfig, TactileModule

ABLATIONS = ("full", "no_action_seq", "no_ssl")
SSL_BATCH_KEYS = ("future_images", "current_target_images", "future_tactile", "future_is_pad")


@dataclass
class TauConfig(Pi05ModelConfig):
    """Args (plus those of `Pi05ModelConfig`: backbone, cameras, num_steps):
    ablation: full | no_action_seq | no_ssl (paper Table 2; "w/o Tactile Module" is `model=pi05`).
    tactile: the tactile module (`tau.tactile.TactileConfig`).
    ssl: the predictive branch (`tau.ssl.SSLConfig`; read only when ablation != no_ssl).
    """

    ablation: str = "full"
    tactile: TactileConfig = field(default_factory=TactileConfig)
    ssl: SSLConfig = field(default_factory=SSLConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.ablation not in ABLATIONS:
            hint = " (w/o Tactile Module is π0.5: model=pi05)" if self.ablation == "no_tactile" else ""
            raise ValueError(f"ablation={self.ablation!r}: expected one of {ABLATIONS}{hint}")
        horizon = self.backbone.action_horizon
        if self.use_ssl and max(self.ssl.offsets) > horizon:
            raise ValueError(
                f"ssl.offsets={self.ssl.offsets}: every offset must fit inside the action horizon H={horizon}"
            )

    @property
    def use_ssl(self) -> bool:
        return self.ablation != "no_ssl"

    @property
    def use_action_tokens(self) -> bool:
        return self.ablation == "full"


class TauModel(Pi05):
    config_class = TauConfig
    name = "tau"
    linked_fields = ("backbone", "cameras", "ssl")
    training_only = ("ssl", "cbar")

    def __init__(self, config: TauConfig, *, training: bool = True) -> None:
        super().__init__(config, training=training)
        bb = self.backbone
        self.tactile = TactileModule(config.tactile, bb.vision_tower, bb.vision_width, bb.vlm_width)
        self.ssl = None
        if config.use_ssl and training:
            self._build_ssl(config)

    def _build_ssl(self, config: TauConfig) -> None:
        bb, offsets = self.backbone, config.ssl.offsets
        self.ssl = PredictiveBranch(
            config.ssl,
            bb.vision_tower,
            bb.vision_features,
            horizon=bb.config.action_horizon,
            action_dim=bb.config.action_dim,
            vlm_width=bb.vlm_width,
            vision_width=bb.vision_width,
            tactile_tokens_per_sensor=self.tactile.tokens_per_sensor(bb.config.num_image_tokens),
            use_action_tokens=config.use_action_tokens,
        )
        # Filled from the data statistics by `set_data_stats`; NaN until then so a forgotten c̄ is loud.
        self.register_buffer("cbar", torch.full((len(offsets),), float("nan")), persistent=True)

    @property
    def batch_keys(self) -> tuple[str, ...]:
        keys = (*super().batch_keys, "tactile")
        if self.ssl is None:
            return keys
        return keys + SSL_BATCH_KEYS + (("episode_index", "frame_index") if self.config.ssl.cache_targets else ())

    # ------------------------------------------------------------------ context (prefix) encoding
    def tactile_tokens(self, batch: dict) -> torch.Tensor:
        """Z_touch (B, 2N, W_vlm)."""
        return self.tactile(batch["tactile"])

    def tactile_prefix(self, z_touch: torch.Tensor):
        pad = torch.ones(z_touch.shape[:2], dtype=torch.bool, device=z_touch.device)  # (B, 2N)
        return z_touch, pad

    def extra_prefix(self, batch: dict):
        return self.tactile_prefix(self.tactile_tokens(batch))

    # ------------------------------------------------------------------ the two verbs
    def compute_loss(self, batch: dict, noise: torch.Tensor | None = None, time: torch.Tensor | None = None) -> dict:
        """Named loss terms: il, ssl, total (weighted here and only here, Eq. 10; plus object_aux's term when on,
        `Pi05.weighted_total`) + diagnostics."""
        z_touch = self.tactile_tokens(batch)
        out = self.imitation_loss(batch, noise, time, self.tactile_prefix(z_touch))
        if self.ssl is None:
            out["total"] = self.weighted_total(out, out["il"])
            return out
        if torch.isnan(self.cbar).any():
            raise RuntimeError("c̄ is not set: call TauModel.set_data_stats with the data statistics before training")
        out.update(self.ssl(z_touch, batch, self.cbar))
        out["total"] = self.weighted_total(out, out["il"] + self.config.ssl.weight * out["ssl"])
        return out

    # ------------------------------------------------------------------ SSL normalization scale
    def set_data_stats(self, stats: Mapping[str, Any]) -> None:
        """c̄ of Eq. 8 for the configured offsets, from `stats["cbar_per_offset"]` (index d-1 = offset d)."""
        super().set_data_stats(stats)
        if self.ssl is None:
            return
        per = stats.get("cbar_per_offset")
        if per is None:
            raise ValueError("the SSL branch needs c̄ from the data statistics (meta/tau_stats.json); got none")
        offsets = self.config.ssl.offsets
        values = [per[d - 1] if d <= len(per) else None for d in offsets]
        bad = [d for d, v in zip(offsets, values) if v is None or not math.isfinite(v) or v <= 0]
        if bad:
            raise ValueError(
                f"c̄ (tau_stats.json cbar_per_offset) is missing, non-finite or <= 0 for offset(s) {bad}; "
                f"expected a value > 0 for each of ssl.offsets={offsets} (recompute the data set's statistics)"
            )
        self.set_cbar(values)

    def set_cbar(self, cbar: list[float]) -> None:
        """c̄ per offset; pooled to one scalar unless ssl.cbar_mode=per_offset."""
        k = len(self.config.ssl.offsets)
        if len(cbar) != k:
            raise ValueError(f"c̄ has {len(cbar)} values; expected one per offset ({k}: {self.config.ssl.offsets})")
        t = torch.tensor(cbar, dtype=torch.float32)
        if self.config.ssl.cbar_mode == "pooled":
            t = t.mean().expand(k).clone()
        self.cbar.copy_(t)
