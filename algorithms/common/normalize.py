"""Normalization statistics stored as model buffers, so a checkpoint carries its own statistics."""
from __future__ import annotations

import torch
from torch import nn


# Floor of a dim's scale (std, or half range), in the dims' own units: radians, metres, unit
# quaternion. Proprio has dims that barely move in the demos (a wrist joint the expert never turns,
# the tool quaternion's x/y/z, with stds of 1e-5 to 1e-3). With a 1e-4 floor they were amplified
# 10–1000x, so a 1e-3 wobble in closed loop became an input many sigmas out of distribution and an
# ACT checkpoint jumped to the wrong phase of the task at its second step (grasping thin air). Below
# 1 cm / 0.01 rad a proprio dim carries no task information here, so it is kept near zero instead.
MIN_SCALE = 1e-2


class Normalizer(nn.Module):
    """Normalize one low-dimensional key (proprio or action).

    ``mode="mean_std"`` (ACT family) maps to zero mean, unit variance; ``mode="min_max"`` (Diffusion
    Policy) maps the training range to [-1, 1]. Statistics come from the training split only. A
    dim's scale never falls below ``eps`` (``MIN_SCALE`` by default; see there why).
    """

    def __init__(self, dim: int, mode: str = "mean_std", eps: float = MIN_SCALE):
        super().__init__()
        if mode not in ("mean_std", "min_max"):
            raise ValueError(f"unknown normalization mode {mode!r}; choose 'mean_std' or 'min_max'")
        self.mode, self.eps = mode, eps
        self.register_buffer("shift", torch.zeros(dim))
        self.register_buffer("scale", torch.ones(dim))

    @torch.no_grad()
    def fit(self, x: torch.Tensor) -> "Normalizer":
        x = x.reshape(-1, x.shape[-1]).float()
        if self.mode == "mean_std":
            self.shift.copy_(x.mean(0))
            self.scale.copy_(x.std(0).clamp_min(self.eps))
        else:
            lo, hi = x.min(0).values, x.max(0).values
            self.shift.copy_((hi + lo) / 2)
            self.scale.copy_(((hi - lo) / 2).clamp_min(self.eps))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.shift) / self.scale

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        return y * self.scale + self.shift
