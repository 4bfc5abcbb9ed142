"""Normalization statistics stored as model buffers, so a checkpoint carries its own statistics."""
from __future__ import annotations

import torch
from torch import nn


class Normalizer(nn.Module):
    """Normalize one low-dimensional key (proprio or action).

    ``mode="mean_std"`` (ACT family) maps to zero mean, unit variance; ``mode="min_max"`` (Diffusion
    Policy) maps the training range to [-1, 1]. Statistics come from the training split only.
    """

    def __init__(self, dim: int, mode: str = "mean_std", eps: float = 1e-4):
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
