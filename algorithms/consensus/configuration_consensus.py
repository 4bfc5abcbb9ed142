"""Configuration of Policy Consensus (``policy_consensus``): Diffusion Policy's fields plus the experts.

Presets: Diffusion Policy's (algorithms/diffusion/configuration_diffusion.py) with these changes at
``cpu``. Each denoising step runs one U-Net per expert, and on one core a cpu-preset U-Net call is
dispatch-bound (~80 small ops): two 3-level U-Nets cost twice DP's chunk time, and one grouped pass
was slower still. So each expert has a 2-level U-Net, and the touch expert's two pads share one
encoder and go through it as one batch (a ResNet call at batch 4 costs about what it costs at 2).
Two experts per training step cost ~1.8x DP's step time, so the cpu run keeps 4000 steps.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from vitacbullet.algorithms.diffusion.configuration_diffusion import DP_PRESETS, DiffusionConfig
from vitacbullet.errors import VitacError, check_choice

CONSENSUS_PRESETS = {
    "tiny": DP_PRESETS["tiny"],
    "cpu": {"model": {**DP_PRESETS["cpu"]["model"], "down_dims": (32, 64), "share_pad_encoder": True},
            "train": {**DP_PRESETS["cpu"]["train"], "steps": 4000}},
    "paper": DP_PRESETS["paper"],
}


@dataclass
class ConsensusConfig(DiffusionConfig):
    """Policy Consensus: one diffusion expert per modality, mixed by a router (or fixed weights)."""

    presets: ClassVar[dict] = CONSENSUS_PRESETS
    not_options: ClassVar[frozenset] = DiffusionConfig.not_options | {"expert_configs", "fixed_weights"}

    tactile_repr: str = "raw"
    experts: tuple = ("vision", "touch")  # modalities; each expert also sees proprio
    router_hidden: int = 128
    # Fixed-weight composition of separately trained ``dp`` experts: their configs and the weights.
    # When set, there is no router and ``experts`` is ignored.
    expert_configs: list = field(default_factory=list)
    fixed_weights: list = field(default_factory=list)

    def validate(self) -> "ConsensusConfig":
        super().validate()
        if self.expert_configs:
            if len(self.fixed_weights) != len(self.expert_configs):
                raise VitacError(f"{len(self.expert_configs)} experts but {len(self.fixed_weights)} fixed weights; "
                                 "give one weight per expert")
            return self
        for m in self.experts:
            check_choice("consensus expert", m, ("vision", "touch"))
        if "vision" in self.experts and not self.use_vision:
            raise VitacError("the vision expert needs cameras; set cameras or drop 'vision' from experts")
        if "touch" in self.experts and not self.use_tactile:
            raise VitacError("the touch expert needs tactile input; set tactile_repr to raw, cumulative or tmc")
        if len(self.experts) < 1:
            raise VitacError("policy_consensus needs at least one expert")
        return self
