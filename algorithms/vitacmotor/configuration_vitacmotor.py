"""Configuration of ViTacMotor, the paper's method, and its ablations (Tables 2 and 4).

Tokens: p=[z, proprio MLP], I=cameras, T=tactile, Corr=TMC, each modality with its own ResNet; the
encoder fuses them by ``fusion``: mot (MoT, the paper's residual form, default) | concat | cross_attn.
``tactile_repr``: tmc (T + Corr, default) | raw (T only) | cumulative (T + cumulative flow as the Corr
modality) | none (vision + proprio only). Table 2: Base = raw+concat, +TMC = tmc+concat, +MoT = raw+mot,
full = tmc+mot. Table 4: concat / cross_attn / mot, all with tmc.

Every other field is ACT's (algorithms/act/configuration_act.py), and so are the presets: the paper
compares ViTacMotor with the ACT baselines at one model size.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from vitacbullet.algorithms.act.configuration_act import ACT_PRESETS, ACTConfig
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import FUSIONS, TACTILE_REPRS

VITACMOTOR_PRESETS = ACT_PRESETS


@dataclass
class ViTacMotorConfig(ACTConfig):
    presets: ClassVar[dict] = VITACMOTOR_PRESETS
    tactile_choices: ClassVar[dict] = {"vitacmotor": ("tmc", TACTILE_REPRS)}

    policy: str = "vitacmotor"
    tactile_repr: str = "tmc"
    fusion: str = "mot"

    def validate_fusion(self) -> None:
        check_choice("fusion", self.fusion, FUSIONS)
        if self.fusion == "cross_attn" and self.tactile_repr == "none":
            raise VitacError("fusion 'cross_attn' needs tactile tokens to attend to; use --tactile-repr tmc|raw|cumulative")
