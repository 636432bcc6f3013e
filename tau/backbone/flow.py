"""Flow matching as the π0.5 reference does it (small pure functions).

Reference facts implemented here (openpi `src/openpi/models_pytorch/pi0_pytorch.py`: `sample_time`,
`forward`, `sample_actions`, `create_sinusoidal_pos_embedding`; github.com/Physical-Intelligence/openpi):
- t ~ Beta(1.5, 1.0) * 0.999 + 0.001; t = 1 is noise, t = 0 is data.
- x_t = t * noise + (1 - t) * actions; target u = noise - actions; loss = MSE(u, v_t).
- Reference trainers average over all 32 padded dims; the default here masks to the real dims.
- Time sinusoid: dim = expert width, periods geometric from 4e-3 to 4.0, output [sin, cos],
  computed in float64 as `1 / period * 2 * pi * t` like the reference.
- Inference: Euler with dt = -1/num_steps from x = noise at t = 1, `time` a float32 scalar that is
  advanced by `time += dt` while `time >= -dt / 2`. The float32 accumulation gives the times
  1.0, 0.9, 0.79999995, ..., 0.09999993 rather than the exact grid; because the sinusoid's smallest
  period is 4e-3, the exact grid would move sampled actions by ~1e-5 from the third step on. The
  accumulated grid is used for every model (not only pretrained ones): it is the sampler openpi and
  LeRobot run, and a model trained on continuous Beta times has no preference between the two grids.

Legend: B batch, H action horizon, A padded action dims (32), a real action dims.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

TIME_BETA_ALPHA, TIME_BETA_BETA = 1.5, 1.0
TIME_SCALE, TIME_OFFSET = 0.999, 0.001  # keeps t away from 0, where the target is pure data
MIN_PERIOD, MAX_PERIOD = 4e-3, 4.0


def sample_time(
    batch_size: int, device: torch.device | str = "cpu", generator: torch.Generator | None = None
) -> torch.Tensor:
    """(B,) flow times from the reference Beta(1.5, 1) (favours the noisy end).

    Beta(a, 1) has CDF x^a, so t = u^(1/a) with u ~ U(0, 1) is exact and takes a generator
    (reproducible per-step draws for resumable training).
    """
    assert TIME_BETA_BETA == 1.0, "the inverse-CDF draw below is exact only for Beta(a, 1)"
    u = torch.rand(batch_size, device=device, generator=generator)
    return u.pow(1.0 / TIME_BETA_ALPHA) * TIME_SCALE + TIME_OFFSET


def sample_noise(
    shape: tuple[int, ...], device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    return torch.randn(shape, device=device, dtype=dtype)


def make_noisy_actions(
    actions: torch.Tensor, noise: torch.Tensor, time: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """x_t (B, H, A) and the velocity target u = noise - actions (B, H, A) for times (B,)."""
    t = time[:, None, None]  # (B, 1, 1)
    x_t = t * noise + (1.0 - t) * actions
    return x_t, noise - actions


def flow_matching_loss(target: torch.Tensor, v_t: torch.Tensor, real_dims: int | None) -> torch.Tensor:
    """Per-step MSE (B, H) over the first `real_dims` dims, or over all dims when None."""
    if real_dims is not None:
        target, v_t = target[..., :real_dims], v_t[..., :real_dims]
    return F.mse_loss(v_t.float(), target.float(), reduction="none").mean(dim=-1)  # (B, H)


def time_sincos(time: torch.Tensor, dim: int) -> torch.Tensor:
    """Sine-cosine embedding (B, dim) of flow times (B,), periods min_period..max_period."""
    if dim % 2:
        raise ValueError(f"time embedding dim must be even, got {dim}")
    fraction = torch.linspace(0.0, 1.0, dim // 2, dtype=torch.float64, device=time.device)
    period = MIN_PERIOD * (MAX_PERIOD / MIN_PERIOD) ** fraction  # (dim/2,)
    scaling = 1.0 / period * 2 * math.pi  # the reference's operation order (float64)
    angles = scaling[None, :] * time.double()[:, None]  # (B, dim/2)
    return torch.cat([angles.sin(), angles.cos()], dim=-1).float()  # (B, dim)


def euler_step_size(num_steps: int) -> torch.Tensor:
    """dt = -1/num_steps as the float32 scalar tensor the reference multiplies v by."""
    if num_steps <= 0:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    return torch.tensor(-1.0 / num_steps, dtype=torch.float32)


def euler_times(num_steps: int) -> list[torch.Tensor]:
    """Float32 scalar times at which v is evaluated: 1.0, 0.9, 0.79999995, ... for 10 steps.

    The reference loop: `time = 1.0 (float32); while time >= -dt / 2: ...; time += dt`.
    """
    dt = euler_step_size(num_steps)
    time = torch.tensor(1.0, dtype=torch.float32)
    times = []
    while time >= -dt / 2:
        times.append(time.clone())
        time += dt
    return times
