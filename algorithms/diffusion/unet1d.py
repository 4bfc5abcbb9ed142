"""The 1-D temporal convolution U-Net of Diffusion Policy (Chi et al. 2023), our own implementation.

The noisy action sequence (B, T, A) is convolved over time. Every residual block is FiLM-conditioned
(per-channel scale and bias) on [diffusion-step embedding ‖ global observation features]; blocks are
Conv1d → GroupNorm → Mish. ``down_dims`` gives the channel width per level; every level but the last
halves the time axis, so the horizon must be divisible by 2^(len(down_dims) − 1).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vitacbullet.errors import VitacError


class SinusoidalEmbedding(nn.Module):
    """Transformer-style sinusoidal embedding of the (integer) diffusion step."""

    def __init__(self, dim: int):
        super().__init__()
        if dim % 2:
            raise VitacError(f"diffusion step embedding dim must be even, got {dim}")
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000) * torch.arange(half, device=t.device, dtype=torch.float32) / (half - 1))
        ang = t.float()[:, None] * freqs[None]
        return torch.cat([ang.sin(), ang.cos()], -1)


class Conv1dBlock(nn.Module):
    def __init__(self, cin: int, cout: int, kernel: int, groups: int):
        super().__init__()
        self.conv = nn.Conv1d(cin, cout, kernel, padding=kernel // 2)
        self.norm = nn.GroupNorm(groups, cout)

    def forward(self, x):
        return F.mish(self.norm(self.conv(x)))


class FiLMResBlock(nn.Module):
    """Two conv blocks; the first one's output is modulated by scale·h + bias predicted from ``cond``."""

    def __init__(self, cin: int, cout: int, cond_dim: int, kernel: int, groups: int):
        super().__init__()
        self.block1 = Conv1dBlock(cin, cout, kernel, groups)
        self.block2 = Conv1dBlock(cout, cout, kernel, groups)
        self.film = nn.Linear(cond_dim, 2 * cout)
        self.skip = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x, cond):
        h = self.block1(x)
        scale, bias = self.film(F.mish(cond)).unsqueeze(-1).chunk(2, dim=1)
        h = self.block2(scale * h + bias)
        return h + self.skip(x)


class ConditionalUnet1D(nn.Module):
    def __init__(self, action_dim: int, global_cond_dim: int, down_dims=(256, 512, 1024),
                 step_embed_dim: int = 128, kernel_size: int = 5, n_groups: int = 8):
        super().__init__()
        down_dims = tuple(down_dims)
        bad = [d for d in down_dims if d % n_groups]
        if bad:
            raise VitacError(f"U-Net widths {bad} are not divisible by n_groups={n_groups}; pick multiples of it")
        self.n_down = len(down_dims) - 1
        self.step_embed = nn.Sequential(SinusoidalEmbedding(step_embed_dim),
                                        nn.Linear(step_embed_dim, step_embed_dim * 4), nn.Mish(),
                                        nn.Linear(step_embed_dim * 4, step_embed_dim))
        cond_dim = step_embed_dim + global_cond_dim
        dims = (action_dim,) + down_dims
        pairs = list(zip(dims[:-1], dims[1:]))

        def res(cin, cout):
            return FiLMResBlock(cin, cout, cond_dim, kernel_size, n_groups)

        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(pairs):
            last = i == len(pairs) - 1
            self.down.append(nn.ModuleList([res(cin, cout), res(cout, cout),
                                            nn.Conv1d(cout, cout, 3, 2, 1) if not last else nn.Identity()]))
        mid = down_dims[-1]
        self.mid = nn.ModuleList([res(mid, mid), res(mid, mid)])
        self.up = nn.ModuleList()
        # One up level per halving; each consumes the matching skip and doubles the time axis back.
        # (The finest skip, at full resolution, is not concatenated, as in the reference.)
        for cin, cout in reversed(pairs[1:]):
            self.up.append(nn.ModuleList([res(cout * 2, cin), res(cin, cin), nn.ConvTranspose1d(cin, cin, 4, 2, 1)]))
        self.final = nn.Sequential(Conv1dBlock(down_dims[0], down_dims[0], kernel_size, n_groups),
                                   nn.Conv1d(down_dims[0], action_dim, 1))

    def check_horizon(self, horizon: int) -> None:
        if horizon % (2 ** self.n_down):
            raise VitacError(f"horizon {horizon} is not divisible by 2^{self.n_down} (one halving per U-Net level "
                             f"but the last); choose a multiple of {2 ** self.n_down} or fewer down_dims")

    def forward(self, x: torch.Tensor, t: torch.Tensor, global_cond: torch.Tensor) -> torch.Tensor:
        """x: (B, T, A) noisy actions, t: (B,) steps, global_cond: (B, C) -> (B, T, A)."""
        self.check_horizon(x.shape[1])
        cond = torch.cat([self.step_embed(t), global_cond], -1)
        h = x.transpose(1, 2)
        skips = []
        for r1, r2, down in self.down:
            h = r2(r1(h, cond), cond)
            skips.append(h)
            h = down(h)
        for r in self.mid:
            h = r(h, cond)
        for r1, r2, up in self.up:
            h = torch.cat([h, skips.pop()], 1)
            h = up(r2(r1(h, cond), cond))
        return self.final(h).transpose(1, 2)
