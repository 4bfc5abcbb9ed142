"""Configuration of the ACT baselines: ACT*, ACT + T and TactileACT (Table 1), and ACT's tactile ablation (Table 3).

| policy        | tokens in the transformer encoder (DETR post-norm)                              |
|---------------|---------------------------------------------------------------------------------|
| act           | [z, proprio] + camera tokens (+ one tactile repr, own ResNet, if tactile_repr≠none) |
| act_t         | [z, proprio ‖ pooled tactile features] + camera tokens; tactile through the camera ResNet |
| tactile_act   | [z, proprio] + camera tokens + tactile tokens (own ResNet)                      |

``tactile_repr`` for ``act`` (Table 3): none | raw (tactile RGB) | cumulative (("flow",pad,"cumulative"), 2 ch) |
tmc (1 ch); ``act`` with raw builds the same token groups, and so the same network, as ``tactile_act``.
Touch groups (tactile, TMC, flow; ACT + T's pooled tactile) also carry each pad's magnitude features
(``touch_magnitude``, algorithms/common/magnitude.py): the GroupNorm ResNets alone are blind to input scale.
ViTacMotor shares this configuration and its presets (algorithms/vitacmotor/configuration_vitacmotor.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from vitacbullet.algorithms.common.base import PolicyConfig, check_bool
from vitacbullet.algorithms.common.encoders import NORMS
from vitacbullet.algorithms.common.executor import ENSEMBLE_COEFF
from vitacbullet.errors import VitacError, check_choice
from vitacbullet.schema import TACTILE_REPRS

# decoder_semantics: "all_layers" feeds every decoder layer in sequence (the fix); "first_layer_only"
# reproduces the original ACT code, which read the first layer's output (act#10/#25/#52).
DECODER_SEMANTICS = ("all_layers", "first_layer_only")
# action_frame: "absolute" regresses the joint targets themselves (ACT); "relative" regresses each chunk
# entry minus the current joint/gripper proprio, normalized per chunk step. Absolute targets spread
# over the whole workspace (std up to 0.29 rad on the whiteboard demos), so a small normalized error is
# millimetres at the tool; the next step's offset from the current joints has std 0.010–0.013 rad.
ACTION_FRAMES = ("absolute", "relative")
# tactile_ref: "first" feeds raw tactile images as differences from the episode's first frame (the gel
# before contact), as GelSight-style pipelines do. Why: each episode draws a new random marker pattern
# (sensor randomization), so a raw image is mostly that episode's texture; a from-scratch ResNet learns
# to ignore it and its output goes constant (README, "touch probes"). The difference keeps what contact
# changed: marker motion and shading. "none" is the paper's raw image.
TACTILE_REFS = ("none", "first")

# The family's presets: model sizes ("model") and training-loop entries that differ from the loop's own
# table ("train"; none for this family).
ACT_PRESETS = {
    "tiny": {"model": dict(hidden=64, ffn=128, heads=2, enc_layers=1, dec_layers=2, vae_enc_layers=1, latent_dim=8,
                           chunk_size=8, dropout=0.0, camera_hw=(32, 32), tactile_hw=(24, 32), corr_hw=(24, 32),
                           resnet_width=8),
             "train": {}},
    # cpu: relative actions and 10-step chunks since recipe revision 4 (the whiteboard ladder, results log
    # entries 22-25: relative frame rung 3, 10-step chunks rung 6, whole task 3/15 -> 9/15 with longer
    # training, 15/50 against ACT*'s 3/50 at that recipe)
    "cpu": {"model": dict(hidden=128, ffn=512, heads=4, enc_layers=2, dec_layers=3, vae_enc_layers=2, latent_dim=32,
                          chunk_size=10, action_frame="relative", dropout=0.1, camera_hw=(64, 64), tactile_hw=(48, 64),
                          corr_hw=(36, 48), resnet_width=16, corr_resnet_width=8),
            "train": {}},
    # Table 6 of the paper; images at the simulator's native size; full-width ResNet-18. Relative actions
    # as at the cpu preset (not measured at this size); the paper's 100-step chunks.
    "paper": {"model": dict(hidden=512, ffn=3200, heads=8, enc_layers=4, dec_layers=7, vae_enc_layers=4, latent_dim=32,
                            chunk_size=100, action_frame="relative", beta=10.0, dropout=0.1, camera_hw=(128, 128),
                            tactile_hw=(120, 160), corr_hw=(120, 160), resnet_width=64),
              "train": {}},
}


@dataclass
class ACTConfig(PolicyConfig):
    presets: ClassVar[dict] = ACT_PRESETS
    legacy_defaults: ClassVar[dict] = {"touch_magnitude": False}
    not_options: ClassVar[frozenset] = frozenset({"policy", "preset", "cameras", "pads", "proprio_dim", "action_dim"})
    # policy -> (its default tactile_repr, the ones it accepts)
    tactile_choices: ClassVar[dict] = {"act": ("none", TACTILE_REPRS), "act_t": ("raw", ("raw",)),
                                       "tactile_act": ("raw", ("raw",))}

    policy: str = "act"
    preset: str = "cpu"
    tactile_repr: str = "none"
    fusion: str = "none"
    hidden: int = 128
    ffn: int = 512
    heads: int = 4
    enc_layers: int = 2
    dec_layers: int = 3
    vae_enc_layers: int = 2
    latent_dim: int = 32
    chunk_size: int = 25
    beta: float = 10.0
    dropout: float = 0.1
    camera_hw: tuple = (64, 64)
    tactile_hw: tuple = (48, 64)
    corr_hw: tuple = (36, 48)  # TMC / flow maps: smooth (DIS works on patches), so encoded smaller than tactile RGB
    resnet_width: int = 16
    corr_resnet_width: int = 0  # ResNet width for the 1-2 channel TMC/flow maps (0 = resnet_width)
    backbone_norm: str = "group"  # from scratch, no pretrained BN statistics; GroupNorm has no train/eval gap
    # Log-scale magnitude features of each pad's touch input added to that pad's tokens (ACT + T: to the
    # state input), since the GroupNorm ResNets are blind to input scale (algorithms/common/magnitude.py).
    # False rebuilds the scale-invariant networks of before (same weights and outputs for the same seed).
    touch_magnitude: bool = True
    # Norm of the touch backbones (tactile, TMC/flow); backbone_norm="batch" still makes every backbone
    # BatchNorm, and ACT + T's tactile images go through the camera ResNet, so they follow backbone_norm.
    touch_norm: str = "group"
    decoder_semantics: str = "all_layers"
    action_frame: str = "absolute"
    tactile_ref: str = "none"
    executor: str = "ensemble"  # "ensemble" (temporal ensembling, query every step) | "queue"
    n_action_steps: int = 0  # queue executor: actions run per chunk (0 = the whole chunk)
    ensemble_coeff: float = ENSEMBLE_COEFF
    ensemble_scale: float = 0.0  # the ensemble's bilateral scale σ (executor.py; 0: off, ACT's plain weights)
    cameras: list = field(default_factory=list)
    pads: list = field(default_factory=list)
    proprio_dim: int = 14
    action_dim: int = 7

    def validate_fusion(self) -> None:
        if self.fusion not in (None, "none"):
            raise VitacError(f"--fusion applies to vitacmotor only (got {self.fusion!r} for {self.policy}); drop it")

    def validate(self):
        super().validate()
        check_choice("policy", self.policy, self.tactile_choices)
        self.validate_fusion()
        allowed = self.tactile_choices[self.policy][1]
        if self.tactile_repr not in allowed:
            raise VitacError(f"--tactile-repr {self.tactile_repr!r} is not available for {self.policy}; choose one of: "
                             f"{', '.join(allowed)}")
        check_choice("decoder_semantics", self.decoder_semantics, DECODER_SEMANTICS)
        check_choice("executor", self.executor, ("ensemble", "queue"))
        check_choice("action_frame", self.action_frame, ACTION_FRAMES)
        check_choice("tactile_ref", self.tactile_ref, TACTILE_REFS)
        check_choice("backbone_norm", self.backbone_norm, NORMS)
        check_choice("touch_norm", self.touch_norm, NORMS)
        check_bool("touch_magnitude", self.touch_magnitude)
        if self.hidden % self.heads:
            raise VitacError(f"hidden {self.hidden} must be divisible by heads {self.heads}")
        return self

    @classmethod
    def dataset_fields(cls, name: str, info: dict, model: dict) -> dict:
        shapes = info["shapes"]
        cameras = [c for c in ("third", "wrist") if f"pixels/{c}" in shapes]
        if not cameras:
            raise VitacError("the dataset has no ('pixels', cam) images; the ACT family needs at least one camera")
        return {**super().dataset_fields(name, info, model), "policy": name,
                "tactile_repr": model.get("tactile_repr") or cls.tactile_choices[name][0],
                "fusion": model.get("fusion") or cls.__dataclass_fields__["fusion"].default,
                "cameras": cameras, "pads": [p for p in ("left", "right") if f"tactile/{p}" in shapes]}
