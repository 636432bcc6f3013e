"""The per-sensor pseudo-wrench: a 6-D force/torque-like summary of one vision-based tactile map.

ForceVLA feeds a 6-D wrench (force/torque sensor) and ForceFlow a 10-step force history; our
sensors give two maps [normal, shear_x, shear_y] instead. The adaptation (ours, following the
baselines' "total normal, total shear, centre of pressure, torsion") computes, per sensor, on the
maps as the DataModule normalizes them (normal ÷ its q99 over contact pixels; by default both shear
channels ÷ one shared scale, the q99 of the shear magnitude, so the shear direction is kept —
`data.shear_norm=shared`; `per_channel` divides each by its own q99; no shift: 0 = no contact):

    F_n        = mean_p n_p                                   total normal force
    F_x, F_y   = mean_p sx_p,  mean_p sy_p                    total shear force
    c_x, c_y   = mean_p n⁺_p x_p / (mean_p n⁺_p + ε)          centre of pressure (0 without contact)
    τ_z        = mean_p [(x_p - c_x) sy_p - (y_p - c_y) sx_p] torsion of the shear field about the
                                                              contact normal through the CoP

in that order. "Total" is the mean over the pixel grid, i.e. the sum times the pixel area with the
pad's area taken as 1, so the numbers do not depend on the tactile resolution. Pixel centres have
coordinates x (columns, left to right) and y (rows, top to bottom) in [-1, 1]; n⁺ = max(n, 0)
weights the CoP; ε = 1e-4 (ours) keeps the CoP at 0 when nothing touches.
`torsion_about="center"` takes the moment about the pad centre instead of the CoP (the
alternative where the reference is silent).

Legend: B batch, S sensors, H/W map height/width.
"""

from __future__ import annotations

import torch

WRENCH_DIM = 6  # [F_n, F_x, F_y, c_x, c_y, τ_z] per sensor
WRENCH_NAMES = ("normal", "shear_x", "shear_y", "cop_x", "cop_y", "torsion")
COP_EPS = 1e-4  # ours: normalized units, 0.01% of a q99 contact pixel averaged over the pad
TORSION_ABOUT = ("cop", "center")


def pixel_coordinates(h: int, w: int, device=None, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel-centre coordinates (H, W) each in [-1, 1]: x along columns, y along rows."""
    xs = torch.linspace(-1 + 1 / w, 1 - 1 / w, w, device=device, dtype=dtype)
    ys = torch.linspace(-1 + 1 / h, 1 - 1 / h, h, device=device, dtype=dtype)
    return xs[None, :].expand(h, w), ys[:, None].expand(h, w)


def pseudo_wrench(tactile: torch.Tensor, torsion_about: str = "cop") -> torch.Tensor:
    """Normalized maps (..., 3, H, W) = [normal, shear_x, shear_y] -> pseudo-wrench (..., 6), float32."""
    if tactile.ndim < 3 or tactile.shape[-3] != 3:
        raise ValueError(
            f"tactile maps must be (..., 3, H, W) = [normal, shear_x, shear_y]; got {tuple(tactile.shape)}"
        )
    if torsion_about not in TORSION_ABOUT:
        raise ValueError(f"torsion_about={torsion_about!r}: expected one of {TORSION_ABOUT}")
    maps = tactile.float()
    normal, sx, sy = maps[..., 0, :, :], maps[..., 1, :, :], maps[..., 2, :, :]  # (..., H, W) each
    x, y = pixel_coordinates(*normal.shape[-2:], device=maps.device)  # (H, W)

    def mean(v: torch.Tensor) -> torch.Tensor:
        return v.mean(dim=(-2, -1))  # (...)

    f_n, f_x, f_y = mean(normal), mean(sx), mean(sy)
    weight = normal.clamp(min=0.0)
    total = mean(weight) + COP_EPS
    c_x, c_y = mean(weight * x) / total, mean(weight * y) / total  # (...)
    if torsion_about == "cop":
        rx, ry = x - c_x[..., None, None], y - c_y[..., None, None]  # (..., H, W)
    else:
        rx, ry = x, y
    torsion = mean(rx * sy - ry * sx)
    return torch.stack([f_n, f_x, f_y, c_x, c_y, torsion], dim=-1)  # (..., 6)
