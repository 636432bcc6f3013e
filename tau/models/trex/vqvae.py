"""T-Rex's tactile-window tokenizer as a VQ-VAE over pseudo-wrench windows (the `tokenizer=vqvae` switch).

T-Rex (Niu et al. 2026) tokenizes 16-frame windows of 6-D force with a temporal VQ-VAE trained
beforehand and frozen in the policy. Ours: the window is the per-sensor pseudo-wrench
(`forcevla/pseudo_wrench.py`) over `window` frames; encoder and decoder are two-layer MLPs
(ours), codes and codebook entries are unit vectors (ViT-VQGAN's l2-normalized codes, ours: the
code scale cannot drift), the codebook starts from encoder outputs of random windows (ours) and is learned with the
VQ-VAE losses (reconstruction + codebook + 0.25 x commitment, van den Oord et al. 2017) and the
straight-through estimator.

    python -m tau.models.trex.vqvae --data DIR --out vqvae.safetensors --window 1 --image-size 64

reads every episode's tactile maps, normalizes them with the data set's tactile scales, resizes
them as the DataModule does, builds the windows (the first frames of an episode repeat frame 0)
and writes one safetensors file (weights + its config as metadata; nothing is pickled).

Legend: N windows, L window length, K tokens per window, C code dim, E codebook entries.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import nn

from tau.models.forcevla.pseudo_wrench import WRENCH_DIM

COMMITMENT = 0.25  # β of the VQ-VAE paper


@dataclass(frozen=True)
class VQVAEConfig:
    """Args: window L, hidden MLP width, code_dim C, codebook_size E, num_tokens K per window."""

    window: int = 1
    hidden: int = 128
    code_dim: int = 64
    codebook_size: int = 256
    num_tokens: int = 1

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"VQVAEConfig.{name}={value!r}: expected a positive int")


class TactileVQVAE(nn.Module):
    def __init__(self, cfg: VQVAEConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d_in, d_code = cfg.window * WRENCH_DIM, cfg.num_tokens * cfg.code_dim
        self.encoder = nn.Sequential(nn.Linear(d_in, cfg.hidden), nn.GELU(), nn.Linear(cfg.hidden, d_code))
        self.codebook = nn.Embedding(cfg.codebook_size, cfg.code_dim)
        self.decoder = nn.Sequential(nn.Linear(d_code, cfg.hidden), nn.GELU(), nn.Linear(cfg.hidden, d_in))
        nn.init.uniform_(self.codebook.weight, -1 / cfg.codebook_size, 1 / cfg.codebook_size)

    def encode(self, windows: torch.Tensor) -> torch.Tensor:
        """(N, L, 6) -> z_e (N, K, C)."""
        if windows.ndim != 3 or windows.shape[1:] != (self.cfg.window, WRENCH_DIM):
            raise ValueError(f"windows must be (N, {self.cfg.window}, {WRENCH_DIM}); got {tuple(windows.shape)}")
        z = self.encoder(windows.flatten(1)).unflatten(1, (self.cfg.num_tokens, self.cfg.code_dim))
        return F.normalize(z, dim=-1)  # unit-norm codes (ViT-VQGAN): the code scale cannot drift

    def quantize(self, z_e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """z_e (N, K, C) -> nearest codebook vectors z_q (N, K, C) and their indices (N, K)."""
        book = F.normalize(self.codebook.weight, dim=-1)  # (E, C)
        dist = z_e.pow(2).sum(-1, keepdim=True) - 2 * z_e @ book.t() + book.pow(2).sum(-1)  # (N, K, E)
        idx = dist.argmin(dim=-1)
        return book[idx], idx

    def forward(self, windows: torch.Tensor) -> dict[str, torch.Tensor]:
        z_e = self.encode(windows)
        z_q, idx = self.quantize(z_e)
        z_st = z_e + (z_q - z_e).detach()  # straight-through estimator
        recon = self.decoder(z_st.flatten(1)).unflatten(1, (self.cfg.window, WRENCH_DIM))
        out = {
            "recon": F.mse_loss(recon, windows),
            "codebook": F.mse_loss(z_q, z_e.detach()),
            "commitment": F.mse_loss(z_e, z_q.detach()),
            "indices": idx,
        }
        out["total"] = out["recon"] + out["codebook"] + COMMITMENT * out["commitment"]
        return out


def train_vqvae(
    windows: torch.Tensor, cfg: VQVAEConfig, steps: int = 2000, batch: int = 256, lr: float = 1e-3, seed: int = 0
) -> tuple[TactileVQVAE, list[float]]:
    """Fit a VQ-VAE to pseudo-wrench windows (N, L, 6); returns the model (eval mode) and the loss curve."""
    if not torch.isfinite(windows).all():
        raise ValueError("train_vqvae: the windows contain non-finite values")
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    model = TactileVQVAE(cfg)
    with torch.no_grad():  # data-dependent codebook init (ours): encoder outputs of random windows, no dead codes
        pick = torch.randint(0, windows.shape[0], (cfg.codebook_size,), generator=gen)
        model.codebook.weight.copy_(model.encode(windows[pick])[:, 0])
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        idx = torch.randint(0, windows.shape[0], (min(batch, windows.shape[0]),), generator=gen)
        loss = model(windows[idx])["total"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return model.eval(), losses


def save_vqvae(model: TactileVQVAE, path: str | Path) -> Path:
    """Weights + config (safetensors metadata), written atomically; an existing file is refused."""
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} exists; choose another --out (nothing is overwritten)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    os.close(fd)
    state = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    save_file(state, tmp, metadata={"vqvae_config": json.dumps(asdict(model.cfg))})
    os.replace(tmp, path)
    return path


def load_vqvae(path: str | Path) -> TactileVQVAE:
    """The frozen tokenizer from `save_vqvae`'s file (weights only, strict)."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"vqvae_path={str(path)!r} does not exist (train it with python -m tau.models.trex.vqvae)"
        )
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
    if "vqvae_config" not in meta:
        raise ValueError(f"{path}: no vqvae_config metadata; not a file written by tau.models.trex.vqvae")
    model = TactileVQVAE(VQVAEConfig(**json.loads(meta["vqvae_config"])))
    model.load_state_dict(load_file(str(path)), strict=True)
    for p in model.parameters():
        p.requires_grad_(False)
    return model.eval()


