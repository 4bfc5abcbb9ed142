"""The training loop's presets (``TRAIN_PRESETS``, ``PRESETS``).

The table is defined with the policy contract (algorithms/common/train_presets.py): every policy's
``config["train"]`` starts from it, and the policies must not import the training package, which
imports them (no import cycle).
"""
from vitacbullet.algorithms.common.train_presets import PRESETS, TRAIN_PRESETS

__all__ = ["PRESETS", "TRAIN_PRESETS"]
