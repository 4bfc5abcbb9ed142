"""ViTacMotor (the paper's method): ACT's CVAE policy with its own tokenizers and fusion encoder.

What it changes in ``ACTPolicy``: the tactile image and its motion correlation (TMC, or cumulative
flow) are two modalities with their own ResNets (T and Corr), proprio enters through an MLP, and the
encoder fuses p / I / T / Corr by ``fusion``: MoT (per-modality weights, one global attention; the
paper's eqs. 4–7), concat (one dense stack) or cross_attn (robot + vision and touch as two streams).
T and Corr tokens carry their pad's magnitude features as ACT's touch groups do (``touch_magnitude``): TMC
is the paper's force-magnitude cue, which a GroupNorm ResNet alone cannot see.
"""
from __future__ import annotations

from torch import nn

from vitacbullet.algorithms.act.modeling_act import ACTPolicy, camera_group, repr_groups
from vitacbullet.algorithms.common.base import register_policy
from vitacbullet.algorithms.vitacmotor.configuration_vitacmotor import ViTacMotorConfig
from vitacbullet.algorithms.vitacmotor.mot import FusionEncoder


@register_policy("vitacmotor")
class ViTacMotorPolicy(ACTPolicy):
    config_class = ViTacMotorConfig

    def token_groups(self, cfg: ViTacMotorConfig) -> list[dict]:
        g = [camera_group(cfg)]
        if cfg.pads and cfg.tactile_repr != "none":
            groups = repr_groups(cfg)
            g.append(groups["raw"])
            if cfg.tactile_repr in ("tmc", "cumulative"):
                g.append(groups[cfg.tactile_repr])
        return g

    def make_state_proj(self, n_in: int, d: int) -> nn.Module:
        """The paper's proprio MLP encoder."""
        return nn.Sequential(nn.Linear(n_in, d), nn.ReLU(), nn.Linear(d, d))

    def make_encoder(self, cfg: ViTacMotorConfig, n_modalities: int) -> nn.Module:
        return FusionEncoder(cfg.fusion, cfg.enc_layers, cfg.hidden, cfg.heads, cfg.ffn, cfg.dropout, n_modalities)

    def segments(self, segments: list, sizes: dict, total: int) -> list:
        if self.cfg.fusion == "cross_attn":  # stream A = state + vision, stream B = tactile modalities
            split = sizes["p"] + sizes.get("I", 0)
            return [(0, split), (split, total)]
        return segments