def dataset_windows(root: str | Path, window: int, image_size: int, torsion_about: str = "cop") -> torch.Tensor:
    """(N, window, 6) pseudo-wrench windows of every episode and both sensors of a τ data set."""
    from datamodules.format import LeRobotDataset
    from datamodules.stats import normalize_tactile
    from datamodules.transforms import resize_with_pad
    from tau import sensors
    from tau.models.forcevla.pseudo_wrench import pseudo_wrench

    ds = LeRobotDataset(root)
    if ds.tau_stats is None:
        raise ValueError(f"{root}: meta/tau_stats.json is missing (run python -m datamodules.stats {root})")
    scale = ds.tau_stats["tactile_scale"]
    out = []
    for ep in range(ds.num_episodes):
        frames = ds.episode_frames(ep, list(sensors.TACTILE_KEYS))
        for key in sensors.TACTILE_KEYS:
            raw = torch.from_numpy(np.array(frames[key], dtype=np.float32))  # (T, 3, H, W), a writable copy
            maps = resize_with_pad(normalize_tactile(raw, scale), image_size)  # (T, 3, R, R)
            wrench = pseudo_wrench(maps, torsion_about)  # (T, 6)
            padded = torch.cat([wrench[:1].expand(window - 1, -1), wrench])  # frame 0 repeats before the start
            out.append(padded.unfold(0, window, 1).transpose(1, 2))  # (T, window, 6)
    return torch.cat(out)


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="τ data set root (LeRobot v3 layout)")
    parser.add_argument("--out", required=True, help="safetensors file to write (refused if it exists)")
    parser.add_argument("--window", type=int, default=1)
    parser.add_argument("--image-size", type=int, required=True, help="the model's tactile resolution")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--codebook-size", type=int, default=256)
    parser.add_argument("--num-tokens", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    windows = dataset_windows(args.data, args.window, args.image_size)
    cfg = VQVAEConfig(window=args.window, codebook_size=args.codebook_size, num_tokens=args.num_tokens)
    model, losses = train_vqvae(windows, cfg, steps=args.steps, seed=args.seed)
    path = save_vqvae(model, args.out)
    print(f"{windows.shape[0]} windows; loss {losses[0]:.4f} -> {losses[-1]:.4f}; wrote {path}")
    return path


if __name__ == "__main__":
    main()
