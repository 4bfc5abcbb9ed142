"""Policy names -> implementing classes, imported lazily so one policy's import cost is paid only when used."""
from __future__ import annotations

import importlib

from vitacbullet.errors import check_choice
from vitacbullet.schema import POLICIES

# name -> "module:Class" under vitacbullet.algorithms
POLICY_CLASSES = {
    "act": "act.modeling_act:ACTPolicy",
    "act_t": "act.modeling_act:ACTPolicy",
    "tactile_act": "act.modeling_act:ACTPolicy",
    "vitacmotor": "act.modeling_act:ACTPolicy",
    "dp": "diffusion.modeling_diffusion:DiffusionPolicy",
    "policy_consensus": "consensus.modeling_consensus:PolicyConsensus",
}
assert set(POLICY_CLASSES) == set(POLICIES)


def policy_class(name: str):
    check_choice("policy", name, POLICIES)
    mod, cls = POLICY_CLASSES[name].split(":")
    return getattr(importlib.import_module(f"vitacbullet.algorithms.{mod}"), cls)
