"""π0.5 model: PaliGemma prefix, Gemma action expert with adaRMSNorm, flow-matching head.

Reference facts implemented here (openpi `src/openpi/models_pytorch/pi0_pytorch.py` `PI0Pytorch`
with `pi05=True`; github.com/Physical-Intelligence/openpi):
- Prefix = per image `multi_modal_projector(siglip(img))` (not scaled), then the language tokens
  `embed_tokens(tokens) * sqrt(width)`; all ar = 0 (bidirectional). τ's extra prefix tokens (the
  tactile tokens) come after the language tokens, ar = 0, not scaled.
- π0.5 suffix = `action_in_proj(x_t)` only (the state is in the prompt), ar = [1] + [0]*(H-1);
  with `state_encoding="continuous"` (tiny/small) the prompt has no state and one prefix token
  `state_proj(state padded to A)` follows the language tokens (ar = 0, not scaled); with
  `state_encoding="none"` (ours, an ablation) the prompt has no state and no state token either;
  the time enters through `cond = silu(time_mlp_out(silu(time_mlp_in(sincos(t)))))` which drives
  every adaRMSNorm of the expert; `v_t = action_out_proj(expert output)`.
- Flow matching and Euler sampling per `flow.py`; the prefix is run once into a KV cache and
  each Euler step runs only the expert against it.
- Attribute names give the reference state_dict keys: `paligemma_with_expert.paligemma.model...`,
  `paligemma_with_expert.gemma_expert.model...`, `action_in_proj`, `action_out_proj`,
  `time_mlp_in`, `time_mlp_out` (`tau.checkpoints.keys` is the tested table). There is no `lm_head`
  (unused by the action loss; reference files store the tied token embedding under that name).
- The flow heads (`action_in_proj`, `action_out_proj`, time MLPs) take and return float32 like the
  reference's, whatever dtype the two Gemma streams run in.

π0 (`tau/backbone/pi0.py`) subclasses this model and replaces the suffix and its heads only.

Observation `obs` = {"images": list of (B, 3, R, R) in [-1, 1], "image_masks": list of (B,) bool,
"tokens": (B, L) long, "token_masks": (B, L) bool, "state": (B, S) normalized}; `Pi05Model.observation`
builds it ("state" is read only with state_encoding="continuous" and by π0).

Legend: B batch, H action horizon, A = max_action_dim, a = action_dim, Np prefix tokens,
W_vis / W_vlm / W_exp the vision, VLM and expert widths.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from tau.backbone.attention import make_attention_mask, position_ids_from_pad, suffix_attention_mask
from tau.backbone.config import Pi05Config
from tau.backbone.flow import (
    euler_step_size,
    euler_times,
    flow_matching_loss,
    make_noisy_actions,
    sample_noise,
    sample_time,
    time_sincos,
)
from tau.backbone.paligemma_with_expert import KVCache, PaliGemmaWithExpert
from tau.backbone.tokenizer import ByteTokenizer, PromptTokenizer, SentencePieceTokenizer
from tau.backbone.vision import run_vision_tower

ExtraPrefix = tuple[torch.Tensor, torch.Tensor]  # embs (B, N, W_vlm), pad_mask (B, N) bool


class Prefix(NamedTuple):
    embs: torch.Tensor  # (B, Np, W_vlm)
    pad_masks: torch.Tensor  # (B, Np) bool, True = real token
    ar_masks: torch.Tensor  # (B, Np) bool, all False for π0.5's prefix
    state: torch.Tensor | None = None  # (B, A) padded state for π0's suffix token; None for π0.5


def append_to_prefix(prefix: Prefix, tokens: torch.Tensor) -> Prefix:
    """`prefix` with real, bidirectional tokens (B, K, W_vlm) appended at its end."""
    pad = torch.ones(tokens.shape[:2], dtype=torch.bool, device=tokens.device)  # (B, K)
    embs = torch.cat([prefix.embs, tokens.to(prefix.embs.dtype)], dim=1)
    return prefix._replace(
        embs=embs,
        pad_masks=torch.cat([prefix.pad_masks, pad], dim=1),
        ar_masks=torch.cat([prefix.ar_masks, torch.zeros_like(pad)], dim=1),
    )


class Suffix(NamedTuple):
    embs: torch.Tensor  # (B, H, W_exp)
    pad_masks: torch.Tensor  # (B, H) bool
    ar_masks: torch.Tensor  # (B, H) bool, [1] + [0]*(H-1) (π0: (B, 1 + H), [1, 1] + [0]*(H-1))
    cond: torch.Tensor | None  # (B, W_exp) adaRMSNorm condition; None for π0 (no adaRMS)


def build_prompt_tokenizer(config: Pi05Config) -> PromptTokenizer:
    if config.tokenizer == "byte":
        text = ByteTokenizer()
    elif config.tokenizer_path is None:
        raise ValueError(
            f"Pi05Config(size_name={config.size_name!r}) uses tokenizer='sentencepiece' but "
            "tokenizer_path is None: give the local PaliGemma SentencePiece model file "
            "(nothing can be downloaded)"
        )
    else:
        text = SentencePieceTokenizer(config.tokenizer_path)
    if text.vocab_size > config.vocab_size:
        raise ValueError(f"tokenizer has {text.vocab_size} ids but Pi05Config.vocab_size={config.vocab_size}")
    pad_to = config.max_action_dim if config.pad_state_in_prompt else None
    style = {"text": "pi05", "continuous": "task", "suffix": "pi0", "none": "task"}[config.state_encoding]
    return PromptTokenizer(text, config.max_token_len, pad_state_to=pad_to, style=style)


class Pi05Model(nn.Module):
    ARCH = "pi05"

    def __init__(self, config: Pi05Config) -> None:
        super().__init__()
        if config.arch != self.ARCH:
            raise ValueError(
                f"{type(self).__name__} builds arch={self.ARCH!r} but the config has arch={config.arch!r}; "
                "use tau.backbone.build_model(config)"
            )
        self.config = config
        self.paligemma_with_expert = PaliGemmaWithExpert(config)
        self.action_in_proj = nn.Linear(config.max_action_dim, config.expert.width)
        self.action_out_proj = nn.Linear(config.expert.width, config.max_action_dim)
        self._build_heads()
        self._tokenizer: PromptTokenizer | None = None

    def _build_heads(self) -> None:
        """π0.5's time MLP feeding adaRMSNorm (+ τ's continuous state projection)."""
        width = self.config.expert.width
        self.time_mlp_in = nn.Linear(width, width)
        self.time_mlp_out = nn.Linear(width, width)
        if self.config.state_encoding == "continuous":
            self.state_proj = nn.Linear(self.config.max_action_dim, self.config.vlm.width)

    def head_modules(self) -> dict[str, nn.Module]:
        """The flow-matching heads outside the two Gemma streams, by attribute name."""
        names = ["action_in_proj", "action_out_proj", "time_mlp_in", "time_mlp_out"]
        if self.config.state_encoding == "continuous":
            names.append("state_proj")
        return {name: getattr(self, name) for name in names}

    # ---- parts τ reads -------------------------------------------------------------------------
    @property
    def vision_tower(self) -> nn.Module:
        return self.paligemma_with_expert.paligemma.model.vision_tower

    @property
    def vlm_width(self) -> int:
        return self.config.vlm.width

    @property
    def vision_width(self) -> int:
        return self.config.vision.width

    @property
    def tokenizer(self) -> PromptTokenizer:
        if self._tokenizer is None:  # lazy: a meta-device pi05 needs no tokenizer file
            self._tokenizer = build_prompt_tokenizer(self.config)
        return self._tokenizer

    def observation(
        self, images: list[torch.Tensor], image_masks: list[torch.Tensor], tasks: list[str], state: torch.Tensor
    ) -> dict:
        """`obs` from camera images (B, 3, R, R), their masks (B,), task texts and normalized state (B, S)."""
        tokens, token_masks = self.tokenizer.encode_prompts(list(tasks), state)  # on state.device
        return {
            "images": list(images),
            "image_masks": list(image_masks),
            "tokens": tokens,
            "token_masks": token_masks,
            "state": state,
        }

    def parameter_counts(self) -> dict[str, int]:
        pg = self.paligemma_with_expert.paligemma.model
        heads = self.head_modules()
        parts = {
            "vision_tower": pg.vision_tower,
            "multi_modal_projector": pg.multi_modal_projector,
            "language_model": pg.language_model,
            "gemma_expert": self.paligemma_with_expert.gemma_expert,
            "action_time_heads": [m for name, m in heads.items() if name != "state_proj"],
        }
        if "state_proj" in heads:
            parts["state_proj"] = heads["state_proj"]
        counts = {name: _count(mods) for name, mods in parts.items()}
        counts["total"] = sum(p.numel() for p in self.parameters())
        return counts

    # ---- embeddings ----------------------------------------------------------------------------
    def vision_features(self, images: torch.Tensor) -> torch.Tensor:
        """SigLIP output without the projector (τ's JEPA targets): (B, 3, R, R) -> (B, N, W_vis)."""
        return run_vision_tower(self.vision_tower, images)

    def embed_image(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, R, R) -> (B, N, W_vlm); image features are not scaled by sqrt(width)."""
        return self.paligemma_with_expert.paligemma.model.multi_modal_projector(self.vision_features(images))

    def embed_language(self, tokens: torch.Tensor) -> torch.Tensor:
        embs = self.paligemma_with_expert.paligemma.model.language_model.embed_tokens(tokens)  # (B, L, W_vlm)
        return embs * math.sqrt(embs.shape[-1])

    def embed_state(self, state: torch.Tensor) -> torch.Tensor:
        """state_encoding="continuous": normalized state (B, S) -> one token (B, 1, W_vlm)."""
        padded = F.pad(state, (0, self.config.max_action_dim - state.shape[1]))  # (B, A)
        return self.state_proj(padded.to(self.state_proj.weight.dtype))[:, None, :]

    def embed_prefix(self, obs: dict, extra_prefix: ExtraPrefix | None = None) -> Prefix:
        _check_obs(obs, self.config)
        embs, pads = [], []
        for image, present in zip(obs["images"], obs["image_masks"]):
            tokens = self.embed_image(image)  # (B, N_img, W_vlm)
            embs.append(tokens)
            pads.append(present[:, None].expand(-1, tokens.shape[1]))
        embs.append(self.embed_language(obs["tokens"]))
        pads.append(obs["token_masks"])
        if self.config.state_encoding == "continuous":
            embs.append(self.embed_state(obs["state"]).to(embs[-1].dtype))
            pads.append(torch.ones_like(obs["token_masks"][:, :1]))
        if extra_prefix is not None:
            _check_extra_prefix(extra_prefix, obs["tokens"].shape[0], self.vlm_width)
            embs.append(extra_prefix[0].to(embs[-1].dtype))
            pads.append(extra_prefix[1])
        pad_masks = torch.cat(pads, dim=1).bool()  # (B, Np)
        return Prefix(torch.cat(embs, dim=1), pad_masks, torch.zeros_like(pad_masks))

    def embed_suffix(self, x_t: torch.Tensor, time: torch.Tensor, state: torch.Tensor | None = None) -> Suffix:
        """Noisy actions x_t (B, H, A) and times (B,) -> expert tokens and the adaRMS condition."""
        embs = self.action_in_proj(x_t.to(self.action_in_proj.weight.dtype))  # (B, H, W_exp)
        t_emb = time_sincos(time, self.config.expert.width).to(embs.dtype)  # (B, W_exp)
        cond = F.silu(self.time_mlp_out(F.silu(self.time_mlp_in(t_emb))))  # (B, W_exp)
        pad, ar = _action_block_masks(x_t)
        return Suffix(embs, pad, ar, cond)

    def project_velocity(self, expert_out: torch.Tensor) -> torch.Tensor:
        """The expert's output on the action tokens (B, H, W_exp) -> v_t (B, H, A) in float32 heads."""
        return self.action_out_proj(expert_out.to(self.action_out_proj.weight.dtype))

    # ---- velocity field ------------------------------------------------------------------------
    def predict_velocity(self, prefix: Prefix, x_t: torch.Tensor, time: torch.Tensor) -> torch.Tensor:
        """v_t (B, H, A) from one joint pass over [prefix ; suffix] (training, uncached sampling)."""
        suffix = self.embed_suffix(x_t, time, prefix.state)
        pad = torch.cat([prefix.pad_masks, suffix.pad_masks], dim=1)  # (B, Np + Ns)
        ar = torch.cat([prefix.ar_masks, suffix.ar_masks], dim=1)
        mask, positions = make_attention_mask(pad, ar), position_ids_from_pad(pad)
        _, out, _ = self.paligemma_with_expert(prefix.embs, suffix.embs, mask, positions, suffix.cond)
        return self.project_velocity(out[:, -x_t.shape[1] :])  # (B, H, A)

    def fill_prefix_cache(self, prefix: Prefix) -> KVCache:
        mask = make_attention_mask(prefix.pad_masks, prefix.ar_masks)  # (B, Np, Np)
        positions = position_ids_from_pad(prefix.pad_masks)
        _, _, cache = self.paligemma_with_expert(prefix.embs, None, mask, positions, fill_cache=True)
        return cache

    def predict_velocity_cached(
        self, prefix: Prefix, cache: KVCache, x_t: torch.Tensor, time: torch.Tensor
    ) -> torch.Tensor:
        """v_t (B, H, A) running only the expert, attending the cached prefix keys/values."""
        suffix = self.embed_suffix(x_t, time, prefix.state)
        mask = suffix_attention_mask(prefix.pad_masks, suffix.pad_masks, suffix.ar_masks)  # (B, Ns, Np + Ns)
        positions = position_ids_from_pad(suffix.pad_masks, offset=prefix.pad_masks.sum(dim=1))
        _, out, _ = self.paligemma_with_expert(None, suffix.embs, mask, positions, suffix.cond, past_kv=cache)
        return self.project_velocity(out[:, -x_t.shape[1] :])  # (B, H, A)

    # ---- the two verbs -------------------------------------------------------------------------
    def compute_loss(
        self,
        obs: dict,
        actions: torch.Tensor,
        noise: torch.Tensor | None = None,
        time: torch.Tensor | None = None,
        extra_prefix: ExtraPrefix | None = None,
        prefix: Prefix | None = None,
    ) -> torch.Tensor:
        """Per-step flow-matching MSE (B, H); the caller masks `action_is_pad` and averages.

        actions: normalized (B, H, a); noise: (B, H, A) or None; time: (B,) in (0, 1] or None.
        prefix: `embed_prefix(obs, extra_prefix)` when the caller has computed it (it reads the image
        tokens too: `Pi05ModelConfig.object_aux`); then `extra_prefix` must be None (it is in there).
        """
        actions = self._pad_actions(actions)  # (B, H, A)
        b, h, a = actions.shape
        noise = sample_noise((b, h, a), actions.device, actions.dtype) if noise is None else noise
        time = sample_time(b, actions.device).to(actions.dtype) if time is None else time
        _check_shape("noise", noise, (b, h, a))
        _check_shape("time", time, (b,))
        x_t, target = make_noisy_actions(actions, noise, time)  # (B, H, A) each
        v_t = self.predict_velocity(self._prefix(obs, extra_prefix, prefix), x_t, time)
        real_dims = None if self.config.loss_over_padded_dims else self.config.action_dim
        return flow_matching_loss(target, v_t, real_dims)  # (B, H)

    @torch.no_grad()
    def sample_actions(
        self,
        obs: dict,
        noise: torch.Tensor | None = None,
        num_steps: int = 10,
        extra_prefix: ExtraPrefix | None = None,
        use_kv_cache: bool = True,
        prefix: Prefix | None = None,
    ) -> torch.Tensor:
        """Euler-integrate the flow from noise at t = 1 to t = 0: (B, H, a) normalized actions.
        prefix: as in `compute_loss` (then `extra_prefix` must be None)."""
        prefix = self._prefix(obs, extra_prefix, prefix)
        b, cfg = prefix.embs.shape[0], self.config
        shape = (b, cfg.action_horizon, cfg.max_action_dim)
        x = sample_noise(shape, prefix.embs.device, prefix.embs.dtype) if noise is None else noise
        _check_shape("noise", x, shape)
        cache = self.fill_prefix_cache(prefix) if use_kv_cache else None
        dt = euler_step_size(num_steps).to(x.device)  # float32 scalar, as the reference
        noise_pad = x[..., cfg.action_dim :].clone()  # (B, H, A - a)
        for t in euler_times(num_steps):  # float32 accumulated: 1.0, 0.9, 0.79999995, ...
            t = t.to(x.device)
            time = t.expand(b)
            if cache is None:
                v_t = self.predict_velocity(prefix, x, time)
            else:
                v_t = self.predict_velocity_cached(prefix, cache, x, time)
            x = x + dt * v_t
            if not cfg.loss_over_padded_dims:
                # The masked loss never trains the padded dims' velocity, so integrating it would drift
                # the padded inputs off what training showed (x_t = t * noise there): keep them on that path.
                x = torch.cat([x[..., : cfg.action_dim], (t + dt) * noise_pad], dim=-1)
        return x[..., : cfg.action_dim]

    def _prefix(self, obs: dict, extra_prefix: ExtraPrefix | None, prefix: Prefix | None) -> Prefix:
        """The caller's prefix (embedded with its extra tokens), else `embed_prefix(obs, extra_prefix)`."""
        if prefix is None:
            return self.embed_prefix(obs, extra_prefix)
        if extra_prefix is not None:
            raise ValueError("pass extra_prefix or a prefix embedded with it, not both")
        return prefix

    def _pad_actions(self, actions: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        if actions.ndim != 3 or actions.shape[1:] != (cfg.action_horizon, cfg.action_dim):
            raise ValueError(
                f"actions must be (B, action_horizon={cfg.action_horizon}, action_dim={cfg.action_dim}), "
                f"got {tuple(actions.shape)}"
            )
        return F.pad(actions, (0, cfg.max_action_dim - cfg.action_dim))  # zeros in the padded dims


def _action_block_masks(x_t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """pad (B, H) all True and ar (B, H) = [1] + [0]*(H-1): the action block opens after what precedes it."""
    b, h = x_t.shape[:2]
    pad = torch.ones(b, h, dtype=torch.bool, device=x_t.device)
    ar = torch.zeros_like(pad)
    ar[:, 0] = True
    return pad, ar


def _count(modules: nn.Module | list[nn.Module]) -> int:
    modules = modules if isinstance(modules, list) else [modules]
    return sum(p.numel() for m in modules for p in m.parameters())


def _check_shape(name: str, x: torch.Tensor, shape: tuple[int, ...]) -> None:
    if tuple(x.shape) != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {tuple(x.shape)}")


def _check_obs(obs: dict, config: Pi05Config) -> None:
    required = {"images", "image_masks", "tokens", "token_masks"}
    if config.state_encoding in ("continuous", "suffix"):
        required.add("state")
    missing = required - set(obs)
    if missing:
        raise ValueError(
            f"obs is missing keys {sorted(missing)} (state_encoding={config.state_encoding!r}); "
            "build it with Pi05Model.observation"
        )
    if "state" in required and (obs["state"].ndim != 2 or obs["state"].shape[1] > config.max_action_dim):
        raise ValueError(
            f"obs['state'] must be (B, S <= max_action_dim={config.max_action_dim}), got {tuple(obs['state'].shape)}"
        )
    if len(obs["images"]) != len(obs["image_masks"]) or not obs["images"]:
        raise ValueError(
            f"obs needs one image mask per image and at least one image, got "
            f"{len(obs['images'])} images and {len(obs['image_masks'])} masks"
        )
    r = config.image_size
    for i, image in enumerate(obs["images"]):
        if image.ndim != 4 or tuple(image.shape[1:]) != (3, r, r):
            raise ValueError(f"obs['images'][{i}] must be (B, 3, {r}, {r}), got {tuple(image.shape)}")
    if obs["tokens"].shape != obs["token_masks"].shape:
        raise ValueError(
            f"obs tokens {tuple(obs['tokens'].shape)} and token_masks {tuple(obs['token_masks'].shape)} differ"
        )


def _check_extra_prefix(extra_prefix: ExtraPrefix, batch: int, width: int) -> None:
    embs, pad = extra_prefix
    if embs.ndim != 3 or embs.shape[0] != batch or embs.shape[2] != width or tuple(pad.shape) != embs.shape[:2]:
        raise ValueError(
            f"extra_prefix must be (embs (B={batch}, N, {width}), pad_mask (B, N)), got "
            f"{tuple(embs.shape)} and {tuple(pad.shape)}"
        )
