"""A convolutional vision tower with SigLIP's interface (ours; `Pi05Config.vision_tower="cnn"`).

An analysis lever of the CPU-scale ladder, never the paper's model: π0.5 reads images through a
pretrained SigLIP ViT, which the CPU scale cannot supply, and a ViT trained from scratch on a few
hundred episodes localizes the object no better than its random initialization
(`results/sim/ladder/notes.md`). A convolutional trunk is the standard from-scratch encoder of
visuomotor policies (Levine et al. 2016; robomimic; Diffusion Policy, all ResNets with GroupNorm),
so this tower asks whether the convolution's locality lets the tiny policy see the object.

Same contract as `SiglipVisionTower`: (B, 3, R, R) in [-1, 1] -> (B, N, W_vis) tokens with
N = (R / patch_size)^2, so the projector, E_tou (a copy of this tower), the SSL targets and every
mask count stay as they are. Reads `SiglipSpec.width`, `depth` and `patch_size`; `mlp_dim` and
`num_heads` are SigLIP's and unused here.

Architecture (ours), for patch_size p = 2^n:
- n stride-2 3x3 convolutions ("down"), channels doubling to `width` at the last
  (width / 2^(n-1), ..., width / 2, width), each followed by GroupNorm and GELU: (B, W, R/p, R/p);
- `depth` pre-activation residual blocks (GroupNorm, GELU, 3x3 conv, twice) at that stride;
- a learned position embedding per token (the name SigLIP's has, so the precision policy keeps it
  float32) and a final LayerNorm (`post_layernorm`, as SigLIP's).
Keys read `vision_model.embeddings.down.{i}.*`, `vision_model.encoder.layers.{j}.*`,
`vision_model.post_layernorm.*` (`tau.checkpoints.keys` writes the same table from the config).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from tau.backbone.config import SiglipSpec, check_cnn_spec

MAX_GROUPS = 8  # GroupNorm groups (ours; robomimic / Diffusion Policy use 16 on wider ResNets)


def cnn_channels(spec: SiglipSpec) -> list[int]:
    """Output channels of each stride-2 convolution: doubling to `spec.width` at stride `patch_size`."""
    n = spec.patch_size.bit_length() - 1
    return [max(spec.width >> (n - 1 - i), 1) for i in range(n)]


def cnn_stages(spec: SiglipSpec) -> list[tuple[int, int]]:
    """(in, out) channels of each stride-2 convolution, from the 3 RGB channels."""
    channels = cnn_channels(spec)
    return list(zip([3, *channels[:-1]], channels, strict=True))


def groups(channels: int) -> int:
    return next(g for g in range(min(MAX_GROUPS, channels), 0, -1) if channels % g == 0)


class DownStage(nn.Module):
    """3x3 stride-2 conv -> GroupNorm -> GELU: (B, C_in, H, H) -> (B, C, H/2, H/2)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3, stride=2, padding=1)
        self.norm = nn.GroupNorm(groups(c_out), c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.gelu(self.norm(self.conv(x)))


class ResidualBlock(nn.Module):
    """Pre-activation residual block: x + conv(gelu(gn(conv(gelu(gn(x)))))), shape kept."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.norm1 = nn.GroupNorm(groups(channels), channels)
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.norm2 = nn.GroupNorm(groups(channels), channels)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.conv1(F.gelu(self.norm1(x)))
        return x + self.conv2(F.gelu(self.norm2(h)))


class CnnEmbeddings(nn.Module):
    """The stride-2 stages and the token grid's position embedding."""

    def __init__(self, spec: SiglipSpec, image_size: int) -> None:
        super().__init__()
        self.down = nn.ModuleList(DownStage(c_in, c) for c_in, c in cnn_stages(spec))
        self.grid = image_size // spec.patch_size
        self.position_embedding = nn.Embedding(self.grid * self.grid, spec.width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for stage in self.down:
            x = stage(x)
        return x  # (B, W, R/p, R/p)

    def positions(self, grid: int) -> torch.Tensor:
        """(grid^2, W): the table, bicubically resampled for another grid (SigLIP's interpolate_pos_encoding)."""
        table = self.position_embedding.weight
        if grid == self.grid:
            return table
        square = table.reshape(1, self.grid, self.grid, -1).permute(0, 3, 1, 2)  # (1, W, g, g)
        square = F.interpolate(square, size=(grid, grid), mode="bicubic", align_corners=False)
        return square.permute(0, 2, 3, 1).reshape(grid * grid, -1)


class CnnEncoder(nn.Module):
    def __init__(self, spec: SiglipSpec) -> None:
        super().__init__()
        self.layers = nn.ModuleList(ResidualBlock(spec.width) for _ in range(spec.depth))


class CnnTransformerLike(nn.Module):
    """Holds `embeddings`, `encoder`, `post_layernorm` under the names SigLIP's transformer uses."""

    def __init__(self, spec: SiglipSpec, image_size: int) -> None:
        super().__init__()
        self.embeddings = CnnEmbeddings(spec, image_size)
        self.encoder = CnnEncoder(spec)
        self.post_layernorm = nn.LayerNorm(spec.width, eps=1e-6)


class CnnVisionTower(nn.Module):
    """forward(pixel_values (B, 3, R, R) in [-1, 1], interpolate_pos_encoding=False) -> (B, N, W_vis)."""

    def __init__(self, spec: SiglipSpec, image_size: int) -> None:
        super().__init__()
        check_cnn_spec(spec)
        self.vision_model = CnnTransformerLike(spec, image_size)
        self.patch_size = spec.patch_size
        self.gradient_checkpointing = False  # accepted for the tower's interface; convs are not checkpointed

    def forward(self, pixel_values: torch.Tensor, interpolate_pos_encoding: bool = False) -> torch.Tensor:
        if pixel_values.ndim != 4 or pixel_values.shape[1] != 3:
            raise ValueError(f"vision tower expects (B, 3, R, R) images, got {tuple(pixel_values.shape)}")
        vm = self.vision_model
        grid = pixel_values.shape[-1] // self.patch_size
        if grid != vm.embeddings.grid and not interpolate_pos_encoding:
            raise ValueError(
                f"cnn vision tower built for {vm.embeddings.grid * self.patch_size} px, got {pixel_values.shape[-1]} px "
                "(interpolate_pos_encoding=True resamples the position table)"
            )
        x = pixel_values.to(vm.post_layernorm.weight.dtype)
        x = vm.embeddings(x)  # (B, W, g, g)
        for block in vm.encoder.layers:
            x = block(x)
        tokens = x.flatten(2).transpose(1, 2)  # (B, g*g, W), row-major as SigLIP's patches
        tokens = tokens + vm.embeddings.positions(grid).to(tokens.dtype)
        return vm.post_layernorm(tokens)  # (B, N, W_vis)
