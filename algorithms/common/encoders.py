"""Image encoders written without torchvision (it does not import beside the CPU torch wheel).

``ResNet18`` follows He et al. (2016): a 7×7 stem, four stages of two BasicBlocks (64, 128, 256,
512 channels). ``norm="batch"`` matches torchvision; ``norm="group"`` is what Diffusion Policy uses
(BatchNorm and EMA do not mix). ``width`` scales every stage, so tiny presets can use 16 or 32.
Weights train from scratch; ``load_state_dict`` accepts torchvision-named keys for users with
local pretrained weights.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


NORMS = ("group", "batch")


def _norm(kind: str, c: int) -> nn.Module:
    if kind == "batch":
        return nn.BatchNorm2d(c)
    if kind == "group":
        return nn.GroupNorm(max(1, c // 16), c)
    raise ValueError(f"unknown norm {kind!r}; choose 'batch' or 'group'")


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int, norm: str):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = _norm(norm, cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = _norm(norm, cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _norm(norm, cout))

    def forward(self, x):
        idt = x if self.downsample is None else self.downsample(x)
        y = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(y)) + idt)


class ResNet18(nn.Module):
    """ResNet-18 trunk returning the last feature map (B, C, H/32, W/32); no pooling, no fc."""

    def __init__(self, in_channels: int = 3, width: int = 64, norm: str = "batch"):
        super().__init__()
        w = [width, width * 2, width * 4, width * 8]
        self.out_channels = w[-1]
        self.conv1 = nn.Conv2d(in_channels, w[0], 7, 2, 3, bias=False)
        self.bn1 = _norm(norm, w[0])
        layers, cin = [], w[0]
        for i, c in enumerate(w):
            stride = 1 if i == 0 else 2
            layers.append(nn.Sequential(BasicBlock(cin, c, stride, norm), BasicBlock(c, c, 1, norm)))
            cin = c
        self.layer1, self.layer2, self.layer3, self.layer4 = layers

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.max_pool2d(F.relu(self.bn1(self.conv1(x))), 3, 2, 1)
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


class SpatialSoftmax(nn.Module):
    """Keypoints from a feature map (Levine et al. 2016): softmax over space, expected x/y per channel."""

    def __init__(self, in_channels: int, num_kp: int = 32):
        super().__init__()
        self.proj = nn.Conv2d(in_channels, num_kp, 1)
        self.out_features = num_kp * 2

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        b, _, h, w = feat.shape
        logits = self.proj(feat).flatten(2)  # B, K, HW
        attn = logits.softmax(-1)
        ys = torch.linspace(-1, 1, h, device=feat.device, dtype=feat.dtype)
        xs = torch.linspace(-1, 1, w, device=feat.device, dtype=feat.dtype)
        gy, gx = torch.meshgrid(ys, xs, indexing="ij")
        grid = torch.stack([gx.flatten(), gy.flatten()], -1)  # HW, 2
        return (attn @ grid).flatten(1)  # B, 2K


def resize(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """Bilinear, antialiased resize of a (..., C, H, W) float tensor (the torchvision-free Resize)."""
    if tuple(x.shape[-2:]) == tuple(hw):
        return x
    lead = x.shape[:-3]
    y = F.interpolate(x.reshape(-1, *x.shape[-3:]), size=hw, mode="bilinear", antialias=True,
                      align_corners=False)
    return y.reshape(*lead, *y.shape[-3:])


def rgb_image(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """(B, H, W, 3) RGB, uint8 (0–255) or float (0–1) -> (B, 3, h, w) float in [0, 1] resized to ``hw``.

    uint8 is resized first, then converted: resizing the uint8 channels-last view costs about a tenth of
    resizing floats, and differs from it by the rounding to uint8 (at most 1/255).
    """
    x = x.permute(0, 3, 1, 2)
    if x.dtype != torch.uint8:
        return resize(x.float(), hw)
    return resize(x, hw).float() / 255.0
