"""Explicit magnitude features of a touch input, per pad: what a GroupNorm ResNet cannot see.

A ResNet whose convolutions have no bias, followed by GroupNorm, is exactly invariant to the overall
scale of its input: tripling a TMC map changes ``ResNet18(1, 8, "group")``'s output by about 1e-5
relative, and spatial-softmax keypoints are position-only too. So TMC, flow and (tactile − first
frame) inputs told the policies where they touch, never how hard (issue #29, review note M3/H2).

``TouchMagnitude`` reads exactly the tensor the pad's backbone receives (normalized TMC, flow, the
tactile image or its difference from the first frame) and returns, per image and channel,
log1p(mean|x| / eps) and log1p(max|x| / eps), optionally projected by a learned linear layer. With
``eps`` a small fraction of the input's normalized scale, a pad without contact sits at a stable floor
(0 for an exactly zero input) and tripling an input in contact moves each feature by about log 3.
"""
from __future__ import annotations

import torch
from torch import nn

# eps per input kind, in the units the backbone sees. TMC and flow are divided by their training
# std/RMS: 1 % of it is below any contact signal. Tactile images are in [0, 1]: one 8-bit level, so
# differences under a quantization step stay at the floor.
MAGNITUDE_EPS = {"tmc": 1e-2, "flow": 1e-2, "rgb": 1.0 / 255.0}
STATS_PER_CHANNEL = 2  # log mean |x|, log max |x|


def magnitude_stats(x: torch.Tensor, eps: float) -> torch.Tensor:
    """(N, C, H, W) -> (N, 2C): [log1p(mean|x|/eps) per channel, log1p(max|x|/eps) per channel]."""
    a = x.abs().flatten(2)
    return torch.cat([torch.log1p(a.mean(-1) / eps), torch.log1p(a.amax(-1) / eps)], -1)


class TouchMagnitude(nn.Module):
    """Log-scale magnitude statistics of one touch input kind, projected to ``out_dim`` (0: no projection)."""

    def __init__(self, in_channels: int, kind: str, out_dim: int = 0):
        super().__init__()
        self.eps = MAGNITUDE_EPS[kind]
        self.n_stats = STATS_PER_CHANNEL * in_channels
        self.proj = nn.Linear(self.n_stats, out_dim) if out_dim else None
        self.out_features = out_dim or self.n_stats

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = magnitude_stats(x, self.eps)
        return s if self.proj is None else self.proj(s)
